"""Planned vs executed trajectory over the heatmap, with the gain the robot experienced (the paper's Fig. 5).

Top: the gain map (common.render) with the planned path, the executed (true) trajectory,
optionally the robot's estimate, start, goal and a red cross at every collision.  Below:
g along the executed trajectory against time (sampled at GAIN_HZ, each sample in its
gain colour), with the threshold G (drawn last, thin, so it shows where an average equals it),
the planned path's average and the experienced (time) average, each in its own style; the line
under the panel names each number (the executed path's waypoint average is the planners' measure
over the waypoints driven through, comparable to the planned path's).  The lines and numbers
(`gain_lines`, `drive_numbers`) are the vector version's too (common/evaluation/vector.py `drive_plot`).
"""

from __future__ import annotations

import cv2
import numpy as np

from common.gainmap import GainMap
from common.render import PathOverlay, render_heatmap
from common.render_frame import heatmap_frame
from common.render_style import FONT, INK, LEVEL_BGR, SHIFT
from common.robot.result import GAIN_HZ, DriveResult

PLANNED_BGR = (255, 0, 255)    # magenta, as the heatmap's first path
EXECUTED_BGR = (0, 0, 0)       # black, cased in white
ESTIMATED_BGR = (128, 128, 128)
COLLISION_BGR = (0, 0, 230)
THRESHOLD_BGR = (60, 60, 60)   # dark grey, thin, drawn over the averages
EXPERIENCED_BGR = (139, 69, 19)  # dark blue, dotted: not the executed trajectory's black


def render_drive(gmap: GainMap, planned, result: DriveResult, *, width: int = 800, title: str | None = None,
                 estimate: bool = False) -> np.ndarray:
    """The figure as an (H, W, 3) BGR image; `estimate` also draws the robot's own pose estimate.

    >>> from common.robot.result import DriveResult
    >>> g = GainMap(0.1, (0.0, 0.0), np.full((20, 30), 0.6))
    >>> r = DriveResult("r", True, "", "", 2.0, 0.1, 20.0, 0.0, [], 0.0, 0.0, 0.1, 1.0, 1.0,
    ...                 [[0, 0.5, 1.0, 0], [2, 1.5, 1.0, 0]], [], [[0, 0.6], [2, 0.6]], 0.6, 0.6, 0.6, 0.5, {})
    >>> render_drive(g, [[0.5, 1.0], [1.5, 1.0]], r, width=400).shape
    (559, 400, 3)
    """
    traj = np.asarray(result.trajectory, float).reshape(-1, 4)
    planned = np.asarray(planned, float)
    overlays = [PathOverlay(planned, "planned", PLANNED_BGR)]
    if estimate and result.estimated:
        overlays.append(PathOverlay(np.asarray(result.estimated, float)[:, 1:3], "estimate (odometry)",
                                    ESTIMATED_BGR))
    img = render_heatmap(gmap, width=width, paths=overlays, start=planned[0], goal=planned[-1], title=title)
    f = heatmap_frame(gmap, width)
    k = max(width, 600) / 800
    # the executed trajectory: a thin line on top of the planned band, so a deviation shows as an offset
    uv = np.stack(f.world_to_pixel(traj[:, 1], traj[:, 2]), -1)
    pts = np.round(uv * (1 << SHIFT)).astype(np.int32)
    plot = img[f.top:f.top + f.plot_height, f.left:f.left + f.plot_width]
    shifted = pts - np.array([f.left, f.top]) * (1 << SHIFT)
    cv2.polylines(plot, [shifted], False, EXECUTED_BGR, max(1, round(1.5 * k)), cv2.LINE_AA, SHIFT)
    for c in result.collisions:
        _cross(img, f.world_to_pixel(c["x"], c["y"]), round(7 * k), COLLISION_BGR, max(2, round(2 * k)))
    return np.vstack([img, _gain_panel(result, img.shape[1], f.left, f.plot_width, k)])


def gain_lines(result: DriveResult) -> list[tuple]:
    """The gain panel's horizontal lines: (value, colour BGR, legend name, dash px at 800 px (0: solid), width px
    at 800 px), G last (drawn on top); the PNG and the vector figure (common/evaluation/vector.py) draw these.

    >>> from types import SimpleNamespace
    >>> [(name, dash) for _, _, name, dash, _ in gain_lines(SimpleNamespace(planned_gain=0.7, experienced_gain=0.6,
    ...                                                                     threshold=0.65))]
    [('planned avg', 10), ('experienced avg', 3), ('G', 6)]
    """
    return [(result.planned_gain, PLANNED_BGR, "planned avg", 10, 3),
            (result.experienced_gain, EXPERIENCED_BGR, "experienced avg", 3, 2),
            (result.threshold, THRESHOLD_BGR, "G", 6, 1)]


SAID = {"planned avg": "planned path avg", "experienced avg": "experienced avg (over time)", "G": "G (threshold)"}


