"""Replanning's accounting (common/twin/replan.py) against exhaustive search: from any point of a trip, DP-WA*
with the trip's surplus plans the shortest rest that lets the whole trip meet G, or proves none does."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.errors import InputError
from common.planners import PlanRequest, plan
from common.planners.graph import build_graph
from common.twin.replan import (ReplanParams, levels_from_db, passed, promise_broken, rest_of_path, shortfall,
                                surplus, trip_summary)
from tests.oracles import exhaustive_simple_path
from tests.test_planners import small_problems, xy

NORM = {"db_min": -100.0, "db_max": 0.0}  # level L reads as -100 + 10 L dB


def prefix_walk(gmap, start, steps: int, rng) -> list:
    """A random simple walk of up to `steps` moves from `start` on the planners' graph: the trip so far."""
    g = build_graph(gmap)
    walk = [g.node(start)]
    for _ in range(steps):
        options = [u for u in g.nbr[walk[-1]] if u >= 0 and u not in walk]
        if not options:
            break
        walk.append(int(rng.choice(options)))
    return [tuple(int(c) for c in g.cells[v]) for v in walk]


def samples_on(gmap, cells, per_cell: int = 3):
    """Measurements along a trip: `per_cell` samples at each cell's centre, reading its map level (as dB)."""
    xy_ = np.repeat(np.array([gmap.position(*c) for c in cells], float), per_cell, axis=0)
    db = np.repeat([-100.0 + 10 * gmap.level[j, i] for i, j in cells], per_cell)
    return xy_[:, 0], xy_[:, 1], db


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=14), st.integers(0, 6), st.integers(0, 2**32 - 1))
def test_a_replan_from_a_trips_middle_with_its_surplus_is_the_shortest_rest_that_lets_the_trip_meet_G(
        problem, steps, seed):
    """The trip so far (a random walk from the start, measured), its surplus S from the passed waypoints, then
    DP-WA* from its end with S: the rest it returns makes the whole trip meet G and is as short as exhaustive
    search's shortest such rest; where exhaustive search finds none, DP-WA* proves there is none."""
    gmap, start, goal, G = problem
    prefix = prefix_walk(gmap, start, steps, np.random.default_rng(seed))
    trip = passed(gmap, *samples_on(gmap, prefix), NORM)
    assert [tuple(c) for c in trip.cells] == prefix
    here = prefix[-1]
    if here == goal:
        return
    S = surplus(trip.levels, G)
    res = plan(gmap, "dpwastar", PlanRequest(xy(gmap, here), xy(gmap, goal), G, surplus=S))
    length, cells = exhaustive_simple_path(gmap, here, goal, G, surplus=S)
    if length is None:
        assert res.path is None and res.infeasible == "proven", res.reason
        return
    assert res.path is not None and res.length == pytest.approx(length)
    assert res.cells[0] == here and res.cells[-1] == goal
    whole = [gmap.level[j, i] for i, j in prefix[:-1] + [tuple(c) for c in res.cells]]
    assert np.mean(whole) >= 10 * G - 1e-9  # the whole trip's average meets G
    assert trip_summary(passed(gmap, *samples_on(gmap, prefix[:-1] + list(res.cells)), NORM), G)["meets"]


def test_the_surplus_counts_every_passed_waypoint_but_the_current_one_at_its_experienced_level():
    levels = levels_from_db([-100.0, -28.0, -36.0, -3.0, -120.0], NORM)  # 0, 7.2, 6.4, 9.7, clipped
    assert levels.tolist() == [0, 7, 6, 10, 0]
    assert surplus(levels, 0.5) == pytest.approx(-0.5 + 0.2 + 0.1 + 0.5)
    assert surplus([7], 0.5) == 0.0  # at the start nothing is driven yet


def test_a_shortfall_is_judged_over_the_last_window_against_the_plans_promise_there():
    from common.twin.replan import Passed
    trip = Passed(np.zeros((6, 2), int), np.array([9, 9, 9, 5, 5, 5]), np.array([0, 0.5, 1, 1.5, 2, 2.5]))
    promised = [9, 9, 9, 7, 7, 7]
    assert shortfall(trip, promised, 1.0, 0.1)          # 0.5 against 0.7 over the last metre
    assert not shortfall(trip, promised, 1.0, 0.2)      # ... is not more than 0.2 behind
    assert not shortfall(trip, promised, 3.0, 0.1)      # not judged before 3 m are driven
    assert not shortfall(trip, [9, 9, 9, 5, 5, 5], 1.0, 0.0)  # the promise kept


def test_a_new_map_breaks_the_promise_when_the_rest_no_longer_lets_the_trip_meet_G():
    rest = rest_of_path([[0, 0], [1, 0], [2, 0], [3, 0]], (1, 1))
    assert rest.tolist() == [[1, 0], [2, 0], [3, 0]]
    assert not promise_broken([7, 7, 7], 0.0, 0.7) and promise_broken([7, 6, 7], 0.0, 0.7)
    assert not promise_broken([7, 6, 7], 0.1, 0.7)  # the surplus collected pays for it


def test_replan_parameters_are_checked_by_name():
    assert ReplanParams().to_dict() == {"method": "dpwastar", "tolerance": 0.3, "window_m": 1.0, "on_map_change": True,
                                        "min_interval_s": 2.0, "max_replans": 64, "time_limit": 3.0}
    for bad, what in (({"tolerance": -0.1}, "tolerance"), ({"window_m": 0}, "window_m"), ({"time_limit": 0}, "time_limit"),
                      ({"on_map_change": "yes"}, "on_map_change"), ({"max_replans": 1.5}, "max_replans"),
                      ({"method": "scott-dpwastar"}, "method")):
        with pytest.raises(InputError, match=f"replan parameter '{what}'"):
            ReplanParams.from_dict(bad)
    with pytest.raises(InputError, match="unknown parameter"):
        ReplanParams.from_dict({"every": 1})
