"""Bird's-eye heatmap of a gain map: the VLM's input and the canvas of result figures.

As in the paper: the normalized gain g(p) in 11 discrete colours (0.0 red ... 1.0 blue),
obstacles white, metric axes (x right, y up) with a grid a model can read coordinates
from, a colour-bar legend, and optional overlays (labelled paths, start/goal, focus areas).
Start and goal are drawn off the gain palette and labelled on the map: "start" a magenta disc,
"goal" a cyan diamond, each with a black outline.  The images the VLM sees are made of this one
(`common/vlm_image.py`).

Three modules under it hold its parts: `common/render_style.py` the looks (palette, path styles,
markers, text sizes), `common/render_frame.py` the geometry (`HeatmapFrame`, the one pixel <-> metre
transform, which `heatmap_frame` computes without rendering, so whoever reads a model's pixel answer
uses exactly the renderer's geometry), `common/render_draw.py` the drawing of paths, markers, axes and
legend.  This one checks the overlays and composes the image.  Pixels are OpenCV's (u, v) = (column,
row), integer at pixel centres; images are BGR.

>>> from common.dtmap import default_gainmap
>>> img = render_heatmap(default_gainmap("lab"), width=600, start=(-2.5, -1.0), goal=(2.5, 4.5))
>>> img.shape[1], img.dtype.name, encode_png(img)[:4]
(600, 'uint8', b'\x89PNG')
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from common.errors import InputError
from common.files import write_atomic
from common.focus import FocusArea
from common.gainmap import GainMap
from common.render_draw import circle, draw_axes, draw_legend, draw_mark_labels, draw_marker, draw_paths, text
from common.render_frame import HeatmapFrame, heatmap_frame, ticks
from common.render_style import INK, LEVEL_BGR, OBSTACLE_BGR, PATH_BGR, PATH_STYLE, SHIFT, size_factor, text_layout


@dataclasses.dataclass(frozen=True)
class PathOverlay:
    points: list  # [[x, y], ...] metres
    label: str = ""
    color: tuple[int, int, int] | None = None  # BGR, like the image; None: next of PATH_BGR
    style: int | None = None   # index into PATH_STYLE; None: PLAIN, or with no colour given its colour's index
    note: str = ""             # legend lines under the label (length and average gain; a fallback)


def render_heatmap(gmap: GainMap, *, width: int = 800, paths: Sequence[PathOverlay] = (),
                   focus: Sequence[FocusArea] = (), start: Sequence[float] | None = None,
                   goal: Sequence[float] | None = None, title: str | None = None,
                   legend: bool = True, axes: bool = True) -> np.ndarray:
    """The gain map as an (H, W, 3) uint8 BGR image, with optional overlays (metres)."""
    f = heatmap_frame(gmap, width, axes=axes, legend=legend)
    overlays, focus = _check_paths(paths), _check_focus(focus)
    start, goal = _check_point(start, "start"), _check_point(goal, "goal")
    k = size_factor(width)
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
        xticks, yticks = ticks(gmap.extent[:2], f.px_per_m), ticks(gmap.extent[2:], f.px_per_m)
        tick_u = np.round(f.world_to_pixel(xticks[0], 0)[0]).astype(int) - f.left
        tick_v = np.round(f.world_to_pixel(0, yticks[0])[1]).astype(int) - f.top
        plot[:, tick_u[(tick_u >= 0) & (tick_u < f.plot_width)]] //= 2
        plot[tick_v[(tick_v >= 0) & (tick_v < f.plot_height)], :] //= 2

    for a in focus:  # outlines only: a tint would shift the gain colours inside (1.0 reading as 0.9)
        centre, radius = circle(f, a.x, a.y, a.radius * f.px_per_m)
        cv2.circle(plot, centre, radius, (255, 255, 255), max(3, round(5 * k)), cv2.LINE_AA, SHIFT)
        cv2.circle(plot, centre, radius, (0, 0, 0), max(1, round(2 * k)), cv2.LINE_AA, SHIFT)

    # on the plot's view: a path is cut at the map's edge (a focus crop's too)
    draw_paths(plot, [(np.stack(f.world_to_pixel(o.points[:, 0], o.points[:, 1]), -1) - (f.left, f.top),
                        o.color, o.style) for o in overlays], k)
    cv2.rectangle(img, (f.left - 1, f.top - 1), (f.left + f.plot_width, f.top + f.plot_height), INK, 1)
    marks = [(kind, f.world_to_pixel(*p)) for kind, p in (("start", start), ("goal", goal)) if p is not None]
    for kind, uv in marks:  # over the frame, so a marker at the map's edge stays whole
        draw_marker(img, uv, kind, k)
    draw_mark_labels(img, f, marks, k)
    if axes:
        draw_axes(img, f, xticks, yticks, k)
    if legend:
        draw_legend(img, f, overlays, bool(focus), start is not None, goal is not None, k)
    if title:
        scale, thick, _ = text_layout(k)
        text(img, title, (f.left + f.plot_width / 2, f.top / 2), 1.3 * scale, thick + 1, "center")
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
    k = size_factor(width)
    legend = np.full((h, width, 3), 255, np.uint8)
    frame = HeatmapFrame(width, h, 0, round(36 * k), 0, 0, 1.0, 0.0, 0.0)
    draw_legend(legend, frame, paths, bool(first.get("focus")), first.get("start") is not None,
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


# -- the overlays checked -----------------------------------------------------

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
