"""The robot simulator's core (common/robot): driving the paper's DP-WA* paths, collisions,
odometry noise, determinism, several robots, refusals, cancel, messages, the figure."""

from __future__ import annotations

import dataclasses
import json
import math
import threading

import numpy as np
import pybullet as pb
import pytest
from scipy.interpolate import RegularGridInterpolator

import common.render_frame
import common.robot
from common import schemas
from common.dtmap import default_gainmap
from common.errors import InputError
from common.gainmap import GainMap
from common.planners import PlanRequest, plan
from common.robot import GEOMETRY, RobotParams, World, drive, render_drive
from common.robot import body, world
from common.robot.body import load_body
from common.robot.mission import MEASURE_BATCH
from common.robot.result import MAX_MEASUREMENTS, gains_at, measurement_record
from common.ros import convert
from common.scenarios import PAPER_SCENARIOS
from common.scenes import load_scene
from common.twin.truth import FLOOR_DB, TruthParams

GOAL_TOLERANCE = RobotParams().goal_tolerance  # 0.05 m: "reached" means the TRUE pose ended this close
NOISELESS_RMS, NOISELESS_MAX = 0.01, 0.03     # tracking-error bounds without odometry noise [m]


@pytest.fixture(scope="module")
def scene():
    return load_scene("lab")


@pytest.fixture(scope="module")
def gmap():
    return default_gainmap("lab")


@pytest.fixture(scope="module")
def planned(gmap):
    """DP-WA* paths of the paper's path1 and path3 (path3 takes seconds: once per module)."""
    out = {}
    for name in ("path1", "path3"):
        s = PAPER_SCENARIOS[name]
        r = plan(gmap, "dpwastar", PlanRequest(s.start, s.goal, s.threshold))
        assert r.feasible
        out[name] = (r.path, s.threshold, r.avg_gain)
    return out


@pytest.fixture(scope="module")
def driven(scene, gmap, planned):
    """Both paths driven at default settings."""
    return {name: drive(scene, gmap, path, threshold=G) for name, (path, G, _) in planned.items()}


def short_path(planned, n=15):
    return planned["path1"][0][:n]


# -- the paper's paths --------------------------------------------------------------

@pytest.mark.parametrize("name", ["path1", "path3"])
def test_dpwastar_paths_are_driven_to_the_goal_without_collision(driven, planned, name):
    r = driven[name]
    assert r.reached and r.reason == ""
    assert r.final_error <= GOAL_TOLERANCE
    assert r.collision_count == 0 and r.collisions == []
    assert r.min_clearance > 0.005                      # the body never came within 5 mm of a box or wall
    assert r.driven_length == pytest.approx(r.planned_length, rel=0.03)
    assert r.planned_gain == pytest.approx(planned[name][2], abs=1e-6)  # the planners' own average
    assert r.threshold == planned[name][1]
    json.dumps(r.to_dict())                              # plain JSON types only


@pytest.mark.parametrize("name", ["path1", "path3"])
def test_without_odometry_noise_the_tracking_error_is_small(driven, name):
    r = driven[name]
    assert r.params["odom_noise"] == 0 and r.params["odom_drift"] == 0
    assert r.tracking_error_rms < NOISELESS_RMS
    assert r.tracking_error_max < NOISELESS_MAX


