"""The robot simulator's radio truth (common/twin/truth.py): the prior changed by events, shadowing, noise."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common.dtmap import compute_gainmap, default_gainmap
from common.errors import InputError
from common.gainmap import GainMap
from common.scenes import AccessPoint, load_scene
from common.twin.truth import FLOOR_DB, Event, RadioTruth, TruthParams, shadowing_field


@pytest.fixture(scope="module")
def lab():
    return load_scene("lab")


@pytest.fixture(scope="module")
def prior():
    return default_gainmap("lab")  # Sionna RT's: the truth's changes come from the model all the same


@pytest.fixture(scope="module")
def two_aps(lab):
    """The lab with a second access point in its lower right, and the model's map of it."""
    scene = dataclasses.replace(lab, access_points=lab.access_points + (AccessPoint("ap1", 2.5, -1.5, 2.5, 2.4, 20.0),))
    return scene, compute_gainmap(scene, "model")


def near(gmap: GainMap, x: float, y: float, radius: float) -> np.ndarray:
    """The free waypoints within radius of (x, y)."""
    ny, nx = gmap.shape
    X, Y = np.meshgrid(gmap.origin[0] + np.arange(nx) * gmap.resolution, gmap.origin[1] + np.arange(ny) * gmap.resolution)
    return gmap.free & (np.hypot(X - x, Y - y) <= radius)


def lag_correlation(field: np.ndarray, lag: int) -> float:
    a, b = field[:, :-lag].ravel(), field[:, lag:].ravel()
    return float(np.corrcoef(a, b)[0, 1])


# -- no change: the prior ---------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["sionna", "model"])
def test_without_events_or_shadowing_the_truth_is_the_prior_cell_for_cell(lab, prior, backend):
    gmap = prior if backend == "sionna" else compute_gainmap(lab, "model")
    truth = RadioTruth(lab, gmap, TruthParams())
    for t in (0.0, 3.0, 1e4):
        np.testing.assert_array_equal(truth.truth_db(t), gmap.gain_db)  # NaN where the map has obstacles
    assert truth.truth_map(1.0).version == gmap.version
    free = np.argwhere(gmap.free)[::97]
    xy = gmap.position(free[:, 1], free[:, 0])
    assert truth.sample(xy[:, 0], xy[:, 1], 2.0) == pytest.approx(gmap.gain_db[free[:, 0], free[:, 1]], abs=1e-9)


# -- events -----------------------------------------------------------------------------------

def test_an_access_point_switched_off_lowers_the_gain_near_it_and_not_near_the_other(lab, two_aps):
    scene, gmap = two_aps
    truth = RadioTruth(scene, gmap, TruthParams(events=[{"ap": 1, "kind": "off", "at_s": 2.0}]))
    before, after = truth.truth_db(1.999), truth.truth_db(2.0)
    np.testing.assert_array_equal(before, gmap.gain_db)
    drop = before - after
    by_ap1, by_ap0 = near(gmap, 2.5, -1.5, 1.0), near(gmap, -2.9, 4.9, 1.5)
    assert drop[by_ap1].min() > 15.0                       # ap0 is 8 m away behind walls there
    assert np.all(drop[by_ap0] == 0.0)                     # ap0 served these before and after
    assert np.nanmin(drop) >= 0.0 and np.nanmax(drop) > 20
    # with the model as the prior, the truth is exactly the model's map of the lab without ap1
    np.testing.assert_allclose(after[gmap.free], compute_gainmap(lab, "model").gain_db[gmap.free], atol=1e-9)
    assert [a["name"] for a in truth.truth_map(2.0).access_points] == ["ap0"]
    assert [a["name"] for a in truth.truth_map(0.0).access_points] == ["ap0", "ap1"]


def test_the_only_access_point_off_leaves_the_receiver_at_its_noise_floor(lab, prior):
    truth = RadioTruth(lab, prior, TruthParams(events=[{"ap": 0, "kind": "off", "at_s": 0.0}]))
    assert np.all(truth.truth_db(0.0)[prior.free] == FLOOR_DB)
    assert np.all(np.isnan(truth.truth_db(0.0)[~prior.free]))


