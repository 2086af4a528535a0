"""Every Zenoh key expression scott-dt uses, in one place (documented in docs/KEYS.md).

    dt/<scene>/gainmap                       get: the DT's gain map; put on every new version
    dt/<scene>/config                        put: scene changes (move an access point); get: current scene
    dt/<scene>/heatmap                       get: PNG of the map, overlays from selector parameters
    dt/<scene>/solve/<method>                get: one solve by any live solver instance
    dt/<scene>/solve/<method>/@<instance>    get: one solve by that instance (the planner's load spreading)
    dt/<scene>/solvers/<instance>            liveliness token: the solver instances that serve the scene
    dt/<scene>/plan                          get: the planner's entry point; replies with a job handle
    dt/<scene>/jobs                          get: the plan jobs, newest first, `limit=N;after=<id>` a page
    dt/<scene>/jobs/<id>[/<part>]            get: job status / progress / result / cancel; put: every part
    dt/<scene>/robot/<id>/<part>             robot simulator: get navigate (-> a drive job), put pose,
                                             get trajectory (the last drive's), put gain (what it measures),
                                             put path (the path it follows: at a drive's start and each replan)
    dt/<scene>/drives[/<id>[/<part>]]        the robot's drive jobs (listed, progress, result, cancel)
    dt/health/<service>/<instance>           liveliness token, and a queryable with version and uptime
    dt/<scene>/ask                           get: a natural-language request -> a plan job (its `request` part)
    dt/vlm/config                            put: switch the planner's active VLM site; get: sites and order
    dt/vlm/<site>/chat                       get: one chat completion at that VLM site
    dt/vlm/sites/<site>                      liveliness token of each VLM site
    dt/launcher/status                       get: the local launcher's children (up, starting, frozen, restarting)

Instance names sit in a verbatim chunk (`@name`): wildcards never match it, so
`dt/lab/solve/*` reaches the shared queryables only, never a per-instance one.
"""

from __future__ import annotations

import re

from common.errors import InputError
from common.text import shown

ROOT = "dt"
VLM_CONFIG = f"{ROOT}/vlm/config"
HEALTH_ALL = f"{ROOT}/health/**"
LAUNCHER_STATUS = f"{ROOT}/launcher/status"  # get: every child of `scott-dt up`, its state, restarts and faults
JOB_PARTS = ("progress", "request", "coarse", "focus", "path", "result")  # a plan job's parts
CANCEL = "cancel"  # get <job>/cancel cancels a job; put <job>/cancel announces it
ROBOT_PARTS = ("navigate", "pose", "trajectory", "gain", "path")  # gain: what it measures; path: what it follows

QUOTED = 40  # characters of an untrusted name quoted in an error message (common.text.shown)
MAX_NAME = 64  # characters of any name in a key: every key stays far below Zenoh's 64 KiB limit
_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")  # fullmatch: "$" would let a final newline through


def chunk(value: str, what: str) -> str:
    """A name that is safe as one key chunk (no '/', wildcards, '@', '$', '?', ';'), at most MAX_NAME long.

    Every name from outside (instance names in liveliness tokens, job ids, robot ids, site names)
    passes here before a key is built from it.

    >>> chunk("solver-1", "instance")
    'solver-1'
    >>> chunk("x" * 65518, "instance")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    common.errors.InputError: instance 'xxx...x… (65,520 characters) must be 1-64 letters, digits, '_', '.' or '-'
    """
    if not isinstance(value, str) or len(value) > MAX_NAME or not _CHUNK.fullmatch(value):
        raise InputError("bad_name", f"{what} {shown(value, QUOTED)} must be 1-{MAX_NAME} letters, digits, '_', '.' "
                         "or '-'")
    return value


def gainmap(scene: str) -> str:
    return f"{ROOT}/{chunk(scene, 'scene')}/gainmap"


def scene_config(scene: str) -> str:
    return f"{ROOT}/{chunk(scene, 'scene')}/config"


def heatmap(scene: str) -> str:
    return f"{ROOT}/{chunk(scene, 'scene')}/heatmap"


def solve(scene: str, method: str = "*") -> str:
    """The shared solve key; `method="*"` is what each solver instance declares."""
    return f"{ROOT}/{chunk(scene, 'scene')}/solve/{_or_any(method, 'method')}"


def solve_instance(scene: str, instance: str, method: str = "*") -> str:
    return f"{solve(scene, method)}/@{chunk(instance, 'instance')}"


