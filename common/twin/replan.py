"""Replanning while driving: the trip's accounting and when to ask the planner again (issue 22 §3).

A trip is the sequence of waypoints the robot passed, in order: each measurement's true position taken to
its nearest free waypoint, repeats in a row merged (`passed`).  A waypoint's experienced gain is what the
receiver read there -- the mean of its visit's samples in dB, normalized with the PRIOR's normalization and
quantized to a level as every GainMap is (`levels_from_db`), so a level means the same dB as on the maps.

The whole trip must meet G on average: with K waypoints passed and a rest r_0 .. r_T planned from the
current one (r_0 = the last passed waypoint p_K), the trip is p_1 .. p_{K-1}, r_0 .. r_T and

    (1 / (K - 1 + T + 1)) (sum_{k<K} g(p_k) + sum_t g(r_t)) >= G
    <=>  sum_t (g(r_t) - G) >= -S,      S = sum_{k<K} (g_exp(p_k) - G)          (`surplus`)

which is PlanRequest.surplus: DP-WA* plans the rest with the trip's surplus as its credit.

When to ask (`ReplanParams`): a new map version that breaks the plan's promise -- the rest of the current
path, judged on the new map with the surplus, no longer meets G (`promise_broken`) -- or a shortfall: over
the last `window_m` metres driven, the experienced mean is below what the plan's map promised for the same
waypoints by more than `tolerance` (`shortfall`).  Every replan waits `min_interval_s` (sim s) after the
last, and a drive makes at most `max_replans`.

The default tolerance, 0.3, is set against shadowing: on lab-2ap a gain of 0.1 is 1.76 dB (its prior's
normalization spans 17.6 dB), so 4 dB of log-normal shadowing is 0.23 of gain, and the mean over a metre
(the field decorrelates over about one) still strays by ~0.2.  With 0.1 the trigger fired on shadowing
alone and spent the drive's replans before anything had changed (benchmarks/replan.py, seed 0: 8 of 8
before the failure); an access point off drops the readings by 18 dB median (1.0 of gain) on its route.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from common import methods
from common.gainmap import GAIN_STEP, GainMap
from common.params import Params, param
from common.robot.result import nearest_free

WHY = ("map_changed", "shortfall")  # robot_path_msg's reasons for a replan ("start" is the first path)


@dataclasses.dataclass(frozen=True)
class ReplanParams(Params):
    """When a drive asks for a new plan (common/params.py, strict: a navigate message's JSON).

    >>> ReplanParams.from_dict({"tolerance": 0.2}).window_m
    1.0
    >>> ReplanParams(method="scott")
    Traceback (most recent call last):
    ...
    common.errors.InputError: replan parameter 'method' must be one of astar, nwastar, dpwastar, got 'scott'
    """

    label: ClassVar[str] = "replanning"
    strict: ClassVar[bool] = True

    method: str = param("dpwastar", "the planner's method for a new plan (a solver method)",
                        choices=methods.names("solver"))
    tolerance: float = param(0.3, "a shortfall: the experienced mean below the plan's promise by more than this",
                             lo=0.0, hi=1.0, unit="gain")
    window_m: float = param(1.0, "the driven stretch a shortfall is judged over", lo=0.0, lo_open=True, hi=100.0,
                            unit="m")
    on_map_change: bool = param(True, "replan when a new map version breaks the plan's promise")
    min_interval_s: float = param(2.0, "simulated time between replans", lo=0.0, hi=3600.0, unit="s")
    max_replans: int = param(64, "replans in one drive at most (a calibrating twin makes a new map every 2 s: "
                             "a tight plan is replanned about as often, as Nav2 replans at 1 Hz)", lo=0, hi=256)
    time_limit: float = param(3.0, "a new plan's budget (DP-WA*'s time_limit): the robot drives on meanwhile, "
                              "so a path found within it is taken even when not yet proven optimal",
                              lo=0.0, lo_open=True, hi=120.0, unit="s")

    @classmethod
    def where(cls, name: str) -> str:
        return f"replan parameter '{name}'"


@dataclasses.dataclass(frozen=True)
class Passed:
    """The waypoints a trip passed, in order: cells (K, 2) as (i, j), each visit's experienced level (0-10)
    and `s`, the distance driven [m] (along the samples) where the visit began."""
    cells: np.ndarray
    levels: np.ndarray
    s: np.ndarray

    def __len__(self) -> int:
        return len(self.cells)


def levels_from_db(gain_db, norm: dict) -> np.ndarray:
    """Path gain [dB] as integer levels round(10 g), g normalized by `norm` {db_min, db_max} and clipped.

    >>> levels_from_db([-80.0, -60.0, -41.0, -10.0], {"db_min": -80.0, "db_max": -40.0}).tolist()
    [0, 5, 10, 10]
    """
    g = np.clip((np.asarray(gain_db, float) - norm["db_min"]) / (norm["db_max"] - norm["db_min"]), 0.0, 1.0)
    return np.round(g / GAIN_STEP).astype(np.int64)


def passed(gmap: GainMap, x, y, gain_db, norm: dict) -> Passed:
    """The trip of samples at (x, y) [m] reading gain_db [dB]: visits to nearest free waypoints, in order.

    >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.2, 0.4, 0.9]]))
    >>> p = passed(g, [0.0, 0.3, 0.9, 1.2, 2.0], [0] * 5, [-80, -70, -60, -60, -40], {"db_min": -80, "db_max": -40})
    >>> p.cells.tolist(), p.levels.tolist(), p.s.tolist()
    ([[0, 0], [1, 0], [2, 0]], [1, 5, 10], [0.0, 0.9, 2.0])
    """
    x, y, db = (np.asarray(a, float).ravel() for a in (x, y, gain_db))
    if len(x) == 0:
        return Passed(np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0))
    i, j = nearest_free(gmap, np.stack([x, y], axis=1))
    cells = np.stack([i, j], axis=1)
    first = np.r_[True, (np.diff(cells, axis=0) != 0).any(axis=1)]
    visit = np.cumsum(first) - 1
    mean_db = np.bincount(visit, db) / np.bincount(visit)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    return Passed(cells[first], levels_from_db(mean_db, norm), np.round(s[first], 6))


def surplus(levels, threshold: float) -> float:
    """S = sum over the passed waypoints but the current (last) one of (g_exp - G), in gain units.

    >>> surplus([8, 6, 9, 3], 0.7)     # (0.8 - 0.7) + (0.6 - 0.7) + (0.9 - 0.7); the current 0.3 is the rest's
    0.2
    """
    lv = np.asarray(levels, np.int64)[:-1]
    return round((int(lv.sum()) - 10 * threshold * len(lv)) * GAIN_STEP, 6)


def trip_summary(trip: Passed, threshold: float | None) -> dict:
    """The whole trip as experienced: its waypoints, their mean experienced gain (the planners' average), and
    against G its sum of (g - G) and whether it meets G.

    >>> trip_summary(Passed(np.zeros((3, 2)), np.array([8, 6, 9]), np.zeros(3)), 0.7)
    {'waypoints': 3, 'experienced_gain': 0.766667, 'threshold': 0.7, 'surplus': 0.2, 'meets': True}
    """
    n = len(trip)
    gain = round(float(trip.levels.mean()) * GAIN_STEP, 6) if n else None
    out = {"waypoints": n, "experienced_gain": gain, "threshold": threshold}
    if threshold is not None and n:
        total = surplus(np.r_[trip.levels, 0], threshold)  # every waypoint counts: none is left to a rest
        out |= {"surplus": total, "meets": total >= -1e-9}
    return out


def shortfall(trip: Passed, promised, window_m: float, tolerance: float) -> bool:
    """Whether, over the visits of the last `window_m` metres driven, the experienced mean level falls below the
    mean of `promised` (the plan's map's level at each passed waypoint, aligned with `trip`) by more than
    `tolerance` (gain).  Judged only once the trip has driven `window_m`.

    >>> t = Passed(np.zeros((4, 2)), np.array([7, 7, 4, 4]), np.array([0.0, 0.5, 1.0, 1.5]))
    >>> shortfall(t, [7, 7, 7, 7], 1.0, 0.1), shortfall(t, [7, 7, 5, 5], 1.0, 0.1), shortfall(t, [7] * 4, 2.0, 0.1)
    (True, False, False)
    """
    if len(trip) == 0 or trip.s[-1] < window_m:
        return False
    last = trip.s >= trip.s[-1] - window_m
    return float(np.mean(np.asarray(promised)[last]) - np.mean(trip.levels[last])) * GAIN_STEP > tolerance + 1e-9


def rest_of_path(path_cells, current) -> np.ndarray:
    """The path's cells from the one nearest the current cell (i, j) on: what is left to drive.

    >>> rest_of_path([[0, 0], [1, 0], [2, 0], [3, 1]], (2, 1)).tolist()
    [[2, 0], [3, 1]]
    """
    cells = np.asarray(path_cells, np.int64).reshape(-1, 2)
    k = int(np.argmin(((cells - np.asarray(current)) ** 2).sum(axis=1)))
    return cells[k:]


def promise_broken(rest_levels, trip_surplus: float, threshold: float) -> bool:
    """Whether a rest of these levels (from the current waypoint on) no longer lets the trip meet G:
    S + sum (g - G) < 0.

    >>> promise_broken([7, 7, 6], 0.05, 0.7), promise_broken([7, 7, 6], 0.1, 0.7)
    (True, False)
    """
    lv = np.asarray(rest_levels, np.int64)
    return int(lv.sum()) - 10 * threshold * len(lv) + 10 * trip_surplus < -1e-6


def from_nearest(path, position, within_m: float) -> list:
    """The path from its point nearest `position` among those within `within_m` of path length from its start:
    a new path planned from where the robot was is joined where the robot is now, not driven back to.

    >>> from_nearest([[0, 0], [0.1, 0], [0.2, 0], [0.3, 0]], (0.17, 0.01), 0.25)
    [[0.2, 0.0], [0.3, 0.0]]
    >>> from_nearest([[0, 0], [0.1, 0], [0.2, 0]], (0.17, 0.01), 0.05)   # beyond reach: the path as planned
    [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]
    """
    p = np.asarray(path, float).reshape(-1, 2)
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))]
    reach = int(np.searchsorted(s, within_m, side="right"))
    k = int(np.argmin(np.hypot(*(p[:reach] - np.asarray(position, float)).T))) if reach > 1 else 0
    return p[min(k, len(p) - 1):].tolist()