def drive_numbers(result: DriveResult) -> tuple[list[str], list[str]]:
    """The two lines of numbers under the gain panel: the gains named (G first), then the drive's collisions
    and tracking error.

    >>> from types import SimpleNamespace
    >>> r = SimpleNamespace(planned_gain=0.7, experienced_gain=0.6, threshold=0.65, executed_path_gain=None,
    ...                     collision_count=1, tracking_error_rms=0.012)
    >>> drive_numbers(r)
    (['G (threshold) 0.65', 'experienced avg (over time) 0.60', 'planned path avg 0.70'], \
['1 collision', 'tracking error rms 1.2 cm'])
    """
    numbers = [f"{SAID[name]} {g:.2f}" for g, _, name, _, _ in gain_lines(result)[::-1] if g is not None]
    if result.executed_path_gain is not None:
        numbers.append(f"executed path avg (waypoints) {result.executed_path_gain:.2f}")
    drive = [f"{result.collision_count} collision{'s' * (result.collision_count != 1)}",
             f"tracking error rms {100 * result.tracking_error_rms:.1f} cm"]
    return numbers, drive


def _gain_panel(result: DriveResult, width: int, left: int, plot_w: int, k: float) -> np.ndarray:
    """g(t) along the executed trajectory, in the frame's horizontal extent."""
    scale, thick, row = 0.45 * k, max(1, round(k)), round(20 * k)
    height = round(190 * k) + row
    top, plot_h = round(30 * k), round(110 * k)
    panel = np.full((height, width, 3), 255, np.uint8)
    samples = np.asarray(result.gain_samples, float).reshape(-1, 2)
    t_end = max(result.sim_time_s, 1e-9)

    def uv(t, g):
        return (int(round(left + t / t_end * (plot_w - 1))), int(round(top + (1 - g) * (plot_h - 1))))

    for g in (0.0, 0.5, 1.0):  # axis and grid
        cv2.line(panel, uv(0, g), uv(t_end, g), (210, 210, 210), 1)
        _text(panel, f"{g:.1f}", (left - round(8 * k), uv(0, g)[1]), scale, thick, "right")
    cv2.rectangle(panel, (left - 1, top - 1), (left + plot_w, top + plot_h), INK, 1)
    bar = max(1, int(np.ceil(plot_w / max(len(samples), 1))))
    for t, g in samples:  # each sample as a bar in its gain colour
        u0, v0 = uv(t, g)
        v0 = min(v0, top + plot_h - 3)  # g = 0 still shows
        cv2.rectangle(panel, (u0, v0), (min(u0 + bar - 1, left + plot_w - 1), top + plot_h - 1),
                      LEVEL_BGR[int(round(g * 10))].tolist(), -1)
    lines = gain_lines(result)
    for g, color, _, dash, w in lines:
        if g is not None:
            _line(panel, uv(0, g), uv(t_end, g), color, max(1, round(w * k)), round(dash * k))
    _text(panel, f"gain along the executed trajectory ({GAIN_HZ:g} Hz)", (left, top / 2), scale, thick)
    x_key = left + plot_w + round(20 * k)  # the map legend's column: the map's trajectory, then these lines
    keys = [("executed (true)", EXECUTED_BGR, 0, 1.5), ("collision", COLLISION_BGR, None, 2)]
    keys += [(name, color, dash, w) for _, color, name, dash, w in lines]
    for n, (label, color, dash, w) in enumerate(keys):
        y = int(top + n * (row + round(4 * k)) + row / 2)
        if dash is None:
            _cross(panel, (x_key + round(14 * k), y), round(6 * k), color, max(2, round(2 * k)))
        else:
            _line(panel, (x_key, y), (x_key + round(28 * k), y), color, max(1, round(w * k)), round(dash * k))
        _text(panel, label, (x_key + round(36 * k), y), scale, thick)
    bottom = top + plot_h
    for t in _ticks(t_end):
        u = uv(t, 0)[0]
        cv2.line(panel, (u, bottom), (u, bottom + round(5 * k)), INK, 1)
        _text(panel, f"{t:g}", (u, bottom + round(5 * k) + row / 2 + 2), scale, thick, "center")
    _text(panel, "t [s]", (left + plot_w + round(10 * k), bottom + round(5 * k) + row / 2 + 2), scale, thick)
    for n, line in enumerate(drive_numbers(result)):
        _text(panel, "   ".join(line), (left, height - (1.5 - n) * row - round(4 * k)), scale, thick)
    return panel


def _ticks(t_end: float) -> list[float]:
    step = next(s for s in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 5000) if t_end / s <= 10)
    return [float(t) for t in np.arange(0, t_end + 1e-9, step)]


def _text(img, s: str, org, scale: float, thick: int, align: str = "left", color=INK) -> None:
    (w, h), _ = cv2.getTextSize(s, FONT, scale, thick)
    dx = {"left": 0, "center": w / 2, "right": w}[align]
    cv2.putText(img, s, (int(round(org[0] - dx)), int(round(org[1] + h / 2))), FONT, scale, color, thick,
                cv2.LINE_AA)


def _line(img, a, b, color, thick: int, dash: int = 0) -> None:
    """A horizontal line from a to b, dashed when dash > 0 (dash length in px)."""
    (u0, v0), (u1, _) = a, b
    step = 2 * dash if dash else u1 - u0 + 1
    for u in range(u0, u1, step):
        cv2.line(img, (u, v0), (min(u + (dash or u1 - u0), u1), v0), color, thick, cv2.LINE_AA)


def _cross(img, uv, r: int, color, thick: int) -> None:
    u, v = int(round(float(uv[0]))), int(round(float(uv[1])))
    for du, dv in ((r, r), (r, -r)):
        cv2.line(img, (u - du, v - dv), (u + du, v + dv), (255, 255, 255), thick + 2, cv2.LINE_AA)
        cv2.line(img, (u - du, v - dv), (u + du, v + dv), color, thick, cv2.LINE_AA)
