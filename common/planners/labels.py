"""DP-WA*'s exact search: A*-ordered label setting with ng-route memory (`ngroute.py`).

A label is (waypoint v, cost, surplus s, ng-memory, parent): among the waypoints of v's
neighbourhood N(v) the ones it visited, as bits of one int64.  A label may not re-enter a
remembered waypoint, and dominance — cost <=, surplus >=, memory a subset — prunes the
rest.  The queue is ordered by f = cost + bound (`bounds.heuristic`), ties deepest
first, so the first goal label popped is the relaxation's optimum below ub.  With
`elementary` a label may not step onto any of its ancestors either: a heuristic search
for a simple path (dominance still only sees the memory).

>>> import math
>>> import numpy as np
>>> from common.gainmap import GainMap
>>> from common.planners.solver import Solver
>>> from common.planners.graph import build_graph
>>> from common.planners.ngroute import Neighbourhoods
>>> g = build_graph(GainMap(1.0, (0.0, 0.0), np.array([[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]])))
>>> solver = Solver(g, 0, 2, 0.5, 10.0, 10**6)
>>> status, path, cost = solver.search(Neighbourhoods(g), math.inf, elementary=False)
>>> status == FOUND, path, round(cost, 3)
(True, [0, 4, 5, 2], 3.414)
"""

from __future__ import annotations

import math

import numba
import numpy as np

from common.planners.bounds import EPS, clock, heuristic

F_GRID = 1e8         # the queue orders f on a 1e-8 m grid: paths of equal length tie, and ties go deepest first
FOUND, EXHAUSTED, GROW, OUT_OF_BUDGET = 0, 1, 2, 3  # label-search exit codes


