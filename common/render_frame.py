"""The heatmap's geometry: where the plot lies in the image and the one pixel <-> metre transform.

`heatmap_frame` computes it without rendering, so whoever reads a model's pixel answer uses exactly
the renderer's geometry (`common/render.py` draws into it).  Metric axes have x right and y up; pixels
are OpenCV's (u, v) = (column, row), integer at pixel centres.

>>> from common.dtmap import default_gainmap
>>> f = heatmap_frame(default_gainmap("lab"), 800)
>>> u, v = f.world_to_pixel(0.0, 0.0)
>>> [round(float(c), 6) for c in f.pixel_to_world(u, v)]
[0.0, 0.0]
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from common.errors import InputError
from common.gainmap import GainMap
from common.render_style import size_factor, text_layout
from common.schemas.params import HEATMAP_WIDTH

MIN_WIDTH, MAX_WIDTH = HEATMAP_WIDTH  # one range: the heatmap query checks the same (common/schemas/params.py)
LEGEND_ENTRIES = 8  # overlay legend rows every layout leaves room for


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


def heatmap_frame(gmap: GainMap, width: int = 800, axes: bool = True, legend: bool = True) -> HeatmapFrame:
    """The geometry render_heatmap uses for these parameters (overlays and title do not change it)."""
    if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or not MIN_WIDTH <= width <= MAX_WIDTH:
        raise InputError("bad_render", f"width must be an integer in [{MIN_WIDTH}, {MAX_WIDTH}] px, got {width!r}")
    k = size_factor(width)
    left = round((64 if axes else 12) * k)
    right = round((160 if legend else 20) * k)
    top, bottom = round(36 * k), round((50 if axes else 12) * k)
    xmin, xmax, ymin, ymax = gmap.extent
    # fit the plot into the free width; a tall map stops at twice the width
    scale = min((width - left - right) / (xmax - xmin), 2 * width / (ymax - ymin))
    plot_w = max(1, round((xmax - xmin) * scale))
    scale = plot_w / (xmax - xmin)
    plot_h = max(1, round((ymax - ymin) * scale))
    rows = text_layout(k)[2]
    legend_h = (13 + LEGEND_ENTRIES) * rows + round(30 * k) if legend else 0  # header, 11 levels, obstacle
    return HeatmapFrame(int(width), top + max(plot_h, legend_h) + bottom, left, top, plot_w, plot_h,
                        scale, xmin, ymax)


def ticks(span, px_per_m: float, min_px: float = 36):
    """Round-metre ticks (1-2-5 steps, 0.5 m on the lab map) at least min_px apart, and their labels.

    >>> ticks((-1.2, 1.3), 40.0)[1], ticks((-1.2, 1.3), 80.0)[1]
    (['-1', '0', '1'], ['-1.0', '-0.5', '0.0', '0.5', '1.0'])
    """
    step = next(s * 10.0 ** e for e in range(-2, 5) for s in (1, 2, 5) if s * 10.0 ** e * px_per_m >= min_px)
    lo, hi = span
    values = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    return values, [f"{v + 0.0:.{decimals}f}" for v in values]  # + 0.0: no "-0.0"