def test_a_moved_access_point_changes_the_prior_by_the_models_difference(lab, prior):
    params = TruthParams(events=[{"ap": 0, "kind": "move", "at_s": 1.0, "to": [2.5, 4.5]}])
    model, moved = compute_gainmap(lab, "model"), compute_gainmap(lab.move_access_point(0, 2.5, 4.5), "model")
    np.testing.assert_allclose(RadioTruth(lab, model, params).truth_db(1.0)[model.free], moved.gain_db[model.free],
                               atol=1e-9)
    change = RadioTruth(lab, prior, params).truth_db(1.0) - prior.gain_db
    np.testing.assert_allclose(change[prior.free], (moved.gain_db - model.gain_db)[prior.free], atol=1e-9)
    assert np.nanmax(change) > 10 and np.nanmin(change) < -10  # it is near the window now, far from the corner


def test_a_power_change_shifts_a_single_access_points_map_by_exactly_that(lab, prior):
    truth = RadioTruth(lab, prior, TruthParams(events=[{"ap": 0, "kind": "power", "at_s": 0.5, "delta_db": 6.0}]))
    np.testing.assert_allclose(truth.truth_db(0.5)[prior.free], prior.gain_db[prior.free] + 6.0, atol=1e-9)
    lifted = truth.truth_map(0.5)
    assert lifted.normalization == prior.normalization     # the prior's scale: levels compare
    assert np.all(lifted.level[prior.free] >= prior.level[prior.free]) and lifted.level.sum() > prior.level.sum()
    assert lifted.source["kind"] == "truth" and lifted.source["prior"] == prior.version
    assert lifted.source["params"]["events"][0]["delta_db"] == 6.0


def test_events_switch_in_at_their_time_in_order(two_aps):
    scene, gmap = two_aps
    truth = RadioTruth(scene, gmap, TruthParams(events=[{"ap": 1, "kind": "off", "at_s": 5.0},
                                                        {"ap": 1, "kind": "power", "at_s": 2.0, "delta_db": -10.0}]))
    cell = tuple(np.argwhere(near(gmap, 2.5, -1.5, 0.5))[0])
    values = [truth.truth_db(t)[cell] for t in (0.0, 1.99, 2.0, 4.99, 5.0, 60.0)]
    assert values[0] == values[1] == gmap.gain_db[cell]
    assert values[2] == values[3] == pytest.approx(gmap.gain_db[cell] - 10.0, abs=1e-9)  # ap1 still serves it
    assert values[4] == values[5] < values[3] - 10
    assert truth.times == [2.0, 5.0]


def test_at_fraction_resolves_against_the_drive_time_and_must_be_resolved(lab, prior):
    params = TruthParams(events=[{"ap": 0, "kind": "off", "at_fraction": 0.25}, {"ap": 0, "kind": "power",
                                                                                   "at_s": 1.0, "delta_db": 3}])
    assert [e.at_s for e in params.resolved(8.0).events] == [2.0, 1.0]
    assert params.resolved(8.0).events[0].at_fraction is None
    with pytest.raises(InputError, match="truth event 0: resolve its at_fraction"):
        RadioTruth(lab, prior, params)


# -- shadowing and noise ----------------------------------------------------------------------

