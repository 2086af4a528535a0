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
   It runs only when none of the Lagrangian trees' paths (step 1) meets G.
1. Incumbent (`incumbent.py`): the Lagrangian trees' paths; where a first,
   table-free pass cannot settle the query, two-leg paths that may make a hairpin
   into a pocket of high gain, and the shortest tree WALK that meets G (W).
2. Bounds (`bounds.py`) on the remaining length from v with a surplus need of k:
   Lagrangian, λ k + D_λ(v), and the surplus table H(v, k), the shortest walk from
   v collecting k, over the states that can lie on a path shorter than a horizon T
   (T just above W: the walk optimum is no longer, the simple optimum seldom much
   longer; nothing below T, and T grows).
3. Exact search (`labels.py`, `ngroute.py`): A*-ordered label setting with ng-route
   memory and decremental state-space relaxation; a relaxed optimum that folds a
   hairpin onto one lane is handed to an ancestor-checked search for its simple
   twin of the same length (after each miss in a row, twice as seldom: on hard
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
from common.planners.astar import octile_astar, weighted_astar
from common.planners.base import PlanRequest, PlanResult, check_stop, ignore, never, octile, resolve, result_from_nodes
from common.planners.bounds import EPS
from common.planners.incumbent import hairpin_incumbent, path_length, quick_incumbent
from common.planners.labels import EXHAUSTED, FOUND, GROW, OUT_OF_BUDGET, _Labels, label_search
from common.planners.ngroute import NG_MAX, Neighbourhoods, is_simple, twin_search_space

Q = 1000              # surplus units per gain level
QUICK_GAP = 0.08      # the table-free first pass runs when the incumbent is within 8 % of the bound ...
QUICK_LABELS = 20_000  # ... and gives up after this many labels
REPAIR_LABELS = 50_000  # the ancestor-checked search for a simple twin gives up after this many
WALK_MARGIN = 0.005   # the table's horizon T: this much above the shortest feasible tree walk ...
HORIZON_GROWTH = 1.1  # ... and, with nothing below it, this factor more each time
MAX_TABLE_BYTES = 2 << 30  # the surplus table's memory: past it, a smaller horizon
TABLE_STATE_BYTES = 8 + 8  # its value, and a queue entry while it is built
NG_FULL = (f"optimality not proven: the lower-bound search kept revisiting waypoints after learning to avoid "
           f"revisits near {NG_MAX} of them (its limit); a longer time_limit will not change that, focus areas "
           f"or a coarser map (fewer waypoints) may")

_EMPTY_F = np.empty(0)
_EMPTY_I = np.zeros(0, np.int64)


class _Solver:
    """One DP-WA* query: graph, surplus weights, bounds and budget."""

    def __init__(self, graph, start: int, goal: int, threshold: float, time_limit: float, max_labels: int,
                 surplus: float = 0.0):
        self.g, self.start, self.goal = graph, start, goal
        self.w = graph.level.astype(np.int64) * Q - int(round(threshold * 10 * Q))
        # a surplus credit is the start's: a simple path holds it once, and every bound stays admissible
        # (a path through the start again is no simple path from it, so a richer start only weakens them)
        self.w[start] += int(round(surplus * 10 * Q))
        self.deadline = time.perf_counter() + time_limit
        self.max_labels = max_labels
        self.expanded = 0
        self.r_min = graph.resolution  # the shortest move
        # bounds in units of `unit` surplus: whole levels, or the step of G's levels (half a level
        # for G = 0.55) so that the weights are exact; past a quarter level they are rounded up,
        # which keeps the bounds admissible for any G (a weight 0.2 units high adds up along a path)
        self.unit = max(math.gcd(Q, int(round(threshold * 10 * Q))), Q // 4)
        self.wu = -((-self.w) // self.unit)
        self.lams = bounds.lagrange_multipliers(self.wu, self.r_min)
        self.D, self.toward = bounds.lagrangian_distances(graph.nbr, graph.cost, self.wu, goal, self.lams)
        self.d = self.D[0]
        self.k0 = -int(self.wu[start])  # the start's need in table units (a lower bound on its real need)
        self.Df = None  # forward Lagrangian distances, computed with the first table
        self.H, self.lo, self.off, self.T = _EMPTY_F, _EMPTY_I, _EMPTY_I, math.inf  # no table: Lagrangian only
        self.flat = _EMPTY_I
        self.table_states = 0
        self.compiling = 0.0  # seconds spent readying kernels after the clock started (not counted)

    def forward(self):
        if self.Df is None:
            self.Df, self.to_start = bounds.forward_distances(self.g.nbr, self.g.cost, self.wu, self.start, self.lams)
            self.Dfn = np.ascontiguousarray(self.Df.T)
        return self.Df

    def prepare(self, T: float, lower: float = 0.0) -> float:
        """(Re)build the surplus table for paths shorter than T, or than the largest horizon in
        (lower, T] whose table fits in MAX_TABLE_BYTES; returns that horizon (lower: none fits)."""
        Df = self.forward()
        g = self.g
        if len(self.flat) == 0:
            self.flat = bounds.flat_needs(g.nbr, g.cost, self.wu, self.goal, self.d, np.argsort(self.d, kind="stable"))

        def windows(horizon):
            return bounds.surplus_windows(self.D, Df, self.lams, self.k0, self.goal, horizon, self.flat)

        lo, off = windows(T)
        if off[-1] * TABLE_STATE_BYTES > MAX_TABLE_BYTES:  # the largest horizon that fits, by bisection
            fits, too_big = lower, T
            for _ in range(12):
                mid = (fits + too_big) / 2
                if windows(mid)[1][-1] * TABLE_STATE_BYTES > MAX_TABLE_BYTES:
                    too_big = mid
                else:
                    fits = mid
            if fits <= lower:
                return lower
            T = fits
            lo, off = windows(T)
        self.lo, self.off = lo, off
        self.H, self.T, self.settled = bounds.surplus_table(g.nbr, g.cost, self.wu, self.goal, self.lo, self.off,
                                                            self.d, self.flat, self.Dfn, self.lams, self.k0,
                                                            self.r_min, T, self.deadline)
        self.table_states = int(self.off[-1])
        return T

    def bound_at_start(self) -> float:
        return bounds.heuristic(self.start, self.w[self.start], self.goal, self.unit, self.D, self.lams,
                                self.H, self.lo, self.off, self.flat, self.T)

    def search(self, ng: Neighbourhoods, ub: float, elementary: bool, share: float = 1.0,
               max_expand: int | None = None, allowed: np.ndarray = np.zeros(0, np.bool_)):
        """One label search below ub with `share` of the remaining budget (and at most max_expand labels).

        Returns (status, path nodes, its cost | the open lower bound)."""
        g = self.g
        now = time.perf_counter()
        deadline = now + share * max(0.0, self.deadline - now)
        max_expand = min(int(share * max(0, self.max_labels - self.expanded)), max_expand or self.max_labels)
        ng_pos, trans_off, ng_trans = ng.tables()
        L = _Labels(g.n)
        L.node[0], L.cost[0], L.surp[0], L.mask[0] = self.start, 0.0, self.w[self.start], 1
        L.parent[0], L.alive[0], L.next[0] = -1, True, -1
        L.head[self.start] = 0
        L.heap_f[0], L.heap_c[0], L.heap_id[0] = self.bound_at_start(), 0.0, 0
        L.ctr[:] = (1, 1, 0, -1)
        while True:
            status = label_search(g.nbr, g.cost, self.w, self.goal, self.unit, self.D, self.lams, self.H, self.lo,
                                  self.off, self.flat, self.T, ng.size, ng_pos, trans_off, ng_trans, elementary,
                                  allowed, ub, max_expand, deadline, L.node, L.cost, L.surp, L.mask, L.parent,
                                  L.next, L.alive, L.head, L.heap_f, L.heap_c, L.heap_id, L.ctr)
            if status != GROW:
                break
            L.grow()
        self.expanded += int(L.ctr[2])
        if status == FOUND:
            lid = int(L.ctr[3])
            return status, L.path(lid), float(L.cost[lid])
        if status == OUT_OF_BUDGET:
            return status, None, min(float(L.heap_f[0]), ub) if L.ctr[1] > 0 else ub
        return status, None, ub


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
    bounds._STOP.check = should_stop
    try:
        result = _plan_dpwastar(gmap, req, params, should_stop, emit, within)
    finally:
        bounds._STOP.check = None
    check_stop(should_stop)  # a cancel that ended a search early must not pass for a budget exhaustion
    return result


def _plan_dpwastar(gmap, req: PlanRequest, params: DPWAStarParams, should_stop, emit, within) -> PlanResult:
    t0 = time.perf_counter()
    prob = resolve(gmap, req, within)
    solver = _Solver(prob.graph, prob.start, prob.goal, prob.threshold, params.time_limit, params.max_labels,
                     prob.surplus)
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
    incumbent, upper = quick_incumbent(g, start, goal, w, solver.toward)  # best so far
    if incumbent is None:  # only then can a proof that no path meets G succeed (on the floor it costs seconds)
        proof = certify.certificate(g, start, goal, w, prob.threshold, 10 * Q, credit=prob.surplus != 0)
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
                region, revisited, tube = twin_search_space(g, path)
                with ng.remembering(region, revisited):
                    status, twin, length = solver.search(ng, upper, elementary=True, share=0.25,
                                                         max_expand=REPAIR_LABELS, allowed=tube)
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
        emit("progress", {"stage": "incumbent", "message": f"incumbent {upper:.3f} m from the quick candidates"})
    # 1. Lagrangian bounds alone: enough whenever the incumbent is already close
    if incumbent is not None and upper <= (1 + QUICK_GAP) * lower:
        if relax(upper, share=0.25, max_expand=QUICK_LABELS) == "ng_full":
            reason = NG_FULL
    # 2. the surplus table below a horizon T: just above the shortest tree walk that meets G
    #    (the walk relaxation's optimum is no longer, the simple optimum seldom much longer);
    #    with nothing below T, T widens
    if upper > lower + EPS and not reason:
        solver.compiling = warm.warm("table")  # neither the budget nor time_s pays for compiling the table's kernels
        solver.deadline += solver.compiling
        solver.forward()
        path, length, walk = hairpin_incumbent(g, start, goal, w, solver.wu, solver.lams, solver.toward, solver.D,
                                               solver.to_start, incumbent, upper)
        improve(path, length, "a two-leg path")
        T = min(upper, (1 + WALK_MARGIN) * walk if math.isfinite(walk) else HORIZON_GROWTH * lower)
        while upper > lower + EPS and lower < longest and not reason:
            check_stop(should_stop)
            emit("progress", {"stage": "bounds", "message": f"surplus table below {T:.3f} m; "
                              f"bounds [{lower:.3f}, {upper:.3f}] m"})
            horizon = solver.prepare(T, lower)
            check_stop(should_stop)
            if horizon <= lower:
                reason = f"the surplus table would need more than {MAX_TABLE_BYTES / 2**30:.3g} GB"
                break
            lower = max(lower, min(solver.bound_at_start(), solver.T))
            if not math.isfinite(lower):
                return done(None, optimal=True, lower_bound=None, reason=proven("the surplus table (no walk meets G)"))
            outcome = relax(min(upper, solver.T)) if lower < min(upper, solver.T) else "proven"
            if solver.T < horizon and outcome == "proven":
                outcome = "budget"  # the table stopped short of T: the budget ran out building it
            if outcome != "proven":
                reason = NG_FULL if outcome == "ng_full" else "budget exhausted before optimality was proven"
            T = min(upper, max(T, lower) * HORIZON_GROWTH)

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
    solver = _Solver(graph, start, goal, 0.5, 60.0, 10**6)
    quick_incumbent(graph, start, goal, solver.w, solver.toward)
    certify.certificate(graph, start, goal, solver.w, 0.5, 10 * Q)
    solver.search(Neighbourhoods(graph), math.inf, elementary=False)
    weighted_astar(graph.nbr, graph.cost, np.zeros(graph.n), octile(graph, goal), start, goal)
    octile_astar(graph.nbr, graph.cost, np.zeros(graph.n), graph.cells, graph.resolution, start, goal)


@warm.stage("table", after="core")
def _warm_table() -> None:
    """The surplus table, the two-leg incumbent, the twin search: the hard queries' kernels."""
    graph, start, goal = _tiny()
    solver = _Solver(graph, start, goal, 0.5, 60.0, 10**6)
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
