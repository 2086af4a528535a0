"""The reference site's eyes: start, goal and a drawn path read back from the heatmap PNG's pixels.

A vision-capable reference site gets what a VLM gets: the PNG and the prompt's text.  It may know
what the markers look like, as a model knows what "start" looks like in the image (the legend
shows them: start a magenta disc, goal a cyan diamond, both outlined in black; SCoTT's coarse path
a black line in a white casing), but not the renderer's geometry (`common.render_frame.HeatmapFrame`).
So it finds the plot box from the pixels (the axes frame: the dark grey rectangle whose edges
span the plot), maps pixels to metres with the extent the prompt states (the frame's outer edges
are the map's (xmin, xmax, ymin, ymax)), and takes each marker's centre as the centroid of its
filled shape.  Pixels are OpenCV's: (u, v) = (column, row), integer at pixel centres.

>>> from common.dtmap import default_gainmap
>>> from common.vlm_image import vlm_heatmap_png
>>> lab = default_gainmap("lab")
>>> marks = find_marks(vlm_heatmap_png(lab, 800, start=(-2.5, -1.0), goal=(2.5, 4.5)), lab.extent)
>>> [round(v, 2) for v in marks["start"]], [round(v, 2) for v in marks["goal"]], marks["path"]
([-2.5, -1.0], [2.5, 4.5], None)
"""

from __future__ import annotations

import cv2
import numpy as np

# What the image's legend shows, with margins for anti-aliasing (BGR): saturated magenta and cyan
# occur nowhere on the gain palette, nor in its blends with white obstacles or the darkened grid.
def _magenta(b, g, r):
    return (b >= 170) & (r >= 170) & (g <= 90)


def _cyan(b, g, r):
    return (b >= 170) & (g >= 170) & (r <= 90)


FRAME_MIN, FRAME_MAX, FRAME_SPREAD = 25, 70, 20  # the axes frame: dark grey (channels in [25, 70], within 20)
PATH_MAX = 25            # the coarse path's core: black (text and frame are grey 40, the grid never this dark)
MARKER_RADIUS_800 = 11   # px at 800 px width (the legend's markers are 0.8 of it); only to reject specks


