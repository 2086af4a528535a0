"""DP-WA*: the shortest SIMPLE path whose average waypoint gain is at least G.

Problem.  A path p_0..p_T is feasible when (1/(T+1)) sum_k g(p_k) >= G.  With
integer levels L = 10 g and the surplus weight w(p) = L(p) - 10 G this reads
sum_k w(p_k) >= 0: a shortest path with one resource that may go up or down.
The paper's Bellman recursion over (p, W) solves it over walks, and on real
maps the optimal walk shuttles between the best-covered waypoints to pump its
average.  A robot wants a simple path, so here the walk optimum is only a bound.

Method (exact; every stage keeps a certified lower bound):
0. Proof that no path meets G (`certify.py`): the cluster-tour bound, which a walk's
   shuttles among the waypoints above G cannot inflate; where it is negative, no search runs.
   It runs only when none of the Lagrangian trees' paths nor of the two-leg paths (step 1)
   meets G (where one does, a proof would run for nothing).
1. Incumbent: the richest shortest path (`solver.py`), which where it meets G is the
   optimum, proven before the bounds' other λ rows are computed; the Lagrangian trees'
   paths (`incumbent.py`); where none meets G or a first, table-free pass cannot settle
   the query, two-leg paths that may make a hairpin into a pocket of high gain, and the
   shortest tree WALK that meets G (W).
2. Bounds (`bounds.py`) on the remaining length from v with a surplus need of k:
   Lagrangian, λ k + D_λ(v), and the surplus table H(v, k), the shortest walk from
   v collecting k, over the states that can lie on a path shorter than a horizon T
   (T just above W: the walk optimum is no longer, the simple optimum seldom much
   longer; nothing below T, and T grows).
3. Exact search (`labels.py`, `ngroute.py`): A*-ordered label setting with ng-route
   memory and decremental state-space relaxation; a relaxed optimum that folds a
   hairpin onto one lane is handed to an ancestor-checked search for its simple
   twin of the same length, and where that runs out of budget, to the same search
   from the goal back to the start (`solver.py`: a hairpin one end cannot unfold is
   often plain from the other); after each miss in a row, twice as seldom (on hard
   queries the misses cost most of the time).  It ends when the relaxed optimum is simple, the bound
   meets the incumbent, or the budget (time, labels) runs out: then the incumbent
   comes back with `optimal: false` and the certified lower bound.
Surplus is kept in integer units of 1/1000 level, so G is honoured to 1e-4.  The
kernels are compiled (or loaded from numba's cache) outside the budget: their warm-up
stages are registered here with `warm.py`, and `warm_tables` readies them all.
"""

from __future__ import annotations

import math
import time

import numpy as np

from common.methods import DPWAStarParams
from common.planners import bounds, certify, warm
from common.planners import solver as query
from common.planners.astar import octile_astar, weighted_astar
from common.planners.base import PlanRequest, PlanResult, check_stop, ignore, never, octile, resolve, result_from_nodes
from common.planners.bounds import EPS
from common.planners.incumbent import hairpin_incumbent, path_length, quick_incumbent
from common.planners.labels import EXHAUSTED, FOUND, OUT_OF_BUDGET
from common.planners.ngroute import NG_MAX, Neighbourhoods, is_simple, twin_search_space

QUICK_GAP = 0.08      # the table-free first pass runs when the incumbent is within 8 % of the bound ...
QUICK_LABELS = 8_000  # ... and gives up after this many labels (its successes took <= 7,000 on the trips)
REPAIR_LABELS = 50_000  # the ancestor-checked search for a simple twin gives up after this many
WALK_MARGIN = 0.005   # the table's horizon T: this much above the shortest feasible tree walk ...
HORIZON_GROWTH = 1.1  # ... and, with nothing below it, this factor more each time
PROBE_MOVES = 0.5     # before that horizon, probes this many shortest moves above the lower bound, ...
PROBE_GROWTH = 4      # ... this factor further each time, ...
PROBE_SHARE = 0.25    # ... while they lie in this share of the way from the lower bound to the horizon, ...
PROBE_LABELS = 50_000  # ... and their searches take at most this many labels (a higher table searches again)
NG_FULL = (f"optimality not proven: the lower-bound search kept revisiting waypoints after learning to avoid "
           f"revisits near {NG_MAX} of them (its limit); a longer time_limit will not change that, focus areas "
           f"or a coarser map (fewer waypoints) may")