def test_noise_makes_the_robot_deviate_and_the_gain_is_read_where_it_went(scene, gmap, planned, driven):
    path, G, _ = planned["path1"]
    noisy = drive(scene, gmap, path, RobotParams(odom_noise=0.003, localization_hz=0), threshold=G)
    clean = driven["path1"]
    assert noisy.tracking_error_rms > 10 * clean.tracking_error_rms
    # pose_hz = GAIN_HZ = 10: the same instants (the trajectory also ends with the final pose, off that clock)
    at = {t for t, _ in noisy.gain_samples}
    true_xy = np.array([row[1:3] for row in noisy.trajectory if row[0] in at])
    est_xy = np.array([row[1:3] for row in noisy.estimated if row[0] in at])
    assert len(true_xy) == len(est_xy) == len(noisy.gain_samples)
    g_true, g_est = gains_at(gmap, true_xy), gains_at(gmap, est_xy)
    assert [g for _, g in noisy.gain_samples] == pytest.approx(g_true.tolist())
    assert noisy.experienced_gain == pytest.approx(g_true.mean(), abs=1e-6)
    # the estimate believed it followed the plan (its gains match the plan's), the true pose did not
    assert abs(g_est.mean() - clean.experienced_gain) < 0.05
    assert noisy.experienced_gain < g_est.mean() - 0.1
    assert noisy.experienced_gain < G <= noisy.planned_gain


# -- collisions -----------------------------------------------------------------------

def test_a_path_into_a_table_is_refused_and_driven_unchecked_reports_the_hit(scene, gmap):
    into_table = [[-0.7, 0.8], [-0.7, 0.0]]            # table-1 spans y in [-0.3, 0.4]
    with pytest.raises(InputError) as e:
        drive(scene, gmap, into_table)
    assert e.value.code == "path_in_obstacle"
    r = drive(scene, gmap, into_table, RobotParams(stop_on_collision=True), validate=False)
    assert not r.reached and r.reason == "collision"
    (hit,) = r.collisions
    assert hit["with"] == "table-1"
    assert hit["x"] == pytest.approx(-0.7, abs=0.01) and hit["y"] == pytest.approx(0.4, abs=0.005)
    assert r.min_clearance < 0.001


def test_pushing_against_a_wall_is_one_collision_until_the_time_limit(scene, gmap):
    r = drive(scene, gmap, [[-0.7, 0.8], [-0.7, 0.0]], RobotParams(time_limit=4.0), validate=False)
    assert r.reason == "time_limit" and not r.reached
    assert [c["with"] for c in r.collisions] == ["table-1"]
    assert r.sim_time_s == pytest.approx(4.0, abs=0.02)


def test_a_robot_standing_on_a_legal_path_is_hit(scene, gmap):
    with World(scene, gmap) as w:
        w.add_robot("parked", -2.255, -0.3)
        w.add_robot("mover", -2.255, -0.9, math.pi / 2)
        m = w.start("mover", [[-2.255, -0.9], [-2.255, 0.3]], RobotParams(stop_on_collision=True))
        w.run()
    assert m.result.reason == "collision"
    assert m.result.collisions[0]["with"] == "robot:parked"
    assert m.result.collisions[0]["y"] == pytest.approx(-0.3 - GEOMETRY.body_radius, abs=0.005)


# -- determinism, several robots, threads ------------------------------------------------

def test_same_seed_same_trajectory_other_seed_another(scene, gmap, planned):
    path = short_path(planned)
    noisy = dict(odom_noise=0.002, odom_drift=0.01)
    a, b = (drive(scene, gmap, path, RobotParams(seed=7, **noisy)) for _ in range(2))
    c = drive(scene, gmap, path, RobotParams(seed=8, **noisy))
    assert a.trajectory == b.trajectory and a.estimated == b.estimated and a.collisions == b.collisions
    assert a.trajectory != c.trajectory


def test_two_robots_in_one_world_both_reach_their_goals(scene, gmap, planned):
    results = {}
    with World(scene, gmap) as w:
        for name, (path, G, _) in planned.items():
            (x0, y0), (x1, y1) = path[0], path[1]
            w.add_robot(name, x0, y0, math.atan2(y1 - y0, x1 - x0))
            results[name] = w.start(name, path, threshold=G)
        w.run()
        assert not w.active
    for m in results.values():
        assert m.result.reached and m.result.collision_count == 0
        assert m.result.final_error <= GOAL_TOLERANCE


