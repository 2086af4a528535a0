"""Bird's-eye heatmap of a gain map: the VLM's input and the canvas of result figures.

As in the paper: the normalized gain g(p) in 11 discrete colours (0.0 red ... 1.0 blue),
obstacles white, metric axes (x right, y up) with a grid a model can read coordinates
from, a colour-bar legend, and optional overlays (labelled paths, start/goal, focus areas).
Start and goal are drawn off the gain palette and labelled on the map: "start" a magenta disc,
"goal" a cyan diamond, each with a black outline.  The images the VLM sees are made of this one
(`common/vlm_image.py`).

`HeatmapFrame` is the one pixel <-> metre transform; `heatmap_frame` computes it without
rendering, so whoever reads a model's pixel answer uses exactly the renderer's geometry.
Pixels are OpenCV's (u, v) = (column, row), integer at pixel centres; images are BGR.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from common.errors import InputError
from common.focus import FocusArea
from common.files import write_atomic
from common.gainmap import GainMap
from common.schemas.params import HEATMAP_WIDTH

# Gain level k (g = k/10) -> colour, RGB: red/orange (weak) through yellow and green to blue
# (strong).  Hue rises monotonically and no level comes near white, which means "obstacle".
LEVEL_RGB = (
    (165, 20, 10), (220, 55, 20), (240, 100, 30), (250, 150, 40), (253, 200, 50), (235, 230, 60),
    (170, 215, 70), (90, 180, 75), (30, 160, 120), (40, 130, 200), (35, 55, 150),
)
LEVEL_BGR = np.array([c[::-1] for c in LEVEL_RGB], np.uint8)
OBSTACLE_BGR = (255, 255, 255)
# Path colours (BGR) chosen off the gain palette: magenta, black, white, cyan, violet, pink, grey, brown.
PATH_BGR = ((255, 0, 255), (0, 0, 0), (255, 255, 255), (255, 255, 0),
            (211, 0, 148), (180, 105, 255), (128, 128, 128), (19, 69, 139))
# Path n's line: (width factor, dash length in px at 800 px; 0 solid).  Colour, dash and width all differ,
# and (paths 0-2, the usual A*, N-WA*, DP-WA*) each is narrower than the one before it, so paths that
# overlap still show each other: the wider one around the narrower, a dashed one's casing between its dashes.
PLAIN = (1.0, 0)  # a path given its colour but no style: one solid line (the VLM's coarse path, a drive's plan)
PATH_STYLE = ((3.0, 0), (1.7, 12), (0.7, 0), (1.7, 5), (1.2, 0), (0.7, 12), (1.2, 5), (0.7, 0))
# Start and goal markers (BGR), also off the gain palette: a magenta disc and a cyan diamond with a
# black outline and their letter, labelled "start" and "goal" beside them on the map.
START_BGR, GOAL_BGR, MARK_OUTLINE_BGR = (255, 0, 255), (255, 255, 0), (0, 0, 0)
MARKERS = {"start": (START_BGR, "S"), "goal": (GOAL_BGR, "G")}
MARKER_RADIUS = 11     # px at 800 px width: the disc's radius; the diamond's half-diagonal is 1.25 times it

MIN_WIDTH, MAX_WIDTH = HEATMAP_WIDTH  # one range: the heatmap query checks the same (common/schemas/params.py)
FONT = cv2.FONT_HERSHEY_SIMPLEX
SHIFT = 4  # sub-pixel drawing: OpenCV coordinates in 1/16 px
INK = (40, 40, 40)
LEGEND_ENTRIES = 8  # overlay legend rows every layout leaves room for


@dataclasses.dataclass(frozen=True)
class PathOverlay:
    points: list  # [[x, y], ...] metres
    label: str = ""
    color: tuple[int, int, int] | None = None  # BGR, like the image; None: next of PATH_BGR
    style: int | None = None   # index into PATH_STYLE; None: PLAIN, or with no colour given its colour's index
    note: str = ""             # legend lines under the label (length and average gain; a fallback)


@dataclasses.dataclass(frozen=True)
class HeatmapFrame:
    """Image geometry: the plot's pixel box and the metre <-> pixel map (uniform scale, y up)."""
    width: int
    height: int
    left: int          # plot box: columns [left, left + plot_width), rows [top, top + plot_height)
    top: int
    plot_width: int
    plot_height: int
    px_per_m: float
    x_min: float       # metres at the plot's left and top edges
    y_max: float

    def world_to_pixel(self, x, y):
        u = self.left + (np.asarray(x, float) - self.x_min) * self.px_per_m - 0.5
        v = self.top + (self.y_max - np.asarray(y, float)) * self.px_per_m - 0.5
        return u, v

    def pixel_to_world(self, u, v):
        x = self.x_min + (np.asarray(u, float) + 0.5 - self.left) / self.px_per_m
        y = self.y_max - (np.asarray(v, float) + 0.5 - self.top) / self.px_per_m
        return x, y


