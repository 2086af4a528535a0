"""One DP-WA* query's state (`Solver`): its graph, surplus weights, bounds and budget, and its searches.

The surplus weights w (integer units of 1/Q level), the Lagrangian bounds toward the goal, the
surplus table below a horizon (`prepare`, `bounds.py`), the label search (`search`, `labels.py`)
and the search for a simple twin of a relaxed optimum (`twin`), which may run the query
backward, from the goal to the start (`backward`).  `dpwastar.py` drives it.

>>> import math
>>> from common.gainmap import GainMap
>>> from common.planners.graph import build_graph
>>> g = build_graph(GainMap(1.0, (0.0, 0.0), np.array([[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]])))
>>> forward = Solver(g, 0, 2, 0.5, 60.0, 10**6)
>>> back = forward.backward()                     # 2 -> 0, the same weights
>>> (back.start, back.goal), bool((back.w == forward.w).all())
((2, 0), True)
>>> status, path, cost = back.search(Neighbourhoods(g), math.inf, elementary=True)
>>> path[::-1], round(cost, 3)                    # an optimum (forward: 0 4 5 2), reversed
([0, 3, 4, 2], 3.414)
"""

from __future__ import annotations

import math
import time

import numpy as np

from common.planners import bounds
from common.planners.labels import FOUND, GROW, OUT_OF_BUDGET, _Labels, label_search
from common.planners.ngroute import Neighbourhoods, twin_search_space

Q = 1000              # surplus units per gain level
MAX_TABLE_BYTES = 2 << 30  # the surplus table's memory: past it, a smaller horizon
TABLE_STATE_BYTES = 8 + 8  # its value, and a queue entry while it is built

_EMPTY_F = np.empty(0)
_EMPTY_I = np.zeros(0, np.int64)


