"""The messages of the DT and the solvers: gain maps, plan requests and results, jobs, robots, health, scenes.

Every `*_from_msg` checks what it reads (types, sizes, finite numbers) and raises InputError
naming the first problem; none of them trusts the sender.
"""

from __future__ import annotations

import math
import time

from common.errors import InputError
from common.focus import FocusArea, corridor_from
from common.gainmap import GainMap
from common.planners.base import PlanRequest, PlanResult
from common.schemas.wire import MAX_ARRAY_ELEMENTS, V, array_from_msg, expect, shown

__all__ = ["MAX_FOCUS_AREAS", "MAX_MOVES", "MAX_NAME", "focus_from_msg", "gainmap_from_msg", "gainmap_msg", "health",
           "job_handle", "job_list", "job_result", "job_row", "navigate", "plan_request_from_msg", "plan_request_msg",
           "plan_result_msg", "point", "pose", "progress", "scene_msg", "scene_update",
           "scene_update_moves"]  # common.schemas re-exports

MAX_NAME = 64           # a job id or map version inside a message (keys.MAX_NAME)
MAX_FOCUS_AREAS = 32    # focus discs in one request
MAX_MAP_TEXT = 256      # a map's name
MAX_ACCESS_POINTS = 256  # access points a map lists


def gainmap_msg(gmap: GainMap) -> dict:
    return {"v": V, "kind": "gainmap", "version": gmap.version, "name": gmap.name,
            "resolution": gmap.resolution, "origin": list(gmap.origin), "gain": gmap.gain,
            "gain_db": gmap.gain_db, "access_points": list(gmap.access_points),
            "normalization": gmap.normalization, "source": gmap.source}


def gainmap_from_msg(msg: dict, *, max_cells: int = MAX_ARRAY_ELEMENTS) -> GainMap:
    """The map of a gainmap message, its arrays at most `max_cells` each (a scene's grid), its content
    hash checked against the version it announces."""
    expect(msg, "gainmap")
    gain_db, name, aps = msg.get("gain_db"), msg.get("name", ""), msg.get("access_points") or []
    if not isinstance(name, str) or len(name) > MAX_MAP_TEXT:
        raise InputError("bad_message", f"a map's name is text of at most {MAX_MAP_TEXT} characters")
    if not isinstance(aps, list) or len(aps) > MAX_ACCESS_POINTS:
        raise InputError("bad_message", f"a map's access_points are a list of at most {MAX_ACCESS_POINTS}")
    try:
        gmap = GainMap(resolution=msg["resolution"], origin=tuple(msg["origin"]),
                       gain=array_from_msg(msg["gain"], max_elements=max_cells),
                       gain_db=None if gain_db is None else array_from_msg(gain_db, max_elements=max_cells),
                       name=name, access_points=tuple(aps),
                       normalization=msg.get("normalization"), source=msg.get("source"))
        announced = msg["version"]
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, InputError) and e.code == "too_large":
            raise
        raise InputError("bad_message", f"malformed gain map message: {type(e).__name__}: {shown(str(e), 200)}") \
            from None
    if gmap.version != announced:
        raise InputError("bad_message", f"gain map content hash {gmap.version} != announced {shown(announced)}")
    return gmap


def plan_request_msg(method: str, req: PlanRequest, map_version: str, job: str | None = None) -> dict:
    """A solve request; `job` names the planner job it serves (its cancel key and progress)."""
    return {"v": V, "kind": "plan_request", "method": method, "start": list(req.start),
            "goal": list(req.goal), "threshold": req.threshold,
            "focus": None if req.focus is None else [a.to_dict() for a in req.focus],
            "params": dict(req.params), "map_version": map_version, "job": job,
            **({"surplus": req.surplus} if req.surplus else {})}


