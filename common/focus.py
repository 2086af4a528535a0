"""Focus areas: discs (centre, radius in metres) that restrict a planner's search.

As in the paper, areas resolve to waypoints with a kd-tree (scipy's cKDTree);
planners then search only the union.  File/JSON form:
`{"areas": [{"center": [x, y], "radius": r}, ...]}` (a bare list is accepted).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from common.errors import InputError
from common.files import read_json_file
from common.gainmap import GainMap


@dataclasses.dataclass(frozen=True)
class FocusArea:
    x: float
    y: float
    radius: float

    def to_dict(self) -> dict:
        return {"center": [self.x, self.y], "radius": self.radius}


def parse_focus(data) -> list[FocusArea]:
    """Focus areas from their JSON form; errors name the bad entry."""
    items = data.get("areas") if isinstance(data, dict) else data
    if not isinstance(items, list) or not items:
        raise InputError("bad_focus", "focus must be a non-empty list of areas {center: [x, y], radius: r}")
    areas = []
    for k, item in enumerate(items):
        try:
            (x, y), radius = item["center"], item["radius"]
            area = FocusArea(float(x), float(y), float(radius))
        except (KeyError, TypeError, ValueError, OverflowError):
            raise InputError("bad_focus", f"focus area {k} must look like {{\"center\": [x, y], \"radius\": r}}") from None
        if not (np.isfinite([area.x, area.y, area.radius]).all() and area.radius > 0):
            raise InputError("bad_focus", f"focus area {k} needs finite centre and a positive radius")
        areas.append(area)
    return areas


def load_focus(path: str | Path) -> list[FocusArea]:
    """Focus areas from a JSON file; every way the file can be wrong is an InputError naming it."""
    data = read_json_file(path, "bad_focus", "focus file")
    try:
        return parse_focus(data)
    except InputError as e:
        raise InputError(e.code, f"focus file '{path}': {e.message}") from None


def focus_mask(gmap: GainMap, areas: list[FocusArea]) -> np.ndarray:
    """Boolean (ny, nx) mask of the waypoints inside any focus area."""
    from scipy.spatial import cKDTree  # here, not at the top: a plan without focus never pays scipy's import

    ny, nx = gmap.shape
    jj, ii = np.mgrid[0:ny, 0:nx]
    points = gmap.position(ii.ravel(), jj.ravel())
    tree = cKDTree(points)
    mask = np.zeros(ny * nx, bool)
    for a in areas:
        mask[tree.query_ball_point([a.x, a.y], a.radius + 1e-9)] = True
    return mask.reshape(ny, nx)
