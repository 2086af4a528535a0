"""The plan follows, on the real system (router and services through the launcher, scene lab-2ap): a drive of
DP-WA*'s path1 whose serving access point goes off a third of the way, replanning on the calibrated map: the
twin finds the access point off, the robot replans on that map version at once, and is told that no rest meets G."""

import threading

import numpy as np
import pytest

from client.zenoh_client import Client
from common import keys, schemas
from common.dtmap import default_gainmap
from common.evaluation.replan import SCENE, failure_truth, serving_ap
from common.scenarios import load_scenarios
from common.scenes import load_scene
from common.twin.replan import passed, surplus
from deploy.launcher import Launcher, free_port
from deploy.services import SERVICES

ONLY = {s.name: 0 for s in SERVICES} | {"gainmap": 1, "solver": 1, "planner": 1, "robot": 1}


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with Launcher(SCENE, f"tcp/127.0.0.1:{free_port()}", tmp_path_factory.mktemp("logs"), replicas=ONLY,
                  log=lambda m: None, state_dir=tmp_path_factory.mktemp("state")) as up, Client(up.connect) as c:
        yield c


def test_a_drive_whose_access_point_goes_off_replans_with_the_trips_surplus_and_puts_each_path(client):
    sc = load_scenarios()["path1"]
    route = client.plan(SCENE, sc.start, sc.goal, sc.threshold, "dpwastar")["result"]["path"]
    ap = serving_ap(load_scene(SCENE), route)
    assert ap == 1  # the lower-right access point serves the route along the south and east walls
    heard, lock = [], threading.Lock()

    def on_path(sample):
        with lock:
            heard.append(schemas.from_sample(sample))

    sub = client.session.declare_subscriber(keys.robot(SCENE, "r1", "path"), on_path)
    try:
        # paced to the wall clock: a replan's planning time is driving time, as on a robot (unpaced, the
        # simulator drove the whole path in 3 s of wall time, before any replan could come back)
        msg = client.drive(SCENE, "r1", route, threshold=sc.threshold, reset=True, truth=failure_truth(ap, 0),
                           params={"realtime": True}, replan={"window_m": 1.0})
    finally:
        sub.undeclare()
    drive = msg["result"]
    replans = drive["replans"]
    adopted = [r for r in replans if r["adopted_t"] is not None]
    assert adopted and all(r["why"] in ("map_changed", "shortfall") for r in replans), replans
    off = drive["measurements"]["truth"]["events"][0]["at_s"]
    # the twin learns that ap1 went off within a few batches, and the robot replans on that map at once
    after = next(r for r in replans if r["t"] >= off)
    assert after["why"] == "map_changed" and after["access_points_off"] == ["ap1"] and after["t"] - off < 3.0, after
    # planned on the map that called for it (map=V), even if the planner had not heard of it yet
    result = client.get_one(f"{keys.job(SCENE, after['job'], 'result')}?wait=8")
    assert result["result"]["map_version"] == after["map_version"]
    # at G = 0.7 no rest meets G once ap1 is off (benchmarks/results/replan.md): said, and the robot drives on
    assert result["result"]["path"] is None and after["error"].startswith("no_path: no new path"), after
    assert drive["reached"]
    with lock:
        whys = [(m["why"], m["replan"]) for m in heard]
    assert whys[0] == ("start", 0) and whys[1:] == [(r["why"], k + 1) for k, r in enumerate(replans)
                                                    if r["adopted_t"] is not None][:len(whys) - 1]
    first = next(m for m in heard if m["replan"] > 0)
    assert first["path"] == adopted[0]["path"] and first["surplus"] == adopted[0]["surplus"]
    # the surplus is what the waypoints passed up to the trigger give, at their measured levels
    prior, m = default_gainmap(SCENE), drive["measurements"]
    t = np.asarray(m["t"])
    for r in replans:
        upto = t <= r["t"] + 1e-9
        trip = passed(prior, np.asarray(m["x"])[upto], np.asarray(m["y"])[upto], np.asarray(m["gain_db"])[upto],
                      prior.normalization)
        assert len(trip) == r["waypoints"] and surplus(trip.levels, sc.threshold) == pytest.approx(r["surplus"])
    trip = drive["trip"]
    assert trip["waypoints"] > 50 and trip["threshold"] == sc.threshold and 0 < trip["experienced_gain"] < 1
    assert drive["paths"][0]["t"] == 0 and len(drive["paths"]) == 1 + len(adopted)