def solvers(scene: str, instance: str = "*") -> str:
    """Scene-scoped liveliness of solver instances (the health token does not name the scene)."""
    return f"{ROOT}/{chunk(scene, 'scene')}/solvers/{_or_any(instance, 'instance')}"


def parse_solver(scene: str, key: str) -> str:
    """The instance of a `dt/<scene>/solvers/<instance>` liveliness key; InputError for anything else.

    >>> parse_solver("lab", "dt/lab/solvers/host-12")
    'host-12'
    """
    parts = key.split("/")
    if len(parts) != 4 or parts[:3] != [ROOT, scene, "solvers"]:
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {ROOT}/{scene}/solvers/<instance>")
    return chunk(parts[3], "solver instance")


def parse_solve(scene: str, key: str) -> tuple[str, str | None]:
    """(method, instance or None) of a solve query's key: `dt/<scene>/solve/<method>[/@<instance>]`, concrete.

    >>> parse_solve("lab", "dt/lab/solve/astar/@s1"), parse_solve("lab", "dt/lab/solve/dpwastar")
    (('astar', 's1'), ('dpwastar', None))
    >>> parse_solve("lab", "dt/**")
    Traceback (most recent call last):
    ...
    common.errors.InputError: 'dt/**' is not dt/lab/solve/<method>[/@<instance>]: ask one method's key, no wildcards
    """
    parts = key.split("/")
    if len(parts) not in (4, 5) or parts[:3] != [ROOT, scene, "solve"] or not _name(parts[3]) or (
            len(parts) == 5 and not (parts[4].startswith("@") and _name(parts[4][1:]))):
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {ROOT}/{scene}/solve/<method>[/@<instance>]: "
                         "ask one method's key, no wildcards")
    return parts[3], parts[4][1:] if len(parts) == 5 else None


def plan(scene: str) -> str:
    return f"{ROOT}/{chunk(scene, 'scene')}/plan"


def ask(scene: str) -> str:
    return f"{ROOT}/{chunk(scene, 'scene')}/ask"


def jobs(scene: str) -> str:
    """The plan jobs' prefix of a scene (the planner's job store)."""
    return f"{ROOT}/{chunk(scene, 'scene')}/jobs"


def job(scene: str, job_id: str, part: str | None = None) -> str:
    """A plan job's key: `job("lab", "ab12", "result")` -> 'dt/lab/jobs/ab12/result'."""
    return job_key(f"{ROOT}/{chunk(scene, 'scene')}/jobs", job_id, part)


def job_key(prefix: str, job_id: str, part: str | None = None, parts=JOB_PARTS) -> str:
    """The key of a job (or one of its parts) under a job store's prefix.

    >>> job_key("dt/lab/robot/r1/jobs", "ab12", "cancel")
    'dt/lab/robot/r1/jobs/ab12/cancel'
    """
    base = f"{prefix}/{_or_any(job_id, 'job id')}"
    if part is None:
        return base
    if part not in (*parts, CANCEL):
        raise InputError("bad_key", f"job part {shown(part, QUOTED)} is not one of {', '.join((*parts, CANCEL))}")
    return f"{base}/{part}"


def parse_job_key(prefix: str, key: str, parts=JOB_PARTS) -> tuple[str, str | None]:
    """(job id, part or None) from a key under a job store's prefix; InputError otherwise."""
    head = f"{prefix}/"
    rest = key[len(head):].split("/") if key.startswith(head) else []
    if len(rest) not in (1, 2) or not _name(rest[0]) or (len(rest) == 2 and rest[1] not in (*parts, CANCEL)):
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {head}<id> or "
                         f"{head}<id>/<{'|'.join((*parts, CANCEL))}>")
    return rest[0], (rest[1] if len(rest) == 2 else None)


def _name(value: str) -> bool:
    """Whether `value` is a valid key chunk (see `chunk`)."""
    return isinstance(value, str) and len(value) <= MAX_NAME and bool(_CHUNK.fullmatch(value))


def drives(scene: str) -> str:
    """The robot simulator's drive jobs' prefix (its job store)."""
    return f"{ROOT}/{chunk(scene, 'scene')}/drives"


DRIVE_PARTS = ("progress", "result")


def robot(scene: str, robot_id: str, part: str) -> str:
    """`robot("lab", "r1", "pose")` -> 'dt/lab/robot/r1/pose'; robot_id may be '*'."""
    if part not in ROBOT_PARTS:
        raise InputError("bad_key", f"robot part {shown(part, QUOTED)} is not one of {', '.join(ROBOT_PARTS)}")
    return f"{ROOT}/{chunk(scene, 'scene')}/robot/{_or_any(robot_id, 'robot id')}/{part}"


