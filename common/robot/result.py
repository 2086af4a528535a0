"""What a drive produced, and the measures computed from the executed trajectory.

- tracking error: the distance of the TRUE pose from the planned polyline, RMS and
  maximum over the trajectory samples (pose_hz);
- experienced gain: the average of g over the true trajectory sampled every
  1 / GAIN_HZ simulated seconds, g read from the DT map at the nearest free waypoint
  (a time average: where the robot lingers counts more);
- executed path gain: the planners' average (1 / (T + 1)) sum g(p_k) over the
  waypoints the true trajectory passed through (nearest free waypoint of each
  sample, repeats in a row merged), directly comparable to planned_gain, the same
  average over the planned path's waypoints;
- clearance: the smallest distance between the body's edge and any box or room wall;
- measurements: the path gain [dB] the robot's receiver read (the drive's radio truth,
  common/twin/truth.py) at the true pose at GAIN_HZ, as `measurement_record` keeps them;
- trip: the trip as the receiver experienced it (common/twin/replan.py `trip_summary`): the waypoints
  passed, their mean measured gain (levels under the prior's normalization, the planners' average),
  against G its sum of (g - G) and whether it meets G;
- paths: every path the drive followed, [{t, k, points}] from sim time t (trajectory sample k) on: the
  first at 0, one more per replan the mission adopted (`Mission.switch`).
"""

from __future__ import annotations

import dataclasses
import math
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from common.gainmap import GAIN_STEP, GainMap

GAIN_HZ = 10.0  # experienced-gain and measurement sampling rate [simulated Hz]
MAX_MEASUREMENTS = 3000  # measurements a result keeps (300 s, the default time limit, at GAIN_HZ)


@dataclasses.dataclass
class DriveResult:
    """One mission's outcome; `to_dict()` holds plain JSON types only."""
    robot_id: str
    reached: bool                 # the true pose ended within goal_tolerance of the last waypoint
    reason: str                   # "" when reached, else a code: cancelled, stopped, time_limit, collision,
                                  # goal_missed (the estimate arrived, the true pose did not)
    message: str                  # the reason in words
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float       # sim_time_s / wall_time_s
    final_error: float            # true distance to the goal at the end [m]
    collisions: list              # [{t, x, y, with}], one per contact that began
    tracking_error_rms: float     # true pose vs the planned polyline [m]
    tracking_error_max: float
    min_clearance: float          # body edge to the nearest box or wall [m]; < 0 means overlap
    driven_length: float          # along the true trajectory [m]
    planned_length: float
    trajectory: list              # true [[t, x, y, yaw], ...] at pose_hz
    estimated: list               # the robot's estimate, same instants
    gain_samples: list            # [[t, g], ...] at GAIN_HZ along the true trajectory
    experienced_gain: float | None  # mean of gain_samples
    executed_path_gain: float | None  # planners' average over the waypoints driven through
    planned_gain: float | None    # planners' average over the planned waypoints
    threshold: float | None       # G, when the caller gave it
    params: dict
    measurements: dict | None = None  # measurement_record: what the receiver read, the truth's params
    trip: dict | None = None      # trip_summary of the measured gains (None without a truth)
    paths: list = dataclasses.field(default_factory=list)  # [{t, k, points}]: the paths followed, in order

    @property
    def collision_count(self) -> int:
        return len(self.collisions)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["collision_count"] = self.collision_count
        return d


def measurement_record(samples, truth: dict) -> dict:
    """A drive's measurements as its result keeps them: their count and mean, every `stride`-th sample
    (all while there are at most MAX_MEASUREMENTS) as columns t [s], x, y [m], gain_db, and the truth's
    parameters (its events' times resolved).

    >>> r = measurement_record([(0.0, 1.0, 2.0, -50.0), (0.1, 1.01, 2.0, -52.0)], {"noise_db": 0.0})
    >>> r["count"], r["mean_db"], r["stride"], r["gain_db"]
    (2, -51.0, 1, [-50.0, -52.0])
    """
    stride = max(1, math.ceil(len(samples) / MAX_MEASUREMENTS))
    t, x, y, g = (list(c) for c in zip(*samples[::stride])) if samples else ([], [], [], [])
    mean = round(float(np.mean([s[3] for s in samples])), 3) if samples else None
    return {"count": len(samples), "mean_db": mean, "hz": GAIN_HZ, "stride": stride, "t": t, "x": x, "y": y,
            "gain_db": g, "truth": truth}