def plan_request_from_msg(msg: dict) -> tuple[str, PlanRequest, str]:
    """(method, request, map version) — what a solver needs to answer (the job id: `msg.get("job")`).

    >>> plan_request_from_msg({"v": 1, "kind": "plan_request", "method": "astar", "start": "12",
    ...                        "goal": [0, 0], "threshold": 0.5, "map_version": "ab"})
    Traceback (most recent call last):
    ...
    common.errors.InputError: plan request: start must be [x, y], finite metres, got '12'
    """
    expect(msg, "plan_request")
    method, version, params, job = msg.get("method"), msg.get("map_version"), msg.get("params"), msg.get("job")
    for what, text in (("method", method), ("map_version", version)):
        if not isinstance(text, str) or not 0 < len(text) <= MAX_NAME:
            raise InputError("bad_message", f"plan request: {what} must be text of 1-{MAX_NAME} characters, "
                             f"got {shown(text)}")
    if job is not None and not (isinstance(job, str) and 0 < len(job) <= MAX_NAME):
        raise InputError("bad_message", f"plan request: job must be a job id or null, got {shown(job)}")
    if params is not None and not isinstance(params, dict):
        raise InputError("bad_message", f"plan request: params must be a map of method parameters, got {shown(params)}")
    threshold = msg.get("threshold")
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
        raise InputError("bad_message", f"plan request: threshold must be a number, got {shown(threshold)}")
    surplus = msg.get("surplus", 0.0)
    if not _finite(surplus):
        raise InputError("bad_message", f"plan request: surplus must be a finite number, got {shown(surplus)}")
    req = PlanRequest(start=point(msg.get("start"), "start"), goal=point(msg.get("goal"), "goal"),
                      threshold=float(threshold), focus=focus_from_msg(msg.get("focus")), params=dict(params or {}),
                      surplus=float(surplus))
    return method, req, version


def point(value, what: str) -> tuple[float, float]:
    """[x, y] of finite numbers, from a message.

    >>> point([1, -2.5], "start")
    (1.0, -2.5)
    """
    if not (isinstance(value, list) and len(value) == 2 and all(_finite(v) for v in value)):
        raise InputError("bad_message", f"plan request: {what} must be [x, y], finite metres, got {shown(value)}")
    return float(value[0]), float(value[1])


def focus_from_msg(value) -> tuple[FocusArea, ...] | None:
    """Focus discs [{center: [x, y], radius}] and corridors [{path: [[x, y], ...], radius}] from a message
    (None: no focus), at most MAX_FOCUS_AREAS.

    >>> focus_from_msg([{"center": [0, 1], "radius": 0.5}])
    (FocusArea(x=0.0, y=1.0, radius=0.5),)
    """
    if value is None:
        return None
    if not isinstance(value, list) or not 0 < len(value) <= MAX_FOCUS_AREAS:
        raise InputError("bad_focus", f"focus must be null or a list of 1-{MAX_FOCUS_AREAS} areas")
    areas = []
    for k, a in enumerate(value):
        if isinstance(a, dict) and "path" in a:
            areas.append(corridor_from(a, k))
            continue
        if not (isinstance(a, dict) and _finite(a.get("radius")) and a["radius"] > 0):
            raise InputError("bad_focus", f"focus area {k} must be {{center: [x, y], radius > 0}}")
        x, y = point(a.get("center"), f"focus area {k}'s center")
        areas.append(FocusArea(x, y, float(a["radius"])))
    return tuple(areas)


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def plan_result_msg(result: PlanResult, gmap: GainMap, solver: str) -> dict:
    """A solver's answer: the result, the map it was planned on (version and how it was made) and who solved it."""
    return {"v": V, "kind": "plan_result", **result.to_dict(), "map_version": gmap.version,
            "map_source": gmap.source, "solver": solver}


def job_handle(job_id: str, method: str, state: str, keys: dict) -> dict:
    """A job's handle: `keys` names its progress, result and cancel keys (follow any job by them)."""
    return {"v": V, "kind": "job", "job": job_id, "method": method, "state": state, "keys": keys}


def job_row(job_id: str, kind: str, state: str, created: float, client: str) -> dict:
    """One job in a job store's listing: its id, kind (the method, `ask`, `drive`), state, when it was
    submitted (Unix seconds) and who submitted it."""
    return {"id": job_id, "kind": kind, "state": state, "created": created, "client": client}


def job_list(rows: list[dict], next_after: str | None, total: int) -> dict:
    """A page of a job store's jobs, newest first: `rows` (`job_row`s); `next` is the `after` of the
    next page (None on the last); `total` how many jobs the store holds.

    >>> page = job_list([job_row("ab12", "astar", "done", 1.5, "alice")], None, 1)
    >>> page["kind"], page["jobs"][0]["state"], page["next"]
    ('job_list', 'done', None)
    """
    return {"v": V, "kind": "job_list", "jobs": rows, "next": next_after, "total": total}


