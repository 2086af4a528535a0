"""Drawing on the heatmap's canvas: text, paths with their casings and dashes, start and goal markers
and their labels, axes and the legend (`common/render.py` composes them into the heatmap).

Every function draws in place on a BGR image, in the looks of `common/render_style.py` and at a size
factor k (`size_factor`); positions are pixels, sub-pixel where OpenCV takes fixed point (`SHIFT`).

>>> import numpy as np
>>> img = np.full((40, 40, 3), 255, np.uint8)
>>> draw_paths(img, [(np.array([[5.0, 20.0], [35.0, 20.0]]), (255, 0, 255), None)], 1.0)
>>> tuple(int(c) for c in img[20, 20]), tuple(int(c) for c in img[5, 20])
((255, 0, 255), (255, 255, 255))
"""

from __future__ import annotations

import cv2
import numpy as np

from common.render_frame import HeatmapFrame
from common.render_style import (FONT, INK, LEVEL_BGR, MARK_OUTLINE_BGR, MARKER_RADIUS, MARKERS, PATH_STYLE, PLAIN,
                                 SHIFT, text_layout)


def fixed(uv):
    """A pixel point in OpenCV's fixed-point coordinates (1/16 px).

    >>> fixed((1.5, 2.25))
    (24, 36)
    """
    return tuple(int(round(float(c) * (1 << SHIFT))) for c in uv)


def circle(f: HeatmapFrame, x, y, radius_px):
    """Centre and radius in the plot view's fixed-point coordinates."""
    u, v = f.world_to_pixel(x, y)
    return fixed((u - f.left, v - f.top)), int(round(radius_px * (1 << SHIFT)))


def draw_paths(img, lines, k: float):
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


def draw_marker(img, uv, kind: str, k: float, size: float = 1.0):
    """Start: a magenta disc; goal: a cyan diamond; each with a black outline and its letter."""
    color, letter = MARKERS[kind]
    scale, thick, _ = text_layout(k)
    r, line = MARKER_RADIUS * k * size, max(2, round(2 * k * size))
    if kind == "start":
        centre, rr = fixed(uv), int(round(r * (1 << SHIFT)))
        cv2.circle(img, centre, rr, color, -1, cv2.LINE_AA, SHIFT)
        cv2.circle(img, centre, rr, MARK_OUTLINE_BGR, line, cv2.LINE_AA, SHIFT)
    else:
        d = 1.25 * r
        pts = np.array([fixed((uv[0] + du, uv[1] + dv)) for du, dv in ((0, -d), (d, 0), (0, d), (-d, 0))], np.int32)
        cv2.fillPoly(img, [pts], color, cv2.LINE_AA, SHIFT)
        cv2.polylines(img, [pts], True, MARK_OUTLINE_BGR, line, cv2.LINE_AA, SHIFT)
    text(img, letter, uv, scale * size, thick, "center", MARK_OUTLINE_BGR)


def draw_mark_labels(img, f: HeatmapFrame, marks, k: float):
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
        text(img, kind, org, scale, halo, "center", (255, 255, 255))
        text(img, kind, org, scale, thick, "center", MARK_OUTLINE_BGR)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def text(img, s: str, org, scale: float, thick: int, align: str = "left", color=INK):
    """Text vertically centred on org[1]; align is the horizontal anchor (left/center/right)."""
    (w, h), _ = cv2.getTextSize(s, FONT, scale, thick)
    dx = {"left": 0, "center": w / 2, "right": w}[align]
    cv2.putText(img, s, (int(round(org[0] - dx)), int(round(org[1] + h / 2))), FONT, scale, color, thick, cv2.LINE_AA)


def draw_axes(img, f: HeatmapFrame, xticks, yticks, k: float):
    """Tick marks and their labels (`ticks`) below and left of the plot, and the axes' names in metres."""
    scale, thick, row = text_layout(k)
    bottom, tick = f.top + f.plot_height, round(5 * k)
    for t, label in zip(*xticks):
        u = int(round(float(f.world_to_pixel(t, 0)[0])))
        cv2.line(img, (u, bottom), (u, bottom + tick), INK, 1)
        text(img, label, (u, bottom + tick + row / 2 + 2), scale, thick, "center")
    for t, label in zip(*yticks):
        v = int(round(float(f.world_to_pixel(0, t)[1])))
        cv2.line(img, (f.left - 1 - tick, v), (f.left - 1, v), INK, 1)
        text(img, label, (f.left - tick - 4 * k, v), scale, thick, "right")
    text(img, "x [m]", (f.left + f.plot_width / 2, bottom + tick + 1.6 * row), scale, thick, "center")
    text(img, "y [m]", (f.left - tick - 4 * k, f.top - row / 2 - 2), scale, thick, "right")


def draw_legend(img, f: HeatmapFrame, overlays, focus: bool, start: bool, goal: bool, k: float):
    """Right of the plot: the colour bar of the 11 gain levels and the obstacle swatch, then one row per
    labelled path (its notes under it), the focus areas, start and goal, as many as fit."""
    scale, thick, row = text_layout(k)
    x0, swatch = f.left + f.plot_width + round(20 * k), round(28 * k)
    x_text, y = x0 + swatch + round(8 * k), f.top
    text(img, "gain (0-1)", (x0, y + row / 2), scale, thick)
    y += row + round(6 * k)
    for level in range(10, -1, -1):  # high gain on top, as on a colour bar
        cv2.rectangle(img, (x0, y), (x0 + swatch, y + row), LEVEL_BGR[level].tolist(), -1)
        text(img, f"{level / 10:.1f}", (x_text, y + row / 2), scale, thick)
        y += row
    cv2.rectangle(img, (x0, f.top + row + round(6 * k)), (x0 + swatch, y), INK, 1)
    y += round(6 * k)
    cv2.rectangle(img, (x0, y), (x0 + swatch, y + row), INK, 1)
    text(img, "obstacle", (x_text, y + row / 2), scale, thick)
    y += row + round(18 * k)

    entries = [("path", o) for o in overlays if o.label]
    entries += [("focus", None)] * focus + [("mark", "start")] * start + [("mark", "goal")] * goal
    max_w, end = f.width - x_text - round(4 * k), f.height - round(4 * k)
    for kind, what in entries:
        mid = y + row / 2
        if y + row > end:  # no room left below the map
            break
        if kind == "path":
            draw_paths(img, [(np.array([[x0, mid], [x0 + swatch, mid]]), what.color, what.style)], k)
            label = what.label
            for line in what.note.splitlines():
                if y + round(0.8 * row) + row > end:
                    break
                y += round(0.8 * row)
                text(img, _fit(line, max_w, 0.85 * scale, thick), (x_text, y + row / 2), 0.85 * scale, thick)
        elif kind == "focus":
            c = (x0 + swatch // 2, int(mid))
            cv2.circle(img, c, round(8 * k), (0, 0, 0), max(1, round(2 * k)), cv2.LINE_AA)
            label = "focus area"
        else:
            draw_marker(img, (x0 + swatch / 2, mid), what, k, 0.8)
            label = what
        text(img, _fit(label, max_w, scale, thick), (x_text, mid), scale, thick)
        y += row + round(4 * k)


def _fit(s: str, max_w: int, scale: float, thick: int) -> str:
    """Shorten s with '..' until it fits max_w pixels."""
    fitted = s
    while cv2.getTextSize(fitted, FONT, scale, thick)[0][0] > max_w and len(fitted) > 3:
        s = s[:-1]
        fitted = s + ".."
    return fitted