def plan_dpwastar(gmap, req: PlanRequest, params: DPWAStarParams = DPWAStarParams(), *, should_stop=never,
                  emit=ignore, within: np.ndarray | None = None) -> PlanResult:
    """The shortest simple path whose average gain reaches G, proven optimal within the budget.

    The budget's clock runs only while it searches: compiling or loading the kernels (`warm.py`)
    happens before it starts, or moves its deadline (and is not in `time_s` either).  `within`: a
    boolean (ny, nx) mask the search keeps to, besides the request's focus.

    >>> import numpy as np
    >>> from common.gainmap import GainMap
    >>> gmap = GainMap(resolution=1.0, origin=(0.0, 0.0), gain=np.array([[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]]))
    >>> r = plan_dpwastar(gmap, PlanRequest((0, 0), (2, 0), threshold=0.5))
    >>> r.path, round(r.length, 3), round(r.avg_gain, 3), r.optimal
    ([[0.0, 0.0], [1.0, 1.0], [2.0, 1.0], [2.0, 0.0]], 3.414, 0.55, True)
    """
    warm.warm("core")  # before the clock: compiling or loading kernels is no part of the budget
    bounds._STOP.check, bounds._STOP.beat = should_stop, None  # the heartbeat starts with the search
    try:
        result = _plan_dpwastar(gmap, req, params, should_stop, emit, within)
    finally:
        bounds._STOP.check = bounds._STOP.beat = None
    check_stop(should_stop)  # a cancel that ended a search early must not pass for a budget exhaustion
    return result


