"""The twin's calibration (common/twin/calibrate.py) against a plain dense Gaussian-process oracle,
its limits (noise-free interpolation, reversion to the prior, the std), and one drive across the
lab with an access point switched off."""

import dataclasses

import numpy as np
import pytest

from common.dtmap import compute_gainmap, gainmap_from_db
from common.errors import InputError
from common.gainmap import GainMap
from common.scenes import AccessPoint, load_scene
from common.twin import calibrate as cal_mod
from common.twin.calibrate import calibrate, map_error, near_route

NORM = {"db_min": -80.0, "db_max": -40.0, "step": 0.1}


def small_prior(ny=9, nx=8, r=0.5, seed=1) -> GainMap:
    rng = np.random.default_rng(seed)
    db = rng.uniform(-75, -45, (ny, nx))
    free = np.ones((ny, nx), bool)
    free[3:5, 4] = False  # an obstacle
    return gainmap_from_db(db, free, resolution=r, origin=(-1.0, 2.0), norm=NORM).replace(source={"backend": "model"})


def oracle(prior, px, py, z, ell, sigma, noise):
    """The GP posterior over every free cell from the raw samples (no binning), by explicit inverse."""
    fj, fi = np.nonzero(prior.free)
    cells = prior.position(fi, fj)
    pts = np.stack([px, py], -1)
    k = lambda a, b: sigma ** 2 * np.exp(-np.linalg.norm(a[:, None] - b[None], axis=-1) / ell)  # noqa: E731
    resid = z - np.array([prior.gain_db[prior.snap(x, y)[::-1]] for x, y in zip(px, py)])
    inv = np.linalg.inv(k(pts, pts) + noise ** 2 * np.eye(len(pts)))
    ks = k(cells, pts)
    mean, var = np.full(prior.shape, np.nan), np.full(prior.shape, np.nan)
    mean[fj, fi] = prior.gain_db[fj, fi] + ks @ inv @ resid
    var[fj, fi] = sigma ** 2 - np.einsum("ij,jk,ik->i", ks, inv, ks)
    return mean, np.sqrt(var)


def samples_at_cells(prior, cells, repeat, rng):
    """Samples exactly at cell centres, `repeat` of them per cell (binning then loses nothing)."""
    ij = np.repeat(np.asarray(cells), repeat, axis=0)
    xy = prior.position(ij[:, 0], ij[:, 1])
    return xy[:, 0], xy[:, 1], rng.normal(-60, 8, len(ij))


@pytest.mark.parametrize("chunk", [cal_mod.CHUNK, 7])
def test_posterior_equals_a_dense_gp_on_raw_samples(monkeypatch, chunk):
    monkeypatch.setattr(cal_mod, "CHUNK", chunk)  # blocks of 7 cells: every chunk boundary inside the map
    prior, rng = small_prior(), np.random.default_rng(2)
    x, y, z = samples_at_cells(prior, [(0, 0), (3, 2), (5, 7), (6, 1), (1, 8)], [1, 3, 2, 1, 4], rng)
    cal = calibrate(prior, x, y, z, correlation_m=1.2, sigma_db=5.0, noise_db=1.5)
    mean, std = oracle(prior, x, y, z, 1.2, 5.0, 1.5)
    np.testing.assert_allclose(cal.gmap.gain_db, mean, atol=1e-6)
    np.testing.assert_allclose(cal.std_db, std, atol=1e-6)
    assert np.isnan(cal.std_db[3:5, 4]).all() and np.isnan(cal.gmap.gain[3:5, 4]).all()
    assert (cal.samples, cal.cells, cal.dropped) == (11, 5, 0)
    # the calibrated gains are the calibrated dB under the prior's normalization, quantized
    g = np.round(np.clip((mean - NORM["db_min"]) / 40.0, 0, 1) * 10) / 10
    np.testing.assert_allclose(cal.gmap.gain[prior.free], g[prior.free], atol=1e-9)
    assert cal.gmap.normalization == prior.normalization
    assert cal.gmap.source == {"backend": "model", "calibrated_from": 11, "cells": 5, "prior_version": prior.version,
                               "kernel": {"name": "exponential", "correlation_m": 1.2, "sigma_db": 5.0,
                                          "noise_db": 1.5}}


