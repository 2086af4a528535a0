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