def test_cancel_from_another_thread_ends_the_mission(scene, gmap, planned):
    path = planned["path1"][0]
    with World(scene, gmap) as w:
        w.add_robot("r", *path[0], math.pi / 4)
        seen = threading.Event()

        def emit(part, msg):
            if part == "pose" and msg["t"] >= 1.0:
                seen.set()
        m = w.start("r", path, emit=emit)
        stepper = threading.Thread(target=w.run)
        stepper.start()
        assert seen.wait(30)
        m.cancel()
        stepper.join(30)
        assert m.wait(0) is m.result and m.done and not w.active
        pose = w.pose("r")
        assert not w.step() and w.pose("r") == pose   # nothing runs any more
    assert not m.result.reached and m.result.reason == "cancelled"
    assert 1.0 <= m.result.sim_time_s < 30.0         # path1 takes 33 s


def test_should_stop_is_polled_each_period(scene, gmap, planned):
    clock = {"n": 0}

    def should_stop():
        clock["n"] += 1
        return clock["n"] > 30
    r = drive(scene, gmap, planned["path1"][0], should_stop=should_stop)
    assert r.reason == "stopped" and r.sim_time_s == pytest.approx(30 / 60, abs=1e-6)


# -- messages --------------------------------------------------------------------------

def test_pose_progress_and_result_messages(scene, gmap, planned):
    got = {"pose": [], "progress": [], "result": [], "scan": [], "gain": []}
    r = drive(scene, gmap, short_path(planned), RobotParams(lidar=True, lidar_beams=8),
              emit=lambda part, msg: got[part].append(msg))
    poses = got["pose"]
    assert set(poses[0]) >= {"t", "x", "y", "yaw", "est_x", "est_y", "est_yaw", "v", "w", "gain"}
    assert np.diff([p["t"] for p in poses]).max() <= 0.1 + 1e-6   # >= 10 Hz of simulated time
    assert max(p["v"] for p in poses) == pytest.approx(RobotParams().max_speed, rel=0.1)
    fractions = [p["fraction"] for p in got["progress"]]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0, abs=0.01)
    assert got["result"] == [r.to_dict()]
    assert len(got["scan"]) == len(poses) - 1 and {len(s["ranges"]) for s in got["scan"]} == {8}  # the last: at rest


@pytest.mark.parametrize("end", ["", "cancelled", "time_limit"], ids=["reached", "cancelled", "failed"])
def test_a_drive_ends_with_a_pose_at_rest_whose_odometry_has_zero_twist(scene, gmap, planned, end):
    got = []

    def emit(part, msg):
        got.append((part, msg))
        if end == "cancelled" and part == "pose" and msg["t"] >= 1.0:
            mission.cancel()
    path = short_path(planned) if end == "" else planned["path1"][0]
    with World(scene, gmap) as w:
        w.add_robot("r", *path[0], math.pi / 4)
        mission = w.start("r", path, RobotParams(time_limit=2.0 if end == "time_limit" else 300.0), emit=emit)
        w.run()
        stands = w.pose("r")
        assert not w.step() and w.pose("r") == stands
    r = mission.result
    (result, _), (part, last) = got[-2:]
    assert r.reason == end and (result, part) == ("result", "pose")
    assert max(m["v"] for p, m in got if p == "pose") > 0.2 and (last["v"], last["w"]) == (0.0, 0.0)
    assert [last["t"], last["x"], last["y"], last["yaw"]] == pytest.approx(r.trajectory[-1], abs=1e-5)
    assert (last["x"], last["y"], last["yaw"]) == pytest.approx(stands, abs=1e-3)  # where it stands (to 1 mm)
    odom = convert.odometry(schemas.pose(last), child_frame="r/base_link", t=r.sim_time_s)
    twist = odom.twist.twist
    assert (twist.linear.x, twist.linear.y, twist.angular.z) == (0.0, 0.0, 0.0)
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (last["x"], last["y"])


