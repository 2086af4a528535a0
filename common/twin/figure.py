"""The calibrated map's uncertainty drawn: its posterior std on the heatmap's canvas (common/render.py).

The std is shown in the heatmap's 11 colours, as how well each cell is known: blue where the
measurements pin the map down (std near 0 dB), red where the map is the prior alone (std sigma_f),
obstacles white; a colour bar beside it gives each colour's std in dB.  Geometry, axes, overlays,
start and goal are the heatmap's own (`render_heatmap`), so a route drawn on both figures lies on
the same pixels.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from common.errors import InputError
from common.gainmap import GainMap
from common.render import PathOverlay, render_heatmap
from common.render_style import FONT, INK, LEVEL_BGR


def render_uncertainty(gmap: GainMap, std_db, *, width: int = 800, sigma_db: float | None = None,
                       paths: Sequence[PathOverlay] = (), start=None, goal=None,
                       title: str | None = None) -> np.ndarray:
    """The posterior std `std_db` (dB, `gmap`'s grid) as an (H, W', 3) uint8 BGR image: the heatmap of
    `width` px with a colour bar in dB beside it.  `sigma_db`: the std drawn red (default: the largest).

    >>> m = GainMap(0.5, (0.0, 0.0), np.full((4, 6), 0.5))
    >>> img = render_uncertainty(m, np.linspace(0, 4, 24).reshape(4, 6), width=600)
    >>> img.shape[1] > 600, img.dtype.name
    (True, 'uint8')
    """
    std = np.asarray(std_db, float)
    if std.shape != gmap.shape:
        raise InputError("bad_render", f"std_db of shape {std.shape} for a map of shape {gmap.shape}")
    top = float(sigma_db) if sigma_db is not None else float(np.nanmax(std, initial=0.0))
    top = top if np.isfinite(top) and top > 0 else 1.0
    known = np.where(gmap.free & np.isfinite(std), 1.0 - np.clip(np.nan_to_num(std) / top, 0.0, 1.0), np.nan)
    img = render_heatmap(GainMap(gmap.resolution, gmap.origin, known), width=width, paths=paths, start=start,
                         goal=goal, title=title or "posterior std of the calibrated map", legend=False)
    return np.hstack([img, _colour_bar(img.shape[0], top, max(width, 600) / 800)])


def _colour_bar(height: int, top: float, k: float) -> np.ndarray:
    scale, thick, row = 0.45 * k, max(1, round(k)), round(20 * k)
    panel = np.full((height, round(150 * k), 3), 255, np.uint8)
    x0, swatch, y = round(10 * k), round(28 * k), round(36 * k)
    cv2.putText(panel, "std (dB)", (x0, y + row // 2), FONT, scale, INK, thick, cv2.LINE_AA)
    for level in range(10, -1, -1):  # well known on top, as the heatmap's legend puts high gain
        y += row
        cv2.rectangle(panel, (x0, y), (x0 + swatch, y + row), LEVEL_BGR[level].tolist(), -1)
        cv2.putText(panel, f"{top * (1 - level / 10):.1f}", (x0 + swatch + round(8 * k), y + round(15 * k)),
                    FONT, scale, INK, thick, cv2.LINE_AA)
    return panel