def find_marks(png: bytes, extent) -> dict:
    """Metre positions of the start and goal markers (None where absent) and the drawn path's
    vertices ([(x, y), ...] from start to goal, or None) in a heatmap PNG; extent is the map's
    (xmin, xmax, ymin, ymax) in metres, as the prompt states it.  Also the plot box found,
    `box` = (left, top, width, height) in pixels, and `px_per_m` = (x scale, y scale).

    Start and goal markers drawn over each other (closer than a marker's size) are not told apart
    exactly; a path's acute corners (under about 30 degrees) come back rounded, and a path that
    crosses or touches itself may come back cut short.  Raises ValueError for bytes that are no
    image, or an image without a plot frame."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR) if png else None
    if img is None:
        raise ValueError("not a decodable image")
    xmin, xmax, ymin, ymax = (float(v) for v in extent)
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"extent must be (xmin, xmax, ymin, ymax), xmin < xmax and ymin < ymax; got {extent!r}")
    left, top, w, h = plot_box(img)
    sx, sy = w / (xmax - xmin), h / (ymax - ymin)

    def world(u, v):
        return float(xmin + (u + 0.5 - left) / sx), float(ymax - (v + 0.5 - top) / sy)

    reach = MARKER_RADIUS_800 * max(img.shape[1], 600) / 800
    bgr = [img[..., c].astype(np.int16) for c in range(3)]
    found = {kind: _marker(colour(*bgr), (left, top, w, h), min_area=0.8 * reach ** 2)
             for kind, colour in (("start", _magenta), ("goal", _cyan))}
    path = _path(img, (left, top, w, h), [m for m in found.values() if m is not None], reach,
                 found["start"], found["goal"])
    return {"start": None if found["start"] is None else world(*found["start"][0]),
            "goal": None if found["goal"] is None else world(*found["goal"][0]),
            "path": None if path is None else [world(u, v) for u, v in path],
            "box": (left, top, w, h), "px_per_m": (sx, sy)}


def plot_box(img: np.ndarray) -> tuple[int, int, int, int]:
    """The plot's interior (left, top, width, height) in pixels, inside its one-pixel frame.

    The frame is dark grey (the axes' ink), unlike the black marker outlines and path drawn over
    it.  Its rows are the outermost rows grey across most of the longest grey row; its columns the
    outermost columns grey along most of the span between those rows and at a corner (a marker
    may hide the other one; the colour bar's outline beside the plot reaches neither)."""
    hi, lo = img.max(axis=2).astype(np.int16), img.min(axis=2).astype(np.int16)
    grey = (hi >= FRAME_MIN) & (hi <= FRAME_MAX) & (hi - lo <= FRAME_SPREAD)
    rows = grey.sum(axis=1)
    if rows.max() < 20:
        raise ValueError("no plot frame found (no long dark grey line)")
    cand = np.nonzero(rows >= 0.7 * rows.max())[0]
    top, bottom = int(cand[0]), int(cand[-1])
    if bottom - top < 10:
        raise ValueError("no plot frame found (one dark grey line, not a box)")
    cols = grey[top:bottom + 1].sum(axis=0)
    cand = np.nonzero((cols >= 0.7 * (bottom - top + 1)) & (grey[top] | grey[bottom]))[0]
    if len(cand) < 2 or cand[-1] - cand[0] < 10:
        raise ValueError("no plot frame found (no two dark grey columns joining its top and bottom)")
    left, right = int(cand[0]), int(cand[-1])
    return left + 1, top + 1, right - left - 1, bottom - top - 1


def _marker(mask: np.ndarray, box, min_area: float):
    """The largest filled blob of the marker colour whose centroid lies on the plot (the legend's
    lies beside it): ((u, v), its filled mask), or None.  The letter inside is a hole, filled."""
    left, top, w, h = box
    mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    best = None
    for c in contours:
        if cv2.contourArea(c) < 0.5 * min_area:
            continue
        filled = np.zeros_like(mask)
        cv2.drawContours(filled, [c], -1, 1, -1)
        m = cv2.moments(filled, binaryImage=True)
        if m["m00"] < min_area:
            continue
        u, v = m["m10"] / m["m00"], m["m01"] / m["m00"]
        if left - 1 <= u <= left + w and top - 1 <= v <= top + h and (best is None or m["m00"] > best[2]):
            best = ((u, v), filled, m["m00"])
    return None if best is None else best[:2]


def _path(img: np.ndarray, box, markers, reach: float, start, goal, cell: float = 3.0):
    """The black polyline on the plot as pixel vertices in travel order, or None.

    Its core pixels (the markers, outline and letter included, taken out) fall into connected
    pieces (a label or marker may cover it).  Each piece is ordered along itself: by the geodesic
    distance within it from its far end, averaged per `cell` px of that distance; the pieces are
    chained from the one nearest the start marker, each next the one whose end is nearest, and
    the chain simplified to vertices (`_corners`).  The markers' centres close its ends where it
    runs under them."""
    left, top, w, h = box
    black = np.zeros(img.shape[:2], np.uint8)
    black[top:top + h, left:left + w] = img[top:top + h, left:left + w].max(axis=2) <= PATH_MAX
    for _, filled in markers:
        black[cv2.dilate(filled, np.ones((11, 11), np.uint8)) > 0] = 0  # with the outline around the fill
    n, labels, stats, _ = cv2.connectedComponentsWithStats(black, connectivity=8)
    pieces = []
    for k in np.nonzero(stats[:, cv2.CC_STAT_AREA] >= 2 * reach)[0]:  # a speck is no line
        if k == 0:
            continue
        x, y, bw, bh = stats[k, :4]
        v, u = np.nonzero(labels[y:y + bh, x:x + bw] == k)
        pieces.append(_ordered(np.stack([u + x, v + y], -1).astype(float), cell))
    if not pieces:
        return None
    here = np.asarray(start[0]) if start is not None else None
    if here is None:  # no start marker: begin at the end farthest from every other piece
        ends = np.array([p[[0, -1]] for p in pieces]).reshape(-1, 2)
        here = ends[np.argmax([np.hypot(*(ends - e).T).sum() for e in ends])]
    chain = []
    while pieces:
        d = [(np.hypot(*(p[0] - here)), k, False) for k, p in enumerate(pieces)] + \
            [(np.hypot(*(p[-1] - here)), k, True) for k, p in enumerate(pieces)]
        _, k, flip = min(d)
        piece = pieces.pop(k)
        chain.append(piece[::-1] if flip else piece)
        here = chain[-1][-1]
    chain = np.vstack(chain)
    if start is not None and np.hypot(*(chain[0] - start[0])) <= 2 * reach:
        chain = np.vstack([start[0], chain])
    if goal is not None and np.hypot(*(chain[-1] - goal[0])) <= 2 * reach:
        chain = np.vstack([chain, goal[0]])
    return [tuple(float(c) for c in p) for p in _corners(chain)]


def _corners(chain: np.ndarray, tolerance: float = 3.5) -> np.ndarray:
    """A chain of points along a polyline -> its vertices: Douglas-Peucker (tolerance px) finds the
    segments; a line fitted to each segment's middle part puts each inner vertex where its two
    lines cross (the drawn line rounds a corner, the more the sharper it is)."""
    idx = _dp(chain, tolerance)
    merged = idx[:1]  # a rounded corner can leave two vertices a few px apart: one corner
    for a in idx[1:]:
        if a != idx[-1] and len(merged) > 1 and np.hypot(*(chain[a] - chain[merged[-1]])) < 3 * tolerance:
            merged[-1] = (merged[-1] + a) // 2
        else:
            merged.append(a)
    idx = merged
    out = chain[idx].astype(float)
    lines = []
    for a, b in zip(idx[:-1], idx[1:]):
        trim = (b - a) // 5
        seg = chain[a + trim:b - trim + 1]
        lines.append(cv2.fitLine(seg.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
                     if len(seg) >= 3 else None)
    for k in range(1, len(idx) - 1):
        l1, l2 = lines[k - 1], lines[k]
        if l1 is None or l2 is None:
            continue
        d1, p1, d2, p2 = l1[:2], l1[2:], l2[:2], l2[2:]
        det = d1[0] * -d2[1] + d2[0] * d1[1]
        if abs(det) < 0.05:  # nearly parallel: keep the chain's point
            continue
        t = ((p2 - p1)[0] * -d2[1] + d2[0] * (p2 - p1)[1]) / det
        crossing = p1 + t * d1
        if np.hypot(*(crossing - out[k])) <= 4 * tolerance:  # only a corner's rounding, no far guess
            out[k] = crossing
    return out


def _dp(chain: np.ndarray, tolerance: float) -> list[int]:
    """Indices of the Douglas-Peucker vertices of an open chain."""
    keep, stack = {0, len(chain) - 1}, [(0, len(chain) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        d = chain[b] - chain[a]
        rel = chain[a + 1:b] - chain[a]
        norm = np.hypot(*d)
        dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / norm if norm > 0 else np.hypot(*rel.T)
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep.add(a + 1 + k)
            stack += [(a, a + 1 + k), (a + 1 + k, b)]
    return sorted(keep)


def _ordered(uv: np.ndarray, cell: float) -> np.ndarray:
    """One connected piece of a thick line ((N, 2) integer pixel centres) as a chain of points along
    it: the pixels binned by their geodesic distance from the piece's far end (a piece that crosses
    or touches itself is cut short at the crossing: coarse paths rarely do)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    u, v = uv[:, 0].astype(int), uv[:, 1].astype(int)
    u0, v0 = u.min(), v.min()
    grid = np.full((v.max() - v0 + 2, u.max() - u0 + 3), -1, np.int64)  # a border, so neighbours stay inside
    grid[v - v0, u - u0 + 1] = np.arange(len(u))
    rows, cols, weights = [], [], []
    for du, dv, wt in ((1, 0, 1.0), (0, 1, 1.0), (1, 1, 2 ** 0.5), (-1, 1, 2 ** 0.5)):
        j = grid[v - v0 + dv, u - u0 + 1 + du]
        ok = j >= 0
        rows.append(np.nonzero(ok)[0]), cols.append(j[ok]), weights.append(np.full(ok.sum(), wt))
    rows, cols, weights = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = coo_matrix((weights, (rows, cols)), shape=(len(u), len(u))).tocsr()
    far = int(np.argmax(dijkstra(graph, directed=False, indices=0)))
    dist = dijkstra(graph, directed=False, indices=far)
    bins = (dist // cell).astype(int)
    counts = np.bincount(bins)
    keep = counts > 0
    return np.stack([np.bincount(bins, uv[:, 0])[keep] / counts[keep],
                     np.bincount(bins, uv[:, 1])[keep] / counts[keep]], -1)