def test_lidar_ranges_match_the_walls(scene, gmap):
    with World(scene, gmap) as w:
        w.add_robot("r", -2.475, -1.0, 0.0)
        ranges = body.lidar_scan(w._client, -2.475, -1.0, 0.0, 4, 4.0, GEOMETRY.body_radius + 0.002)
    # east: nothing within 4 m along y = -1; north: cupboards-door from y = 0.4; west: the room's
    # wall at x = -3.5; south: the room's wall at y = -2
    assert ranges[1:].round(3).tolist() == [1.4, 1.025, 1.0]
    assert ranges[0] == pytest.approx(4.0)


# -- refusals before anything moves ---------------------------------------------------------

@pytest.mark.parametrize("path, code", [
    ([], "empty_path"),
    ([[0.0, 0.0, 1.0]], "bad_path"),
    ([[-2.475, -1.0], [9.0, -1.0]], "off_map"),
    ([[-2.475, -1.0], [-0.7, 0.0]], "path_in_obstacle"),                 # a waypoint in table-1
    ([[-1.6, -0.6], [-1.6, 0.0], [0.2, 0.6]], "path_in_obstacle"),      # a segment across table-1
    ([[-2.475, -1.0], [-2.475, -1.99]], "path_at_wall"),                 # 0.01 m from the south wall
])
def test_bad_paths_are_refused_before_anything_moves(scene, gmap, path, code):
    with World(scene, gmap) as w:
        w.add_robot("r", -2.475, -1.0)
        before = w.pose("r")
        with pytest.raises(InputError) as e:
            w.start("r", path)
        assert e.value.code == code
        assert not w.active and not w.step() and w.physics_steps == 0 and w.pose("r") == before


def test_the_leg_to_a_distant_path_start_is_checked_too(scene, gmap):
    with World(scene, gmap) as w:
        w.add_robot("r", -0.7, 0.8)
        with pytest.raises(InputError) as e:
            w.start("r", [[-0.7, -0.6], [-0.5, -0.6]])   # the legal path lies behind table-1
        assert e.value.code == "path_in_obstacle" and "robot's position" in e.value.message


@pytest.mark.parametrize("change", [
    {"max_speed": -0.1}, {"max_speed": 3.0}, {"lookahead": 0}, {"goal_tolerance": "5"}, {"seed": -1},
    {"seed": 1.5}, {"realtime": 1}, {"odom_noise": float("nan")}, {"control_hz": 70.0}, {"pose_hz": 5.0},
    {"time_limit": 0}, {"lidar_beams": 2},
])
def test_bad_params_are_refused(change):
    with pytest.raises(InputError) as e:
        RobotParams(**change)
    assert e.value.code == "bad_param" and next(iter(change)) in e.value.message


def test_params_from_a_request(scene, gmap):
    assert RobotParams.from_dict({"max_speed": 0.2}) == RobotParams(max_speed=0.2)
    with pytest.raises(InputError, match="unknown robot parameter 'speed'"):
        RobotParams.from_dict({"speed": 0.2})
    with World(scene, gmap) as w:
        w.add_robot("a", -2.475, -1.0)
        w.add_robot("b", 1.485, -1.0)
        w.start("a", [[-2.475, -1.0], [-2.255, -1.0]])
        with pytest.raises(InputError) as e:
            w.start("b", [[1.485, -1.0], [1.375, -1.0]], RobotParams(control_hz=30.0))
        assert e.value.code == "rate_conflict"
        with pytest.raises(InputError) as e:
            w.start("a", [[-2.475, -1.0]])
        assert e.value.code == "robot_busy"


