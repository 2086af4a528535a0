"""What the web page draws of the twin's messages (pure): the map and its uncertainty as the page's
arrays, and messages without the fields it never draws.

Maps become flat lists of levels and dB row by row from the bottom (j = 0), in metres; a drive's result
loses the columns the robot's own entry draws (trajectory, gain samples, measurements) and its replans'
paths; any message loses grid cells, call ledgers and estimates.  `services/web/state.py` keeps them.

>>> slim(slim_result({"reached": True, "trajectory": [[0, 0, 0, 0]], "cells": [[1, 2]]}))
{'reached': True}
"""

from __future__ import annotations

import numpy as np

DROP = {"cells", "calls", "estimated"}  # big fields of results the page never draws
MAX_REPLANS = 64       # replans a drive's result lists to the page
RESULT_BULK = ("trajectory", "gain_samples")  # drawn from the robot's entry, not sent with the result


def slim(msg):
    """A message without the fields the page does not draw (grid cells, call ledgers, estimates).

    >>> slim({"result": {"path": [[0, 0]], "cells": [[1, 2]], "scott": {"calls": [1], "focus": {}}}})
    {'result': {'path': [[0, 0]], 'scott': {'focus': {}}}}
    """
    if isinstance(msg, dict):
        return {k: slim(v) for k, v in msg.items() if k not in DROP}
    if isinstance(msg, list):
        return [slim(v) for v in msg]
    return msg


def map_view(gmap, palette) -> dict:
    """The map as the page draws it: cell levels 0..10 (-1 obstacle) and dB row by row from the
    bottom (j = 0), the geometry in metres, the access points and the dB normalization.

    >>> from common.gainmap import GainMap
    >>> m = map_view(GainMap(0.5, (0.0, 0.0), np.array([[0.2, np.nan]])), [(0, 0, 0)] * 11)
    >>> m["nx"], m["ny"], m["levels"], m["extent"], m["calibrated_from"]
    (2, 1, [2, -1], [-0.25, 0.75, -0.25, 0.25], None)
    """
    ny, nx = gmap.shape
    db = None
    if gmap.gain_db is not None:
        db = [None if not np.isfinite(v) else round(float(v), 1) for v in np.asarray(gmap.gain_db).ravel()]
    aps = []
    for ap in gmap.access_points:
        pos = list(ap.get("position") or [ap.get("x"), ap.get("y"), ap.get("z")])
        aps.append({"name": ap.get("name", ""), "x": pos[0], "y": pos[1], "z": pos[2] if len(pos) > 2 else None,
                    "frequency_ghz": ap.get("frequency_ghz"), "power_dbm": ap.get("power_dbm")})
    return {"version": gmap.version, "name": gmap.name, "resolution": gmap.resolution,
            "origin": [float(v) for v in gmap.origin], "nx": nx, "ny": ny,
            "extent": [round(float(v), 9) for v in gmap.extent], "levels": gmap.level.ravel().tolist(),
            "gain_db": db, "access_points": aps, "normalization": gmap.normalization,
            "palette": [list(c) for c in palette], "backend": (gmap.source or {}).get("backend"),
            "calibrated_from": (gmap.source or {}).get("calibrated_from")}


def uncertainty_view(msg: dict) -> dict:
    """The calibrated map's posterior std as the page draws it (an uncertainty message's fields,
    common/twin/calibrate.py): dB per cell, row by row from the bottom like `map_view`'s levels (None at
    obstacles), and `sigma`, the largest (drawn as "the prior alone").

    >>> v = uncertainty_view({"version": "ab", "std_db": np.array([[0.123, np.nan], [4.0, 2.0]]), "samples": 3})
    >>> v["std"], v["sigma"], v["samples"]
    ([0.12, None, 4.0, 2.0], 4.0, 3)
    """
    std = np.asarray(msg["std_db"], float)
    finite = np.isfinite(std)
    return {"version": msg.get("version"), "samples": msg.get("samples"), "cells": msg.get("cells"),
            "sigma": float(std[finite].max()) if finite.any() else None,
            "std": [round(float(v), 2) if ok else None for v, ok in zip(std.ravel(), finite.ravel())]}


def slim_result(result: dict) -> dict:
    """A drive's result as the page lists it: no trajectory, gain samples or measurement columns (the
    robot's entry draws them), the latest MAX_REPLANS replans without their paths.

    >>> slim_result({"reached": True, "trajectory": [[0, 0, 0, 0]], "measurements": {"count": 2, "t": [0, 1]},
    ...               "replans": [{"t": 1.0, "why": "shortfall", "path": [[0, 0]]}]})
    {'reached': True, 'measurements': {'count': 2}, 'replans': [{'t': 1.0, 'why': 'shortfall'}]}
    """
    out = {k: v for k, v in result.items() if k not in RESULT_BULK}
    if isinstance(out.get("measurements"), dict):
        out["measurements"] = {k: v for k, v in out["measurements"].items() if k not in ("t", "x", "y", "gain_db")}
    if isinstance(out.get("replans"), list):
        out["replans"] = [{k: v for k, v in p.items() if k != "path"} if isinstance(p, dict) else p
                          for p in out["replans"][-MAX_REPLANS:]]
    return out


def thinned(path: list, most: int) -> list:
    """At most `most` points of a path, evenly spaced, its first and last kept.

    >>> thinned([[k, 0] for k in range(10)], 4)
    [[0, 0], [3, 0], [6, 0], [9, 0]]
    """
    if len(path) <= most:
        return path
    step = (len(path) - 1) / (most - 1)
    return [path[round(k * step)] for k in range(most)]


def gains_at(traj: list, samples: list) -> list:
    """The gain the robot experienced at each trajectory point: the latest gain sample at or before it.

    >>> gains_at([[0, 0, 0, 0], [0.5, 0, 0, 0], [1.0, 0, 0, 0]], [[0.0, 0.6], [0.8, 0.9]])
    [0.6, 0.6, 0.9]
    """
    out, k = [], 0
    for p in traj:
        while k + 1 < len(samples) and samples[k + 1][0] <= p[0] + 1e-9:
            k += 1
        out.append(samples[k][1] if samples else None)
    return out
