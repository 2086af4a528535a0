"""What the web view knows of the twin, and the events it sends browsers (pure: no networking).

`TwinState` keeps the latest state of the scene as the Zenoh messages report it: the map, the
recent plan jobs part by part, the recent drive jobs, each robot's pose and the trajectory of its
current drive, its newest measurements and the paths of its current drive (the first and each
replan), the services' health and the VLM sites.  Everything is bounded: jobs, drives, robots,
trail points, measurements, paths and their points.  Every update returns the events it makes,
`(name, data)`; `snapshot()` is the whole state, which a browser gets first on connect.  Messages are
kept as the page draws them (`services/web/views.py`); `Hub` (`services/web/hub.py`) couples the state
to the connected browsers so that none misses an event or sees one twice.

>>> st = TwinState("lab", robots=["r1"])
>>> st.on_job("ab12", "progress", {"kind": "progress", "state": "running", "fraction": 0.5})[0][0]
'job'
>>> [e[0] for e in st.on_pose("r1", {"t": 0.0, "x": 1.0, "y": 2.0, "yaw": 0.0, "gain": 0.7})]
['pose']
>>> st.snapshot()["robots"]["r1"]["trail"]
[[1.0, 2.0, 0.7]]
"""

from __future__ import annotations

import collections
import time

from common import schemas
from services.web.views import gains_at, slim, slim_result, thinned

LATE_AFTER_S = 0.5     # after a drive's result, a pose later than this on its clock belongs to that drive
MAX_TRAIL = 20_000     # trajectory points kept per robot (300 s of simulated time at 10 Hz is 3,000)
MAX_LISTED = 256       # services, and VLM sites, a page lists: any client can declare tokens, a flood must not grow it
MAX_ROBOTS = 32        # robots kept: any client can put on dt/<scene>/robot/<id>/..., a flood must not grow it
MAX_MEASURED = 2000    # measurements drawn per robot, the newest (200 s of simulated time at 10 Hz)
MAX_PATHS = 8          # paths kept per robot: its current drive's latest (the first, then each replan)
MAX_DRAWN = 2000       # points of a kept path (a longer one is thinned, its ends kept)