@pytest.mark.parametrize("args, code", [
    (("r", -0.7, 0.0), "in_obstacle"), (("r", 9.0, 0.0), "off_map"), (("r", -2.475, -1.99), "at_wall"),
    (("r", -2.45, -1.0), "robot_overlap"), (("", 0.0, -1.0), "bad_robot"), (("a", -1.0, -1.0), "robot_exists"),
])
def test_robots_are_placed_only_where_they_fit(scene, gmap, args, code):
    with World(scene, gmap) as w:
        w.add_robot("a", -2.475, -1.0)
        with pytest.raises(InputError) as e:
            w.add_robot(*args)
        assert e.value.code == code


# -- footprint, body, figure --------------------------------------------------------------

def test_the_world_refuses_a_map_the_robot_does_not_fit(scene):
    def blank(s):
        (x0, y0), shape = s.grid()
        return GainMap(s.resolution, (x0, y0), np.full(shape, 0.5))
    fine = scene.with_resolution(0.06)                # paths 0.03 m from boxes: the body is 0.035 m
    with pytest.raises(InputError) as e:
        World(fine, blank(fine))
    assert e.value.code == "robot_too_big" and "clearance >= 0.020 m" in e.value.message
    World(dataclasses.replace(fine, clearance=0.02), blank(fine)).close()
    with pytest.raises(InputError) as e:
        World(scene, blank(fine))
    assert e.value.code == "map_mismatch"


def test_the_loaded_body_has_the_urdf_geometry():
    c = pb.connect(pb.DIRECT)
    try:
        b, (left, right) = load_body(c, 0.0, 0.0, 0.0)
        body_shape = pb.getCollisionShapeData(b, -1, physicsClientId=c)[0]
        wheel_shape = pb.getCollisionShapeData(b, left, physicsClientId=c)[0]
        y = [pb.getJointInfo(b, j, physicsClientId=c)[14][1] for j in (left, right)]
    finally:
        pb.disconnect(c)
    assert body_shape[2] == wheel_shape[2] == pb.GEOM_CYLINDER      # implicit cylinders, not meshes
    assert body_shape[3][1] == pytest.approx(GEOMETRY.body_radius) == 0.035
    assert wheel_shape[3][1] == pytest.approx(GEOMETRY.wheel_radius)
    assert y[0] - y[1] == pytest.approx(GEOMETRY.track)
    assert GEOMETRY.body_radius + world.TRACKING_MARGIN <= 0.11 / 2   # fits the lab map as shipped