def _size(width: int) -> float:
    """Size of text and margins relative to an 800 px image; floored so small images stay legible."""
    return max(width, 600) / 800


def _layout(k: float):
    """Font scale, thickness and row height."""
    return 0.45 * k, max(1, round(k)), round(20 * k)


def heatmap_frame(gmap: GainMap, width: int = 800, axes: bool = True, legend: bool = True) -> HeatmapFrame:
    """The geometry render_heatmap uses for these parameters (overlays and title do not change it)."""
    if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or not MIN_WIDTH <= width <= MAX_WIDTH:
        raise InputError("bad_render", f"width must be an integer in [{MIN_WIDTH}, {MAX_WIDTH}] px, got {width!r}")
    k = _size(width)
    left = round((64 if axes else 12) * k)
    right = round((160 if legend else 20) * k)
    top, bottom = round(36 * k), round((50 if axes else 12) * k)
    xmin, xmax, ymin, ymax = gmap.extent
    # fit the plot into the free width; a tall map stops at twice the width
    scale = min((width - left - right) / (xmax - xmin), 2 * width / (ymax - ymin))
    plot_w = max(1, round((xmax - xmin) * scale))
    scale = plot_w / (xmax - xmin)
    plot_h = max(1, round((ymax - ymin) * scale))
    rows = _layout(k)[2]
    legend_h = (13 + LEGEND_ENTRIES) * rows + round(30 * k) if legend else 0  # header, 11 levels, obstacle
    return HeatmapFrame(int(width), top + max(plot_h, legend_h) + bottom, left, top, plot_w, plot_h,
                        scale, xmin, ymax)


def render_heatmap(gmap: GainMap, *, width: int = 800, paths: Sequence[PathOverlay] = (),
                   focus: Sequence[FocusArea] = (), start: Sequence[float] | None = None,
                   goal: Sequence[float] | None = None, title: str | None = None,
                   legend: bool = True, axes: bool = True) -> np.ndarray:
    """The gain map as an (H, W, 3) uint8 BGR image, with optional overlays (metres)."""
    f = heatmap_frame(gmap, width, axes=axes, legend=legend)
    overlays, focus = _check_paths(paths), _check_focus(focus)
    start, goal = _check_point(start, "start"), _check_point(goal, "goal")
    k = _size(width)
    img = np.full((f.height, f.width, 3), 255, np.uint8)
    plot = img[f.top:f.top + f.plot_height, f.left:f.left + f.plot_width]  # a view: drawing clips to the map

    # each pixel shows the cell its centre falls in (the inverse of world_to_pixel)
    ny, nx = gmap.shape
    cell_px = f.px_per_m * gmap.resolution
    cols = np.minimum(((np.arange(f.plot_width) + 0.5) / cell_px).astype(int), nx - 1)
    rows = ny - 1 - np.minimum(((np.arange(f.plot_height) + 0.5) / cell_px).astype(int), ny - 1)
    table = np.vstack([LEVEL_BGR, OBSTACLE_BGR]).astype(np.uint8)  # level -1 (obstacle) -> last row
    plot[:] = table[gmap.level[np.ix_(rows, cols)]]

    if axes:  # grid: darken, so it reads on every colour and on white obstacles
        xticks, yticks = _ticks(gmap.extent[:2], f.px_per_m), _ticks(gmap.extent[2:], f.px_per_m)
        tick_u = np.round(f.world_to_pixel(xticks[0], 0)[0]).astype(int) - f.left
        tick_v = np.round(f.world_to_pixel(0, yticks[0])[1]).astype(int) - f.top
        plot[:, tick_u[(tick_u >= 0) & (tick_u < f.plot_width)]] //= 2
        plot[tick_v[(tick_v >= 0) & (tick_v < f.plot_height)], :] //= 2

    for a in focus:  # outlines only: a tint would shift the gain colours inside (1.0 reading as 0.9)
        centre, radius = _circle(f, a.x, a.y, a.radius * f.px_per_m)
        cv2.circle(plot, centre, radius, (255, 255, 255), max(3, round(5 * k)), cv2.LINE_AA, SHIFT)
        cv2.circle(plot, centre, radius, (0, 0, 0), max(1, round(2 * k)), cv2.LINE_AA, SHIFT)

    # on the plot's view: a path is cut at the map's edge (a focus crop's too)
    _draw_paths(plot, [(np.stack(f.world_to_pixel(o.points[:, 0], o.points[:, 1]), -1) - (f.left, f.top),
                        o.color, o.style) for o in overlays], k)
    cv2.rectangle(img, (f.left - 1, f.top - 1), (f.left + f.plot_width, f.top + f.plot_height), INK, 1)
    marks = [(kind, f.world_to_pixel(*p)) for kind, p in (("start", start), ("goal", goal)) if p is not None]
    for kind, uv in marks:  # over the frame, so a marker at the map's edge stays whole
        _draw_marker(img, uv, kind, k)
    _draw_mark_labels(img, f, marks, k)
    if axes:
        _draw_axes(img, f, xticks, yticks, k)
    if legend:
        _draw_legend(img, f, overlays, bool(focus), start is not None, goal is not None, k)
    if title:
        scale, thick, _ = _layout(k)
        _text(img, title, (f.left + f.plot_width / 2, f.top / 2), 1.3 * scale, thick + 1, "center")
    return img