def test_noise_free_interpolates_the_measurements():
    prior, rng = small_prior(), np.random.default_rng(3)
    cells = [(0, 0), (2, 2), (7, 8), (5, 1)]
    x, y, z = samples_at_cells(prior, cells, 1, rng)
    cal = calibrate(prior, x, y, z, correlation_m=1.0, sigma_db=6.0, noise_db=0.0)
    for (i, j), zk in zip(cells, z):
        assert cal.gmap.gain_db[j, i] == pytest.approx(zk, abs=1e-5)
        assert cal.std_db[j, i] == pytest.approx(0.0, abs=1e-3)


def line_prior(n=200, r=0.1) -> GainMap:
    return gainmap_from_db(np.full((1, n), -60.0), np.ones((1, n), bool), resolution=r, origin=(0.0, 0.0),
                           norm=NORM)


def test_far_away_it_is_the_prior_and_std_is_sigma_and_std_shrinks_towards_the_measurements():
    prior = line_prior()  # 20 m of cells
    cal = calibrate(prior, [0.0] * 4, [0.0] * 4, [-50.0] * 4, correlation_m=1.0, sigma_db=4.0, noise_db=1.0)
    d = np.arange(200) * 0.1
    far = d >= 10.0  # 10 correlation lengths
    assert (cal.gmap.gain_db[0, far] == -60.0).all() and (cal.std_db[0, far] == 4.0).all()
    assert abs(cal.gmap.gain_db[0, 50] + 60.0) < 0.1  # 5 l: within 0.1 dB of the prior
    assert np.all(np.diff(cal.std_db[0, :60]) > 0)  # std grows with the distance from the measured cell
    assert np.all(np.diff(cal.gmap.gain_db[0, :60]) < 0)  # the correction fades
    # at the measured cell: 4 samples of 1 dB noise -> the exact posterior of one cell, two numbers
    s2, n2 = 16.0, 1.0 / 4
    assert cal.gmap.gain_db[0, 0] == pytest.approx(-60 + 10 * s2 / (s2 + n2), abs=1e-6)
    assert cal.std_db[0, 0] == pytest.approx(np.sqrt(s2 - s2 ** 2 / (s2 + n2)), abs=1e-6)


def test_no_measurement_on_the_map_gives_the_prior_itself():
    prior = small_prior()
    cal = calibrate(prior, [100.0, 0.0], [0.0, 100.0], [-50.0, -50.0])
    assert cal.gmap is prior and cal.dropped == 2 and cal.samples == 0
    assert np.all(cal.std_db[prior.free] == cal_mod.DEFAULT_SIGMA_DB)


def test_bad_input_is_named(monkeypatch):
    prior = small_prior()
    with pytest.raises(InputError, match="correlation_m"):
        calibrate(prior, [0.0], [2.0], [-50.0], correlation_m=0)
    with pytest.raises(InputError, match="noise_db"):
        calibrate(prior, [0.0], [2.0], [-50.0], noise_db=float("nan"))
    with pytest.raises(InputError, match="no gain_db"):
        calibrate(prior.replace(gain_db=None), [0.0], [2.0], [-50.0])
    with pytest.raises(InputError, match="same length"):
        calibrate(prior, [0.0, 1.0], [2.0], [-50.0])
    monkeypatch.setattr(cal_mod, "MAX_CELLS", 2)
    x, y, z = samples_at_cells(prior, [(0, 0), (1, 1), (2, 2)], 1, np.random.default_rng(0))
    with pytest.raises(InputError, match="3 cells: at most 2") as e:
        calibrate(prior, x, y, z)
    assert e.value.code == "too_large"


def test_near_route_against_a_dense_sampling_of_the_polyline():
    prior = small_prior()
    route = np.array([[-1.0, 2.0], [1.3, 4.1], [2.2, 4.1]])
    mask = near_route(prior, route, 0.7)
    t = np.linspace(0, 1, 2001)[:, None]
    dense = np.vstack([a + t * (b - a) for a, b in zip(route, route[1:])])  # 1 mm apart at most
    fj, fi = np.nonzero(prior.free)
    d = np.min(np.linalg.norm(prior.position(fi, fj)[:, None] - dense[None], axis=-1), axis=1)
    sure = np.abs(d - 0.7) > 2e-3
    assert (mask[fj, fi] == (d <= 0.7))[sure].all() and sure.sum() > 60
    assert not mask[~prior.free].any() and 10 < mask.sum() < prior.n_free
    assert near_route(prior, [[0.0, 3.0]], 0.6).sum() == 5  # one point: a disc, its 4 neighbours 0.5 m away
    assert near_route(prior, [[0.0, 3.0]], 0.75).sum() == 9  # and the diagonal ones, 0.71 m


