"""The twin learns on the real system: the gain-map service (through the launcher, with its router) fuses a
robot's measurement batch into a new map version, serves its uncertainty, survives bad batches, resets."""

import numpy as np
import pytest

from client.zenoh_client import Client
from common import keys, schemas
from common.dtmap import default_gainmap
from common.twin.calibrate import reset_msg, uncertainty_from_msg
from deploy.launcher import Launcher, free_port
from deploy.services import SERVICES
from tests.e2e.conftest import wait_for
from transport.session import put_msg

ONLY_GAINMAP = {s.name: 0 for s in SERVICES} | {"gainmap": 1}
MAP, CONFIG, GAIN = keys.gainmap("lab"), keys.scene_config("lab"), keys.robot("lab", "r1", "gain")


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with Launcher("lab", f"tcp/127.0.0.1:{free_port()}", tmp_path_factory.mktemp("logs"), replicas=ONLY_GAINMAP,
                  log=lambda m: None, state_dir=tmp_path_factory.mktemp("state")) as up, Client(up.connect) as c:
        yield c


def current(client):
    return schemas.gainmap_from_msg(client.get_one(MAP))


def test_a_batch_makes_a_calibrated_version_with_its_uncertainty_and_a_reset_restores_the_prior(client):
    prior = default_gainmap("lab")
    assert current(client).version == prior.version
    x, y = np.linspace(-2.5, 0.5, 100), np.full(100, -1.0)
    put_msg(client.session, GAIN, schemas.measurements_msg("r1", "d1", np.arange(100) * 0.1, x, y, [-75.0] * 100))
    wait_for(lambda: (current(client).source or {}).get("calibrated_from") == 100, 20, "a calibrated map", 0.2)
    gmap = current(client)
    assert gmap.version != prior.version and gmap.source["prior_version"] == prior.version
    assert gmap.source["backend"] == "sionna" and gmap.normalization == prior.normalization
    i, j = prior.snap(-1.0, -1.0)
    assert gmap.gain_db[j, i] == pytest.approx(-75.0, abs=0.5) and gmap.level[j, i] == 0
    std = uncertainty_from_msg(client.get_one(f"{MAP}?uncertainty"), max_cells=prior.gain.size)
    assert std["version"] == gmap.version and std["samples"] == 100
    far = prior.snap(2.5, 5.0)
    assert std["std_db"][j, i] < 0.7 and std["std_db"][far[1], far[0]] == pytest.approx(4.0, abs=0.02)
    assert schemas.gainmap_from_msg(client.get_one(f"{MAP}?prior")).version == prior.version

    for bad in ({"v": 1, "kind": "measurements", "robot": "r1", "t": [0], "x": [0], "y": [0], "gain_db": [1e9]},
                {"v": 1, "kind": "pose"}):
        put_msg(client.session, GAIN, bad)
    client.session.put(GAIN, b"\xc1 not msgpack", encoding=schemas.MSGPACK)
    wait_for(lambda: client.get_one(keys.health("gainmap", "gainmap-1"))["details"].get("refused", {})
             .get("a measurement batch") == 3, 10, "three bad batches refused", 0.2)
    assert current(client).version == gmap.version  # still up, still the calibrated map

    put_msg(client.session, CONFIG, reset_msg())
    wait_for(lambda: current(client).version == prior.version, 20, "the prior back after a reset", 0.2)
    assert current(client).source == prior.source
    assert client.get_one(keys.health("gainmap", "gainmap-1"))["details"]["measurements"] == 0


@pytest.fixture(scope="module")
def client_2ap(tmp_path_factory):
    with Launcher("lab-2ap", f"tcp/127.0.0.1:{free_port()}", tmp_path_factory.mktemp("logs"),
                  replicas=ONLY_GAINMAP, log=lambda m: None, state_dir=tmp_path_factory.mktemp("state")) as up, \
            Client(up.connect) as c:
        yield c


def test_readings_of_an_access_point_gone_dark_switch_it_off_in_the_twin_everywhere(client_2ap):
    """Not only near the readings (the kriging's reach): the whole map loses the access point, the readings
    before the change are dropped, and health names it; a reset believes every access point on again."""
    from common.scenes import load_scene
    from common.twin.aps import predicted_db
    prior, scene = default_gainmap("lab-2ap"), load_scene("lab-2ap")
    the_map = lambda: schemas.gainmap_from_msg(client_2ap.get_one(keys.gainmap("lab-2ap")))
    gain = keys.robot("lab-2ap", "r1", "gain")
    off = predicted_db(scene, prior, (True, False))
    j, i = np.unravel_index(np.nanargmax(prior.gain_db - off), off.shape)   # where ap1 serves most
    x, y = prior.point(i, j)
    put_msg(client_2ap.session, gain, schemas.measurements_msg("r1", "d1", np.arange(5) * 0.1, [x] * 5, [y] * 5,
                                                               prior.gain_db[j, i] + np.zeros(5)))
    wait_for(lambda: (the_map().source or {}).get("calibrated_from") == 5, 20, "a map calibrated with ap1 on", 0.2)
    put_msg(client_2ap.session, gain, schemas.measurements_msg("r1", "d1", 0.5 + np.arange(5) * 0.1, [x] * 5, [y] * 5,
                                                               off[j, i] + np.zeros(5)))
    wait_for(lambda: (the_map().source or {}).get("access_points_off") == ["ap1"], 20, "ap1 off in the twin", 0.2)
    gmap = the_map()
    assert gmap.source["calibrated_from"] == 3 and gmap.source["prior_version"] == prior.version  # the newest 3
    free = np.isfinite(gmap.gain_db)   # the readings are the model's exactly: the kriging adds nothing anywhere
    assert free.sum() > 3000 and np.allclose(gmap.gain_db[free], off[free], atol=1e-6)
    assert (gmap.level < prior.level)[free].sum() > 1000   # the map went dark where ap1 served, not only here
    health = client_2ap.get_one(keys.health("gainmap", "gainmap-1"))["details"]
    assert health["access_points_off"] == ["ap1"]
    put_msg(client_2ap.session, keys.scene_config("lab-2ap"), reset_msg())
    wait_for(lambda: the_map().version == prior.version, 20, "the prior back after a reset", 0.2)
    assert client_2ap.get_one(keys.health("gainmap", "gainmap-1"))["details"]["access_points_off"] == []