def test_the_figure_draws_the_executed_trajectory(gmap, planned, driven):
    img = render_drive(gmap, planned["path1"][0], driven["path1"], width=800)
    f = common.render_frame.heatmap_frame(gmap, 800)
    assert img.shape[1] == 800 and img.shape[0] > f.height
    t, x, y, _ = driven["path1"].trajectory[len(driven["path1"].trajectory) // 2]
    u, v = (int(round(float(c))) for c in f.world_to_pixel(x, y))
    assert img[v - 1:v + 2, u - 1:u + 2].max(axis=2).min() < 60   # black (not the magenta plan) there



# -- what the robot measures (the twin's loop) --------------------------------------------------

LINE = [[-2.475, -1.0], [-1.375, -1.0]]  # 1.1 m from the door towards the bench, in open floor


def test_the_robot_measures_the_truth_at_its_true_pose_at_10_hz_and_sees_the_access_point_go_off(scene, gmap):
    batches = []
    r = drive(scene, gmap, LINE, truth=TruthParams(events=[{"ap": 0, "kind": "off", "at_s": 2.0}]),
              emit=lambda part, msg: batches.append(msg) if part == "gain" else None)
    assert r.reached and r.sim_time_s > 3.5
    assert {len(b["t"]) for b in batches[:-1]} == {MEASURE_BATCH} and 0 < len(batches[-1]["t"]) <= MEASURE_BATCH
    assert {b["robot"] for b in batches} == {"robot"}
    t, x, y, g = (np.concatenate([b[k] for b in batches]) for k in ("t", "x", "y", "gain_db"))
    assert t == pytest.approx(np.arange(len(t)) / 10, abs=1e-6)        # 10 Hz of simulated time, from the start
    assert t[-1] > r.sim_time_s - 0.1 - 1e-6                           # up to the end
    rows = {row[0]: row[1:3] for row in r.trajectory}                  # the true pose, also at 10 Hz
    assert np.array([rows[v] for v in t]) == pytest.approx(np.stack([x, y], axis=1), abs=1e-5)
    before = t < 2.0
    (x0, y0), step = gmap.origin, gmap.resolution
    ny, nx = gmap.shape
    grid = RegularGridInterpolator((y0 + np.arange(ny) * step, x0 + np.arange(nx) * step), gmap.gain_db)
    prior = grid(np.stack([y[before], x[before]], axis=1))            # bilinear in the prior's dB
    assert np.isfinite(prior).all() and g[before] == pytest.approx(prior, abs=1e-3)
    assert np.all(g[~before] == FLOOR_DB) and g[before].min() > FLOOR_DB + 40   # the drop once it is off
    kept = r.measurements
    assert kept["count"] == len(t) and kept["stride"] == 1 and kept["hz"] == 10.0
    assert (kept["t"], kept["x"], kept["y"], kept["gain_db"]) == (t.tolist(), x.tolist(), y.tolist(), g.tolist())
    assert kept["mean_db"] == pytest.approx(g.mean(), abs=1e-3) and kept["truth"]["events"][0]["at_s"] == 2.0
    json.dumps(r.to_dict())
    msgs = [schemas.measurements_from_msg(schemas.measurements_msg(b["robot"], "d1", b["t"], b["x"], b["y"],
                                                                   b["gain_db"])) for b in batches]
    assert sum(len(m) for m in msgs) == len(t)                         # every batch is a valid message


def test_a_drive_measures_only_when_asked_the_plain_truth_is_the_map_and_a_fraction_resolves_at_the_start(scene, gmap):
    unasked = drive(scene, gmap, LINE).measurements  # the paper's drives leave the twin's map as it is
    assert not unasked or not unasked.get("count"), unasked
    plain = drive(scene, gmap, LINE, truth=TruthParams()).measurements
    assert plain["truth"] == TruthParams().to_dict() and plain["count"] > 35
    (x0, y0), step = gmap.origin, gmap.resolution
    grid = RegularGridInterpolator((y0 + np.arange(gmap.shape[0]) * step, x0 + np.arange(gmap.shape[1]) * step),
                                   gmap.gain_db)
    assert plain["gain_db"] == pytest.approx(grid(np.stack([plain["y"], plain["x"]], axis=1)), abs=1e-3)
    params = RobotParams(max_speed=0.2)
    r = drive(scene, gmap, LINE, params, truth=TruthParams(events=[{"ap": 0, "kind": "off", "at_fraction": 0.5}]))
    at = r.measurements["truth"]["events"][0]["at_s"]
    assert at == pytest.approx(0.5 * 1.1 / 0.2, abs=1e-4)             # half the planned length at top speed
    off = [s for s, v in zip(r.measurements["t"], r.measurements["gain_db"]) if v == FLOOR_DB]
    assert off[0] == pytest.approx(math.ceil(at * 10 - 1e-6) / 10, abs=1e-6)


def test_a_drive_refuses_a_truth_its_scene_cannot_hold_before_anything_moves(scene, gmap):
    with World(scene, gmap) as w:
        w.add_robot("r", *LINE[0])
        with pytest.raises(InputError, match="truth event 0: scene 'lab' has no access point 2"):
            w.start("r", LINE, truth=TruthParams(events=[{"ap": 2, "kind": "off", "at_s": 1}]))
        assert not w.active


def test_the_world_keeps_the_truths_prior_when_its_map_moves_on(scene, gmap):
    flat = GainMap(gmap.resolution, gmap.origin, np.where(gmap.free, 0.5, np.nan),
                   gain_db=np.where(gmap.free, -50.0, np.nan))
    r = drive(scene, flat, LINE, truth=TruthParams())
    assert set(r.measurements["gain_db"]) == {-50.0}                  # the world's own map by default
    with World(scene, flat, prior=gmap) as w:
        w.add_robot("r", *LINE[0])
        m = w.start("r", LINE, truth=TruthParams())
        w.run()
    assert len(set(m.result.measurements["gain_db"])) > 10 and max(m.result.measurements["gain_db"]) < -40


def test_a_long_drive_keeps_a_bounded_record_of_its_measurements():
    samples = [(k / 10, 0.0, 0.0, -50.0 - k % 7) for k in range(7001)]
    rec = measurement_record(samples, {})
    assert rec["count"] == 7001 and rec["stride"] == 3 and len(rec["t"]) == 2334 <= MAX_MEASUREMENTS
    assert rec["t"][:2] == [0.0, 0.3] and rec["mean_db"] == pytest.approx(np.mean([s[3] for s in samples]), abs=1e-3)


def test_the_service_holds_a_drives_batches_until_the_drive_has_its_id():
    import queue

    from services.robot.__main__ import GainStream

    out = queue.SimpleQueue()
    gains = GainStream(out, "dt/lab/robot/r1/gain")
    batch = {"robot": "r1", "t": [0.0], "x": [1.0], "y": [2.0], "gain_db": [-50.0]}
    gains.put(batch)
    assert out.empty()
    gains.named("d7")
    gains.put({**batch, "t": [0.1]})
    sent = [out.get_nowait(), out.get_nowait()]
    assert [k for k, _ in sent] == ["dt/lab/robot/r1/gain"] * 2
    assert [(m["drive"], m["t"]) for _, m in sent] == [("d7", [0.0]), ("d7", [0.1])]


def test_a_new_path_is_taken_over_at_the_next_control_period_and_the_trip_is_measured(scene, gmap):
    """World.switch (a replan): the mission follows the new path from where the robot is, keeps both paths in
    `paths`, judges tracking against the path in force, and reports the trip at its measured levels."""
    along = [gmap.point(i, 9) for i in range(5, 20)]
    with World(scene, gmap) as w:
        w.add_robot("r", *along[0], 0.0)
        with pytest.raises(InputError, match="not driving") as e:
            w.switch("r", along)
        assert e.value.code == "not_driving"
        m = w.start("r", along, threshold=0.3, truth=TruthParams())
        for _ in range(120):  # 2 s
            w.step()
        i, j = gmap.snap(*w.pose("r")[:2])
        up = [gmap.point(i, jj) for jj in range(j, j + 8)]
        adopted = []
        w.switch("r", up, adopted.append)
        assert adopted == [] and m.polyline.end.tolist() == list(along[-1])  # not before its next period
        w.step()
        assert adopted == [2.0]
        w.run()
    r = m.result
    assert r.reached and math.hypot(*(np.array(r.trajectory[-1][1:3]) - up[-1])) < 0.03
    assert [(p["t"], len(p["points"])) for p in r.paths] == [(0.0, 15), (2.0, 8)]
    assert r.tracking_error_max < 0.05  # against the old path the end would be 0.77 m off
    levels = [gmap.level[jj, ii] for ii, jj in [(i2, 9) for i2 in range(5, i)] + [(i, jj) for jj in range(j, j + 8)]]
    assert r.trip["waypoints"] == len(levels)  # the cells driven through, old path then new
    # measured between waypoints (bilinear), so a visit's level may differ from its cell's by one
    assert abs(r.trip["experienced_gain"] - np.mean(levels) / 10) < 0.03
    assert r.trip["meets"] == (r.trip["experienced_gain"] >= 0.3) and r.trip["surplus"] == pytest.approx(
        round((r.trip["experienced_gain"] - 0.3) * len(levels), 6), abs=1e-5)