def overlays_from_results(results: list[dict]) -> list[PathOverlay]:
    """Planner results ({"method", "path", ...}) as overlays; colours and styles follow list position,
    so a method keeps its look when another one found no path.  The legend's second line gives the
    path's length and average gain; a SCoTT run that fell back to full DP-WA* is marked as the fallback.

    >>> o = overlays_from_results([{"method": "astar", "path": None},
    ...     {"method": "scott-dpwastar", "path": [[0, 0], [1, 0]], "length": 1.0, "avg_gain": 0.7, "fallback": True}])
    >>> [(x.label, x.note, x.style) for x in o]
    [('scott-dpwastar', "fallback: DP-WA*'s\\n1.00 m, gain 0.70", 1)]
    """
    return [PathOverlay(r["path"], r.get("method", ""), PATH_BGR[n % len(PATH_BGR)], n, path_note(r))
            for n, r in enumerate(results) if r.get("path")]


def path_note(result: dict) -> str:
    """A path's legend lines under its name: "fallback: DP-WA*'s" where SCoTT fell back to full
    DP-WA*'s path, then the path's length and average gain.

    >>> path_note({"length": 7.123, "avg_gain": 0.7}), path_note({})
    ('7.12 m, gain 0.70', '')
    """
    numbers = [f"{result['length']:.2f} m"] if result.get("length") is not None else []
    numbers += [f"gain {result['avg_gain']:.2f}"] if result.get("avg_gain") is not None else []
    lines = ["fallback: DP-WA*'s"] * bool(result.get("fallback")) + [", ".join(numbers)] * bool(numbers)
    return "\n".join(lines)


def render_grid(gmap: GainMap, panels: Sequence[dict], *, width: int = 640) -> np.ndarray:
    """Several maps of one gain map as a grid that reads at column width: each panel a
    `render_heatmap` of `width` px without a colour bar (its keyword arguments in `panels`), and one
    legend (the colour bar, the panels' path names, and the first panel's focus, start and goal) in the
    cell after them.

    >>> from common.dtmap import default_gainmap
    >>> render_grid(default_gainmap("lab"), [{"title": "a"}, {"title": "b"}, {"title": "c"}], width=400).shape
    (856, 800, 3)
    """
    if not panels:
        raise InputError("bad_render", "no panel to draw")
    imgs = [render_heatmap(gmap, width=width, legend=False, **p) for p in panels]
    first, paths = panels[0], {}  # every panel's path names, once each, without the per-panel numbers
    for p in panels:
        for o in _check_paths(p.get("paths", ())):
            paths.setdefault(o.label, dataclasses.replace(o, note=""))
    paths = list(paths.values())
    cols = math.ceil(math.sqrt(len(imgs) + 1))
    rows = math.ceil((len(imgs) + 1) / cols)
    h = max(i.shape[0] for i in imgs)
    k = _size(width)
    legend = np.full((h, width, 3), 255, np.uint8)
    frame = HeatmapFrame(width, h, 0, round(36 * k), 0, 0, 1.0, 0.0, 0.0)
    _draw_legend(legend, frame, paths, bool(first.get("focus")), first.get("start") is not None,
                 first.get("goal") is not None, k)
    cells = [np.pad(i, ((0, h - i.shape[0]), (0, 0), (0, 0)), constant_values=255) for i in imgs] + [legend]
    cells += [np.full_like(legend, 255)] * (rows * cols - len(cells))
    return np.vstack([np.hstack(cells[r * cols:(r + 1) * cols]) for r in range(rows)])


