"""Calibration: the robot's path-gain measurements fused into the twin's prior map (kriging of the residual).

The prior m(p) is the ray-traced (or model) map's dB, `prior.gain_db`.  A measurement z at p is

    z = m(p) + f(p) + e,   f ~ GP(0, k),   e ~ N(0, sigma_n^2)

with the residual field f (what the prior got wrong: shadowing, an access point switched off, a
door) a zero-mean Gaussian process -- simple kriging: far from every measurement the map reverts
to the prior -- and the measurement noise e.  The covariance is exponential (Matern 1/2),

    k(p, q) = sigma_f^2 exp(-|p - q| / l),

because that is the standard model of log-normal shadowing's spatial correlation (Gudmundson
1991: R(d) = exp(-d / d_corr)); `l` is the shadowing's correlation length.  A Gaussian kernel would
call the residual smooth to all orders, which shadowing is not, and would overshoot between
measurements.

Measurements are binned to the map's cells first (each sample to the cell its position falls in;
off the map or in an obstacle: dropped): cell c holds the mean residual y_c of its n_c samples,
whose noise variance is sigma_n^2 / n_c.  So the system is exact and bounded: its size N is the
number of cells visited (at most MAX_CELLS), not the number of samples.  With X the N visited cells,
X* the map's cells (Rasmussen & Williams 2006, Algorithm 2.1):

    K     = k(X, X) + diag(sigma_n^2 / n_c)        (N x N; the nugget)
    L     = cholesky(K)                            (scipy.linalg.cho_factor)
    alpha = L^T \\ (L \\ y)
    mu*   = k(X*, X)  alpha                         (posterior mean of f)
    v     = L \\ k(X, X*)
    var*  = sigma_f^2 - sum(v^2)                   (posterior variance of f, noise excluded)

and the calibrated map is m + mu* (dB), normalized with the PRIOR's normalization (so a level
means the same dB before and after, and thresholds in dB convert as before) and quantized as every
GainMap.  Cells farther than REACH correlation lengths from every visited cell keep the prior
(mu* = 0) and var* = sigma_f^2: their covariance with any measurement is below exp(-REACH) sigma_f^2.
Work is O(N^3 + M N^2) for M cells within reach, done in chunks of CHUNK cells (memory O(N^2 + N CHUNK)).

Defaults when the caller gives none: l = 1.5 m (indoor shadowing decorrelates over one to a few
metres, a room's scale: Gudmundson's model fitted indoors), sigma_f = 4 dB (between 3GPP TR 38.901's
indoor-office shadow fading, 3 dB line-of-sight and 8 dB not), sigma_n = 1 dB (a receiver's RSSI
reading).  A caller who knows the world's statistics passes them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.ndimage import distance_transform_edt

from common.dtmap import gainmap_from_db
from common.errors import InputError
from common.gainmap import GainMap
from common.schemas.wire import V, array_from_msg, expect

KERNEL = "exponential"
DEFAULT_CORRELATION_M = 1.5
DEFAULT_SIGMA_DB = 4.0
DEFAULT_NOISE_DB = 1.0
REACH = 6.0          # correlation lengths beyond which a cell keeps the prior (covariance < 0.25 % sigma_f^2)
MAX_CELLS = 6000     # visited cells in one calibration: a 6000^2 Cholesky is ~1 s and 288 MB
CHUNK = 4096         # map cells per block of k(X*, X)
JITTER = 1e-9        # times sigma_f^2 on the diagonal: noise_db = 0 stays positive definite


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """A calibrated map, its posterior std (dB, NaN at obstacles), and what went in."""
    gmap: GainMap
    std_db: np.ndarray
    samples: int      # measurements used (on free cells of the map)
    cells: int        # cells they fell in
    dropped: int      # off the map or in an obstacle


def uncalibrated(prior: GainMap, sigma_db: float = DEFAULT_SIGMA_DB) -> Calibration:
    """The prior as a calibration from no measurement: the prior itself, std sigma_f on every free cell.

    >>> uncalibrated(GainMap(1.0, (0.0, 0.0), np.array([[0.5, np.nan]])), 3.0).std_db.tolist()
    [[3.0, nan]]
    """
    return Calibration(prior, np.where(prior.free, float(sigma_db), np.nan), 0, 0, 0)


def kernel(d, correlation_m: float, sigma_db: float) -> np.ndarray:
    """The covariance k(d) = sigma_f^2 exp(-d / l) of residuals d metres apart (dB^2).

    >>> kernel(np.array([0.0, 1.5]), 1.5, 2.0).round(4).tolist()
    [4.0, 1.4715]
    """
    return sigma_db ** 2 * np.exp(-np.asarray(d, float) / correlation_m)


def on_cells(gmap: GainMap, x, y, values):
    """Samples taken to the cells their (x, y) fall in, in order: (i, j, values) of those on free cells (off
    the map, in an obstacle or not finite: dropped).

    >>> m = GainMap(1.0, (0.0, 0.0), np.array([[0.5, np.nan, 0.5]]))
    >>> [a.tolist() for a in on_cells(m, [0.1, -0.2, 1.0, 2.2, 9.0], [0, 0, 0, 0.1, 0], [1, 3, 7, 5, 9])]
    [[0, 0, 2], [0, 0, 0], [1.0, 3.0, 5.0]]
    """
    x, y, values = (np.asarray(a, float).ravel() for a in (x, y, values))
    if not len(x) == len(y) == len(values):
        raise InputError("bad_message", f"x, y and values must have the same length, got {len(x)}, {len(y)}, "
                         f"{len(values)}")
    ny, nx = gmap.shape
    i = np.round((x - gmap.origin[0]) / gmap.resolution)
    j = np.round((y - gmap.origin[1]) / gmap.resolution)
    ok = np.isfinite(values) & (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    ok[ok] = gmap.free[j[ok].astype(int), i[ok].astype(int)]
    return i[ok].astype(int), j[ok].astype(int), values[ok]


def bin_to_cells(gmap: GainMap, x, y, values):
    """Samples binned to the cells their (x, y) fall in: (i, j, mean, count, dropped), one entry per
    visited free cell (row-major order); samples off the map or in an obstacle are dropped.

    >>> m = GainMap(1.0, (0.0, 0.0), np.array([[0.5, np.nan, 0.5]]))
    >>> i, j, mean, n, dropped = bin_to_cells(m, [0.1, -0.2, 1.0, 2.2, 9.0], [0, 0, 0, 0.1, 0], [1, 3, 7, 5, 9])
    >>> i.tolist(), mean.tolist(), n.tolist(), dropped
    ([0, 2], [2.0, 5.0], [2, 1], 2)
    """
    i, j, values = on_cells(gmap, x, y, values)
    nx = gmap.shape[1]
    visited, inverse, count = np.unique(j * nx + i, return_inverse=True, return_counts=True)
    mean = np.bincount(inverse, values, len(visited)) / np.maximum(count, 1)
    return visited % nx, visited // nx, mean, count, int(np.asarray(x).size - len(values))


def calibrate(prior: GainMap, x, y, gain_db, *, correlation_m: float = DEFAULT_CORRELATION_M,
              sigma_db: float = DEFAULT_SIGMA_DB, noise_db: float = DEFAULT_NOISE_DB) -> Calibration:
    """The prior map corrected by measurements `gain_db` (dB) taken at (x, y) (m): kriging of the
    residual (see the module docstring).  No measurement on the map: the prior itself, std sigma_f.

    >>> prior = GainMap(1.0, (0.0, 0.0), np.full((1, 40), 0.5), gain_db=np.full((1, 40), -60.0),
    ...                 normalization={"db_min": -70.0, "db_max": -50.0}, source={"backend": "model"})
    >>> cal = calibrate(prior, [0.0, 0.0], [0.0, 0.0], [-50.0, -50.0], correlation_m=2.0, noise_db=0.0)
    >>> cal.gmap.gain_db[0, [0, 2, 39]].round(2).tolist(), cal.std_db[0, [0, 39]].round(2).tolist()
    ([-50.0, -56.32, -60.0], [0.0, 4.0])
    >>> cal.gmap.gain[0, [0, 39]].tolist(), cal.gmap.source["calibrated_from"], cal.gmap.source["backend"]
    ([1.0, 0.5], 2, 'model')
    """
    _check(prior, correlation_m, sigma_db, noise_db)
    i, j, z, n, dropped = bin_to_cells(prior, x, y, gain_db)
    std = uncalibrated(prior, sigma_db).std_db
    if len(i) == 0:
        return dataclasses.replace(uncalibrated(prior, sigma_db), dropped=dropped)
    if len(i) > MAX_CELLS:
        raise InputError("too_large", f"measurements in {len(i):,} cells: at most {MAX_CELLS:,} in one calibration")
    r = prior.resolution
    residual = z - prior.gain_db[j, i]
    K = kernel(r * np.hypot(i[:, None] - i, j[:, None] - j), correlation_m, sigma_db)
    K[np.diag_indices_from(K)] += noise_db ** 2 / n + JITTER * sigma_db ** 2
    L = cho_factor(K, lower=True)
    alpha = cho_solve(L, residual)

    measured = np.zeros(prior.shape, bool)
    measured[j, i] = True
    near = prior.free & (distance_transform_edt(~measured) * r <= REACH * correlation_m)
    tj, ti = np.nonzero(near)
    mean = np.zeros(len(ti))
    var = np.zeros(len(ti))
    for s in range(0, len(ti), CHUNK):
        cj, ci = tj[s:s + CHUNK], ti[s:s + CHUNK]
        k_star = kernel(r * np.hypot(ci[:, None] - i, cj[:, None] - j), correlation_m, sigma_db)  # (chunk, N)
        mean[s:s + CHUNK] = k_star @ alpha
        v = solve_triangular(L[0], k_star.T, lower=True, check_finite=False)
        var[s:s + CHUNK] = sigma_db ** 2 - np.einsum("ij,ij->j", v, v)
    gain_db = prior.gain_db.copy()
    gain_db[tj, ti] += mean
    std[tj, ti] = np.sqrt(np.maximum(var, 0.0))
    gmap = gainmap_from_db(gain_db, prior.free, resolution=prior.resolution, origin=prior.origin, name=prior.name,
                           access_points=prior.access_points, norm=prior.normalization)
    source = {"backend": (prior.source or {}).get("backend"), "calibrated_from": int(n.sum()),
              "cells": len(i), "prior_version": prior.version,
              "kernel": {"name": KERNEL, "correlation_m": correlation_m, "sigma_db": sigma_db, "noise_db": noise_db}}
    return Calibration(gmap.replace(source=source), std, int(n.sum()), len(i), dropped)


def _check(prior: GainMap, correlation_m, sigma_db, noise_db) -> None:
    if prior.gain_db is None or not prior.normalization:
        raise InputError("bad_map", f"map '{prior.name}' has no gain_db or no normalization: nothing to calibrate")
    for name, value, lo in (("correlation_m", correlation_m, 1e-6), ("sigma_db", sigma_db, 1e-6),
                            ("noise_db", noise_db, 0.0)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo <= value < 1e6:
            raise InputError("bad_param", f"calibration parameter '{name}' must be a number in "
                             f"[{lo:g}, 1e6), got {value!r}")


def near_route(gmap: GainMap, points, within_m: float) -> np.ndarray:
    """Free cells whose centre lies within `within_m` metres of the polyline through `points` [[x, y], ...].

    >>> m = GainMap(1.0, (0.0, 0.0), np.full((3, 5), 0.5))
    >>> near_route(m, [[0, 0], [4, 0]], 1.0).sum(axis=1).tolist()
    [5, 5, 0]
    """
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) == 0 or not np.isfinite(p).all():
        raise InputError("bad_path", "a route is a non-empty list of finite [x, y] points")
    ny, nx = gmap.shape
    c = gmap.position(*np.meshgrid(np.arange(nx), np.arange(ny)))  # (ny, nx, 2)
    best = np.full((ny, nx), np.inf)
    for a, b in zip(p, p[1:] if len(p) > 1 else p):
        ab = b - a
        t = np.clip(((c - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(c - a - t[..., None] * ab, axis=-1))
    return gmap.free & (best <= within_m)


def map_error(estimate: GainMap, truth: GainMap, mask) -> dict:
    """RMS error of `estimate` against `truth` over the cells of `mask` free in both: in dB (gain_db)
    and in gain levels (10 g).  Levels compare only when both maps share a normalization (the truth
    normalized as the prior is), which this does not check.

    >>> a = GainMap(1.0, (0.0, 0.0), np.array([[0.5, 0.5]]), gain_db=np.array([[-60.0, -60.0]]))
    >>> map_error(a, a.replace(gain=np.array([[0.5, 0.7]]), gain_db=np.array([[-60.0, -57.0]])), [[True, True]])
    {'rms_db': 2.1213, 'rms_levels': 1.4142, 'cells': 2}
    """
    if estimate.shape != truth.shape or estimate.gain_db is None or truth.gain_db is None:
        raise InputError("map_mismatch", f"maps of shapes {estimate.shape} and {truth.shape}, both with gain_db, "
                         "are needed to compare them")
    cells = np.asarray(mask, bool) & estimate.free & truth.free
    if not cells.any():
        raise InputError("bad_path", "no free cell to compare in the mask")
    db = estimate.gain_db[cells] - truth.gain_db[cells]
    levels = (estimate.level[cells] - truth.level[cells]).astype(float)
    return {"rms_db": round(float(np.sqrt(np.mean(db ** 2))), 4),
            "rms_levels": round(float(np.sqrt(np.mean(levels ** 2))), 4), "cells": int(cells.sum())}


# -- on the wire: the uncertainty (`get dt/<scene>/gainmap?uncertainty`) and the reset --------------------
def uncertainty_msg(cal: Calibration) -> dict:
    """The posterior std of the current map, for `get dt/<scene>/gainmap?uncertainty` (services/gainmap).

    >>> from common.schemas.wire import decode, encode
    >>> m = uncertainty_from_msg(decode(encode(uncertainty_msg(uncalibrated(GainMap(1.0, (0, 0), np.ones((1, 2))))))))
    >>> m["std_db"].tolist(), m["samples"]
    ([[4.0, 4.0]], 0)
    """
    return {"v": V, "kind": "gainmap_uncertainty", "version": cal.gmap.version, "std_db": cal.std_db,
            "samples": cal.samples, "cells": cal.cells, "source": cal.gmap.source}


def uncertainty_from_msg(msg: dict, *, max_cells: int | None = None) -> dict:
    """An uncertainty message's fields, its `std_db` an array of at most `max_cells`."""
    expect(msg, "gainmap_uncertainty")
    limit = {} if max_cells is None else {"max_elements": max_cells}
    return {**msg, "std_db": array_from_msg(msg.get("std_db"), **limit)}


def reset_msg() -> dict:
    """Put on dt/<scene>/config: the gain-map service forgets its measurements and serves the prior again."""
    return {"v": V, "kind": "calibration_reset"}
