"""DP-WA*'s parts against independent references: its bounds along exhaustive optima, its
surplus table against a plain value iteration and against Bellman's equation, its
incumbents, its proofs that no path meets G against exhaustive search, and its warm-up
against the budget's clock (nothing here is timed)."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.gainmap import GainMap
from common.planners import PlanRequest, check_path, plan
from common.planners import bounds, certify, dpwastar, incumbent, warm
from common.planners.base import resolve
from common.planners import solver as query
from common.planners.ngroute import Neighbourhoods, is_simple
from common.planners.solver import Solver
from benchmarks.infeasible import random_case, smooth_map
from tests.oracles import best_simple_surplus, exhaustive_simple_path
from tests.test_planners import small_problems, xy


def solver_for(gmap, start, goal, G):
    prob = resolve(gmap, PlanRequest(xy(gmap, start), xy(gmap, goal), G))
    return Solver(prob.graph, prob.start, prob.goal, G, 60.0, 10**7)


def lookup(solver, v, s):
    """The search's bound at waypoint v holding surplus s."""
    return bounds.heuristic(v, s, solver.goal, solver.unit, solver.D, solver.lams, solver.H, solver.lo, solver.off,
                            solver.flat, solver.T)


def walk_values(solver, T: float):
    """H(v, k), the shortest walk v -> goal (not through the goal before its end) collecting >= k
    units after v, by value iteration over a k-range wide enough for every walk shorter than T.
    Returns (H[k - k_min, v], k_min)."""
    g, wu, goal = solver.g, solver.wu, solver.goal
    steps = int(T / g.resolution) + 2
    k_min = -(steps * max(1, int(-wu.min())) + abs(solver.k0) + 2)
    k_max = steps * max(1, int(wu.max())) + abs(solver.k0) + 2
    K = np.arange(k_min, k_max + 1)
    H = np.full((len(K), g.n), np.inf)
    while True:
        new = np.full_like(H, np.inf)
        for e in range(8):
            u = g.nbr[:, e]
            ok = u >= 0
            uu = np.where(ok, u, 0)
            kk = K[:, None] - wu[uu][None, :]
            rest = H[np.clip(kk - k_min, 0, len(K) - 1), uu[None, :]]  # below k_min: as at k_min
            rest = np.where(kk > k_max, np.inf, rest)
            rest = np.where((uu == goal)[None, :], np.where(kk <= 0, 0.0, np.inf), rest)
            new = np.minimum(new, np.where(ok[None, :], g.cost[:, e][None, :] + rest, np.inf))
        new[:, goal] = np.inf  # the goal's own states end the walk
        if np.array_equal(new, H):
            return H, k_min
        H = new


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems())
def test_bounds_never_exceed_what_remains_along_the_exhaustive_optimum(problem):
    """Admissibility, checked directly: along the optimal simple path, the Lagrangian bound and
    the surplus table (any horizon T above the optimum) never promise less than what remains,
    and the forward bound never exceeds the length so far."""
    gmap, start, goal, G = problem
    length, cells = exhaustive_simple_path(gmap, start, goal, G)
    if cells is None or len(cells) < 2:
        return
    solver = solver_for(gmap, start, goal, G)
    g = solver.g
    nodes = [g.node(c) for c in cells]
    done = np.concatenate([[0.0], np.cumsum([g.cost[a, list(g.nbr[a]).index(b)] for a, b in zip(nodes, nodes[1:])])])
    surplus = np.cumsum(solver.w[nodes])
    Df = solver.forward()
    need_t = solver.k0 - np.concatenate([[0], np.cumsum(solver.wu[nodes[1:]])])  # the table's own count
    for v, c, k in zip(nodes, done, need_t):
        assert bounds.forward_bound(Df, solver.lams, solver.k0, v, k) <= c + 1e-9
    for T in (None, length + 1e-6, 1.5 * length + 1.0):
        if T is not None:
            solver.prepare(T)
        for v, s, c in zip(nodes, surplus, done):
            assert lookup(solver, v, s) <= length - c + 1e-9, f"bound at {v} overestimates (T = {T})"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=16))