class Solver:
    """One DP-WA* query: graph, surplus weights, bounds and budget."""

    def __init__(self, graph, start: int, goal: int, threshold: float, time_limit: float, max_labels: int,
                 surplus: float = 0.0, credit_at: int | None = None, lagrangian: bool = True, toward=None):
        self.g, self.start, self.goal = graph, start, goal
        self.threshold, self.surplus = threshold, surplus
        self.credit_at = start if credit_at is None else credit_at
        self.w = graph.level.astype(np.int64) * Q - int(round(threshold * 10 * Q))
        # a surplus credit is the start's (`credit_at`: the backward query's goal): a simple path holds it once,
        # and every bound stays admissible (a bound only sees weights, and a richer waypoint only weakens it)
        self.w[self.credit_at] += int(round(surplus * 10 * Q))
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
        # the λ = 0 row first (shortest distances d): where a shortest path meets G it settles the query alone;
        # `toward`: (D, trees) toward the goal for every λ, where they are known (`backward`)
        self.D, self.toward = toward or bounds.lagrangian_distances(graph.nbr, graph.cost, self.wu, goal,
                                                                     self.lams[:1])
        self.d = self.D[0]
        self.by_d = np.argsort(self.d, kind="stable")  # the waypoints by increasing d
        self.k0 = -int(self.wu[start])  # the start's need in table units (a lower bound on its real need)
        self.Df = None  # forward Lagrangian distances, computed with the first table
        self.H, self.lo, self.off, self.T = _EMPTY_F, _EMPTY_I, _EMPTY_I, math.inf  # no table: Lagrangian only
        self.flat = _EMPTY_I
        self.table_states = 0
        self.building = None  # the horizon of the surplus table being built, while it is
        self.compiling = 0.0  # seconds spent readying kernels after the clock started (not counted)
        self._back, self._back_T = None, None  # the backward query (`backward`) and the horizon of its table
        self.back_first = False  # whether the backward query found the last twin (`twin`)
        if lagrangian:
            self.lagrangian()

    def lagrangian(self) -> None:
        """The Lagrangian bounds' rows for λ > 0 (after the λ = 0 row, the shortest distances d)."""
        if len(self.D) < len(self.lams):
            D, toward = bounds.lagrangian_distances(self.g.nbr, self.g.cost, self.wu, self.goal, self.lams[1:])
            self.D, self.toward = np.vstack((self.D, D)), np.vstack((self.toward, toward))

    def shortest_path(self) -> list[int] | None:
        """The richest shortest path (the most surplus among the paths of length d(start), by
        `bounds.flat_needs` over the exact weights) if it meets G, else None: then it is optimal."""
        g, d, w = self.g, self.d, self.w
        most = bounds.flat_needs(g.nbr, g.cost, w, self.goal, d, self.by_d)  # the most a shortest path collects
        if w[self.start] + most[self.start] < 0:
            return None
        path = [self.start]
        while path[-1] != self.goal:  # follow the steps that keep both the length and the surplus
            v = path[-1]
            path.append(next(int(u) for e, u in enumerate(g.nbr[v]) if u >= 0 and abs(d[u] + g.cost[v, e] - d[v])
                             <= bounds.EPS and w[u] + (0 if u == self.goal else most[u]) == most[v]))
        return path

    def forward(self):
        """The forward Lagrangian distances Df (`bounds.reversed_walks` of those toward the start, D_start)."""
        if self.Df is None:
            self.D_start, self.to_start = bounds.lagrangian_distances(self.g.nbr, self.g.cost, self.wu, self.start,
                                                                      self.lams)
            self.Df = bounds.reversed_walks(self.D_start, self.lams, self.wu, self.start)
            self.Dfn = np.ascontiguousarray(self.Df.T)
        return self.Df

    def prepare(self, T: float, lower: float = 0.0) -> float:
        """(Re)build the surplus table for paths shorter than T, or than the largest horizon in
        (lower, T] whose table fits in MAX_TABLE_BYTES; returns that horizon (lower: none fits)."""
        Df = self.forward()
        g = self.g
        if len(self.flat) == 0:
            self.flat = bounds.flat_needs(g.nbr, g.cost, self.wu, self.goal, self.d, self.by_d)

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
        self.building = T
        self.H, self.T, self.settled = bounds.surplus_table(g.nbr, g.cost, self.wu, self.goal, self.lo, self.off,
                                                            self.d, self.flat, self.Dfn, self.lams, self.k0,
                                                            self.r_min, T, self.deadline)
        self.table_states = int(self.off[-1])
        self.building = None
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

    def backward(self) -> "Solver":
        """The same query from the goal back to the start: a simple path of it, reversed, is one of this
        query's, as long and as rich (the same weights: the credit stays on the start's waypoint).  It
        has this one's deadline, and its table this one's horizon (built when first asked for at it)."""
        if self._back is None:  # its distances are this query's, the other way round: no Dijkstra of its own
            self.forward()
            self.lagrangian()
            back = Solver(self.g, self.goal, self.start, self.threshold, 0.0, self.max_labels, self.surplus,
                          self.credit_at, toward=(self.D_start, self.to_start))
            back.Df, back.to_start = bounds.reversed_walks(self.D, self.lams, self.wu, self.goal), self.toward
            back.Dfn = np.ascontiguousarray(back.Df.T)
            self._back = back
        back = self._back
        back.deadline = self.deadline
        if math.isfinite(self.T) and self._back_T != self.T:
            self.building = self.T  # what a heartbeat reports: this query builds a table
            back.prepare(self.T)
            self.building, self._back_T = None, self.T
        return back

    def twin(self, ng: Neighbourhoods, path: list[int], ub: float, max_expand: int):
        """An ancestor-checked search below ub for a simple twin of the relaxed optimum `path`, near it
        (`twin_search_space`), with a quarter of the remaining time; where it runs out of budget, the same
        search from the other end (`backward`): a hairpin that one end's labels cannot tell apart from its
        fold is often plain from the other.  The end that last found a twin goes first.
        Returns (status, nodes start..goal, length)."""
        region, revisited, tube = twin_search_space(self.g, path)
        with ng.remembering(region, revisited):
            for back in (self.back_first, not self.back_first):
                end = self.backward() if back else self
                end.expanded = self.expanded
                status, nodes, length = end.search(ng, ub, elementary=True, share=0.25, max_expand=max_expand,
                                                   allowed=tube)
                self.expanded = end.expanded
                if status != OUT_OF_BUDGET:
                    break
        if status == FOUND:
            self.back_first = back
            nodes = nodes[::-1] if back else nodes
        return status, nodes, length
