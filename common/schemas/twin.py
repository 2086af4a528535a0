"""The twin's loop on the wire: the path gain a robot measures while it drives (`dt/<scene>/robot/<id>/gain`),
and the path it follows, put when a drive starts and at every replan (`dt/<scene>/robot/<id>/path`).

A batch holds consecutive samples of one robot: sim time `t` (s since the drive started), the true
position `x`, `y` (m) where it was measured, and the measured path gain `gain_db` (dB).  The robot
simulator measures its own truth (common/twin/truth.py); the gain-map service fuses the batches
into the map (common/twin/calibrate.py).  The planner never reads them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from common.errors import InputError
from common.schemas.wire import V, expect, shown

MAX_BATCH = 1000     # samples in one message (10 Hz of sim time: 100 s)
MAX_ABS_DB = 400.0   # a path gain in dB is far inside ±400


@dataclasses.dataclass(frozen=True, eq=False)
class Measurements:
    """Samples of one robot: t (s), x, y (m), gain_db (dB), equal-length float arrays."""
    robot: str
    drive: str | None
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    gain_db: np.ndarray

    def __len__(self) -> int:
        return len(self.t)


def measurements_msg(robot: str, drive: str | None, t, x, y, gain_db) -> dict:
    """A measurements message.

    >>> m = measurements_from_msg(measurements_msg("r1", "d1", [0.0, 0.1], [1, 1.01], [2, 2], [-60.5, -61.0]))
    >>> m.robot, len(m), m.gain_db.tolist()
    ('r1', 2, [-60.5, -61.0])
    """
    return {"v": V, "kind": "measurements", "robot": robot, "drive": drive,
            **{k: [float(v) for v in vals] for k, vals in (("t", t), ("x", x), ("y", y), ("gain_db", gain_db))}}


def measurements_from_msg(msg: dict) -> Measurements:
    """The samples of a measurements message, checked: equal lengths of 1-MAX_BATCH finite numbers.

    >>> measurements_from_msg({"v": 1, "kind": "measurements", "robot": "r1", "t": [0], "x": [0], "y": [0],
    ...                        "gain_db": [float("nan")]})
    Traceback (most recent call last):
    ...
    common.errors.InputError: measurements: gain_db must be finite numbers within ±400
    """
    expect(msg, "measurements")
    robot, drive = msg.get("robot"), msg.get("drive")
    if not isinstance(robot, str) or not 0 < len(robot) <= 64 or not (drive is None or
                                                                      (isinstance(drive, str) and len(drive) <= 64)):
        raise InputError("bad_message", f"measurements: robot (and drive) must be names, got {shown(robot)}")
    columns = {}
    for name in ("t", "x", "y", "gain_db"):
        values = msg.get(name)
        if not (isinstance(values, list) and 0 < len(values) <= MAX_BATCH):
            raise InputError("bad_message", f"measurements: {name} must be a list of 1-{MAX_BATCH} numbers")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                   and abs(v) <= MAX_ABS_DB * (1 if name == "gain_db" else 1e6) for v in values):
            limit = f" within ±{MAX_ABS_DB:g}" if name == "gain_db" else ""
            raise InputError("bad_message", f"measurements: {name} must be finite numbers{limit}")
        columns[name] = np.asarray(values, float)
    if len({len(c) for c in columns.values()}) != 1:
        raise InputError("bad_message", "measurements: t, x, y and gain_db must have the same length")
    return Measurements(robot, drive, **columns)


REASONS = ("start", "map_changed", "shortfall")  # why a robot follows a (new) path


def robot_path_msg(robot: str, drive: str | None, t: float, why: str, path, *, map_version: str | None = None,
                   surplus: float = 0.0, replan: int = 0) -> dict:
    """The path a robot follows from sim time `t` on: `why` one of REASONS, `replan` its number (0: the
    drive's first path), `surplus` the trip's credit the new path was planned with (sum of g - G so far).

    >>> m = robot_path_msg("r1", "d1", 12.5, "map_changed", [[0, 0], [0.11, 0]], map_version="ab", surplus=-0.4, replan=1)
    >>> m["kind"], m["why"], m["replan"], m["path"]
    ('robot_path', 'map_changed', 1, [[0.0, 0.0], [0.11, 0.0]])
    """
    if why not in REASONS:
        raise InputError("bad_message", f"robot path: why must be one of {', '.join(REASONS)}, got {shown(why)}")
    return {"v": V, "kind": "robot_path", "robot": robot, "drive": drive, "t": float(t), "why": why,
            "replan": int(replan), "map_version": map_version, "surplus": float(surplus),
            "path": [[float(x), float(y)] for x, y in path]}


MAX_PATH_POINTS = 20_000  # points of a followed path (a simple path on the lab's grid has at most 4,416)


def robot_path_from_msg(msg: dict) -> dict:
    """A robot path message's fields, checked: names, a REASONS `why`, finite numbers, 1-MAX_PATH_POINTS
    [x, y] points (what the web view and the ros2 service read of dt/<scene>/robot/<id>/path).

    >>> m = robot_path_from_msg(robot_path_msg("r1", "d1", 3.0, "shortfall", [[0, 0], [1, 0]], replan=2))
    >>> m["why"], m["replan"], m["path"]
    ('shortfall', 2, [[0.0, 0.0], [1.0, 0.0]])
    >>> robot_path_from_msg({**m, "v": 1, "kind": "robot_path", "path": [[0, float("inf")]]})
    Traceback (most recent call last):
    ...
    common.errors.InputError: robot path: path must be 1-20000 finite [x, y] points
    """
    expect(msg, "robot_path")
    robot, drive, why, version = msg.get("robot"), msg.get("drive"), msg.get("why"), msg.get("map_version")
    if not all(v is None or (isinstance(v, str) and 0 < len(v) <= 64) for v in (robot, drive, version)) or not robot:
        raise InputError("bad_message", f"robot path: robot, drive and map_version must be names, got {shown(robot)}")
    if why not in REASONS:
        raise InputError("bad_message", f"robot path: why must be one of {', '.join(REASONS)}, got {shown(why)}")
    t, surplus, replan, path = msg.get("t"), msg.get("surplus", 0.0), msg.get("replan", 0), msg.get("path")
    if not all(_finite(v) for v in (t, surplus)) or isinstance(replan, bool) or not isinstance(replan, int) \
            or not 0 <= replan < 1 << 31:
        raise InputError("bad_message", "robot path: t and surplus must be finite numbers, replan a count")
    if not (isinstance(path, list) and 0 < len(path) <= MAX_PATH_POINTS and all(
            isinstance(p, (list, tuple)) and len(p) == 2 and _finite(p[0]) and _finite(p[1]) for p in path)):
        raise InputError("bad_message", f"robot path: path must be 1-{MAX_PATH_POINTS} finite [x, y] points")
    return {"robot": robot, "drive": drive, "t": float(t), "why": why, "replan": replan, "map_version": version,
            "surplus": float(surplus), "path": [[float(x), float(y)] for x, y in path]}


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