def parse_robot(scene: str, key: str) -> tuple[str, str]:
    """(robot id, part) from a `robot(scene, id, part)` key."""
    parts = key.split("/")
    if len(parts) != 5 or parts[:3] != [ROOT, scene, "robot"] or parts[4] not in ROBOT_PARTS or not _name(parts[3]):
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {ROOT}/{scene}/robot/<id>/<{'|'.join(ROBOT_PARTS)}>")
    return parts[3], parts[4]


def health(service: str, instance: str = "*") -> str:
    return f"{ROOT}/health/{chunk(service, 'service')}/{_or_any(instance, 'instance')}"


def parse_health(key: str) -> tuple[str, str]:
    """(service, instance) from a `dt/health/<service>/<instance>` key."""
    parts = key.split("/")
    if len(parts) != 4 or parts[:2] != [ROOT, "health"] or not (_name(parts[2]) and _name(parts[3])):
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {ROOT}/health/<service>/<instance>")
    return parts[2], parts[3]


def _or_any(value: str, what: str) -> str:
    """A name, or '*' for any (subscriptions and wildcard queries)."""
    return value if value == "*" else chunk(value, what)


# -- VLM (chat) --
VLM_RESERVED = ("config", "sites")  # chunks under dt/vlm/ that are not site names


_SITE = re.compile(r"[A-Za-z][A-Za-z0-9_.-]*")  # a name people give a site: a letter first, never "-0"


def vlm_site_name(site: str) -> str:
    """A VLM site name (edge, cloud, ...): one key chunk that starts with a letter, and not one of
    dt/vlm/'s own chunks.

    >>> vlm_site_name("edge")
    'edge'
    >>> vlm_site_name("-0")
    Traceback (most recent call last):
    ...
    common.errors.InputError: VLM site '-0' must start with a letter
    """
    if not _SITE.fullmatch(chunk(site, "VLM site")):
        raise InputError("bad_name", f"VLM site {shown(site, QUOTED)} must start with a letter")
    if site in VLM_RESERVED:
        raise InputError("bad_name", f"VLM site {site!r} is reserved (not one of {', '.join(VLM_RESERVED)})")
    return site


def vlm_chat(site: str) -> str:
    """The chat queryable of one VLM site: get with a `chat_request` payload and a long timeout.

    >>> vlm_chat("edge")
    'dt/vlm/edge/chat'
    """
    return f"{ROOT}/vlm/{vlm_site_name(site)}/chat"


def vlm_sites(site: str = "*") -> str:
    """Liveliness of the VLM sites: one token per running VLM service, `dt/vlm/sites/<site>`.

    >>> vlm_sites(), vlm_sites("cloud")
    ('dt/vlm/sites/*', 'dt/vlm/sites/cloud')
    """
    return f"{ROOT}/vlm/sites/{site if site == '*' else vlm_site_name(site)}"


def parse_vlm_site(key: str) -> str:
    """The site of a `dt/vlm/sites/<site>` liveliness key.

    >>> parse_vlm_site("dt/vlm/sites/edge")
    'edge'
    """
    parts = key.split("/")
    if len(parts) != 4 or parts[:3] != [ROOT, "vlm", "sites"]:
        raise InputError("bad_key", f"{shown(key, QUOTED)} is not {ROOT}/vlm/sites/<site>")
    return vlm_site_name(parts[3])


# -- ROS 2 --
# The ROS 2 side's own keys (topics, services, tokens) follow the ROS conventions: common/ros/naming.py.
def job_results(scene: str) -> str:
    """Every plan job's result publication of a scene (the ros2 service turns them into nav_msgs/Path).

    >>> job_results("lab")
    'dt/lab/jobs/*/result'
    """
    return job(scene, "*", "result")


def robot_gains(scene: str) -> str:
    """Every robot's measurements of a scene (the gain-map service fuses them into the twin).

    >>> robot_gains("lab")
    'dt/lab/robot/*/gain'
    """
    return robot(scene, "*", "gain")


def robot_paths(scene: str) -> str:
    """Every robot's followed paths of a scene (each drive's first, then each replan).

    >>> robot_paths("lab")
    'dt/lab/robot/*/path'
    """
    return robot(scene, "*", "path")


def robot_poses(scene: str) -> str:
    """Every robot's pose publication of a scene.

    >>> robot_poses("lab")
    'dt/lab/robot/*/pose'
    """
    return robot(scene, "*", "pose")
