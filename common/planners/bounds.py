"""DP-WA*'s lower bounds on the remaining length: Lagrangian duality and the surplus table.

A label at waypoint v with surplus s still needs k = ceil(-s / unit) units (a unit is a
gain level, or the step of G's levels, e.g. half a level for G = 0.55, so that the weights
wu = w / unit are exact; for finer G they are rounded up, wu = ceil(w / unit), which keeps
every bound admissible).  Two bounds on the shortest walk from v to the goal that collects
at least k more units, both valid for the simple paths DP-WA* wants:

- Lagrangian (backward): for every λ >= 0, any such walk P has
  c(P) >= λ k + D_λ(v), D_λ(v) = min over walks v -> goal of sum (c - λ wu(entered)),
  one Dijkstra per λ (its move costs stay >= 0 for λ <= r_min / max wu).
  The forward twin F(v, k) = max_λ λ (k0 - k) + Df_λ(v) bounds the length of any walk
  from the start that reaches v with need k (k0: the start's need).

- Surplus table H(v, k): that shortest walk exactly, by a backward Dijkstra over (v, k)
  (Bellman: H(v, k) = min_u c(v, u) + H(u, k - wu(u))).  Only states that can lie on a
  path shorter than a horizon T matter: the relevant ones, F(v, k) + H(v, k) < T.  They
  lie inside a window [lo_v, hi_v] of k per waypoint where the Lagrangian bounds alone
  allow it (F + Lagrangian < T; both are convex in k, so this is an interval), and only
  the window is stored.  Below it the need is "flat": for k <= flat(v), the most a
  shortest path from v collects, H(v, k) = d(v) exactly (on the fine lab map 80 % of the
  relevant states), so those are neither stored nor searched; they seed the table's
  boundary.  A state is expanded only while F + H < T, so the table costs what the
  relevant states cost.  Every relevant state gets its exact value (F is consistent:
  the states along the optimal walk out of a relevant state are relevant too); every
  other lookup returns T, which is safe for a search below T: the label is pruned, and
  none of its completions is shorter than T.

>>> import numpy as np
>>> nbr = np.array([[1, -1], [0, 2], [1, -1]])          # a path 0 - 1 - 2, goal 2
>>> cost = np.where(nbr >= 0, 1.0, np.inf)
>>> wu = np.array([0, 2, 0])                             # only waypoint 1 adds surplus
>>> lams = lagrange_multipliers(wu, 1.0)                 # 0 .. r_min / max wu = 0.5
>>> D, toward = lagrangian_distances(nbr, cost, wu, 2, lams)
>>> D[:, 0].tolist(), toward[0].tolist()                 # 0 -> 1 -> 2: entering 1 earns λ * 2
([2.0, 1.75, 1.5, 1.25, 1.0], [1, 2, -1])
>>> float(lagrangian_bound(D, lams, 0, 3))               # a need of 3 from 0: at least 2.5 m
2.5
"""

from __future__ import annotations

import math
import threading
import time

import numba
import numpy as np

EPS = 1e-9
LAGRANGE_STEPS = (0.0, 0.25, 0.5, 0.75, 1.0)  # λ in units of r_min / max wu

HEARTBEAT_S = 1.0  # the least time between two of a query's heartbeats
_STOP = threading.local()  # the running query's should_stop and heartbeat, per thread


def clock(work: int = 0) -> float:
    """The kernels' clock: perf_counter, or +inf once the query's should_stop() is True, so a
    cancel ends a search at its next budget check (every 1,024 labels, every table bucket).
    At most every HEARTBEAT_S it also calls the query's heartbeat, `beat(work)` (the kernel's
    count so far: labels expanded, table states settled), so a long search says what it does.

    >>> _STOP.beat, _STOP.next_beat, beats = (lambda work: beats.append(work)), 0.0, []
    >>> clock(7) < math.inf, clock(8) < math.inf, beats   # the second call is within the second
    (True, True, [7])
    >>> _STOP.beat = None
    """
    now = time.perf_counter()
    beat = getattr(_STOP, "beat", None)
    if beat is not None and now >= _STOP.next_beat:
        _STOP.next_beat = now + HEARTBEAT_S
        beat(work)
    stop = getattr(_STOP, "check", None)
    return math.inf if stop is not None and stop() else now