def progress(job_id: str, state: str, stage: str, fraction: float, message: str = "") -> dict:
    """state: queued | running | done | failed | cancelled; fraction in [0, 1]."""
    return {"v": V, "kind": "progress", "job": job_id, "state": state, "stage": stage,
            "fraction": round(float(fraction), 4), "message": message, "t": time.time()}


def job_result(job_id: str, state: str, *, result: dict | None = None, error: dict | None = None,
               timing: dict | None = None, request: dict | None = None) -> dict:
    return {"v": V, "kind": "result", "job": job_id, "state": state, "result": result, "error": error,
            "timing": timing or {}, "request": request}


def navigate(path: list | None = None, *, job: str | None = None, threshold: float | None = None,
             params: dict | None = None, reset: bool = False, truth: dict | None = None,
             replan: dict | None = None) -> dict:
    """Drive a path ([[x, y], ...] m) or a planner job's path (`job`); `reset` places the robot at the
    path's start first (otherwise it drives there from where it stands); `params`: RobotParams fields;
    `truth`: TruthParams fields, what the robot measures (common/twin/truth.py; None: it measures nothing,
    {}: the map as it is); `replan`: ReplanParams fields, replan while driving (common/twin/replan.py;
    None: never; a replanning drive measures, by default the map as it is)."""
    return {"v": V, "kind": "navigate", "path": path, "job": job, "threshold": threshold,
            "params": dict(params or {}), "reset": bool(reset),
            **({} if truth is None else {"truth": dict(truth)}), **({} if replan is None else {"replan": dict(replan)})}


def pose(sample: dict) -> dict:
    """A robot's pose message from the simulator's sample: true pose, its estimate, velocities, gain.

    The sample's `v` (speed) and `w` (yaw rate) travel as `speed` and `yaw_rate`: `v` is the schema version.

    >>> pose({"robot": "r1", "t": 0.1, "x": 0, "y": 0, "yaw": 0, "v": 0.2, "w": 0.0})["speed"]
    0.2
    """
    m = {k: v for k, v in sample.items() if k not in ("v", "w")}
    return {**m, "v": V, "kind": "pose", "speed": sample.get("v"), "yaw_rate": sample.get("w")}


def health(service: str, instance: str, version: str, started: float, details: dict, status: str = "up") -> dict:
    """A service instance's health; `status` up, or `degraded` while a part of it (named in `details`,
    with its reason) is failing: it answers, but cannot do all it should (e.g. accept jobs)."""
    return {"v": V, "kind": "health", "service": service, "instance": instance, "version": version,
            "started": started, "uptime_s": round(time.time() - started, 3), "status": status, "details": details}


MAX_MOVES = 64  # access-point moves in one scene update


def scene_update(moves: list[dict]) -> dict:
    """Access-point moves: [{"index": 0, "x": 1.0, "y": 2.0, "z": 2.5 (optional)}, ...]."""
    return {"v": V, "kind": "scene_update", "access_points": moves}


def scene_update_moves(msg: dict) -> list[tuple[int, float, float, float | None]]:
    """[(index, x, y, z or None)] of a scene update: whole indices, finite coordinates, at most MAX_MOVES.

    >>> scene_update_moves(scene_update([{"index": 0, "x": 1, "y": 2}]))
    [(0, 1.0, 2.0, None)]
    """
    expect(msg, "scene_update")
    moves = msg.get("access_points")
    if not isinstance(moves, list) or not 0 < len(moves) <= MAX_MOVES:
        raise InputError("bad_message", f"scene_update needs a list 'access_points' of 1-{MAX_MOVES} moves")
    out = []
    for m in moves:
        index = m.get("index") if isinstance(m, dict) else None
        if not (isinstance(index, int) and not isinstance(index, bool) and 0 <= index < MAX_ACCESS_POINTS
                and _finite(m.get("x")) and _finite(m.get("y")) and (m.get("z") is None or _finite(m["z"]))):
            raise InputError("bad_message", "each access point move looks like {index, x, y[, z]}: a whole "
                             "index and finite metres")
        out.append((index, float(m["x"]), float(m["y"]), None if m.get("z") is None else float(m["z"])))
    return out


def scene_msg(scene_dict: dict, content_hash: str, map_version: str | None) -> dict:
    return {"v": V, "kind": "scene", "scene": scene_dict, "content_hash": content_hash, "map_version": map_version}
