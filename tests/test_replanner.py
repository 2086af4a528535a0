"""The robot service's Replanner (services/robot/replan.py) with its planner, world and map faked: when a
map that switches an access point off makes it replan, and that it does so once per change."""

import types

import numpy as np

from common.gainmap import GainMap
from common.twin.replan import ReplanParams
from services.robot import replan as module


class Planner:
    """The planner key, faked: every plan finds no path (as at G = 0.7 once ap1 is off)."""
    def __init__(self):
        self.asked = []

    def plan(self, scene, start, goal, threshold, method, **kw):
        self.asked.append(kw)
        return {"state": "done", "job": f"j{len(self.asked)}", "result": {"path": None, "reason": "none meets G"}}


def system(monkeypatch, gmap):
    planner = Planner()
    monkeypatch.setattr(module.Client, "on", staticmethod(lambda *a, **k: planner))
    monkeypatch.setattr(module.threading, "Thread", lambda target, args, **k: types.SimpleNamespace(
        start=lambda: target(*args)))  # the replan runs at once, in the caller
    maps = types.SimpleNamespace(current=lambda: maps.gmap, gmap=gmap)
    service = types.SimpleNamespace(world=types.SimpleNamespace(gmap=gmap), maps=maps,
                                    args=types.SimpleNamespace(scene="s"),
                                    svc=types.SimpleNamespace(session=None, instance="1", key=None))
    # measurements along the row at the level the map promises: no shortfall, no broken promise
    samples = [(0.1 * k, float(k), 0.0, -50.0) for k in range(4)]
    mission = types.SimpleNamespace(t=3.0, samples=lambda: samples, truth=types.SimpleNamespace(
        norm={"db_min": -60.0, "db_max": -40.0}), params=types.SimpleNamespace(max_speed=0.3))
    path = [[float(k), 0.0] for k in range(6)]
    return planner, maps, mission, module.Replanner(service, "r1", mission, path, 0.5, ReplanParams())


def test_a_map_with_an_access_point_off_is_judged_at_once_and_once(monkeypatch):
    prior = GainMap(1.0, (0.0, 0.0), np.full((1, 6), 0.5), gain_db=np.full((1, 6), -50.0))
    planner, maps, mission, replanner = system(monkeypatch, prior)
    replanner.tick()
    assert replanner.records == []                      # the map as planned: nothing to do
    dark = GainMap(1.0, (0.0, 0.0), np.full((1, 6), 0.0), gain_db=np.full((1, 6), -120.0),
                   source={"access_points_off": ["ap1"]})
    maps.gmap, replanner.last_t = dark, mission.t - 0.5   # within min_interval_s (2 s) of the last replan
    replanner.tick()
    (record,) = replanner.records
    assert record["why"] == "map_changed" and record["access_points_off"] == ["ap1"]
    assert record["map_version"] == dark.version and planner.asked[0]["map_version"] == dark.version
    assert record["error"].startswith("no_path")
    mission.t += 0.5
    replanner.tick()                                    # failed, but the same world: wait min_interval_s
    assert len(replanner.records) == 1
    mission.t += 2.0
    replanner.tick()                                    # then the broken promise asks again
    assert len(replanner.records) == 2 and replanner.records[1]["why"] == "map_changed"