def _plan_dpwastar(gmap, req: PlanRequest, params: DPWAStarParams, should_stop, emit, within) -> PlanResult:
    t0 = time.perf_counter()
    prob = resolve(gmap, req, within)
    solver = query.Solver(prob.graph, prob.start, prob.goal, prob.threshold, params.time_limit, params.max_labels,
                          prob.surplus, lagrangian=False)
    g, start, goal, w = prob.graph, prob.start, prob.goal, solver.w

    def done(nodes, *, optimal, lower_bound, reason=""):
        bound = lower_bound if lower_bound is not None and math.isfinite(lower_bound) else None
        return result_from_nodes("dpwastar", prob, nodes, t0=t0 + solver.compiling, expanded=solver.expanded,
                                 optimal=optimal, lower_bound=bound, reason=reason)

    def proven(how: str) -> str:
        return f"proven infeasible by {how}: no simple path reaches an average gain of G = {prob.threshold:g}"

    if start == goal:
        ok = w[start] >= 0
        return done([start] if ok else None, optimal=True, lower_bound=0.0,
                    reason="" if ok else "start = goal and its gain is below G")
    if not math.isfinite(solver.d[start]):
        return done(None, optimal=True, lower_bound=None, reason="goal unreachable from start")
    shortest = solver.shortest_path()
    if shortest is not None:  # no feasible path is shorter: proven with one Dijkstra of the bounds'
        return done(shortest, optimal=True, lower_bound=float(solver.d[start]))
    solver.lagrangian()
    def two_leg(best, best_length):
        """The two-leg candidates and W, the shortest tree walk that meets G (`hairpin_incumbent`), after
        readying the hard queries' kernels (neither the budget nor time_s pays for compiling them)."""
        beat, bounds._STOP.beat = bounds._STOP.beat, None  # the warm-up's tiny searches are not this query's
        compiling = warm.warm("table")
        bounds._STOP.beat = beat
        solver.compiling += compiling
        solver.deadline += compiling
        solver.forward()
        return hairpin_incumbent(g, start, goal, w, solver.wu, solver.lams, solver.toward, solver.D, solver.to_start,
                                 best, best_length)

    incumbent, upper = quick_incumbent(g, start, goal, w, solver.toward)  # best so far
    found_by, walk = "the quick candidates", None
    if incumbent is None and w.max() > 0:  # a hairpin into a pocket of high gain, before a proof that would fail
        incumbent, upper, walk = two_leg(None, math.inf)  # (the table needs their forward distances anyway)
        found_by = "a two-leg path"
    if incumbent is None:  # only then can a proof that no path meets G succeed (on the floor it costs seconds)
        proof = certify.certificate(g, start, goal, w, prob.threshold, 10 * query.Q, credit=prob.surplus != 0)
        if proof:
            return done(None, optimal=True, lower_bound=None, reason=proof)
    if w.max() <= 0:
        # no waypoint adds surplus: a feasible path runs on waypoints exactly at G only
        at_g = np.where(w == 0, 0.0, np.inf)
        path, _ = weighted_astar(g.nbr, g.cost, at_g, octile(g, goal), start, goal)
        ok = len(path) > 0 and w[start] == 0 and np.isfinite(at_g[path]).all()
        return done(path.tolist() if ok else None, optimal=True, lower_bound=path_length(g, path) if ok else None,
                    reason="" if ok else proven("a search over the waypoints exactly at G"))

    check_stop(should_stop)
    lower = max(float(solver.d[start]), solver.bound_at_start())  # certified: nothing feasible is shorter
    longest = (g.n - 1) * math.sqrt(2) * g.resolution  # no simple path is longer
    ng = Neighbourhoods(g)

    def heartbeat(work: int) -> None:
        """What the search is doing, at most every second of it (`bounds.clock`): the labels or table states
        settled, the certified lower bound and the incumbent."""
        what = (f"building the surplus table below {solver.building:.3f} m, {work:,} states settled"
                if solver.building is not None else f"searching, {solver.expanded + work:,} labels settled")
        best = f"incumbent {upper:.3f} m" if incumbent is not None else "no incumbent yet"
        emit("progress", {"stage": "search", "message": f"{what}; lower bound {lower:.3f} m, {best}"})
    bounds._STOP.beat, bounds._STOP.next_beat = heartbeat, t0 + bounds.HEARTBEAT_S

    def improve(path, length, how: str):
        nonlocal incumbent, upper
        if path is not None and length < upper:
            incumbent, upper = path, length
            emit("progress", {"stage": "incumbent", "message": f"incumbent {upper:.3f} m ({how})"})

    def relax(ub: float, **budget) -> str:
        """Decremental state-space relaxation below ub: 'proven' (the optimum below ub is
        known, or there is none), 'budget' or 'ng_full'.  A relaxed optimum that is not
        simple is also handed to an ancestor-checked search near it (`twin_search_space`):
        often the hairpin it folds onto one lane has a simple twin of the same length."""
        nonlocal lower
        skip = misses = 0  # twin searches to skip: after each miss in a row, twice as many
        while upper > lower + EPS:
            below = min(ub, upper)  # only a path shorter than the incumbent matters
            status, path, value = solver.search(ng, below, elementary=False, **budget)
            check_stop(should_stop)
            if status == OUT_OF_BUDGET:
                lower = max(lower, value)
                return "budget"
            if status == EXHAUSTED:  # no path below `below`, even relaxed
                lower = max(lower, below)
                return "proven"
            lower = max(lower, value)
            if is_simple(path):
                improve(path, value, "the relaxation's optimum")
                return "proven"
            if skip:
                skip -= 1
            else:
                status, twin, length = solver.twin(ng, path, upper, REPAIR_LABELS)
                check_stop(should_stop)
                found = status == FOUND and length < upper
                if found:
                    improve(twin, length, "a simple twin of the relaxation's optimum")
                misses = 0 if found else misses + 1
                skip = (1 << misses) - 1
            if upper <= lower + EPS:
                return "proven"
            if not ng.augment(path):
                return "ng_full"
        return "proven"

    reason = ""
    if incumbent is not None:
        emit("progress", {"stage": "incumbent", "message": f"incumbent {upper:.3f} m from {found_by}"})
    # 1. Lagrangian bounds alone: enough whenever a quick candidate is already close (after the two-leg
    #    candidates the forward distances are paid for, and the table is the cheaper way on)
    if incumbent is not None and walk is None and upper <= (1 + QUICK_GAP) * lower:
        if relax(upper, share=0.25, max_expand=QUICK_LABELS) == "ng_full":
            reason = NG_FULL
    # 2. the surplus table below a horizon T: first probes just above the certified lower bound (where it
    #    is tight, as on the floor, the optimum lies there and a table so low is cheap), then just above
    #    the shortest tree walk that meets G (the walk relaxation's optimum is no longer, the simple
    #    optimum seldom much longer); with nothing below T, T widens
    if upper > lower + EPS and not reason:
        if walk is None:
            path, length, walk = two_leg(incumbent, upper)
            improve(path, length, "a two-leg path")
        walk_T = (1 + WALK_MARGIN) * walk if math.isfinite(walk) else HORIZON_GROWTH * lower
        probe_top = lower + PROBE_SHARE * (walk_T - lower)

        def horizon_after(T: float, tables: int, probing: bool) -> tuple[float, bool]:
            """The next table's horizon, after `tables` tables, the last below T, and whether it is a probe
            (`probing`: one may be)."""
            probe = lower + PROBE_MOVES * solver.r_min * PROBE_GROWTH ** tables
            if T < walk_T and probing and probe <= probe_top:
                return min(upper, probe), True
            return min(upper, walk_T if T < walk_T else max(T, lower) * HORIZON_GROWTH), False

        (T, probe), tables = horizon_after(0.0, 0, True), 0
        while upper > lower + EPS and lower < longest and not reason:
            check_stop(should_stop)
            emit("progress", {"stage": "bounds", "message": f"surplus table below {T:.3f} m; "
                              f"bounds [{lower:.3f}, {upper:.3f}] m"})
            horizon = solver.prepare(T, lower)
            check_stop(should_stop)
            if horizon <= lower:
                reason = f"the surplus table would need more than {query.MAX_TABLE_BYTES / 2**30:.3g} GB"
                break
            lower = max(lower, min(solver.bound_at_start(), solver.T))
            if not math.isfinite(lower):
                return done(None, optimal=True, lower_bound=None, reason=proven("the surplus table (no walk meets G)"))
            budget = {"max_expand": PROBE_LABELS} if probe else {}  # below the next horizon it runs again
            outcome = relax(min(upper, solver.T), **budget) if lower < min(upper, solver.T) else "proven"
            if solver.T < horizon and outcome == "proven":
                outcome = "budget"  # the table stopped short of T: the budget ran out building it
            spent = probe and outcome == "budget" and solver.expanded < solver.max_labels and \
                time.perf_counter() < solver.deadline  # the probe's own labels ran out: no more probes
            if outcome != "proven" and not spent:
                reason = NG_FULL if outcome == "ng_full" else "budget exhausted before optimality was proven"
            tables += 1
            T, probe = horizon_after(T, tables, probe and not spent)

    if incumbent is None:
        if reason:
            return done(None, optimal=False, lower_bound=lower, reason=f"{reason}; no feasible path found")
        return done(None, optimal=True, lower_bound=None, reason=proven("the exact search (no feasible label left)"))
    if upper <= lower + 1e-7:
        return done(incumbent, optimal=True, lower_bound=upper)
    gap = 100 * (upper - lower) / upper
    return done(incumbent, optimal=False, lower_bound=lower, reason=f"{reason}; gap to lower bound {gap:.2f}%")


