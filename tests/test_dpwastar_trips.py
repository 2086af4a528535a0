"""DP-WA* on the trips users make (issue 20 §5): a shortest path that meets G settles a query alone, two-leg
paths come before the proof that none meets G, a twin is searched for from the goal's end too, and a probe
that runs long hands over to the next horizon."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.gainmap import GainMap
from common.planners import PlanRequest, bounds, certify, check_path, dpwastar, incumbent, plan
from common.planners.base import resolve
from common.planners.ngroute import is_simple
from common.planners.solver import Solver
from tests.oracles import exhaustive_simple_path
from tests.test_dpwastar import pocket_map, solver_for
from tests.test_planners import small_problems, xy


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=14), st.sampled_from([0.0, 0.35]))
def test_the_richest_shortest_path_settles_a_query_only_when_it_is_the_optimum(problem, surplus):
    """`Solver.shortest_path` (the most surplus among the shortest paths, from the λ = 0 row alone): a path
    exactly when some shortest path meets G, and then simple, feasible and as long as the exhaustive optimum."""
    gmap, start, goal, G = problem
    length, _ = exhaustive_simple_path(gmap, start, goal, G, surplus)
    prob = resolve(gmap, PlanRequest(xy(gmap, start), xy(gmap, goal), G, surplus=surplus))
    solver = Solver(prob.graph, prob.start, prob.goal, G, 60.0, 10**6, surplus, lagrangian=False)
    path = solver.shortest_path() if math.isfinite(solver.d[prob.start]) and prob.start != prob.goal else None
    assert len(solver.D) == 1  # the other λ rows are not computed for it
    if path is None:
        assert length is None or length > solver.d[prob.start] + 1e-9
        return
    assert is_simple(path) and path[0] == prob.start and path[-1] == prob.goal and solver.w[path].sum() >= 0
    assert incumbent.path_length(prob.graph, np.array(path)) == pytest.approx(length, abs=1e-9)


def test_a_query_whose_shortest_path_meets_g_is_proven_without_the_other_bounds(monkeypatch):
    """(0, 0) -> (2, 1) has two shortest paths, over (1, 0) and over (1, 1); whichever of them is the rich one
    (and whichever the λ = 0 tree took), the query is proven at once on it: no label searched, no λ > 0 row."""
    dpwastar.warm_tables()  # the warm-up's tiny queries compute their bounds too
    rows = []
    real = bounds.lagrangian_distances
    monkeypatch.setattr(bounds, "lagrangian_distances", lambda *a: rows.append(len(a[-1])) or real(*a))
    for rich in (0, 1):
        gain = np.full((2, 3), 0.5)
        gain[rich, 1], gain[1 - rich, 1] = 0.9, 0.2  # over the rich one the average is 0.633, else 0.4
        rows.clear()
        r = plan(GainMap(1.0, (0.0, 0.0), gain), "dpwastar", PlanRequest((0, 0), (2, 1), 0.6))
        assert r.optimal and r.expanded == 0 and r.path == [[0.0, 0.0], [1.0, float(rich)], [2.0, 1.0]]
        assert r.length == pytest.approx(1 + math.sqrt(2)) and rows == [1]


def test_printer_to_bench_at_half_gain_is_proven_within_a_label_budget():
    """Issue 20 §5: the reverse of bench -> printer was not proven in 60 s (the lower bound reached the optimum,
    7.321 m, but every search for a simple twin from the printer's end ran out of labels, and the incumbent
    stayed 8.217 m); the same twin search from the bench's end (`Solver.backward`) finds it."""
    from common.dtmap import default_gainmap
    from common.scenes import load_scene

    places, gmap = load_scene("lab").places, default_gainmap("lab")
    r = plan(gmap, "dpwastar", PlanRequest(places["printer"], places["bench"], 0.5,
                                           params={"time_limit": 120, "max_labels": 350_000}))
    assert r.optimal is True and r.feasible and not check_path(gmap, r.cells)
    assert r.length == pytest.approx(7.3212, abs=1e-4) and r.lower_bound == pytest.approx(r.length)


def test_a_two_leg_path_that_meets_g_spares_the_proof_that_none_does(monkeypatch):
    """On the pocket map no tree path meets G = 0.5 (a shortest path under additive costs never turns back)
    but a two-leg path into the pocket does: the "no path meets G" certificate, which could only fail, never
    runs (SCoTT-DP-WA*'s focus on the lab's path2 spent 19 of 35 ms in it), and the optimum is still proven."""
    dpwastar.warm_tables()  # the warm-up's tiny query runs the certificate too
    calls = []
    real = certify.certificate
    monkeypatch.setattr(certify, "certificate", lambda *a, **k: calls.append(a) or real(*a, **k))
    gmap = pocket_map()
    length, _ = exhaustive_simple_path(gmap, (0, 0), (6, 0), 0.5)
    solver = solver_for(gmap, (0, 0), (6, 0), 0.5)
    assert incumbent.quick_incumbent(solver.g, solver.start, solver.goal, solver.w, solver.toward)[0] is None
    r = plan(gmap, "dpwastar", PlanRequest((0, 0), (6, 0), 0.5))
    assert r.optimal and r.length == pytest.approx(length) and calls == []


def test_a_probe_that_runs_long_hands_over_to_the_next_horizon():
    """A floor trip (issue 20 §5) whose first probe, just above the lower bound, holds no path: its search
    exhausted 1.4 M labels there, and the next table's search covered them again (2.87 M in all); with the
    probe's search capped (PROBE_LABELS) it is proven within 1.7 M (a budget in labels: deterministic)."""
    from common.dtmap import default_gainmap

    r = plan(default_gainmap("floor"), "dpwastar", PlanRequest((9.0, -12.12), (-19.5, 7.68), 0.422766,
                                                              params={"time_limit": 120, "max_labels": 1_700_000}))
    assert r.optimal is True and r.length == pytest.approx(42.32498, abs=1e-4)