def tracking_errors(samples: np.ndarray, segments) -> tuple[float, float]:
    """(RMS, max) distance of (M, 2) points from the path in force at each: `segments` [(k, polyline), ...], the
    polyline followed from sample k on (the first k is 0; a replan adds one).

    >>> from common.robot.paths import Polyline
    >>> tracking_errors(np.array([[0, 0.1], [1, -0.1]]), [(0, Polyline([[0, 0], [1, 0]]))])
    (0.1, 0.1)
    >>> tracking_errors(np.array([[0, 0.1], [1, 0.3]]), [(0, Polyline([[0, 0], [1, 0]])), (1, Polyline([[1, 0], [1, 1]]))])
    (0.070711, 0.1)
    """
    if len(samples) == 0:
        return 0.0, 0.0
    ends = [k for k, _ in segments[1:]] + [len(samples)]
    d = np.concatenate([line.distance(samples[k:end]) for (k, line), end in zip(segments, ends) if end > k])
    return round(float(np.sqrt(np.mean(d ** 2))), 6), round(float(d.max()), 6)


@lru_cache(maxsize=8)
def _free_tree(gmap: GainMap):
    j, i = np.nonzero(gmap.free)
    return cKDTree(gmap.position(i, j)), i, j


def nearest_free(gmap: GainMap, points) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) of the nearest free waypoint to each (M, 2) point.

    >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.2, np.nan, 0.8]]))
    >>> [a.tolist() for a in nearest_free(g, [[0.9, 0.0], [1.8, 0.1]])]
    [[0, 2], [0, 0]]
    """
    tree, i, j = _free_tree(gmap)
    _, k = tree.query(np.atleast_2d(np.asarray(points, float)))
    return i[k], j[k]


def gains_at(gmap: GainMap, points) -> np.ndarray:
    """g of the nearest free waypoint to each point.

    >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.2, np.nan, 0.8]]))
    >>> gains_at(g, [[1.2, 0.0], [0.1, 0.0]]).tolist()   # (1.2, 0) is nearest the free waypoint at x = 2
    [0.8, 0.2]
    """
    i, j = nearest_free(gmap, points)
    return gmap.level[j, i] * GAIN_STEP


def path_gain(gmap: GainMap, points) -> float | None:
    """The planners' average gain over the waypoints a point sequence passes (repeats in a row merged).

    >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.2, 0.4, 0.9]]))
    >>> round(path_gain(g, [[0, 0], [0.2, 0], [1, 0], [2, 0]]), 3)   # waypoints 0, 1, 2
    0.5
    """
    if len(points) == 0:
        return None
    i, j = nearest_free(gmap, points)
    cells = np.stack([i, j], axis=1)
    keep = np.r_[True, (np.diff(cells, axis=0) != 0).any(axis=1)]
    return round(float(gmap.level[j[keep], i[keep]].mean()) * GAIN_STEP, 6)


def clearance(points: np.ndarray, boxes, bounds, body_radius: float) -> float:
    """Smallest distance from a disc of body_radius at each point to the boxes and the room's walls.

    >>> from common.scenes import Box
    >>> clearance(np.array([[0.0, 0.0]]), [Box("b", (0.5, -1), (1, 1), 1, "wood")], (-2, 2, -2, 2), 0.1)
    0.4
    """
    if len(points) == 0:
        return float("nan")
    x, y = points[:, 0], points[:, 1]
    xmin, xmax, ymin, ymax = bounds
    d = np.minimum.reduce([x - xmin, xmax - x, y - ymin, ymax - y])
    for b in boxes:
        dx = np.maximum.reduce([b.min[0] - x, x - b.max[0], np.zeros_like(x)])
        dy = np.maximum.reduce([b.min[1] - y, y - b.max[1], np.zeros_like(y)])
        d = np.minimum(d, np.hypot(dx, dy))
    return round(float(d.min()) - body_radius, 6)
