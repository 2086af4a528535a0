"""The report's map figures as vector graphics (PDF, SVG) beside their PNGs, drawn with matplotlib.

The PNGs are OpenCV drawings (common/render.py, common/robot/figure.py), made for the VLM and the
screen; a paper needs figures that scale.  Here the gain map is one image of its cells (nearest, so
every cell stays a crisp square at any zoom) and everything else is vector: the paths in the PNG's
colours, dashes and width order (common.render_style.PATH_STYLE), SCoTT's focus areas as outlines, start
and goal, axes in metres, a colour bar of the 11 gain levels and a legend giving each path's length
and average gain (`map_figure`).  The drive figure (`drive_plot`) draws the same map with the planned
path, the executed trajectory and its collisions over a panel of the gain along it, with the PNG's
lines and numbers (common.robot.figure's `gain_lines`, `drive_numbers`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.render_style import GOAL_BGR, LEVEL_RGB, PATH_STYLE, PLAIN, START_BGR


def _rgb(bgr) -> tuple[float, float, float]:
    return tuple(c / 255 for c in bgr[::-1])


def map_figure(gmap, paths=(), *, focus=(), start=None, goal=None, title: str | None = None):
    """A matplotlib Figure of the gain map with these paths (common.render.PathOverlay, checked).

    >>> from common.dtmap import default_gainmap
    >>> from common.render import overlays_from_results
    >>> fig = map_figure(default_gainmap("lab"), overlays_from_results([{"method": "astar",
    ...     "path": [[-2.5, -1.0], [2.5, 4.5]], "length": 7.4, "avg_gain": 0.3}]), start=(-2.5, -1), goal=(2.5, 4.5))
    >>> [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    ['astar: 7.40 m, gain 0.30', 'start', 'goal']
    """
    plt = _pyplot()
    xmin, xmax, ymin, ymax = gmap.extent
    fig, ax = plt.subplots(figsize=(5.2, 5.2 * (ymax - ymin) / (xmax - xmin) + 0.6), dpi=150)
    draw_map(ax, gmap, paths, focus=focus, start=start, goal=goal, title=title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _linestyle(dash: float):
    """A dash length in px at 800 px (0: solid) as matplotlib's line style."""
    return (0, (dash / 3, dash / 3)) if dash else "-"


def draw_map(ax, gmap, paths=(), *, focus=(), start=None, goal=None, title: str | None = None) -> None:
    """The gain map on `ax` (with its colour bar beside it): cells, focus outlines, the paths (cased) in their
    PNG style, start and goal, each labelled for a legend; axes in metres."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Circle
    from matplotlib.patheffects import Normal, Stroke

    from common.render import _check_paths

    xmin, xmax, ymin, ymax = gmap.extent
    cmap = ListedColormap([tuple(c / 255 for c in rgb) for rgb in LEVEL_RGB]).with_extremes(bad="white")
    level = np.ma.masked_less(gmap.level.astype(float), 0)  # obstacles (level -1): white
    im = ax.imshow(level, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, 11), 11), extent=gmap.extent,
                   interpolation="nearest", origin="lower")
    bar = ax.figure.colorbar(im, ax=ax, ticks=range(11), fraction=0.04, pad=0.02)
    bar.ax.set_yticklabels([f"{k / 10:.1f}" for k in range(11)])
    bar.set_label("gain (0-1); white: obstacle")
    for a in focus:
        ax.add_patch(Circle((a.x, a.y), a.radius, fill=False, edgecolor="k", linewidth=1.2,
                            label="focus area" if a is focus[0] else None))
    for o in _check_paths(paths):
        width, dash = PLAIN if o.style is None else PATH_STYLE[o.style]
        casing = "white" if sum(o.color) < 200 else "black"
        label = o.label + (f": {', '.join(o.note.splitlines())}" if o.note else "")
        ax.plot(*o.points.T, color=_rgb(o.color), linewidth=1.2 * width, label=label, linestyle=_linestyle(dash),
                path_effects=[Stroke(linewidth=1.2 * width + 1.0, foreground=casing), Normal()])
    for p, bgr, marker, name in ((start, START_BGR, "o", "start"), (goal, GOAL_BGR, "D", "goal")):
        if p is not None:
            ax.plot(*p, marker=marker, markersize=8, color=_rgb(bgr), markeredgecolor="k", linestyle="", label=name)
    ax.set(xlim=(xmin, xmax), ylim=(ymin, ymax), xlabel="x [m]", ylabel="y [m]", aspect="equal")
    if title:
        ax.set_title(title, fontsize=9)


def drive_plot(gmap, planned, result, *, title: str | None = None, estimate: bool = False):
    """The drive figure (common/robot/figure.py's PNG) as a matplotlib Figure: above, the map with the planned
    path, the executed (true) trajectory, the estimate (with `estimate`) and a cross at each collision; below,
    g along the executed trajectory against time in its gain colours, with the planned and experienced averages
    and G (on top), and the figure's numbers under it.

    >>> from common.gainmap import GainMap
    >>> from common.robot.result import DriveResult
    >>> g = GainMap(0.1, (0.0, 0.0), np.full((20, 30), 0.6))
    >>> r = DriveResult("r", True, "", "", 2.0, 0.1, 20.0, 0.0, [{"t": 1, "x": 1.0, "y": 1.0, "with": "wall"}],
    ...                 0.0, 0.0, 0.1, 1.0, 1.0, [[0, 0.5, 1.0, 0], [2, 1.5, 1.0, 0]], [], [[0, 0.6], [2, 0.6]],
    ...                 0.6, 0.6, 0.6, 0.5, {})
    >>> fig = drive_plot(g, [[0.5, 1.0], [1.5, 1.0]], r)
    >>> [[t.get_text() for t in ax.get_legend().get_texts()] for ax in fig.axes if ax.get_legend()]
    [['planned', 'executed (true)', 'collision', 'start', 'goal'], ['planned avg', 'experienced avg', 'G']]
    """
    from common.render import PathOverlay
    from common.robot.figure import (COLLISION_BGR, ESTIMATED_BGR, EXECUTED_BGR, PLANNED_BGR, drive_numbers,
                                     gain_lines)
    from common.robot.result import GAIN_HZ

    plt = _pyplot()
    xmin, xmax, ymin, ymax = gmap.extent
    map_h = 4.0 * (ymax - ymin) / (xmax - xmin)  # the map's height at about 4 in of width
    fig, (ax, panel) = plt.subplots(2, 1, figsize=(6.4, map_h + 4.0), dpi=150, layout="constrained",
                                    gridspec_kw={"height_ratios": (map_h + 1.0, 2.2)})
    planned = np.asarray(planned, float)
    paths = [PathOverlay(planned, "planned", PLANNED_BGR)]
    if estimate and result.estimated:
        paths.append(PathOverlay(np.asarray(result.estimated, float)[:, 1:3], "estimate (odometry)", ESTIMATED_BGR))
    draw_map(ax, gmap, paths, start=planned[0], goal=planned[-1], title=title)
    traj = np.asarray(result.trajectory, float).reshape(-1, 4)
    ax.plot(traj[:, 1], traj[:, 2], color=_rgb(EXECUTED_BGR), linewidth=0.9, label="executed (true)")
    if result.collisions:
        ax.plot([c["x"] for c in result.collisions], [c["y"] for c in result.collisions], linestyle="",
                marker="x", markersize=8, markeredgewidth=2, color=_rgb(COLLISION_BGR), label="collision")
    handles, labels = ax.get_legend_handles_labels()  # the paths first, then start and goal
    order = sorted(range(len(labels)), key=lambda i: labels[i] in ("start", "goal"))
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="upper center",
              bbox_to_anchor=(0.5, -0.12), ncol=3, fontsize=7, frameon=False)
    samples = np.asarray(result.gain_samples, float).reshape(-1, 2)
    t_end = max(result.sim_time_s, 1e-9)
    if len(samples):
        colours = [tuple(c / 255 for c in LEVEL_RGB[int(round(g * 10))]) for g in samples[:, 1]]
        panel.bar(samples[:, 0], np.maximum(samples[:, 1], 0.01), width=1 / GAIN_HZ, align="edge", color=colours,
                  linewidth=0)
    for z, (g, bgr, name, dash, w) in enumerate(gain_lines(result)):  # G last: on top
        if g is not None:
            panel.axhline(g, color=_rgb(bgr), linewidth=0.6 * w, linestyle=_linestyle(dash), label=name, zorder=3 + z)
    panel.set_title(f"gain along the executed trajectory ({GAIN_HZ:g} Hz)", fontsize=8)
    panel.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    panel.set(xlim=(0, t_end), ylim=(0, 1.02), xlabel="t [s]", ylabel="gain")
    fig.supxlabel("\n".join("   ".join(line) for line in drive_numbers(result)), x=0.02, ha="left", fontsize=6)
    return fig


def save_vector(fig, png: Path) -> list[Path]:
    """Write the figure as PDF and SVG beside `png` (same name); close it; the paths written."""
    import matplotlib.pyplot as plt

    out = [Path(png).with_suffix(s) for s in (".pdf", ".svg")]
    for path in out:
        fig.savefig(path)
    plt.close(fig)
    return out