def test_surplus_table_equals_a_plain_walk_value_iteration(problem):
    """Every state that can lie on a walk shorter than T (F + H < T) holds the exact walk value,
    the flat states included; no state holds less than min(H, T)."""
    gmap, start, goal, G = problem
    solver = solver_for(gmap, start, goal, G)
    if solver.start == solver.goal or not np.isfinite(solver.d[solver.start]) or solver.wu.max() <= 0:
        return
    T = 1.5 * solver.d[solver.start] + 3 * solver.r_min
    solver.prepare(T)
    H, k_min = walk_values(solver, T)
    g = solver.g
    for v in range(g.n):
        if v == solver.goal:
            continue
        for j in range(H.shape[0]):
            k = k_min + j
            got = lookup(solver, v, -k * solver.unit)
            F = bounds.forward_bound(solver.Df, solver.lams, solver.k0, v, k)
            if F + H[j, v] < T - 1e-9:
                assert got == pytest.approx(H[j, v], abs=1e-9), (v, k)
            assert got >= min(H[j, v], T) - 1e-9, (v, k)


def relevant_bellman_gap(solver) -> float:
    """Largest |H(v, k) - min_u [c(v, u) + H(u, k - wu(u))]| over the states with F + H < T."""
    g, worst = solver.g, 0.0
    for v in range(g.n):
        if v == solver.goal:
            continue
        for j in range(solver.off[v + 1] - solver.off[v]):
            k = solver.lo[v] + j
            h = solver.H[solver.off[v] + j]
            if not bounds.forward_bound(solver.Df, solver.lams, solver.k0, v, k) + h < solver.T - 1e-9:
                continue
            best = math.inf
            for e in range(8):
                u = g.nbr[v, e]
                if u >= 0:
                    rest = (0.0 if k - solver.wu[u] <= 0 else math.inf) if u == solver.goal else \
                        lookup(solver, u, -(k - solver.wu[u]) * solver.unit)
                    best = min(best, g.cost[v, e] + rest)
            worst = max(worst, abs(h - best))
    return worst


@pytest.mark.parametrize("resolution, G", [(0.11, 0.7), (0.0275, 0.4), (0.1, 0.6), (0.1, 0.55)])
def test_surplus_table_satisfies_bellmans_equation(resolution, G):
    """The bucket-queue Dijkstra settles every relevant state at its exact value: rounding that
    put a state back into the bucket being drained once left values too high."""
    rng = np.random.default_rng(11)
    gain = np.clip(rng.normal(0.5, 0.3, (40, 40)), 0, 1)
    gain[rng.random((40, 40)) < 0.1] = np.nan
    gain[0, 0] = gain[-1, -1] = 0.5
    gmap = GainMap(resolution, (0.0, 0.0), gain)
    solver = solver_for(gmap, (0, 0), (39, 39), G)
    solver.prepare(1.4 * solver.d[solver.start])
    assert solver.settled > 1000
    assert relevant_bellman_gap(solver) <= 1e-9


def test_weights_are_exact_at_half_levels_and_rounded_up_below():
    gmap = GainMap(1.0, (0.0, 0.0), np.full((2, 3), 0.5))
    assert solver_for(gmap, (0, 0), (2, 0), 0.55).unit == 500   # G = 0.55: half levels, exact
    s = solver_for(gmap, (0, 0), (2, 0), 0.63)
    assert s.unit == 250 and (s.wu * s.unit >= s.w).all() and (s.wu * s.unit - s.w < s.unit).all()


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems())
def test_incumbents_are_legal_simple_feasible_and_never_shorter_than_the_optimum(problem):
    gmap, start, goal, G = problem
    solver = solver_for(gmap, start, goal, G)
    if solver.start == solver.goal:
        return
    length, _ = exhaustive_simple_path(gmap, start, goal, G)
    solver.forward()
    quick = incumbent.quick_incumbent(solver.g, solver.start, solver.goal, solver.w, solver.toward)
    hairpin = incumbent.hairpin_incumbent(solver.g, solver.start, solver.goal, solver.w, solver.wu, solver.lams,
                                          solver.toward, solver.D, solver.to_start)
    if length is not None:
        assert hairpin[2] >= solver.bound_at_start() - 1e-9  # a tree walk is a walk: the Lagrangian bounds it
    for path, path_length in (quick, hairpin[:2]):
        if path is None:
            continue
        cells = [tuple(int(c) for c in solver.g.cells[v]) for v in path]
        assert check_path(gmap, cells, start, goal) == [] and solver.w[path].sum() >= 0
        assert length is not None and path_length >= length - 1e-9


