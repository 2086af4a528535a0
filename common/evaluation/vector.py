"""The report's map figures as vector graphics (PDF, SVG) beside their PNGs, drawn with matplotlib.

The PNGs are OpenCV drawings (common/render.py), made for the VLM and the screen; a paper needs
figures that scale.  Here the gain map is one image of its cells (nearest, so every cell stays a
crisp square at any zoom) and everything else is vector: the paths in the PNG's colours, dashes
and width order (common.render.PATH_STYLE), SCoTT's focus areas as outlines, start and goal, axes
in metres, a colour bar of the 11 gain levels and a legend giving each path's length and average gain.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.render import LEVEL_RGB, PATH_STYLE, PLAIN, START_BGR, GOAL_BGR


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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Circle
    from matplotlib.patheffects import Normal, Stroke

    from common.render import _check_paths

    xmin, xmax, ymin, ymax = gmap.extent
    fig, ax = plt.subplots(figsize=(5.2, 5.2 * (ymax - ymin) / (xmax - xmin) + 0.6), dpi=150)
    cmap = ListedColormap([tuple(c / 255 for c in rgb) for rgb in LEVEL_RGB]).with_extremes(bad="white")
    level = np.ma.masked_less(gmap.level.astype(float), 0)  # obstacles (level -1): white
    im = ax.imshow(level, cmap=cmap, norm=BoundaryNorm(np.arange(-0.5, 11), 11), extent=gmap.extent,
                   interpolation="nearest", origin="lower")
    bar = fig.colorbar(im, ax=ax, ticks=range(11), fraction=0.04, pad=0.02)
    bar.ax.set_yticklabels([f"{k / 10:.1f}" for k in range(11)])
    bar.set_label("gain (0-1); white: obstacle")
    for a in focus:
        ax.add_patch(Circle((a.x, a.y), a.radius, fill=False, edgecolor="k", linewidth=1.2,
                            label="focus area" if a is focus[0] else None))
    for o in _check_paths(paths):
        width, dash = PLAIN if o.style is None else PATH_STYLE[o.style]
        casing = "white" if sum(o.color) < 200 else "black"
        label = o.label + (f": {', '.join(o.note.splitlines())}" if o.note else "")
        ax.plot(*o.points.T, color=_rgb(o.color), linewidth=1.2 * width, label=label,
                linestyle=(0, (dash / 3, dash / 3)) if dash else "-",
                path_effects=[Stroke(linewidth=1.2 * width + 1.0, foreground=casing), Normal()])
    for p, bgr, marker, name in ((start, START_BGR, "o", "start"), (goal, GOAL_BGR, "D", "goal")):
        if p is not None:
            ax.plot(*p, marker=marker, markersize=8, color=_rgb(bgr), markeredgecolor="k", linestyle="", label=name)
    ax.set(xlim=(xmin, xmax), ylim=(ymin, ymax), xlabel="x [m]", ylabel="y [m]", aspect="equal")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7, frameon=False)
    fig.tight_layout()
    return fig


def save_vector(fig, png: Path) -> list[Path]:
    """Write the figure as PDF and SVG beside `png` (same name); close it; the paths written."""
    import matplotlib.pyplot as plt

    out = [Path(png).with_suffix(s) for s in (".pdf", ".svg")]
    for path in out:
        fig.savefig(path)
    plt.close(fig)
    return out