def test_the_shadowing_field_has_the_requested_std_and_correlation_length():
    r, L, sigma = 0.05, 1.0, 4.0
    field = shadowing_field((600, 600), r, sigma, L, seed=7)  # 30 m x 30 m: ~900 correlation areas
    assert field.std() == pytest.approx(sigma, rel=0.08)
    assert abs(field.mean()) < 0.3
    lag = round(L / r)
    assert lag_correlation(field, lag // 2) == pytest.approx(np.exp(-0.25), abs=0.06)
    assert lag_correlation(field, lag) == pytest.approx(np.exp(-1.0), abs=0.06)   # well below 1 at lag L
    assert abs(lag_correlation(field, 4 * lag)) < 0.06                            # none left at 4 L
    short = shadowing_field((600, 600), r, sigma, 0.25, seed=7)
    assert lag_correlation(short, lag) < 0.05                                     # the length is what was asked


def test_shadowing_is_seeded_stays_off_obstacles_and_is_the_same_at_every_time(lab, prior):
    def shadow(seed, events=()):
        truth = RadioTruth(lab, prior, TruthParams(shadowing_db=3.0, correlation_m=0.5, seed=seed, events=events))
        return truth, truth.truth_db(0.0) - prior.gain_db

    _, a = shadow(1)
    _, b = shadow(1)
    _, c = shadow(2)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.isnan(a[~prior.free])) and np.all(np.isfinite(a[prior.free]))
    assert np.abs(a - c)[prior.free].mean() > 1.0
    assert 2.0 < a[prior.free].std() < 4.0                 # 7 m x 7.5 m holds few 0.5 m correlation areas
    truth, d = shadow(1, [{"ap": 0, "kind": "power", "at_s": 1.0, "delta_db": -5.0}])
    np.testing.assert_array_equal(d, a)                    # the same field under the events
    np.testing.assert_allclose((truth.truth_db(1.0) - truth.truth_db(0.0))[prior.free], -5.0, atol=1e-9)


def test_measurement_noise_has_the_requested_std_and_is_seeded(lab, prior):
    j, i = np.argwhere(prior.free)[500]
    x, y = prior.point(i, j)
    truth = RadioTruth(lab, prior, TruthParams(noise_db=2.0, seed=3))
    readings = truth.sample(np.full(4000, x), np.full(4000, y), 0.0)
    assert readings.std() == pytest.approx(2.0, rel=0.05)
    assert readings.mean() == pytest.approx(prior.gain_db[j, i], abs=0.1)
    again = RadioTruth(lab, prior, TruthParams(noise_db=2.0, seed=3)).sample(np.full(4000, x), np.full(4000, y), 0.0)
    np.testing.assert_array_equal(readings, again)
    rng = np.random.default_rng(0)
    assert truth.sample(x, y, 0.0, np.random.default_rng(0)) == prior.gain_db[j, i] + 2.0 * rng.normal()


# -- reading the grid -------------------------------------------------------------------------

def test_a_sample_is_bilinear_over_the_free_waypoints_around_it(lab, prior):
    truth = RadioTruth(lab, prior)
    db, r = prior.gain_db, prior.resolution
    j, i = next((j, i) for j, i in np.argwhere(prior.free) if prior.free[j:j + 2, i:i + 2].all() and j + 1 < 69)
    x, y = prior.point(i, j)
    assert truth.sample(x + r / 2, y, 0.0) == pytest.approx((db[j, i] + db[j, i + 1]) / 2, abs=1e-9)
    assert truth.sample(x + r / 4, y + r / 2, 0.0) == pytest.approx(
        0.375 * (db[j, i] + db[j + 1, i]) + 0.125 * (db[j, i + 1] + db[j + 1, i + 1]), abs=1e-9)
    # next to an obstacle, only the free neighbours count
    jb, ib = next((j, i) for j, i in np.argwhere(~prior.free)
                  if 0 < i < 63 and prior.free[j, i - 1] and not prior.free[j, i])
    xb, yb = prior.point(ib - 1, jb)
    assert truth.sample(xb + 0.9 * r, yb, 0.0) == pytest.approx(db[jb, ib - 1], abs=1e-9)
    # deep inside a box, the nearest free waypoint
    inner = next((j, i) for j, i in np.argwhere(~prior.free) if (~prior.free[j - 1:j + 2, i - 1:i + 2]).all())
    value = truth.sample(*prior.point(inner[1], inner[0]), 0.0)
    assert np.isfinite(value) and value in db[prior.free]


# -- refusals ---------------------------------------------------------------------------------

