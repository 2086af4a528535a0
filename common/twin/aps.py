"""The twin learns which access points are on from what the robots measure: the model-based half of calibration.

Kriging (calibrate.py) corrects the prior near where robots drove and reverts to it farther away: right for
shadowing, wrong for an access point that went off, which changes the map everywhere it served.  So before the
kriging the twin fits its own propagation model's state to the measurements, and krigs only what is left.

With the model's best-server map b (model.py) of the access points on, a state `on` (one flag per access point)
predicts the map

    m_on(p) = max(m(p) + b_on(p) - b_all(p), FLOOR_DB)        [dB]

(m the prior's dB), so every access point on is the prior itself.  A state is judged by its mean squared
residual E(on) = mean (z - m_on(p))^2 over the newest WINDOW measurements z; starting from the current state,
flipping one access point at a time (coordinate descent), a state replaces the current one when

    E(current) >= RATIO * E(new)   and   E(current) >= OFF_ERROR_DB2 (to switch one off; ON_ERROR_DB2 on),

a likelihood ratio and an absolute margin: the current state must be off by three shadowing deviations.  Over a window this short (0.3 s of driving at 10 Hz) log-normal
shadowing is nearly constant, a bias of a few dB rather than noise: an access point that went off where it
served moves the readings by 15 dB and more and passes both tests; a shadowed stretch, or a flip where another
access point serves anyway (it changes nothing), passes neither, so the state does not wander.  An access
point back on is found the same way, on stronger evidence (four deviations): the errors cost differently --
a twin that wrongly believes an access point off plans a longer path, one that wrongly believes it on sends
the robot into a dead zone -- and a 3-sigma shadowed stretch where the two states differ by ~12 dB is, over
a window, as good an "on" as a real one (seen at 1 of 20 seeds of the ap-failure scenario).  Power changes and moves are left to the kriging
(a few dB of power look like shadowing over a window this short).

The twin's model is the same one the simulator's truth computes its events with: for a model-backend prior
this is the best case of model-based calibration (the model is exact up to shadowing); with a ray-traced prior
the model's difference b_on - b_all is an approximation, as it is for the truth.
"""

from __future__ import annotations

import numpy as np

from common.dtmap import gainmap_from_db
from common.gainmap import GainMap
from common.scenes import Scene
from common.twin.calibrate import on_cells
from common.twin.model import best_db
from common.twin.truth import FLOOR_DB

WINDOW = 3            # newest measurements a state is judged on
RATIO = 4.0           # E(current) / E(new) at least
OFF_ERROR_DB2 = 144.0  # E(current) at least to believe an access point off: (12 dB)^2, 3 x the default 4 dB shadowing
ON_ERROR_DB2 = 256.0   # ... to believe it back on: (16 dB)^2, 4 x (a wrong "on" sends robots into a dead zone)


def predicted_db(scene: Scene, prior: GainMap, on) -> np.ndarray:
    """m_on: the prior's dB with the access points flagged off in `on` switched off (module docstring).

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> s, prior = load_scene("lab-2ap"), default_gainmap("lab-2ap")
    >>> bool(np.array_equal(predicted_db(s, prior, [True, True]), prior.gain_db, equal_nan=True))
    True
    >>> drop = prior.gain_db - predicted_db(s, prior, [True, False])
    >>> float(np.nanmin(drop)) == 0.0, float(np.nanmax(drop)) > 15.0
    (True, True)
    """
    on = [bool(v) for v in on]
    if all(on):
        return prior.gain_db
    aps = [{"index": k, "position": [a.x, a.y], "power_dbm": a.power_dbm} for k, a in enumerate(scene.access_points)]
    reference = max(a["power_dbm"] for a in aps)
    b_on = best_db(scene, [a for a, o in zip(aps, on) if o], reference, prior.shape)
    b_all = best_db(scene, aps, reference, prior.shape)
    return np.maximum(prior.gain_db + b_on - b_all, FLOOR_DB)


def predicted_map(scene: Scene, prior: GainMap, on) -> GainMap:
    """m_on as a map on the prior's grid and normalization, its `source` naming the access points off and the
    prior's version; the prior itself when every access point is on.

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> s, prior = load_scene("lab-2ap"), default_gainmap("lab-2ap")
    >>> predicted_map(s, prior, [True, True]) is prior, predicted_map(s, prior, [True, False]).source["access_points_off"]
    (True, ['ap1'])
    """
    if all(on):
        return prior
    gmap = gainmap_from_db(predicted_db(scene, prior, on), prior.free, resolution=prior.resolution,
                           origin=prior.origin, name=prior.name, access_points=prior.access_points,
                           norm=prior.normalization)
    return gmap.replace(source={**(prior.source or {}), "prior_version": prior.version,
                                "access_points_off": names_off(scene, on)})


def estimate(scene: Scene, prior: GainMap, x, y, z, current) -> tuple[bool, ...]:
    """The state (a flag per access point) that explains the newest WINDOW readings z [dB] taken at (x, y) [m]
    (in order, oldest first; those off the map's free cells left out) best, starting from `current`: `current`
    itself unless a flip passes the tests.

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> s, prior = load_scene("lab-2ap"), default_gainmap("lab-2ap")
    >>> off = predicted_db(s, prior, [True, False])
    >>> j, i = np.unravel_index(np.nanargmax(prior.gain_db - off), prior.shape)   # where ap1 serves most
    >>> cells = [np.full(3, v) for v in prior.point(i, j)]
    >>> estimate(s, prior, *cells, np.full(3, off[j, i]), (True, True))            # it reads as ap1 off
    (True, False)
    >>> estimate(s, prior, *cells, np.full(3, prior.gain_db[j, i] - 5.0), (True, True))  # 5 dB of shadowing
    (True, True)
    """
    i, j, z = (a[-WINDOW:] for a in on_cells(prior, np.asarray(x)[-4 * WINDOW:], np.asarray(y)[-4 * WINDOW:],
                                               np.asarray(z)[-4 * WINDOW:]))
    state = tuple(bool(v) for v in current)
    if len(z) == 0:
        return state

    def error(on) -> float:
        return float(np.mean((z - predicted_db(scene, prior, on)[j, i]) ** 2))

    best = error(state)
    for k in range(len(state)):
        flipped = state[:k] + (not state[k],) + state[k + 1:]
        e = error(flipped)
        if best >= max(RATIO * e, ON_ERROR_DB2 if flipped[k] else OFF_ERROR_DB2):
            state, best = flipped, e
    return state


def names_off(scene: Scene, on) -> list[str]:
    """The access points a state has off, by name.

    >>> from common.scenes import load_scene
    >>> names_off(load_scene("lab-2ap"), (True, False))
    ['ap1']
    """
    return [a.name for a, o in zip(scene.access_points, on) if not o]