# -- warm-up (warm.py): each stage's kernels on a tiny problem with a real query's argument types --
def _tiny():
    """A 3 x 4 map whose DP-WA* query (G = 0.5) detours over the top rows."""
    from common.gainmap import GainMap
    from common.planners.graph import build_graph

    gain = np.array([[0.2, 0.2, 0.2, 0.2], [0.9, np.nan, 0.9, 0.9], [0.9, 0.9, 0.9, 0.5]])
    graph = build_graph(GainMap(1.0, (0.0, 0.0), gain))
    return graph, graph.node((0, 0)), graph.node((3, 0))


@warm.stage("core")
def _warm_core() -> None:
    """The Lagrangian bounds, the cluster-tour certificate, the label search and its ng tables, A*: every
    query's kernels."""
    graph, start, goal = _tiny()
    solver = query.Solver(graph, start, goal, 0.5, 60.0, 10**6)
    quick_incumbent(graph, start, goal, solver.w, solver.toward)
    certify.certificate(graph, start, goal, solver.w, 0.5, 10 * query.Q)
    solver.search(Neighbourhoods(graph), math.inf, elementary=False)
    weighted_astar(graph.nbr, graph.cost, np.zeros(graph.n), octile(graph, goal), start, goal)
    octile_astar(graph.nbr, graph.cost, np.zeros(graph.n), graph.cells, graph.resolution, start, goal)


@warm.stage("table", after="core")
def _warm_table() -> None:
    """The surplus table, the two-leg incumbent, the twin search: the hard queries' kernels."""
    graph, start, goal = _tiny()
    solver = query.Solver(graph, start, goal, 0.5, 60.0, 10**6)
    solver.forward()
    hairpin_incumbent(graph, start, goal, solver.w, solver.wu, solver.lams, solver.toward, solver.D, solver.to_start)
    solver.prepare(2 * solver.bound_at_start() + 10.0)
    ng = Neighbourhoods(graph)
    solver.search(ng, solver.T, elementary=False)
    region, revisited, tube = twin_search_space(graph, [start, graph.node((1, 0)), start, goal])
    with ng.remembering(region, revisited):
        solver.search(ng, solver.T, elementary=True, allowed=tube)


def warm_tables() -> float:
    """Ready every DP-WA* kernel, the hard queries' too (the registry's warm-up); the seconds it took.

    >>> warm_tables() >= 0.0, warm.is_warm("table")
    (True, True)
    """
    return warm.warm("table")