@pytest.mark.parametrize("event, words", [
    ({"ap": 0, "kind": "explode", "at_s": 1}, "'kind' must be one of off, move, power"),
    ({"ap": -1, "kind": "off", "at_s": 1}, "'ap' must be an access point's index"),
    ({"ap": True, "kind": "off", "at_s": 1}, "'ap' must be"),
    ({"ap": 0, "kind": "off"}, "exactly one of 'at_s'"),
    ({"ap": 0, "kind": "off", "at_s": 1, "at_fraction": 0.5}, "exactly one of 'at_s'"),
    ({"ap": 0, "kind": "off", "at_fraction": 1.5}, "'at_fraction' must be a number in [0, 1]"),
    ({"ap": 0, "kind": "off", "at_s": float("nan")}, "'at_s' must be a number"),
    ({"ap": 0, "kind": "move", "at_s": 1}, "a move event needs 'to'"),
    ({"ap": 0, "kind": "move", "at_s": 1, "to": [1, "x"]}, "a move event needs 'to'"),
    ({"ap": 0, "kind": "power", "at_s": 1, "delta_db": 1e9}, "'delta_db' must be a number in [-60, 60]"),
    ({"ap": 0, "kind": "off", "at_s": 1, "delta_db": 3}, "'delta_db' belongs to a power event"),
    ({"ap": 0, "kind": "off", "at_s": 1, "when": 3}, "unknown field(s) when"),
    ("off", "an event is a mapping"),
])
def test_a_bad_event_is_refused_naming_it_and_its_field(event, words):
    with pytest.raises(InputError) as e:
        TruthParams.from_dict({"events": [{"ap": 0, "kind": "off", "at_s": 0}, event]})
    assert e.value.code == "bad_param" and e.value.message.startswith("truth event 1: ") and words in e.value.message


@pytest.mark.parametrize("truth, words", [
    ({"noise_db": -1}, "truth parameter 'noise_db' must be a number in [0, 20] (dB)"),
    ({"shadowing_db": "3"}, "truth parameter 'shadowing_db' must be a number"),
    ({"seed": 1.5}, "truth parameter 'seed' must be a whole number"),
    ({"noise": 1}, "unknown truth parameter(s) noise (known: shadowing_db, correlation_m, noise_db, seed, events)"),
    ({"events": {"ap": 0}}, "truth parameter 'events' must be a list"),
    ({"events": [{"ap": 0, "kind": "off", "at_s": k} for k in range(17)]}, "at most 16 events"),
    ([1, 2], "the truth must be a mapping"),
])
def test_bad_truth_parameters_are_refused_naming_them(truth, words):
    with pytest.raises(InputError) as e:
        TruthParams.from_dict(truth)
    assert e.value.code == "bad_param" and words in e.value.message


def test_events_the_scene_cannot_hold_are_refused_by_the_truth(lab, prior):
    with pytest.raises(InputError, match="truth event 0: scene 'lab' has no access point 3 \\(it has 1\\)"):
        RadioTruth(lab, prior, TruthParams(events=[{"ap": 3, "kind": "off", "at_s": 0}]))
    with pytest.raises(InputError, match="truth event 0: access point 'ap0' is inside box 'wall-segment'") as e:
        RadioTruth(lab, prior, TruthParams(events=[{"ap": 0, "kind": "move", "at_s": 0, "to": [-1.5, 3.3]}]))
    assert e.value.code == "bad_param"
    with pytest.raises(InputError, match="has no gain_db"):
        RadioTruth(lab, prior.replace(gain_db=None))
    with pytest.raises(InputError) as e:
        RadioTruth(load_scene("floor"), prior)
    assert e.value.code == "map_mismatch"


def test_params_and_events_round_trip_through_their_mappings():
    raw = {"shadowing_db": 2.0, "correlation_m": 0.8, "noise_db": 1.0, "seed": 5,
           "events": [{"ap": 0, "kind": "move", "at_fraction": 0.5, "to": [1.0, 2.0]},
                      {"ap": 0, "kind": "power", "at_s": 3.0, "delta_db": -4.0}]}
    params = TruthParams.from_dict(raw)
    assert params.to_dict() == raw
    assert TruthParams(events=params.events) == TruthParams(events=raw["events"])
    assert isinstance(params.events[0], Event) and params.events[0].to == (1.0, 2.0)
    assert TruthParams.from_dict(None) == TruthParams.from_dict({}) == TruthParams()