def encode_png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InputError("bad_render", f"cannot encode an image of shape {np.shape(img)} as PNG")
    return buf.tobytes()


def save_png(img: np.ndarray, path: str | Path) -> Path:
    """Write the PNG atomically: readers never see a half-written file."""
    return write_atomic(path, encode_png(img))


# -- overlays and annotations ------------------------------------------------

def _check_paths(paths) -> list[PathOverlay]:
    out, n = [], 0
    for o in paths:
        try:
            pts = np.asarray(o.points, float)
            color = None if o.color is None else np.asarray(o.color, float)
        except (TypeError, ValueError):
            pts = color = np.empty(0)
        if pts.ndim != 2 or pts.shape[1:] != (2,) or len(pts) == 0 or not np.isfinite(pts).all():
            raise InputError("bad_render", f"path '{o.label}' must be a non-empty list of finite [x, y] points")
        style = int(o.style) % len(PATH_STYLE) if o.style is not None else n if color is None else None
        if color is None:
            color, n = PATH_BGR[n % len(PATH_BGR)], n + 1
        elif color.shape != (3,) or not ((0 <= color) & (color <= 255)).all():
            raise InputError("bad_render", f"path '{o.label}' colour must be three values (BGR) in [0, 255]")
        out.append(PathOverlay(pts, o.label, tuple(int(c) for c in color), style, o.note))
    return out


def _check_focus(focus) -> list[FocusArea]:
    for a in focus:
        if not (isinstance(a, FocusArea) and np.isfinite([a.x, a.y, a.radius]).all() and a.radius > 0):
            raise InputError("bad_render", f"focus areas must be FocusArea(x, y, radius > 0), got {a!r}")
    return list(focus)


