"""The twin's access-point state from measurements (common/twin/aps.py), on the ap-failure scenario's truth."""

import numpy as np
import pytest

from common.dtmap import default_gainmap
from common.evaluation.replan import SCENE, failure_truth, serving_ap
from common.planners import PlanRequest, plan
from common.scenarios import load_scenarios
from common.scenes import load_scene
from common.twin import aps
from common.twin.truth import RadioTruth, TruthParams

SPEED, RATE, BATCH = 0.3, 10.0, 5   # m/s, samples per s, samples per batch: the robot's


@pytest.fixture(scope="module")
def drive():
    """DP-WA*'s path1 route in lab-2ap, driven at the robot's speed, sampled at its rate."""
    scene, prior, sc = load_scene(SCENE), default_gainmap(SCENE), load_scenarios()["path1"]
    route = np.asarray(plan(prior, "dpwastar", PlanRequest(sc.start, sc.goal, sc.threshold)).path)
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(route, axis=0).T))]
    t = np.arange(0.0, s[-1] / SPEED, 1 / RATE)
    x, y = (np.interp(t * SPEED, s, route[:, k]) for k in (0, 1))
    return scene, prior, serving_ap(scene, route), t, x, y


def states(scene, prior, t, x, y, z):
    """The twin's state after each batch, as the gain-map service judges it: [(t of the batch's end, state)]."""
    on, changes = (True,) * len(scene.access_points), []
    for b in range(BATCH, len(t) + 1, BATCH):
        new = aps.estimate(scene, prior, x[:b], y[:b], z[:b], on)
        if new != on:
            changes.append((float(t[b - 1]), new))
            on = new
    return changes


@pytest.mark.parametrize("seed", range(12))
def test_an_access_point_that_goes_off_is_found_within_a_few_batches_and_never_before(drive, seed):
    scene, prior, ap, t, x, y = drive
    truth = RadioTruth(scene, prior, TruthParams.from_dict(failure_truth(ap, seed)).resolved(t[-1]))
    off_at = truth.times[0]
    z = np.array([truth.sample(*p) for p in zip(x, y, t)])
    changes = states(scene, prior, t, x, y, z)
    assert changes, "the failure was never found"
    (when, state), rest = changes[0], changes[1:]
    assert state == tuple(k != ap for k in range(len(scene.access_points)))
    assert off_at < when <= off_at + 2.5, (off_at, when)   # 4 dB shadowing: within five batches
    assert rest == [], "the state wandered after the failure"


def test_shadowing_alone_never_switches_an_access_point_off(drive):
    scene, prior, ap, t, x, y = drive
    for seed in range(8):
        truth = RadioTruth(scene, prior, TruthParams(shadowing_db=4.0, correlation_m=1.0, noise_db=1.0, seed=seed))
        z = np.array([truth.sample(*p) for p in zip(x, y, t)])
        assert states(scene, prior, t, x, y, z) == [], seed


def test_an_access_point_back_on_is_found_too(drive):
    scene, prior, ap, t, x, y = drive
    truth = RadioTruth(scene, prior, TruthParams(noise_db=1.0, seed=3))   # all on, the twin thinks ap off
    z = np.array([truth.sample(*p) for p in zip(x, y, t)])
    believed_off = tuple(k != ap for k in range(len(scene.access_points)))
    drop = prior.gain_db - aps.predicted_db(scene, prior, believed_off)
    i, j = (np.round((v - o) / prior.resolution).astype(int) for v, o in zip((x, y), prior.origin))
    b = int(np.nanargmax(drop[j, i])) + 1   # the batch ending where the access point matters most
    assert aps.estimate(scene, prior, x[:b], y[:b], z[:b], believed_off) == (True,) * len(scene.access_points)
    assert aps.estimate(scene, prior, x[:b], y[:b], z[:b] - 10.0, believed_off) == believed_off  # 10 dB: not yet