def test_map_error_by_hand():
    prior = small_prior()
    other = gainmap_from_db(prior.gain_db + 2.0, prior.free, resolution=0.5, origin=prior.origin, norm=NORM)
    mask = np.zeros(prior.shape, bool)
    mask[0, :3] = True
    mask[3, 4] = True  # an obstacle: not counted
    err = map_error(other, prior, mask)
    lv = (other.level - prior.level)[0, :3]
    assert err == {"rms_db": 2.0, "rms_levels": round(float(np.sqrt(np.mean(lv ** 2))), 4), "cells": 3}
    with pytest.raises(InputError, match="both with gain_db"):
        map_error(other, prior.replace(gain_db=None), mask)


def test_one_drive_with_an_access_point_switched_off_corrects_the_map_near_the_route():
    """The twin believes in two access points; the second is off.  The robot drives across the lab
    (path1's start to its goal by a corner near the dead AP), sampling at 10 Hz at 0.3 m/s with 1 dB noise."""
    lab = load_scene("lab")
    twin = dataclasses.replace(lab, access_points=lab.access_points + (AccessPoint("ap1", 2.9, -1.4, 2.5, 2.4, 20.0),))
    prior = compute_gainmap(twin, "model")
    off = compute_gainmap(lab, "model")
    truth = gainmap_from_db(off.gain_db, prior.free, resolution=prior.resolution, origin=prior.origin,
                            norm=prior.normalization)
    route = np.array([[-2.5, -1.0], [2.5, -1.0], [2.5, 4.5]])
    seg = np.r_[0, np.cumsum(np.linalg.norm(np.diff(route, axis=0), axis=1))]
    s = np.arange(0, seg[-1], 0.03)
    x, y = np.interp(s, seg, route[:, 0]), np.interp(s, seg, route[:, 1])
    ij = [prior.snap(a, b) for a, b in zip(x, y)]
    z = np.array([truth.gain_db[j, i] for i, j in ij]) + np.random.default_rng(7).normal(0, 1.0, len(x))
    cal = calibrate(prior, x, y, z)
    near, around = near_route(prior, route, 0.5), near_route(prior, route, 1.0)
    before, after = map_error(prior, truth, near), map_error(cal.gmap, truth, near)
    before1, after1 = map_error(prior, truth, around), map_error(cal.gmap, truth, around)
    # measured: prior 9.69 dB / 4.44 levels, calibrated 0.98 dB / 0.38 levels within 0.5 m (874 cells);
    # within 1 m: 8.99 dB / 4.12 levels -> 1.50 dB / 0.58 levels (1,559 cells)
    # measured: prior 13.76 dB / 6.10 levels -> calibrated 1.60 dB / 0.49 levels within 0.5 m (899 cells);
    # within 1 m: 12.85 dB / 5.67 levels -> 2.91 dB / 0.75 levels (1,748 cells)
    assert before["rms_db"] > 13.0 and before["rms_levels"] > 5.5 and before1["rms_db"] > 12.0
    assert after["rms_db"] < 2.0 and after["rms_levels"] < 0.65
    assert after1["rms_db"] < 3.5 and after1["rms_levels"] < 0.9
    assert cal.gmap.source["calibrated_from"] == len(x) and cal.dropped == 0
    std, on_route = cal.std_db, near_route(prior, route, 0.06)  # measured: 0.84 on the route, 3.68 beyond 2 m,
    assert np.nanmax(std[on_route]) < 1.0                      # 4.00 (sigma_f) in the far corner
    assert np.nanmin(std[~near_route(prior, route, 2.0) & prior.free]) > 3.4
    assert std[prior.snap(-3.0, 5.0)[::-1]] > 3.95