def _check_point(p, what: str):
    if p is None:
        return None
    try:
        x, y = (float(v) for v in p)
    except (TypeError, ValueError):
        raise InputError("bad_render", f"{what} must be [x, y] in metres, got {p!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError("bad_render", f"{what} must be finite, got {p!r}")
    return x, y


def _ticks(span, px_per_m: float, min_px: float = 36):
    """Round-metre ticks (1-2-5 steps, 0.5 m on the lab map) at least min_px apart, and their labels."""
    step = next(s * 10.0 ** e for e in range(-2, 5) for s in (1, 2, 5) if s * 10.0 ** e * px_per_m >= min_px)
    lo, hi = span
    values = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return values, [f"{v + 0.0:.{decimals}f}" for v in values]  # + 0.0: no "-0.0"


def _fixed(uv):
    return tuple(int(round(float(c) * (1 << SHIFT))) for c in uv)


def _circle(f: HeatmapFrame, x, y, radius_px):
    """Centre and radius in the plot view's fixed-point coordinates."""
    u, v = f.world_to_pixel(x, y)
    return _fixed((u - f.left, v - f.top)), int(round(radius_px * (1 << SHIFT)))


def _draw_paths(img, lines, k: float):
    """Polylines (uv (N, 2) pixel points, colour, PATH_STYLE index or None: PLAIN): every casing first, then every
    colour over them, so where paths overlap the narrower later ones lie inside the wider earlier
    ones and all stay visible; the contrasting casing keeps a path visible on every gain colour and
    shows between a dashed path's dashes."""
    layers = []
    for uv, color, style in lines:
        width, dash = PLAIN if style is None else PATH_STYLE[style]
        inner = max(1, round(3 * width * k))
        layers.append((0, (255, 255, 255) if sum(color) < 200 else (0, 0, 0), inner + max(2, round(2 * k)), [uv]))
        layers.append((1, color, inner, _dashes(uv, dash * k)))
    for _, c, thick, pieces in sorted(layers, key=lambda layer: layer[0]):  # stable: casings in path order
        for piece in pieces:
            pts = np.round(piece * (1 << SHIFT)).astype(np.int32)
            cv2.polylines(img, [pts], False, c, thick, cv2.LINE_AA, SHIFT)
            if len(pts) == 1:
                cv2.circle(img, tuple(int(q) for q in pts[0]), (thick << SHIFT) // 2, c, -1, cv2.LINE_AA, SHIFT)


def _dashes(uv: np.ndarray, dash: float) -> list[np.ndarray]:
    """The polyline cut into dashes of `dash` px with equal gaps (the whole line when dash is 0)."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(uv, axis=0).T))])
    if dash <= 0 or s[-1] <= dash:
        return [uv]
    out = []
    for a in np.arange(0.0, s[-1], 2 * dash):
        t = np.concatenate([[a], s[(s > a) & (s < a + dash)], [min(a + dash, s[-1])]])
        out.append(np.stack([np.interp(t, s, uv[:, 0]), np.interp(t, s, uv[:, 1])], -1))
    return out


def _draw_marker(img, uv, kind: str, k: float, size: float = 1.0):
    """Start: a magenta disc; goal: a cyan diamond; each with a black outline and its letter."""
    color, letter = MARKERS[kind]
    scale, thick, _ = _layout(k)
    r, line = MARKER_RADIUS * k * size, max(2, round(2 * k * size))
    if kind == "start":
        centre, rr = _fixed(uv), int(round(r * (1 << SHIFT)))
        cv2.circle(img, centre, rr, color, -1, cv2.LINE_AA, SHIFT)
        cv2.circle(img, centre, rr, MARK_OUTLINE_BGR, line, cv2.LINE_AA, SHIFT)
    else:
        d = 1.25 * r
        pts = np.array([_fixed((uv[0] + du, uv[1] + dv)) for du, dv in ((0, -d), (d, 0), (0, d), (-d, 0))], np.int32)
        cv2.fillPoly(img, [pts], color, cv2.LINE_AA, SHIFT)
        cv2.polylines(img, [pts], True, MARK_OUTLINE_BGR, line, cv2.LINE_AA, SHIFT)
    _text(img, letter, uv, scale * size, thick, "center", MARK_OUTLINE_BGR)


def _draw_mark_labels(img, f: HeatmapFrame, marks, k: float):
    """'start' and 'goal' beside their markers, in a white halo, inside the plot: right of the marker,
    else left, above or below, the first that covers neither marker nor the other label."""
    scale, thick = 0.55 * k, max(1, round(1.2 * k))
    halo, gap, reach = thick + 2 * max(1, round(k)), round(4 * k), 1.25 * MARKER_RADIUS * k + 2
    lo_u, lo_v, hi_u, hi_v = f.left + 2, f.top + 2, f.left + f.plot_width - 3, f.top + f.plot_height - 3
    taken = [(float(u) - reach, float(v) - reach, float(u) + reach, float(v) + reach) for _, (u, v) in marks]
    for kind, (u, v) in marks:
        u, v = float(u), float(v)
        (w, h), _ = cv2.getTextSize(kind, FONT, scale, thick)
        w, h = w + halo, h + halo
        corners = [(u + reach + gap, v - h / 2), (u - reach - gap - w, v - h / 2),
                   (u - w / 2, v - reach - gap - h), (u - w / 2, v + reach + gap)]
        # each side slid onto the plot (a marker at the map's edge or corner)
        boxes = [(x, y, x + w, y + h) for x, y in ((min(max(x, lo_u), hi_u - w), min(max(y, lo_v), hi_v - h))
                                                   for x, y in corners)]
        x0, y0, x1, y1 = next((b for b in boxes if not any(_overlap(b, t) for t in taken)), boxes[0])
        taken.append((x0, y0, x1, y1))
        org = ((x0 + x1) / 2, (y0 + y1) / 2)
        _text(img, kind, org, scale, halo, "center", (255, 255, 255))
        _text(img, kind, org, scale, thick, "center", MARK_OUTLINE_BGR)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _text(img, s: str, org, scale: float, thick: int, align: str = "left", color=INK):
    """Text vertically centred on org[1]; align is the horizontal anchor (left/center/right)."""
    (w, h), _ = cv2.getTextSize(s, FONT, scale, thick)
    dx = {"left": 0, "center": w / 2, "right": w}[align]
    cv2.putText(img, s, (int(round(org[0] - dx)), int(round(org[1] + h / 2))), FONT, scale, color, thick, cv2.LINE_AA)


def _draw_axes(img, f: HeatmapFrame, xticks, yticks, k: float):
    scale, thick, row = _layout(k)
    bottom, tick = f.top + f.plot_height, round(5 * k)
    for t, label in zip(*xticks):
        u = int(round(float(f.world_to_pixel(t, 0)[0])))
        cv2.line(img, (u, bottom), (u, bottom + tick), INK, 1)
        _text(img, label, (u, bottom + tick + row / 2 + 2), scale, thick, "center")
    for t, label in zip(*yticks):
        v = int(round(float(f.world_to_pixel(0, t)[1])))
        cv2.line(img, (f.left - 1 - tick, v), (f.left - 1, v), INK, 1)
        _text(img, label, (f.left - tick - 4 * k, v), scale, thick, "right")
    _text(img, "x [m]", (f.left + f.plot_width / 2, bottom + tick + 1.6 * row), scale, thick, "center")
    _text(img, "y [m]", (f.left - tick - 4 * k, f.top - row / 2 - 2), scale, thick, "right")


def _draw_legend(img, f: HeatmapFrame, overlays, focus: bool, start: bool, goal: bool, k: float):
    scale, thick, row = _layout(k)
    x0, swatch = f.left + f.plot_width + round(20 * k), round(28 * k)
    x_text, y = x0 + swatch + round(8 * k), f.top
    _text(img, "gain (0-1)", (x0, y + row / 2), scale, thick)
    y += row + round(6 * k)
    for level in range(10, -1, -1):  # high gain on top, as on a colour bar
        cv2.rectangle(img, (x0, y), (x0 + swatch, y + row), LEVEL_BGR[level].tolist(), -1)
        _text(img, f"{level / 10:.1f}", (x_text, y + row / 2), scale, thick)
        y += row
    cv2.rectangle(img, (x0, f.top + row + round(6 * k)), (x0 + swatch, y), INK, 1)
    y += round(6 * k)
    cv2.rectangle(img, (x0, y), (x0 + swatch, y + row), INK, 1)
    _text(img, "obstacle", (x_text, y + row / 2), scale, thick)
    y += row + round(18 * k)

    entries = [("path", o) for o in overlays if o.label]
    entries += [("focus", None)] * focus + [("mark", "start")] * start + [("mark", "goal")] * goal
    max_w, end = f.width - x_text - round(4 * k), f.height - round(4 * k)
    for kind, what in entries:
        mid = y + row / 2
        if y + row > end:  # no room left below the map
            break
        if kind == "path":
            _draw_paths(img, [(np.array([[x0, mid], [x0 + swatch, mid]]), what.color, what.style)], k)
            text = what.label
            for line in what.note.splitlines():
                if y + round(0.8 * row) + row > end:
                    break
                y += round(0.8 * row)
                _text(img, _fit(line, max_w, 0.85 * scale, thick), (x_text, y + row / 2), 0.85 * scale, thick)
        elif kind == "focus":
            c = (x0 + swatch // 2, int(mid))
            cv2.circle(img, c, round(8 * k), (0, 0, 0), max(1, round(2 * k)), cv2.LINE_AA)
            text = "focus area"
        else:
            _draw_marker(img, (x0 + swatch / 2, mid), what, k, 0.8)
            text = what
        _text(img, _fit(text, max_w, scale, thick), (x_text, mid), scale, thick)
        y += row + round(4 * k)


def _fit(text: str, max_w: int, scale: float, thick: int) -> str:
    """Shorten text with '..' until it fits max_w pixels."""
    fitted = text
    while cv2.getTextSize(fitted, FONT, scale, thick)[0][0] > max_w and len(fitted) > 3:
        text = text[:-1]
        fitted = text + ".."
    return fitted