# -- Dijkstras ------------------------------------------------------------------
@numba.njit(cache=True)
def lagrangian_distances(nbr, cost, wu, target, lams):
    """D[l, v] = shortest walk v -> target with move cost c - lams[l] * wu(entered waypoint).

    With 0 <= λ <= r_min / max(wu) every modified cost is >= 0, so each row is one
    Dijkstra (an indexed binary heap: every waypoint is queued once, its key lowered in
    place).  toward[l, v] is v's next waypoint on that walk: each row is a tree of simple
    paths to the target."""
    n, deg = nbr.shape
    D = np.full((len(lams), n), np.inf)
    toward = np.full((len(lams), n), -1, np.int64)
    heap_key = np.empty(n)
    heap_node = np.empty(n, np.int64)
    where = np.empty(n, np.int64)  # position in the heap; -1: not queued yet, -2: settled
    for l in range(len(lams)):
        lam = lams[l]
        where[:] = -1
        D[l, target] = 0.0
        heap_key[0], heap_node[0], where[target], size = 0.0, target, 0, 1
        while size > 0:
            u, du = heap_node[0], heap_key[0]
            where[u] = -2
            size -= 1
            if size > 0:  # the last entry sifts down from the root
                key, x = heap_key[size], heap_node[size]
                i = 0
                while True:
                    ch = 2 * i + 1
                    if ch >= size:
                        break
                    if ch + 1 < size and heap_key[ch + 1] < heap_key[ch]:
                        ch += 1
                    if heap_key[ch] >= key:
                        break
                    heap_key[i], heap_node[i] = heap_key[ch], heap_node[ch]
                    where[heap_node[i]] = i
                    i = ch
                heap_key[i], heap_node[i], where[x] = key, x, i
            for e in range(deg):
                v = nbr[u, e]
                if v < 0 or where[v] == -2:
                    continue
                val = du + max(0.0, cost[u, e] - lam * wu[u])
                if val < D[l, v]:
                    D[l, v], toward[l, v] = val, u
                    i = where[v]
                    if i < 0:
                        i, size = size, size + 1
                    while i > 0:  # sift up from v's place
                        parent = (i - 1) >> 1
                        if heap_key[parent] <= val:
                            break
                        heap_key[i], heap_node[i] = heap_key[parent], heap_node[parent]
                        where[heap_node[i]] = i
                        i = parent
                    heap_key[i], heap_node[i], where[v] = val, v, i
    return D, toward


def lagrange_multipliers(wu: np.ndarray, r_min: float) -> np.ndarray:
    """The λ grid: 0 and fractions of r_min / max wu (the largest λ with move costs >= 0)."""
    w_max = int(wu.max())
    return np.array([0.0] if w_max <= 0 else [f * r_min / w_max for f in LAGRANGE_STEPS])


def reversed_walks(Drev, lams, wu, start):
    """The forward distances Df[l, v] = min over walks start -> v of sum (c - λ_l wu(entered)), from
    Drev, the Lagrangian distances toward the start: the reversed walk v -> start enters the same
    waypoints as start -> v except that it enters the start instead of v."""
    return Drev + lams[:, None] * (wu[start] - wu[None, :])


@numba.njit(cache=True)
def lagrangian_bound(D, lams, u, k):
    """Admissible remaining length from u for a need of k units, from Lagrangian
    duality: any walk collecting >= k has length >= λ k + D_λ(u) for every λ >= 0."""
    if k > 0 and len(lams) == 1:
        return np.inf  # no waypoint adds surplus: a positive need is hopeless
    best = D[0, u]
    for l in range(1, len(lams)):
        best = max(best, lams[l] * k + D[l, u])
    return best


@numba.njit(cache=True)
def forward_bound(Df, lams, k0, v, k):
    """Admissible length of any walk from the start that reaches v with need k (start's need k0)."""
    best = Df[0, v]
    for l in range(1, len(lams)):
        best = max(best, lams[l] * (k0 - k) + Df[l, v])
    return best