def pocket_map():
    """A low corridor (row 0) with a two-lane dead-end pocket of high gain above its middle."""
    gain = np.full((6, 7), np.nan)
    gain[0, :] = 0.1
    gain[1:, 2:4] = 0.9
    return GainMap(1.0, (0.0, 0.0), gain)


def test_a_hairpin_into_a_dead_end_pocket_is_found_and_proven():
    gmap = pocket_map()
    length, cells = exhaustive_simple_path(gmap, (0, 0), (6, 0), 0.5)
    solver = solver_for(gmap, (0, 0), (6, 0), 0.5)
    solver.forward()
    path, found, _ = incumbent.hairpin_incumbent(solver.g, solver.start, solver.goal, solver.w, solver.wu,
                                                 solver.lams, solver.toward, solver.D, solver.to_start)
    assert path is not None and is_simple(path) and max(j for _, j in cells) >= 3  # it goes deep into the pocket
    res = plan(gmap, "dpwastar", PlanRequest((0, 0), (6, 0), 0.5))
    assert res.optimal and res.length == pytest.approx(length) and found >= length - 1e-9


def test_the_relaxation_is_a_lower_bound_and_its_simple_optimum_is_the_optimum():
    gmap = pocket_map()
    length, _ = exhaustive_simple_path(gmap, (0, 0), (6, 0), 0.5)
    solver = solver_for(gmap, (0, 0), (6, 0), 0.5)
    ng = Neighbourhoods(solver.g)
    for _ in range(20):
        status, path, value = solver.search(ng, math.inf, elementary=False)
        assert value <= length + 1e-9
        if is_simple(path):
            assert value == pytest.approx(length)
            break
        assert ng.augment(path)
    else:
        pytest.fail("DSSR did not end")


def test_a_map_where_no_waypoint_adds_surplus_needs_waypoints_exactly_at_G():
    gain = np.array([[0.6, 0.6, 0.3], [0.3, 0.6, 0.6]])
    gmap = GainMap(1.0, (0.0, 0.0), gain)
    res = plan(gmap, "dpwastar", PlanRequest((0, 0), (2, 1), 0.6))
    length, _ = exhaustive_simple_path(gmap, (0, 0), (2, 1), 0.6)
    assert res.optimal and res.length == pytest.approx(length) and res.avg_gain == pytest.approx(0.6)
    assert plan(gmap, "dpwastar", PlanRequest((0, 0), (2, 0), 0.6)).path is None  # (2, 0) lies below G


def test_the_budget_clock_starts_after_the_kernels_are_ready(monkeypatch):
    """A first call in a fresh process compiles (or loads) the kernels: that must happen before
    the deadline is set, or move it.  Here readying is made to take a recorded while."""
    ready_at = {}

    def slow_warm(stage="table"):
        ready_at[stage] = warm_clock[0] = warm_clock[0] + 100.0  # 100 s of "compiling" per stage
        return 100.0

    warm_clock = [0.0]
    real_init = Solver.__init__
    budgets = []

    def init(self, graph, start, goal, threshold, time_limit, max_labels, *rest, **options):
        real_init(self, graph, start, goal, threshold, time_limit, max_labels, *rest, **options)
        budgets.append((self, time_limit))

    monkeypatch.setattr(warm, "warm", slow_warm)
    monkeypatch.setattr(Solver, "__init__", init)
    monkeypatch.setattr(dpwastar.time, "perf_counter", lambda: warm_clock[0] + 1e-3)
    gmap = pocket_map()
    res = plan(gmap, "dpwastar", PlanRequest((0, 0), (6, 0), 0.5, params={"time_limit": 5}))
    assert "core" in ready_at and res.optimal  # 200 s of "compiling" against a 5 s budget: still proven
    solver, limit = budgets[0]
    assert solver.deadline - limit >= ready_at["core"]  # the clock started after the core kernels were ready
    if "table" in ready_at:
        assert solver.compiling == 100.0 and solver.deadline - limit - solver.compiling >= ready_at["core"]
    assert res.time_s < 1.0  # the "compiling" is not in time_s either