class TwinState:
    """The latest state of one scene; every `on_*` returns the events it makes."""

    def __init__(self, scene: str, robots=(), keep_jobs: int = 50, keep_drives: int = 20):
        self.scene, self.keep_jobs, self.keep_drives = scene, keep_jobs, keep_drives
        self.map: dict | None = None
        self.jobs: collections.OrderedDict[str, dict] = collections.OrderedDict()    # id -> {part: msg}
        self.drives: collections.OrderedDict[str, dict] = collections.OrderedDict()  # id -> {robot, part: msg}
        self.robots: dict[str, dict] = {r: _robot() for r in robots}
        self.services: dict[str, dict] = {}   # instance -> {service, instance, alive, since}
        self.vlm = {"active": None, "order": [], "live": []}
        self.counts = collections.Counter()

    # -- updates ------------------------------------------------------------
    def on_map(self, view: dict) -> list:
        """A new map version; one calibrated from no measurement (a reset, a scene update) drops the
        measurements drawn: the gain-map service dropped them too."""
        self.map = view
        if not view.get("calibrated_from"):
            for r in self.robots.values():
                r["measured"] = []
        return [("map", view)]

    def on_job(self, job: str, part: str, msg: dict) -> list:
        parts = _upsert(self.jobs, job, self.keep_jobs, {})
        parts[part] = slim(msg)
        self.counts["job"] += 1
        return [("job", {"job": job, "part": part, "msg": parts[part]})]

    def on_drive_started(self, job: str, robot: str, plan_job: str | None) -> list:
        """A drive this service asked for: its robot is known before the drive's result names it."""
        drive = _upsert(self.drives, job, self.keep_drives, {})
        drive.update(robot=robot, plan_job=plan_job)
        return [("drive", {"job": job, "robot": robot, "plan_job": plan_job})]

    def on_drive(self, job: str, part: str, msg: dict) -> list:
        drive = _upsert(self.drives, job, self.keep_drives, {})
        result = (msg.get("result") or {}) if part == "result" else {}
        events = []
        robot = result.get("robot_id") or drive.get("robot")
        r = self._entry(robot) if robot and result else None
        if r is not None:
            traj = result.get("trajectory") or []
            if traj:  # the executed trajectory as the simulator recorded it replaces what the poses drew
                gains = gains_at(traj, result.get("gain_samples") or [])
                r["trail"] = [[round(p[1], 4), round(p[2], 4), g] for p, g in zip(traj, gains)][-MAX_TRAIL:]
            if traj:
                last = traj[-1]
                r["pose"] = {"t": last[0], "x": last[1], "y": last[2], "yaw": last[3], "gain": r["trail"][-1][2],
                             "speed": None}
            r["drive"] = {"job": job, "t_end": traj[-1][0] if traj else None,
                          "experienced_gain": result.get("experienced_gain"),
                          "planned_gain": result.get("planned_gain"), "threshold": result.get("threshold"),
                          "reached": result.get("reached"), "gain_samples": result.get("gain_samples") or []}
            events.append(("robot", {"robot": robot, **r}))
        drive["robot"] = robot
        if result:
            msg = {**msg, "result": slim_result(result)}
        drive[part] = slim(msg)
        self.counts["drive"] += 1
        return [("drive", {"job": job, "robot": robot, "part": part, "msg": drive[part]})] + events

    def on_pose(self, robot: str, msg: dict) -> list:
        """A pose; one whose simulated time goes back starts a new drive's trajectory (each drive's clock
        starts at 0).  Poses and results travel on different keys, so a pose of a drive whose result
        came first may still arrive: its trajectory is drawn already, and the pose is left out."""
        r = self._entry(robot)
        if r is None:
            return []
        pose = {k: msg.get(k) for k in ("t", "x", "y", "yaw", "gain", "speed")}
        t, ended = pose["t"] or 0.0, (r["drive"] or {}).get("t_end")
        if ended is not None and LATE_AFTER_S < t <= ended + 1e-9:
            return []
        new = r["pose"] is None or t < (r["pose"].get("t") or 0.0)
        if new:
            r["trail"], r["drive"] = [], None
        r["pose"] = pose
        r["trail"].append([round(pose["x"], 4), round(pose["y"], 4), pose["gain"]])
        del r["trail"][:-MAX_TRAIL]
        self.counts["pose"] += 1
        return [("pose", {"robot": robot, "pose": pose, "new": new})]

    def on_gain(self, robot: str, msg: dict) -> list:
        """A robot's measurements batch (schemas.measurements_msg, checked): its samples [x, y, gain_db],
        the newest MAX_MEASURED per robot kept.

        >>> st = TwinState("lab", robots=["r1"])
        >>> st.on_gain("r1", schemas.measurements_msg("r1", "d1", [0, 0.1], [1, 1.04], [2, 2], [-60.04, -61]))
        [('gain', {'robot': 'r1', 'samples': [[1.0, 2.0, -60.0], [1.04, 2.0, -61.0]]})]
        """
        m = schemas.measurements_from_msg(msg)
        r = self._entry(robot)
        if r is None:
            return []
        samples = [[round(float(x), 3), round(float(y), 3), round(float(g), 1)]
                   for x, y, g in zip(m.x[-MAX_MEASURED:], m.y[-MAX_MEASURED:], m.gain_db[-MAX_MEASURED:])]
        r["measured"].extend(samples)
        del r["measured"][:-MAX_MEASURED]
        self.counts["gain"] += 1
        return [("gain", {"robot": robot, "samples": samples})]

    def on_path(self, robot: str, msg: dict) -> list:
        """A path a robot follows (schemas.robot_path_msg, checked): a drive's first starts the robot's list
        again, each replan joins it; the latest MAX_PATHS kept, each of at most MAX_DRAWN points.

        >>> st = TwinState("lab", robots=["r1"])
        >>> _ = st.on_path("r1", schemas.robot_path_msg("r1", "d1", 0.0, "start", [[0, 0], [1, 0]]))
        >>> ev = st.on_path("r1", schemas.robot_path_msg("r1", "d1", 4.2, "map_changed", [[0.4, 0], [1, 0.2]],
        ...                                             replan=1, surplus=-0.3))
        >>> ev[0][1]["new"], [(p["why"], p["t"], p["surplus"]) for p in st.robots["r1"]["paths"]]
        (False, [('start', 0.0, 0.0), ('map_changed', 4.2, -0.3)])
        """
        entry = schemas.robot_path_from_msg(msg)
        r = self._entry(robot)
        if r is None:
            return []
        entry["path"] = thinned(entry["path"], MAX_DRAWN)
        paths = r["paths"]
        new = not paths or paths[-1]["drive"] != entry["drive"] or entry["why"] == "start"
        if new:
            paths.clear()
        paths.append(entry)
        del paths[:-MAX_PATHS]
        self.counts["path"] += 1
        return [("path", {"robot": robot, "path": entry, "new": new})]

    def on_health(self, service: str, instance: str, alive: bool, now: float | None = None) -> list:
        """A service instance's token came or went.  Beyond MAX_LISTED instances the oldest gone one makes
        room; when every one is alive, a new name is only counted (`counts["unlisted"]`)."""
        if instance not in self.services and len(self.services) >= MAX_LISTED:
            gone = next((k for k, v in self.services.items() if not v["alive"]), None)
            if gone is None:
                self.counts["unlisted"] += 1
                return []
            del self.services[gone]
        entry = {"service": service, "instance": instance, "alive": alive, "since": now or time.time()}
        self.services[instance] = entry
        return [("health", entry)]

    def on_vlm_config(self, msg: dict) -> list:
        self.vlm["active"], self.vlm["order"] = msg.get("active"), list(msg.get("order") or [])
        if msg.get("live") is not None:
            self.vlm["live"] = sorted(msg["live"])
        return [("vlm", dict(self.vlm))]

    def on_vlm_site(self, site: str, alive: bool) -> list:
        """A VLM site's token came or went; beyond MAX_LISTED live sites a new one not in the configured
        order is only counted.

        >>> st = TwinState("lab")
        >>> st.on_vlm_config({"active": "edge", "order": ["edge"]}) and None
        >>> for k in range(MAX_LISTED + 10):
        ...     _ = st.on_vlm_site(f"fake-{k}", True)
        >>> len(st.vlm["live"]), st.counts["unlisted"], "edge" in [e[1]["live"] for e in st.on_vlm_site("edge", True)][0]
        (256, 10, True)
        """
        live = set(self.vlm["live"])
        if alive and site not in live and len(live) >= MAX_LISTED and site not in self.vlm["order"]:
            self.counts["unlisted"] += 1
            return []
        (live.add if alive else live.discard)(site)
        self.vlm["live"] = sorted(live)
        return [("vlm", dict(self.vlm))]

    # -- reading ------------------------------------------------------------
    def snapshot(self) -> dict:
        """Everything, jobs and drives as [id, parts] pairs oldest first (JSON objects do not keep the
        order of keys that look like numbers)."""
        return {"scene": self.scene, "map": self.map, "jobs": list(self.jobs.items()), "drives": list(self.drives.items()),
                "robots": self.robots, "services": sorted(self.services.values(), key=lambda s: s["instance"]),
                "vlm": self.vlm}

    def job_ids(self) -> list[str]:
        return list(self.jobs)

    def _entry(self, robot: str) -> dict | None:
        """The robot's entry, made on first news of it; None (counted `unlisted`) beyond MAX_ROBOTS."""
        if robot not in self.robots:
            if len(self.robots) >= MAX_ROBOTS:
                self.counts["unlisted"] += 1
                return None
            self.robots[robot] = _robot()
        return self.robots[robot]


def _robot() -> dict:
    return {"pose": None, "trail": [], "drive": None, "measured": [], "paths": []}


def _upsert(store: collections.OrderedDict, key: str, keep: int, empty: dict) -> dict:
    if key not in store:
        store[key] = empty
        while len(store) > keep:
            store.popitem(last=False)
    return store[key]