# -- the windowed surplus table -------------------------------------------------
@numba.njit(cache=True)
def flat_needs(nbr, cost, wu, goal, d, order):
    """flat[v] = the most units a shortest path v -> goal collects (after v, the goal
    included): H(v, k) = d(v) exactly for every k <= flat[v], and H(v, k) > d(v) above.
    `order`: the waypoints by increasing d."""
    n, deg = nbr.shape
    flat = np.full(n, -(1 << 40), np.int64)
    flat[goal] = 0
    for v in order:
        if v == goal or d[v] == np.inf:
            continue
        for e in range(deg):
            u = nbr[v, e]
            if u >= 0 and abs(d[u] + cost[v, e] - d[v]) <= EPS and flat[u] > -(1 << 40):
                flat[v] = max(flat[v], wu[u] + (0 if u == goal else flat[u]))
    return flat


@numba.njit(cache=True)
def surplus_windows(D, Df, lams, k0, goal, T, flat):
    """Per waypoint the k-window [lo, lo + width) of the states to tabulate: F(v, k) +
    λ-bound(v, k) < T (the others are irrelevant) and k > flat[v] (below, H = d(v)).

    Returns (lo, off): v's states sit at off[v] .. off[v + 1] - 1, k-major inside a
    waypoint (a bucket drains its states largely in k order).  Each pair of λ (forward l,
    backward m) bounds k on one side; the window is their intersection, widened by one on
    each side against rounding (a larger window only costs memory)."""
    n = D.shape[1]
    L = len(lams)
    lo = np.zeros(n, np.int64)
    off = np.zeros(n + 1, np.int64)
    for v in range(n):
        a, b = flat[v] + 1, 1 << 40 if L > 1 else 0  # no waypoint adds surplus: a positive need is hopeless
        empty = v == goal or not (D[0, v] + Df[0, v] < T)
        for l in range(L):
            for m in range(L):
                if empty:
                    break
                c = Df[l, v] + lams[l] * k0 + D[m, v]
                slope = lams[m] - lams[l]
                if slope > 0:
                    b = min(b, int(math.floor((T - c) / slope)) + 1)
                elif slope < 0:
                    a = max(a, int(math.ceil((T - c) / slope)) - 1)
                elif not c < T + EPS:
                    empty = True
        lo[v] = a
        off[v + 1] = off[v] + (0 if empty or b < a else b - a + 1)
    return lo, off


@numba.njit(cache=True, inline="always")
def _bucket_push(buckets, fill, b, code):
    """Append `code` to bucket b (a row of `buckets`; rows double in length when one is full)."""
    if fill[b] == buckets.shape[1]:
        wider = np.empty((buckets.shape[0], 2 * buckets.shape[1]), np.int64)
        wider[:, : buckets.shape[1]] = buckets
        buckets = wider
    buckets[b, fill[b]] = code
    fill[b] += 1
    return buckets


NODE_BITS = 22  # a queued state is (table index << NODE_BITS) | waypoint; scenes have <= 4,000,000 waypoints


@numba.njit(cache=True)
def _seeds(nbr, cost, wu, goal, lo, off, d, flat, Dfn, lams, k0, T):
    """The table's boundary: a move from v onto the goal completes the walk when k <= wu(goal);
    a move onto u where the rest of the need is flat (k - wu(u) <= flat[u]) costs c + d(u).
    Returns (codes, values) sorted by value."""
    n, deg = nbr.shape
    L = len(lams)
    code = np.empty(1 << 12, np.int64)
    value = np.empty(code.shape[0])
    ns = 0
    for v in range(n):
        width = off[v + 1] - off[v]
        if width == 0:
            continue
        for e in range(deg):
            u = nbr[v, e]
            if u < 0:
                continue
            c = cost[v, e] + (0.0 if u == goal else d[u])
            top = wu[goal] if u == goal else flat[u] + wu[u]
            for k in range(lo[v], min(lo[v] + width - 1, top) + 1):
                F = Dfn[v, 0]
                for l in range(1, L):
                    F = max(F, lams[l] * (k0 - k) + Dfn[v, l])
                if F + c < T:
                    if ns == code.shape[0]:
                        code = np.concatenate((code, np.empty_like(code)))
                        value = np.concatenate((value, np.empty_like(value)))
                    code[ns], value[ns] = ((off[v] + k - lo[v]) << NODE_BITS) | v, c
                    ns += 1
    order = np.argsort(value[:ns], kind="mergesort")
    return code[:ns][order], value[:ns][order]