def test_warm_readies_every_stage_once():
    warm.warm("table")
    assert warm.is_warm("core") and warm.is_warm("table") and warm.warm("table") == 0.0


def test_a_table_over_its_memory_cap_shrinks_its_horizon_and_stays_certified(monkeypatch):
    from common.dtmap import default_gainmap
    from common.scenarios import PAPER_SCENARIOS
    gmap, case = default_gainmap("lab"), PAPER_SCENARIOS["path3"]   # its table holds ~400,000 states
    req = PlanRequest(case.start, case.goal, case.threshold)
    full = plan(gmap, "dpwastar", req)
    monkeypatch.setattr(query, "MAX_TABLE_BYTES", 1 << 20)
    capped = plan(gmap, "dpwastar", req)
    assert full.optimal and capped.lower_bound is not None and capped.lower_bound <= full.length + 1e-9
    assert not capped.optimal and "surplus table would need more than" in capped.reason
    assert capped.path is None or capped.length >= full.length - 1e-9


# -- proofs that no path meets G (issue 20 §1) ---------------------------------------------------------------
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=14), st.sampled_from([0.0, -0.35, 0.6]), st.sampled_from([0, 1, 12]))
def test_the_cluster_tour_bound_is_never_below_the_best_simple_path(problem, surplus, cluster_max):
    """Soundness, directly: no simple path collects more than the bound (its relaxation of many
    clusters too: cluster_max 0 or 1 adds the other clusters' prizes free)."""
    gmap, start, goal, G = problem
    solver = Solver(*_resolved(gmap, start, goal, G), G, 60.0, 10**6, surplus)
    best = best_simple_surplus(solver.g, solver.start, solver.goal, solver.w)
    if solver.start == solver.goal or best == -math.inf:
        return
    real = certify.CLUSTER_MAX
    certify.CLUSTER_MAX = cluster_max
    try:
        bound, _ = certify.tour_bound(solver.g, solver.start, solver.goal, solver.w)
    finally:
        certify.CLUSTER_MAX = real
    assert bound >= best


def _resolved(gmap, start, goal, G):
    prob = resolve(gmap, PlanRequest(xy(gmap, start), xy(gmap, goal), G))
    return prob.graph, prob.start, prob.goal


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.7, 0.8, 0.9]))
def test_on_small_smooth_maps_no_path_is_proven_exactly_when_exhaustive_search_finds_none(seed, G):
    """The tester's kind of map (a smooth field, rectangular obstacles), small enough to enumerate:
    "proven" never where a path meets G, and every case without one is proven."""
    rng = np.random.default_rng(seed)
    ny, nx = (int(v) for v in rng.integers(3, 6, 2))
    gmap = smooth_map(rng, ny, nx)
    free = np.argwhere(gmap.free)
    if len(free) < 2:
        return
    a, b = rng.choice(len(free), 2, replace=False)
    start, goal = tuple(int(v) for v in free[a][::-1]), tuple(int(v) for v in free[b][::-1])
    res = plan(gmap, "dpwastar", PlanRequest(xy(gmap, start), xy(gmap, goal), G))
    length, _ = exhaustive_simple_path(gmap, start, goal, G)
    if length is None:
        assert res.path is None and res.infeasible == "proven" and res.optimal, res.reason
    else:
        assert res.feasible and res.infeasible is None and res.length == pytest.approx(length)