@numba.njit(cache=True)
def label_search(nbr, cost, w, goal, unit, D, lams, H, lo, off, flat, T,
                 ng_size, ng_pos, trans_off, ng_trans, elementary, allowed, ub, max_expand, deadline,
                 lab_node, lab_cost, lab_surp, lab_mask, lab_parent, lab_next, lab_alive,
                 head, heap_f, heap_c, heap_id, ctr):
    """A*-ordered label setting; resumable (state in the arrays, counters in ctr).

    ctr = [labels, heap size, expanded, found label].  Returns FOUND (ctr[3] is
    the first feasible goal label: the relaxation's optimum below ub), EXHAUSTED
    (nothing below ub), GROW (arrays full: enlarge and call again) or
    OUT_OF_BUDGET (heap_f[0] is then the open lower bound).  With `elementary` a label may
    not step onto its own ancestors (a heuristic: dominance ignores the rest of the path);
    `allowed` (empty: all) restricts the waypoints a label may enter."""
    n_lab, size, expanded = ctr[0], ctr[1], ctr[2]
    restricted = allowed.shape[0] > 0
    status = EXHAUSTED
    while size > 0:
        if n_lab + 8 > lab_node.shape[0] or size + 8 > heap_id.shape[0]:
            status = GROW
            break
        if expanded >= max_expand:
            status = OUT_OF_BUDGET
            break
        if (expanded & 1023) == 0:
            with numba.objmode(now="float64"):
                now = clock(expanded)
            if now > deadline:
                status = OUT_OF_BUDGET
                break
        # pop (f, -cost) minimum
        lid = heap_id[0]
        size -= 1
        if size > 0:
            f, c, x = heap_f[size], heap_c[size], heap_id[size]
            i = 0
            while True:
                ch = 2 * i + 1
                if ch >= size:
                    break
                if ch + 1 < size and (heap_f[ch + 1] < heap_f[ch] or
                                      (heap_f[ch + 1] == heap_f[ch] and heap_c[ch + 1] < heap_c[ch])):
                    ch += 1
                if heap_f[ch] > f or (heap_f[ch] == f and heap_c[ch] >= c):
                    break
                heap_f[i], heap_c[i], heap_id[i] = heap_f[ch], heap_c[ch], heap_id[ch]
                i = ch
            heap_f[i], heap_c[i], heap_id[i] = f, c, x
        if not lab_alive[lid]:
            continue
        v = lab_node[lid]
        if v == goal:
            ctr[3] = lid
            status = FOUND
            break
        expanded += 1
        m = lab_mask[lid]
        for e in range(nbr.shape[1]):
            u = nbr[v, e]
            if u < 0 or (restricted and not allowed[u]):
                continue
            p = ng_pos[v, e]
            if p >= 0 and (m >> p) & 1:
                continue  # u is in this label's ng-memory: re-entering it is forbidden
            if elementary:
                x = lid
                while x >= 0 and lab_node[x] != u:
                    x = lab_parent[x]
                if x >= 0:
                    continue
            c2 = lab_cost[lid] + cost[v, e]
            s2 = lab_surp[lid] + w[u]
            f2 = c2 + heuristic(u, s2, goal, unit, D, lams, H, lo, off, flat, T)
            if not f2 < ub - EPS:
                continue
            f2 = math.floor(f2 * F_GRID) / F_GRID  # ties within float noise order by depth (never rounds up)
            m2 = np.int64(1)  # bit 0 of N(u) is u itself
            for b in range(ng_size[v]):
                if (m >> b) & 1:
                    t = ng_trans[trans_off[v] + e * ng_size[v] + b]
                    if t >= 0:
                        m2 |= np.int64(1) << t
            if u != goal:  # dominance among labels at u
                dominated = False
                prev = -1
                y = head[u]
                while y >= 0:
                    nxt = lab_next[y]
                    if lab_alive[y]:
                        if lab_cost[y] <= c2 + EPS and lab_surp[y] >= s2 and (lab_mask[y] & ~m2) == 0:
                            dominated = True
                            break
                        if c2 <= lab_cost[y] + EPS and s2 >= lab_surp[y] and (m2 & ~lab_mask[y]) == 0:
                            lab_alive[y] = False
                    if lab_alive[y]:
                        prev = y
                    elif prev < 0:
                        head[u] = nxt
                    else:
                        lab_next[prev] = nxt
                    y = nxt
                if dominated:
                    continue
            nid = n_lab
            n_lab += 1
            lab_node[nid], lab_cost[nid], lab_surp[nid], lab_mask[nid] = u, c2, s2, m2
            lab_parent[nid], lab_alive[nid] = lid, True
            lab_next[nid] = head[u]
            head[u] = nid
            # push (f2, -c2): among equal f, deeper labels first
            i = size
            size += 1
            while i > 0:
                pa = (i - 1) >> 1
                if heap_f[pa] < f2 or (heap_f[pa] == f2 and heap_c[pa] <= -c2):
                    break
                heap_f[i], heap_c[i], heap_id[i] = heap_f[pa], heap_c[pa], heap_id[pa]
                i = pa
            heap_f[i], heap_c[i], heap_id[i] = f2, -c2, nid
    ctr[0], ctr[1], ctr[2] = n_lab, size, expanded
    return status


class _Labels:
    """The growable arrays one label search works in."""

    def __init__(self, n: int, capacity: int = 1 << 16):
        self.head = np.full(n, -1, np.int64)
        self.node = np.empty(capacity, np.int64)
        self.cost = np.empty(capacity)
        self.surp = np.empty(capacity, np.int64)
        self.mask = np.empty(capacity, np.int64)
        self.parent = np.empty(capacity, np.int64)
        self.next = np.empty(capacity, np.int64)
        self.alive = np.empty(capacity, np.bool_)
        self.heap_f = np.empty(capacity)
        self.heap_c = np.empty(capacity)
        self.heap_id = np.empty(capacity, np.int64)
        self.ctr = np.zeros(4, np.int64)

    def grow(self):
        for name in ("node", "cost", "surp", "mask", "parent", "next", "alive", "heap_f", "heap_c", "heap_id"):
            a = getattr(self, name)
            b = np.empty(2 * len(a), a.dtype)
            b[: len(a)] = a
            setattr(self, name, b)

    def path(self, lid: int) -> list[int]:
        nodes = []
        while lid >= 0:
            nodes.append(int(self.node[lid]))
            lid = int(self.parent[lid])
        return nodes[::-1]