@numba.njit(cache=True)
def surplus_table(nbr, cost, wu, goal, lo, off, d, flat, Dfn, lams, k0, r_min, T, deadline):
    """H[off[v] + k - lo[v]] = min(T, shortest walk v -> goal whose waypoints after v sum
    to >= k units), exact wherever F + H < T (Dfn: the forward distances, [v, l]).

    Dijkstra with a bucket queue of width r_min (Dial's): no move is shorter, so states
    that share a bucket cannot improve one another and each bucket is settled in any
    order (a pushed value is never put back into the bucket being drained, which float
    rounding once did).  The boundary states (`_seeds`) join their bucket as the front
    reaches it.  A state is queued only while F + value < T; a settled state's value is
    kept negated until the end (its `done` mark).  Past the deadline the Dijkstra stops
    where it is: every unsettled state is at least as far as the current bucket, so
    clamping there keeps the table admissible.  Returns (H, clamp, settled)."""
    n, deg = nbr.shape
    L = len(lams)
    mask = (1 << NODE_BITS) - 1
    key = np.full(off[n], np.inf)
    seed_code, seed_value = _seeds(nbr, cost, wu, goal, lo, off, d, flat, Dfn, lams, k0, T)
    width = r_min
    longest = width
    for c in cost.ravel():
        if c < np.inf and c > longest:
            longest = c
    n_buckets = int(longest / width) + 2  # every queued value lies within one longest move
    buckets = np.empty((n_buckets, 1 << 10), np.int64)
    fill = np.zeros(n_buckets, np.int64)
    si, ns = 0, len(seed_code)
    cur = int(seed_value[0] / width) if ns else 0
    clamp = T
    settled = 0
    while (si < ns or fill.sum() > 0) and cur * width < T:
        with numba.objmode(now="float64"):
            now = clock(settled)
        if now > deadline:
            clamp = min(T, cur * width)
            break
        if fill.sum() == 0:  # nothing queued: jump to the next seed
            cur = max(cur, int(seed_value[si] / width))
        b = cur % n_buckets
        while si < ns and seed_value[si] < (cur + 1) * width:  # the seeds of this bucket join it
            st = seed_code[si] >> NODE_BITS
            if seed_value[si] < key[st]:
                key[st] = seed_value[si]
                buckets = _bucket_push(buckets, fill, b, seed_code[si])
            si += 1
        i = 0
        while i < fill[b]:  # nothing is pushed into the bucket being drained
            code = buckets[b, i]
            i += 1
            st, u = code >> NODE_BITS, code & mask
            h = key[st]
            if h < 0:
                continue  # a stale entry: the state was queued again with a lower value
            key[st] = -h
            settled += 1
            k = st - off[u] + lo[u] + wu[u]  # need at a predecessor v that steps onto u
            for e in range(deg):
                v = nbr[u, e]
                if v < 0 or v == goal:
                    continue
                j = k - lo[v]
                if j < 0 or j >= off[v + 1] - off[v]:
                    continue  # flat (H = d(v)) or outside v's window (no path below T)
                t = off[v] + j
                val = h + cost[u, e]
                if not val < key[t]:
                    continue
                F = Dfn[v, 0]
                for l in range(1, L):
                    F = max(F, lams[l] * (k0 - k) + Dfn[v, l])
                if F + val < T:
                    key[t] = val
                    # val >= (cur + 1) * width exactly; rounding must not put it back into this bucket
                    buckets = _bucket_push(buckets, fill, max(cur + 1, int(val / width)) % n_buckets,
                                           (t << NODE_BITS) | v)
        fill[b] = 0
        cur += 1
    np.abs(key, key)
    np.minimum(key, clamp, key)
    return key, clamp, settled


@numba.njit(cache=True)
def heuristic(u, s, goal, unit, D, lams, H, lo, off, flat, T):
    """Lower bound on the remaining length from u holding surplus s (Q units): the table's
    value (d(u) where the need is flat, T outside u's window), or the Lagrangian bound when
    there is no table (`off` empty)."""
    if u == goal:
        return 0.0 if s >= 0 else np.inf
    k = -(s // unit)  # ceil(need / unit), need = -s
    if off.shape[0] == 0:
        return lagrangian_bound(D, lams, u, k)
    if k <= flat[u]:
        return D[0, u]
    j = k - lo[u]
    return T if j < 0 or j >= off[u + 1] - off[u] else H[off[u] + j]