def test_a_case_that_outran_the_budget_is_proven_by_the_cluster_tour_bound_before_any_search():
    """A random smooth map of the tester's kind (181 waypoints, G = 0.9) where the label search ran
    out of its budget without a path: the walk relaxation pumps its sum among the waypoints at
    gain 1.0.  The cluster-tour bound proves it before any label is expanded."""
    gmap, start, goal = random_case(np.random.default_rng(11), 12, 28)
    assert gmap.n_free == 181
    req = PlanRequest(xy(gmap, start), xy(gmap, goal), 0.9, params={"time_limit": 2})
    res = plan(gmap, "dpwastar", req)
    assert res.path is None and res.infeasible == "proven" and res.optimal and res.expanded == 0
    assert res.reason.startswith("proven infeasible by the cluster-tour bound: any simple path's sum of (g - G)")
    prob = resolve(gmap, req)
    bound, _ = certify.tour_bound(prob.graph, prob.start, prob.goal, prob.graph.level * 1000 - 9000)
    assert f"is at most {bound / 10_000:.3f} < 0 (G = 0.9)" in res.reason and bound < 0


def test_a_search_that_runs_out_of_budget_says_no_path_was_found_not_that_none_exists(monkeypatch):
    """Without the bound (as before it) the same case ends on the budget: `not_found`, not proven."""
    monkeypatch.setattr(certify, "certificate", lambda *args, **kwargs: None)
    gmap, start, goal = random_case(np.random.default_rng(11), 12, 28)
    res = plan(gmap, "dpwastar", PlanRequest(xy(gmap, start), xy(gmap, goal), 0.9, params={"time_limit": 0.5}))
    assert res.path is None and res.infeasible == "not_found" and res.optimal is False
    assert "budget exhausted" in res.reason and res.to_dict()["infeasible"] == "not_found"


def test_bench_to_printer_at_half_gain_is_proven_within_a_label_budget():
    """Issue 20 §5: on the shipped lab map bench -> printer at G = 0.5 took 1.2 M labels (its DSSR reran
    43 times, each with a simple-twin search that missed); with wider ng steps and fewer futile twin
    searches it is proven within 300,000 (a budget in labels, not seconds: deterministic)."""
    from common.dtmap import default_gainmap
    from common.scenes import load_scene

    places, gmap = load_scene("lab").places, default_gainmap("lab")
    r = plan(gmap, "dpwastar", PlanRequest(places["bench"], places["printer"], 0.5,
                                           params={"time_limit": 120, "max_labels": 300_000}))
    assert r.optimal is True and r.feasible and not check_path(gmap, r.cells)
    assert r.length == pytest.approx(7.3212, abs=1e-4) and r.lower_bound == pytest.approx(r.length)


# -- the cluster-tour bound's branching over path prefixes (issue 20 §1) --------------------------------------
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=14), st.sampled_from([0.0, -0.35, 0.6]), st.integers(0, 2**32 - 1))
def test_the_cluster_tour_bound_with_blocked_waypoints_is_never_below_the_best_simple_path_avoiding_them(
        problem, surplus, seed):
    """The bound at every branch: with some waypoints blocked, no simple path that avoids them collects
    more (the oracle searches the graph with their moves removed)."""
    from dataclasses import replace
    gmap, start, goal, G = problem
    solver = Solver(*_resolved(gmap, start, goal, G), G, 60.0, 10**6, surplus)
    g, s, t = solver.g, solver.start, solver.goal
    blocked = np.random.default_rng(seed).random(g.n) < 0.3
    blocked[[s, t]] = False
    cut = g.nbr.copy()
    cut[blocked] = -1
    cut[np.isin(cut, np.flatnonzero(blocked))] = -1
    best = best_simple_surplus(replace(g, nbr=cut), s, t, solver.w)
    if s == t or best == -math.inf:
        return
    assert certify.tour_bound(g, s, t, solver.w, blocked)[0] >= best


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(small_problems(max_free=14), st.sampled_from([0.0, -0.35, 0.6]))
def test_the_branching_proves_exactly_the_cases_where_no_simple_path_meets_G(problem, surplus):
    """Given the budget, the branching over prefixes is exact in sign: a proof (and a bound no simple
    path exceeds) where every simple path's sum is negative, None where one reaches 0."""
    gmap, start, goal, G = problem
    solver = Solver(*_resolved(gmap, start, goal, G), G, 60.0, 10**6, surplus)
    best = best_simple_surplus(solver.g, solver.start, solver.goal, solver.w)
    if solver.start == solver.goal or best == -math.inf:
        return
    proof = certify.branch_bound(solver.g, solver.start, solver.goal, solver.w, 10**9)
    if best >= 0:
        assert proof is None
    else:
        assert proof is not None and best <= proof[0] < 0 and proof[1] >= 1