def test_the_services_state_keeps_the_newest_measurements_and_drops_them_with_the_old_world(monkeypatch, tmp_path):
    from services.gainmap.__main__ import SceneMap

    monkeypatch.setenv("SCOTT_DT_CACHE", str(tmp_path))
    state = SceneMap("lab", "model", max_samples=50)
    prior = state.prior
    x, y = np.linspace(-2.5, 0.0, 80), np.full(80, -1.0)
    assert state.add(x[:30], y[:30], np.full(30, -90.0)) == 30
    assert state.add(x[30:], y[30:], np.full(50, -70.0)) == 50  # the newest 50 kept: the -90 dB batch is gone
    assert state.recalibrate() is True
    source = state.gmap.source
    assert source["calibrated_from"] == 50 and source["prior_version"] == prior.version
    assert source["backend"] == "sionna" and state.details()["measurements"] == 50
    assert state.gmap.gain_db[prior.snap(x[-1], -1.0)[::-1]] == pytest.approx(-70.0, abs=0.5)
    assert state.gmap.gain_db[prior.snap(x[0], -1.0)[::-1]] > -75.0  # no trace of -90 dB
    assert state.recalibrate() is False  # the same measurements: the same version
    assert state.update([(0, 2.0, 4.0, None)]) is True  # a new prior (the model's): measured the old world
    assert state.gmap is state.prior and state.prior.version != prior.version
    assert state.details()["measurements"] == 0 and np.all(state.cal.std_db[state.prior.free] == 4.0)
    state.add(x, y, np.full(80, -70.0))
    assert state.recalibrate() is True and state.reset() is True and state.gmap is state.prior


def test_the_uncertainty_is_drawn_blue_where_measured_and_red_where_only_the_prior_speaks():
    from common.render_frame import heatmap_frame
    from common.render_style import LEVEL_BGR
    from common.twin.figure import render_uncertainty

    prior = small_prior(ny=20, nx=30, r=0.25)
    x, y, z = samples_at_cells(prior, [(1, 1), (2, 1), (3, 1)], 3, np.random.default_rng(4))
    cal = calibrate(prior, x, y, z, correlation_m=0.5, sigma_db=4.0, noise_db=0.5)
    img = render_uncertainty(prior, cal.std_db, width=800, sigma_db=4.0)
    f = heatmap_frame(prior, 800, legend=False)
    def pixel(i, j):  # a third of a cell off its centre: off the axes' grid lines
        u, v = f.world_to_pixel(*(np.array(prior.point(i, j)) + prior.resolution / 3))
        return img[int(round(float(v))), int(round(float(u)))].tolist()

    assert cal.std_db[1, 2] < 0.4 and cal.std_db[19, 29] == 4.0
    assert pixel(2, 1) in LEVEL_BGR[9:].tolist() and pixel(29, 19) == LEVEL_BGR[0].tolist()
    assert img.shape[1] > 800 and pixel(4, 3) == [255, 255, 255]  # the obstacle at rows 3-4, column 4
    with pytest.raises(InputError, match="shape"):
        render_uncertainty(prior, cal.std_db[:3])


def test_with_the_robot_simulators_truth_shadowing_and_noise_the_drive_still_corrects_the_map():
    from common.twin.truth import RadioTruth, TruthParams

    lab = load_scene("lab")
    twin = dataclasses.replace(lab, access_points=lab.access_points + (AccessPoint("ap1", 2.9, -1.4, 2.5, 2.4, 20.0),))
    prior = compute_gainmap(twin, "model")
    truth = RadioTruth(twin, prior, TruthParams(shadowing_db=4.0, correlation_m=1.0, noise_db=1.0, seed=3,
                                                events=[{"ap": 1, "kind": "off", "at_s": 0.0}]))
    route = np.array([[-2.5, -1.0], [2.5, -1.0], [2.5, 4.5]])
    s = np.arange(0, 10.5, 0.03)
    x, y = np.interp(s, [0, 5, 10.5], route[:, 0]), np.interp(s, [0, 5, 10.5], route[:, 1])
    cal = calibrate(prior, x, y, truth.sample(x, y, 0.0))
    near = near_route(prior, route, 0.5)
    before, after = map_error(prior, truth.truth_map(0.0), near), map_error(cal.gmap, truth.truth_map(0.0), near)
    # measured: 13.95 dB / 5.99 levels -> 2.17 dB / 0.64 levels
    assert before["rms_db"] > 12.0 and after["rms_db"] < 0.2 * before["rms_db"]
    assert after["rms_levels"] < 0.2 * before["rms_levels"]
