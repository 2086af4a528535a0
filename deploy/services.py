"""The one list of scott-dt's processes and identities: every fact about a service lives in its spec.

Read by the local launcher (deploy/launcher.py), the compose generator (deploy/compose.py ->
docker-compose.yml), the secure profile's access control (deploy/secure/acl.py) and the key docs
(`python -m deploy.services --keys` -> the generated parts of docs/KEYS.md).  None of them names a
service: a new service is its package and one `ServiceSpec` here (then regenerate compose and KEYS.md).

Every service is configured by environment only (SCOTT_DT_*), so the same entry serves both
bring-ups: the launcher adds the router endpoint, scene and instance name; compose adds the
router's service name and leaves instance names to the container hostnames.

    python -m deploy.services --keys            rewrite the generated parts of docs/KEYS.md
    python -m deploy.services --keys --check    exit 1 if they are not what this generates

>>> [s.name for s in SERVICES][:3], ROUTER.name, LAUNCHER.module
(['gainmap', 'solver', 'heatmap'], 'router', None)
>>> by_name("planner").grants["query"][:2]
('dt/<scene>/solve/**', 'dt/vlm/*/chat')
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import textwrap
from pathlib import Path

from common import keys, methods
from common.files import generated

HEALTH_CHECK = ("python", "-m", "services.healthcheck")  # + the service's name: compose's healthcheck


@dataclasses.dataclass(frozen=True)
class ServiceSpec:
    name: str                    # compose service, log file prefix, certificate CN, and dt/health/<name>/...
    module: str | None           # run as `python -m <module>`; None: an identity without a process of ours
    replicas: int = 1            # the launcher's and compose's default instance count
    env: dict = dataclasses.field(default_factory=dict)  # on top of the common SCOTT_DT_* variables
    compose_env: dict = dataclasses.field(default_factory=dict)  # compose only: container names, host pass-through
    # the launcher only: values with ${VAR} / ${VAR:-default} from the bring-up's free ports and environment
    launch_env: dict = dataclasses.field(default_factory=dict)
    free_ports: tuple[str, ...] = ()  # launcher: env vars given a free local port (unless the environment sets one)
    page: str | None = None      # launcher: the env var with the HOST:PORT people open in a browser
    # access control (deploy/secure/acl.py): {message: key expressions} it may send beyond what anyone may
    grants: dict = dataclasses.field(default_factory=dict)
    instance_keys: bool = False  # its instances serve their own verbatim keys (.../@<instance>): named in the rules
    instance_grants: dict = dataclasses.field(default_factory=dict)  # {rule label: messages} on those instance keys
    ros: bool = False            # sends on the ROS 2 keys (deploy/secure/acl.py ros_keys)
    secrets: tuple[str, ...] = ()  # env vars only this service keeps ("$VAR": the variable VAR names)
    ports: tuple[str, ...] = ()  # compose: published ports ("8088:8088")
    volumes: tuple[str, ...] = ()  # compose: named volumes ("dt-cache:/var/cache/scott-dt")
    profiles: dict = dataclasses.field(default_factory=dict)  # compose: {profile: env}, a <name>-<profile> service each
    health: tuple[str, ...] = HEALTH_CHECK
    start_s: int = 120           # compose: the healthcheck's start period (measured start times, deploy/compose.py)
    about: str = ""              # docs/KEYS.md: what it is

    @property
    def command(self) -> list[str]:
        return ["python", "-m", self.module]

    def instances(self, n: int | None = None) -> list[str]:
        """Its instance names as the launcher and compose name them.

        >>> by_name("solver").instances(), by_name("solver").instances(3)[-1]
        (['solver-1', 'solver-2'], 'solver-3')
        """
        return [f"{self.name}-{k}" for k in range(1, (self.replicas if n is None else n) + 1)]


# -- key expressions for the grants, from common/keys.py's builders ------------------------------------
_SCENE = "_scene_"  # a valid scene chunk, written back as `<scene>` (the ACL expands it per scene)


def scene_key(key: str) -> str:
    """A key built for the placeholder scene, as the ACL writes it.

    >>> scene_key(keys.plan(_SCENE))
    'dt/<scene>/plan'
    """
    return key.replace(f"{keys.ROOT}/{_SCENE}/", f"{keys.ROOT}/<scene>/")


def tree(key: str, up: int = 0) -> str:
    """Everything under a key (`up` chunks above it): `<key>/**`.

    >>> tree(keys.jobs(_SCENE)), tree(keys.solve(_SCENE), up=1)
    ('dt/<scene>/jobs/**', 'dt/<scene>/solve/**')
    """
    return scene_key(key.rsplit("/", up)[0] if up else key) + "/**"


_SITE = "anysite"  # a valid VLM site name, written back as `*`


def any_site(key: str) -> str:
    """A VLM site's key with any site: `dt/vlm/*/chat`.

    >>> any_site(keys.vlm_chat(_SITE))
    'dt/vlm/*/chat'
    """
    return key.replace(f"/{_SITE}/", "/*/")


def instance_key(instance: str) -> str:
    """The key an instance with its own keys serves (a solver: the planner's round robin reaches it there).

    >>> instance_key("solver-1")
    'dt/<scene>/solve/*/@solver-1'
    """
    return scene_key(keys.solve_instance(_SCENE, instance))


PLAN, ASK, JOBS = scene_key(keys.plan(_SCENE)), scene_key(keys.ask(_SCENE)), tree(keys.jobs(_SCENE))
GAINMAP, CONFIG = scene_key(keys.gainmap(_SCENE)), scene_key(keys.scene_config(_SCENE))
HEATMAP, SOLVE = scene_key(keys.heatmap(_SCENE)), tree(keys.solve(_SCENE), up=1)
ROBOTS, DRIVES = tree(keys.robot(_SCENE, "*", "pose"), up=2), tree(keys.drives(_SCENE))
DRIVE_ANY = scene_key(keys.job_key(keys.drives(_SCENE), "*"))
DRIVE_CANCEL = scene_key(keys.job_key(keys.drives(_SCENE), "*", keys.CANCEL))
VLM_CHAT = any_site(keys.vlm_chat(_SITE))
COMMAND_ROBOTS = (scene_key(keys.robot(_SCENE, "*", "navigate")), DRIVES)  # a drive starts, or is cancelled
# what any certified client may ask (the planner, maps, the scene, heatmaps, health, robots' poses, drives)
CLIENT_QUERIES = (PLAN, ASK, JOBS, GAINMAP, CONFIG, HEATMAP, keys.HEALTH_ALL, keys.VLM_CONFIG,
                  scene_key(keys.robot_poses(_SCENE)), scene_key(keys.robot(_SCENE, "*", "trajectory")),
                  scene_key(keys.drives(_SCENE)), DRIVE_ANY, *(scene_key(keys.job_key(keys.drives(_SCENE), "*", part)) for part in keys.DRIVE_PARTS),
                  keys.LAUNCHER_STATUS)
OPERATOR_PUTS = (CONFIG, keys.VLM_CONFIG, DRIVE_CANCEL)  # an operator moves access points, switches sites, stops

# -- the specs ---------------------------------------------------------------------------------------
ROUTER = ServiceSpec("router", "services.router", about="the Zenoh router every process connects to")

SERVICES: tuple[ServiceSpec, ...] = (
    ServiceSpec("gainmap", "services.gainmap", env={"SCOTT_DT_BACKEND": "model"},
                grants={"declare_queryable": (GAINMAP, CONFIG), "put": (GAINMAP, CONFIG)},
                volumes=("dt-cache:/var/cache/scott-dt",), about="the twin's gain map and scene"),
    ServiceSpec("solver", "services.solver", replicas=2,
                grants={"declare_queryable": (SOLVE,), "liveliness_token": (scene_key(keys.solvers(_SCENE)),),
                        "put": (scene_key(keys.job(_SCENE, "*", "progress")),)},
                instance_keys=True, instance_grants={"instances": ("declare_queryable", "reply")},
                about="one path search per query (the planner round-robins over its instances)"),
    ServiceSpec("heatmap", "services.heatmap", grants={"declare_queryable": (HEATMAP,)},
                about="PNG heatmaps of the gain map"),
    ServiceSpec("robot", "services.robot", env={"SCOTT_DT_ROBOTS": "r1,r2"},
                grants={"declare_queryable": (ROBOTS, DRIVES), "put": (ROBOTS, DRIVES)},
                about="the simulated robots and their drives"),
    # MALLOC_ARENA_MAX: glibc's arenas for its many threads, 2 rather than 8 per core (benchmarks/results/load.md)
    ServiceSpec("planner", "services.planner", env={"SCOTT_DT_METHOD": methods.DEFAULT, "SCOTT_DT_JOB_WORKERS": "16",
                                                    "MALLOC_ARENA_MAX": "2"},
                compose_env={"SCOTT_VLM_ORDER": "${SCOTT_VLM_ORDER:-edge,cloud}",
                             "SCOTT_DT_STATE_DIR": "/var/lib/scott-dt"},
                grants={"declare_queryable": (PLAN, ASK, JOBS, keys.VLM_CONFIG), "put": (JOBS, DRIVE_CANCEL),
                        "query": (SOLVE, VLM_CHAT, *COMMAND_ROBOTS)},
                instance_grants={"solver-instances": ("query",)},
                volumes=("planner-state:/var/lib/scott-dt",),  # the VLM choice survives restarts
                about="plan jobs: the entry point, SCoTT, the VLM sites' order"),
    # the edge VLM site: a real model server with the bundled model, and its VLM service
    ServiceSpec("modelserver", "services.modelserver", compose_env={"SCOTT_MODEL_HOST": "0.0.0.0"}, start_s=360,
                free_ports=("SCOTT_MODEL_PORT",), about="the edge site's OpenAI-compatible model server (HTTP)"),
    EDGE_VLM := ServiceSpec(
        "vlm", "services.vlm", env={"SCOTT_VLM_SITE": "edge"},
        compose_env={"SCOTT_VLM_URL": "${SCOTT_DT_COMPOSE_MODEL_URL:-http://modelserver:8080/v1}"},  # another layout
        launch_env={"SCOTT_VLM_URL": "http://127.0.0.1:${SCOTT_MODEL_PORT}/v1"},
        grants={"declare_queryable": (VLM_CHAT,), "liveliness_token": (keys.vlm_sites(),)},
        secrets=("SCOTT_VLM_API_KEY", "SCOTT_VLM_API_KEY_FILE", "$SCOTT_VLM_API_KEY_ENV"),
        about="a VLM site: chat completions in front of an OpenAI-compatible endpoint"),
    # the ROS 2 bridge turns ROS goals into robot drives: it commands robots, like the planner
    ServiceSpec("ros2", "services.ros2", env={"SCOTT_ROS2_CONVENTIONS": "bridge,rmw_zenoh", "SCOTT_DT_ROBOTS": "r1,r2"},
                grants={"query": COMMAND_ROBOTS}, ros=True, about="the twin on ROS 2 topics and actions"),
    ServiceSpec("web", "services.web", env={"SCOTT_DT_ROBOTS": "r1,r2"},
                compose_env={"SCOTT_DT_WEB_HOST": "0.0.0.0", "SCOTT_DT_WEB_URL": "http://localhost:8088/"},
                free_ports=("SCOTT_DT_WEB_PORT",), page="SCOTT_DT_WEB_LISTEN",
                launch_env={"SCOTT_DT_WEB_LISTEN": "${SCOTT_DT_WEB_HOST:-127.0.0.1}:${SCOTT_DT_WEB_PORT}"},
                ports=("8088:8088",), about="the twin in a browser"),  # http://localhost:8088/
)

# a cloud VLM site: `scott-dt up --vlm-cloud-url URL --vlm-cloud-model M`, compose's `cloud` profile
CLOUD_VLM = dataclasses.replace(
    EDGE_VLM, env={"SCOTT_VLM_SITE": "cloud", "SCOTT_VLM_VISION": "true"}, compose_env={}, launch_env={},
    profiles={"cloud": {"SCOTT_VLM_URL": "${SCOTT_VLM_CLOUD_URL:-https://api.openai.com/v1}",
                        "SCOTT_VLM_MODEL": "${SCOTT_VLM_CLOUD_MODEL:-gpt-4o}",
                        "SCOTT_VLM_API_KEY": "${SCOTT_VLM_API_KEY:-}"}})

# identities without a process of ours, with their own certificate
REST = ServiceSpec("rest", None, about="compose's REST plugin (a zenohd client): an ordinary client")
LAUNCHER = ServiceSpec("launcher", None, grants={"declare_queryable": (keys.LAUNCHER_STATUS,)},
                       about="`scott-dt up`'s own session (deploy/launcher.py)")
CLIENTS: tuple[ServiceSpec, ...] = (*SERVICES, REST, LAUNCHER)  # every identity a client of the router
IDENTITIES: tuple[ServiceSpec, ...] = (ROUTER, *CLIENTS)


def by_name(name: str) -> ServiceSpec:
    """The spec of an identity, by name (tests, docs; the wiring loops over the specs instead)."""
    return next(s for s in IDENTITIES if s.name == name)


_VAR = re.compile(r"\$\{(\w+)(?::-([^}]*))?\}")


def expand(template: str, values) -> str:
    """A `launch_env` value: `${VAR}` and `${VAR:-default}` (compose's syntax) from `values`.

    >>> expand("${HOST:-127.0.0.1}:${PORT}", {"PORT": "8088"}), expand("http://${H:-x}/", {"H": "h"})
    ('127.0.0.1:8088', 'http://h/')
    """
    return _VAR.sub(lambda m: values[m[1]] if m[2] is None else (values.get(m[1]) or m[2]), template)


def launch_env(spec: ServiceSpec, values) -> dict:
    """What the launcher sets for one of `spec`'s children beyond the common variables: its free
    ports, its env, its launch_env expanded from `values` (the bring-up's ports and environment).

    >>> launch_env(by_name("vlm"), {"SCOTT_MODEL_PORT": "4242"})["SCOTT_VLM_URL"]
    'http://127.0.0.1:4242/v1'
    """
    return {**{v: values[v] for v in spec.free_ports}, **spec.env,
            **{k: expand(v, values) for k, v in spec.launch_env.items()}}


def common_env(connect: str, scene: str) -> dict:
    return {"SCOTT_DT_CONNECT": connect, "SCOTT_DT_SCENE": scene}


def secret_vars(specs=(*SERVICES, CLOUD_VLM)) -> tuple[str, ...]:
    """Every env var some service keeps to itself.

    >>> secret_vars()[:2]
    ('SCOTT_VLM_API_KEY', 'SCOTT_VLM_API_KEY_FILE')
    """
    return tuple(dict.fromkeys(v for s in specs for v in s.secrets))


# -- docs/KEYS.md's generated parts -----------------------------------------------------------------
KEYS_DOC = Path(__file__).resolve().parent.parent / "docs" / "KEYS.md"
BEGIN, END = "<!-- services: python -m deploy.services --keys -->", "<!-- /services -->"
IDS_BEGIN, IDS_END = "<!-- planner ids: python -m deploy.services --keys -->", "<!-- /planner ids -->"  # inline
COLUMNS = (("serves (get)", "declare_queryable"), ("publishes (put)", "put"), ("queries", "query"),
           ("liveliness", "liveliness_token"))


def _cell(spec: ServiceSpec, message: str) -> str:
    exprs = list(spec.grants.get(message, ()))
    if any(message in messages for messages in spec.instance_grants.values()):
        exprs.append(instance_key("_instance_").replace("_instance_", "<instance>"))
    out = [f"`{e}`" for e in exprs] + (["the ROS 2 keys"] if spec.ros else [])
    return ", ".join(out) or "—"


def keys_block(specs=CLIENTS) -> str:
    """The generated part of docs/KEYS.md: who may say what (deploy/secure/acl.py enforces it).

    >>> print(next(line for line in keys_block().splitlines() if line.startswith("| `gainmap`")))
    | `gainmap` | the twin's gain map and scene | `dt/<scene>/gainmap`, `dt/<scene>/config` | ...
    """
    head = "| identity | what | " + " | ".join(c for c, _ in COLUMNS) + " |"
    rows = [head, "|" + " --- |" * (2 + len(COLUMNS))]
    rows += [f"| `{s.name}` | {s.about} | " + " | ".join(_cell(s, m) for _, m in COLUMNS) + " |" for s in specs]
    prose = ("Generated from `deploy/services.py` (each service's `grants`); the secure profile's router "
             "enforces exactly this (deploy/secure/acl.py). Beyond its row, every identity holds its own health "
             "token and queryable (`dt/health/<service>/*`) and may reply; every certified client may subscribe "
             "to anything and query " + ", ".join(f"`{k}`" for k in CLIENT_QUERIES) + "; operators also put "
             + ", ".join(f"`{k}`" for k in OPERATOR_PUTS) + " and query every key; the "
             f"`{ROUTER.name}` identity forwards everything. The ROS 2 keys: see ROS 2 below.")
    return "\n".join([*textwrap.wrap(prose, 100, break_on_hyphens=False), "", *rows])


def planner_ids() -> str:
    """The `planner_id`s of the ROS 2 ComputePathToPose action (common/ros/nav2.py): every method.

    >>> planner_ids().split("/")[:3]
    ['`astar`', '`nwastar`', '`dpwastar`']
    """
    return "/".join(f"`{name}`" for name in methods.NAMES)


def write_keys_doc(check: bool = False, path: Path = KEYS_DOC) -> int:
    """Rewrite (or, with `check`, compare) docs/KEYS.md's generated parts: the block between BEGIN and END,
    the planner ids between IDS_BEGIN and IDS_END."""
    text = path.read_text()
    for begin, end, body in ((BEGIN, END, f"\n{keys_block()}\n"), (IDS_BEGIN, IDS_END, planner_ids())):
        head, found, rest = text.partition(begin)
        _, closed, tail = rest.partition(end)
        if not (found and closed):
            print(f"{path.name} lacks the markers {begin} ... {end}", file=sys.stderr)
            return 1
        text = f"{head}{begin}{body}{end}{tail}"
    rc = generated(path, text, check, "python -m deploy.services --keys")
    if not (rc or check):
        print(f"wrote {path}")
    return rc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.services", description=__doc__.splitlines()[0])
    p.add_argument("--keys", action="store_true", help="the generated parts of docs/KEYS.md")
    p.add_argument("--check", action="store_true", help="compare instead of writing")
    args = p.parse_args(argv)
    if not args.keys:
        p.error("say what to generate: --keys")
    return write_keys_doc(check=args.check)


if __name__ == "__main__":
    sys.exit(main())