def test_the_case_the_tour_bound_left_to_the_budget_is_proven_by_branching_over_its_prefixes():
    """The benchmark's one small case that ran DP-WA*'s 60 s budget (seed 20, its 73rd map: 225 waypoints,
    start and goal side by side, the gains of 1.0 in the column above them): the tour bound says +0.3,
    as its walk goes out to the column and back through one waypoint.  Past the first steps of every path
    each prefix's bound is negative: at most -0.1, which is the best simple path by hand."""
    rng = np.random.default_rng(20)
    for _ in range(73):
        gmap, start, goal = random_case(rng, 12, 28)
    assert gmap.n_free == 225 and (start, goal) == ((14, 8), (15, 8))
    req = PlanRequest(xy(gmap, start), xy(gmap, goal), 0.9, params={"time_limit": 2})
    prob = resolve(gmap, req)
    w = prob.graph.level * 1000 - 9000
    assert certify.tour_bound(prob.graph, prob.start, prob.goal, w)[0] == 3000
    bound, taken = certify.branch_bound(prob.graph, prob.start, prob.goal, w, certify.BRANCH_WORK)
    assert bound == -1000 and taken > 1
    res = plan(gmap, "dpwastar", req)
    assert res.path is None and res.infeasible == "proven" and res.optimal and res.expanded == 0
    assert res.reason == ("proven infeasible by the cluster-tour bound: any simple path's sum of (g - G) is at most "
                          f"-0.100 < 0 (G = 0.9; over {taken} path prefixes)")


def test_a_long_search_says_what_it_does_at_every_heartbeat(monkeypatch):
    """Issue 23: a hard query (path3's start and goal at G = 0.85: no path within the budget) emits a heartbeat
    while it builds its tables and while it searches (the states or labels settled, the certified lower
    bound, the incumbent), not only on a new incumbent or bound.  With no least time between beats (as if
    every budget check came a second after the last) and a budget in labels, the beats are deterministic."""
    from common.dtmap import default_gainmap

    monkeypatch.setattr(bounds, "HEARTBEAT_S", 0.0)
    beats = []
    req = PlanRequest((1.5, -1.0), (-1.5, -1.0), 0.85, params={"max_labels": 30_000})
    res = plan(default_gainmap("lab"), "dpwastar", req,
               emit=lambda part, msg: beats.append(msg["message"]) if msg["stage"] == "search" else None)
    assert res.path is None and res.infeasible == "not_found" and res.expanded == 30_000
    searching = [m for m in beats if m.startswith("searching, ")]
    building = [m for m in beats if m.startswith("building the surplus table below ")]
    assert len(searching) >= 25 and building and len(searching) + len(building) == len(beats)
    labels = [int(m.split(" labels settled")[0].split(", ")[1].replace(",", "")) for m in searching]
    assert labels == sorted(labels) and labels[-1] >= 29_000  # checked every 1,024 labels
    assert all(m.endswith("m, no incumbent yet") and "; lower bound " in m for m in beats)
    assert bounds._STOP.beat is None  # no heartbeat outlives its query


def test_heartbeats_come_at_most_once_per_second():
    """The kernels' clock beats at most every HEARTBEAT_S, however often it is read."""
    beats = []
    bounds._STOP.beat, bounds._STOP.next_beat = beats.append, 0.0
    try:
        for work in range(1000):
            bounds.clock(work)
    finally:
        bounds._STOP.beat = None
    assert beats == [0]

