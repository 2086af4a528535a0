"""The twin's propagation model per access point: what the truth's events change and what the twin estimates.

An access point k alone gives path gain PG_k(p) by the fast model backend (common/propagation/multiwall.py);
the scene's map is its best server's

    b(p) = max_k (PG_k(p) + P_k) - P_ref        [dB],   P_ref = the scene's own max_k P_k

so "+6 dB on the only access point" is +6 dB everywhere and "off" removes it (with none left, -inf).  The truth
(truth.py) adds b(events) - b(scene as is) to its prior; the twin (aps.py) fits which access points are on.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np

from common.dtmap import best_server_db
from common.propagation import multiwall
from common.scenes import Scene

MODEL_CACHE = 32    # per-access-point model maps kept (a floor's takes ~1 s to compute)

_models: dict = {}
_models_lock = threading.Lock()


def model_db(scene: Scene, index: int, x: float, y: float) -> np.ndarray:
    """The model backend's (ny, nx) path gain [dB] of access point `index` placed at (x, y), cached.

    >>> from common.scenes import load_scene
    >>> s = load_scene("lab")
    >>> db = model_db(s, 0, s.access_points[0].x, s.access_points[0].y)
    >>> db.shape == s.grid()[1], db is model_db(s, 0, s.access_points[0].x, s.access_points[0].y)
    (True, True)
    """
    key = (scene.content_hash(), index, x, y)
    with _models_lock:
        if key in _models:
            return _models[key]
    moved = scene.move_access_point(index, x, y)
    db = multiwall.path_gain_db(dataclasses.replace(moved, access_points=(moved.access_points[index],)))[0]
    with _models_lock:
        _models[key] = db
        while len(_models) > MODEL_CACHE:
            del _models[next(iter(_models))]
    return db


def best_db(scene: Scene, aps, reference: float, shape) -> np.ndarray:
    """b(p) over the access points `aps` ({index, position, power_dbm}, those on) against `reference` [dBm];
    none on: -inf everywhere.

    >>> from common.scenes import load_scene
    >>> s = load_scene("lab")
    >>> ap = {"index": 0, "position": [s.access_points[0].x, s.access_points[0].y], "power_dbm": 26.0}
    >>> on = best_db(s, [ap], 20.0, s.grid()[1])
    >>> float(np.nanmax(on - best_db(s, [ap | {"power_dbm": 20.0}], 20.0, s.grid()[1])))
    6.0
    >>> bool(np.isneginf(best_db(s, [], 20.0, (2, 2))).all())
    True
    """
    if not aps:
        return np.full(shape, -np.inf)
    powers = [a["power_dbm"] for a in aps]
    per_ap = np.stack([model_db(scene, a["index"], *a["position"]) for a in aps])
    return best_server_db(per_ap, powers) + max(powers) - reference
