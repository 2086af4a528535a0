"""ROS 2 on the same Zenoh, end to end through the router: what a ROS node behind zenoh-bridge-ros2dds or on
rmw_zenoh sees of the twin (the ros2 service among every other process of the launcher)."""

import threading
import time
import uuid

import numpy as np
import pytest
import zenoh.ext

from common import keys, schemas
from common.errors import InputError
from common.ros import convert, naming, nav2
from common.ros.types import STORE, decode, encode
from services.ros2.action import ACTION
from services.ros2.bus import MAX_INPUT_BYTES

T = STORE.types
START, GOAL, G = (-2.5, -1.0), (2.5, 4.5), 0.7
BRIDGE, RMW = naming.Bridge(), naming.RmwZenoh(0)   # topic keys do not depend on the node's zid
ACTION_NAMES = naming.action_names("/scott/compute_path_to_pose")


class Collector:
    """Samples of one key (optionally with history, as a TRANSIENT_LOCAL ROS subscriber asks)."""

    def __init__(self, session, key, history=False):
        self.samples, self.cond = [], threading.Condition()
        if history:
            self.sub = zenoh.ext.declare_advanced_subscriber(
                session, key, self._on, history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1))
        else:
            self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self.cond:
            self.samples.append(sample)
            self.cond.notify_all()

    def wait(self, predicate, timeout=20.0):
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                found = [s for s in self.samples if predicate(s)]
                if found or time.monotonic() > deadline:
                    return found
                self.cond.wait(0.2)

    def close(self):
        self.sub.undeclare()


def _path(sample):
    return convert.path_points(decode(sample.payload.to_bytes(), "nav_msgs/msg/Path"))


def _uuid(goal_id: bytes):
    return T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(goal_id, dtype=np.uint8).copy())


def call(client, key, typename, msg, attachment=None, timeout=30.0):
    replies = [r for r in client.session.get(key, payload=encode(msg, typename), attachment=attachment,
                                             timeout=timeout) if r.ok]
    assert len(replies) == 1, f"no single reply on {key}"
    return replies[0].ok


def test_the_node_and_its_entities_are_announced_the_rmw_zenoh_way(client):
    tokens = [str(r.ok.key_expr) for r in client.session.liveliness().get("@ros2_lv/0/**", timeout=3) if r.ok]
    assert sum(t.endswith("/NN/%/%scott/scott_dt") for t in tokens) == 1
    published = {t.split("/")[9] for t in tokens if "/MP/" in t}
    served = {t.split("/")[9] for t in tokens if "/SS/" in t}
    assert {"%scott%plan", "%scott%map", "%scott%gain_map", "%scott%compute_path_to_pose%_action%status",
            "%scott%compute_path_to_pose%_action%feedback"} <= published
    assert served == {f"%scott%compute_path_to_pose%_action%{s}" for s in naming.ACTION_SERVICES}
    health = client.get_one(keys.health("ros2", "ros2-1"))["details"]
    assert health["conventions"] == ["bridge", "rmw_zenoh"]
    assert health["keys"]["plan"] == {"bridge": "scott/plan",
                                      "rmw_zenoh": RMW.topic_key("/scott/plan", "nav_msgs/msg/Path")}


@pytest.mark.parametrize("convention", [BRIDGE, RMW], ids=["bridge", "rmw_zenoh"])
def test_late_subscribers_get_both_grids_of_the_current_map(client, convention):
    gmap = schemas.gainmap_from_msg(client.get_one(keys.gainmap("lab")))
    grids = {}
    for topic in ("/scott/map", "/scott/gain_map"):
        c = Collector(client.session, convention.topic_key(topic, "nav_msgs/msg/OccupancyGrid"), history=True)
        found = c.wait(lambda s: True, timeout=10)
        c.close()
        assert found, f"no {topic} for a late subscriber"
        grids[topic] = decode(found[-1].payload.to_bytes(), "nav_msgs/msg/OccupancyGrid")
    obstacles, gains = grids["/scott/map"], grids["/scott/gain_map"]
    r = gmap.resolution
    assert (obstacles.info.width, obstacles.info.height) == (gmap.shape[1], gmap.shape[0])
    assert obstacles.info.origin.position.x == pytest.approx(gmap.origin[0] - r / 2, abs=1e-9)
    assert obstacles.info.origin.position.y == pytest.approx(gmap.origin[1] - r / 2, abs=1e-9)
    assert np.array_equal(np.asarray(obstacles.data).reshape(gmap.shape) == 100, ~gmap.free)
    back = convert.gainmap_from_grids(obstacles, gains)
    assert np.array_equal(back.level, gmap.level) and back.resolution == r


def test_every_finished_plan_is_published_as_a_path_in_both_conventions(client):
    paths = [Collector(client.session, "scott/plan"),
             Collector(client.session, RMW.topic_key("/scott/plan", "nav_msgs/msg/Path"))]
    time.sleep(0.5)
    msg = client.plan("lab", START, GOAL, G, "astar")
    planned = msg["result"]["path"]
    for c in paths:
        found = c.wait(lambda s: _path(s) == planned)
        assert found, "the plan was not published"
        path = decode(found[0].payload.to_bytes(), "nav_msgs/msg/Path")
        assert path.header.frame_id == "map" and abs(convert.seconds(path.header.stamp) - time.time()) < 30
        a, b = planned[0], planned[1]
        assert convert.yaw_of(path.poses[0].pose.orientation) == pytest.approx(np.arctan2(b[1] - a[1], b[0] - a[0]))
        c.close()
    assert found[0].attachment is not None and naming.parse_attachment(found[0].attachment.to_bytes())[0] >= 1


@pytest.fixture(scope="module")
def parked(client):
    """Robot r1 driven a few cells, so that it has a current pose; (its poses on the ROS side, its last pose)."""
    subs = {(conv, kind): Collector(client.session, conv.topic_key(f"/scott/r1/{kind}", t))
            for conv in (BRIDGE, RMW) for kind, t in (("pose", "geometry_msgs/msg/PoseStamped"),
                                                      ("odom", "nav_msgs/msg/Odometry"))}
    time.sleep(0.5)
    t0 = time.monotonic()
    msg = client.drive("lab", "r1", [[-2.475, -1.0], [-2.255, -1.0], [-2.035, -1.0]], reset=True)
    wall = time.monotonic() - t0
    assert msg["state"] == "done" and msg["result"]["reached"]
    last = msg["result"]["trajectory"][-1] if msg["result"].get("trajectory") else None
    time.sleep(0.5)
    yield subs, last, wall
    for c in subs.values():
        c.close()


def test_the_robots_pose_and_odometry_are_forwarded(parked):
    subs, _, wall = parked
    for (conv, kind), c in subs.items():
        assert c.samples, f"no {kind} on {conv.name}"
        assert len(c.samples) <= 10 * wall + 5  # at most --pose-rate (10 Hz) of wall time
        typename = "geometry_msgs/msg/PoseStamped" if kind == "pose" else "nav_msgs/msg/Odometry"
        msgs = [decode(s.payload.to_bytes(), typename) for s in c.samples]
        poses = [m.pose if kind == "pose" else m.pose.pose for m in msgs]
        assert all(-2.6 < p.position.x < -1.9 and abs(p.position.y + 1.0) < 0.1 for p in poses)
        assert all(m.header.frame_id == "map" for m in msgs)
        if kind == "odom":
            assert {m.child_frame_id for m in msgs} == {"r1/base_link"}


def _odometry(sample):
    return decode(sample.payload.to_bytes(), "nav_msgs/msg/Odometry")


def _twist(odom) -> tuple[float, float, float]:
    t = odom.twist.twist
    return t.linear.x, t.linear.y, t.angular.z


def test_the_last_odometry_of_a_drive_has_zero_twist_where_the_robot_stopped(client, parked):
    subs, last, _ = parked
    stands = client.get_one(keys.health("robot", "robot-1"))["details"]["poses"]["r1"]
    for conv in (BRIDGE, RMW):
        c = subs[(conv, "odom")]
        at_rest = c.wait(lambda s: _twist(_odometry(s)) == (0.0, 0.0, 0.0), timeout=10)
        assert at_rest, f"no odometry at rest on {conv.name}"
        odom = _odometry(c.samples[-1])
        assert _twist(odom) == (0.0, 0.0, 0.0)  # its last says it stopped (a loaded machine may deliver only that one)
        xy = (odom.pose.pose.position.x, odom.pose.pose.position.y)
        # where the drive ended, exactly; and where the simulator has it now, but for pybullet's idle drift of
        # about 1 mm/s while other robots drive (the tests before this one drive)
        assert xy == pytest.approx(last[1:3], abs=1e-4) and xy == pytest.approx(stands[:2], abs=0.05)


def test_a_goal_pose_plans_from_the_robots_current_pose(client, parked):
    results = Collector(client.session, keys.job_results("lab"))
    plans = Collector(client.session, "scott/plan")
    time.sleep(0.5)
    pose = client.get_one(keys.health("robot", "robot-1"))["details"]["poses"]["r1"]
    goal = encode(convert.pose_stamped(*GOAL, 1.0, t=time.time()), "geometry_msgs/msg/PoseStamped")
    client.session.put("scott/goal_pose", goal)                       # as behind zenoh-bridge-ros2dds
    client.session.put(RMW.topic_key("/scott/r1/g60/goal_pose", "geometry_msgs/msg/PoseStamped"), goal,
                       attachment=naming.attachment(1, time.time_ns(), bytes(16)))   # as rmw_zenoh, G = 0.6

    def request(threshold):
        def match(s):
            m = schemas.from_sample(s)
            req = m["request"]
            return req["goal"] == list(GOAL) and req["threshold"] == threshold and m["state"] == "done"
        return match
    for threshold in (0.7, 0.6):
        found = results.wait(request(threshold))
        assert found, f"no plan job for the goal with G = {threshold}"
        job = schemas.from_sample(found[0])
        assert job["request"]["start"] == pytest.approx(pose[:2], abs=1e-9)  # where the simulator has it now
        assert job["request"]["method"] == "dpwastar"
        published = plans.wait(lambda s, planned=job["result"]["path"]: _path(s) == planned)
        assert published, "the goal's plan was not published"
        last = decode(published[0].payload.to_bytes(), "nav_msgs/msg/Path").poses[-1].pose.orientation
        assert convert.yaw_of(last) == pytest.approx(1.0)   # the goal's orientation
    results.close()
    plans.close()


def send_goal(client, key_of, goal, start=None, planner_id="", attachment=None):
    goal_id = uuid.uuid4().bytes
    g = T[f"{ACTION}_Goal"](goal=convert.pose_stamped(*goal, 0.0, t=time.time()),
                            start=convert.pose_stamped(*(start or (0, 0)), 0.0, t=time.time()),
                            planner_id=planner_id, use_start=start is not None)
    reply = call(client, key_of(ACTION_NAMES["send_goal"], f"{ACTION}_SendGoal"), f"{ACTION}_SendGoal_Request",
                 T[f"{ACTION}_SendGoal_Request"](goal_id=_uuid(goal_id), goal=g), attachment)
    assert decode(reply.payload.to_bytes(), f"{ACTION}_SendGoal_Response").accepted
    reply = call(client, key_of(ACTION_NAMES["get_result"], f"{ACTION}_GetResult"), f"{ACTION}_GetResult_Request",
                 T[f"{ACTION}_GetResult_Request"](goal_id=_uuid(goal_id)), attachment, timeout=60)
    return reply, decode(reply.payload.to_bytes(), f"{ACTION}_GetResult_Response")


@pytest.mark.parametrize("convention", [BRIDGE, RMW], ids=["bridge", "rmw_zenoh"])
def test_compute_path_to_pose_answers_with_the_planners_path(client, convention):
    attachment = naming.attachment(5, time.time_ns(), bytes(range(16))) if convention is RMW else None
    reply, res = send_goal(client, convention.service_key, GOAL, START, planner_id="dpwastar", attachment=attachment)
    expected = client.plan("lab", START, GOAL, G, "dpwastar")["result"]
    assert expected["feasible"] and res.status == nav2.SUCCEEDED and res.result.error_code == nav2.NONE
    assert convert.path_points(res.result.path) == expected["path"]
    assert 0 < convert.seconds(res.result.planning_time) < 30
    if convention is RMW:
        seq, _, gid = naming.parse_attachment(reply.attachment.to_bytes())
        assert (seq, gid) == (5, bytes(range(16)))


def test_a_path_below_g_aborts_with_no_valid_path_and_still_carries_the_path(client):
    _, res = send_goal(client, BRIDGE.service_key, GOAL, START, planner_id="astar")  # A* ignores G
    expected = client.plan("lab", START, GOAL, G, "astar")["result"]
    assert not expected["feasible"] and res.status == nav2.ABORTED
    assert res.result.error_code == nav2.NO_VALID_PATH and "average gain >= 0.7" in res.result.error_msg
    assert convert.path_points(res.result.path) == expected["path"]


def test_without_use_start_the_goal_starts_at_the_robot(client, parked):
    pose = client.get_one(keys.health("robot", "robot-1"))["details"]["poses"]["r1"]
    _, res = send_goal(client, BRIDGE.service_key, GOAL)
    path = convert.path_points(res.result.path)
    assert res.status == nav2.SUCCEEDED
    assert np.hypot(path[0][0] - pose[0], path[0][1] - pose[1]) <= 0.11  # its nearest waypoint


def test_a_goal_off_the_map_aborts_with_nav2s_code(client):
    _, res = send_goal(client, BRIDGE.service_key, (9.0, 9.0), START)
    assert res.status == nav2.ABORTED and res.result.error_code == nav2.GOAL_OUTSIDE_MAP
    assert "off the map" in res.result.error_msg


def cancel_unknown_goal(client, key_of=BRIDGE.service_key) -> int:
    info = T["action_msgs/msg/GoalInfo"](goal_id=_uuid(uuid.uuid4().bytes), stamp=convert.stamp(0))
    reply = call(client, key_of(ACTION_NAMES["cancel_goal"], "action_msgs/srv/CancelGoal"),
                 "action_msgs/srv/CancelGoal_Request", T["action_msgs/srv/CancelGoal_Request"](goal_info=info))
    return decode(reply.payload.to_bytes(), "action_msgs/srv/CancelGoal_Response").return_code


def test_cancelling_an_unknown_goal_says_so(client):
    assert cancel_unknown_goal(client) == nav2.CANCEL_UNKNOWN_GOAL


@pytest.mark.parametrize("convention", [BRIDGE, RMW], ids=["bridge", "rmw_zenoh"])
def test_an_over_large_request_is_refused_too_large_and_the_service_goes_on(client, convention):
    key = convention.service_key(ACTION_NAMES["send_goal"], f"{ACTION}_SendGoal")
    replies = list(client.session.get(key, payload=bytes(MAX_INPUT_BYTES + 1), timeout=30))
    assert len(replies) == 1, f"no single reply on {key}"
    with pytest.raises(InputError) as e:
        schemas.from_reply(replies[0])
    assert e.value.code == "too_large" and f"a request to {ACTION_NAMES['send_goal']} of " in e.value.message
    assert cancel_unknown_goal(client, convention.service_key) == nav2.CANCEL_UNKNOWN_GOAL


def test_each_path_a_robot_follows_comes_out_on_its_plan_topic_in_both_conventions(client):
    """A drive's first path and a replan, as the robot service puts them, on /scott/r1/plan (Nav2's per-robot
    `plan`); a path on a robot the service does not drive is not published."""
    topic = "/scott/r1/plan"
    subs = [Collector(client.session, BRIDGE.topic_key(topic, "nav_msgs/msg/Path")),
            Collector(client.session, RMW.topic_key(topic, "nav_msgs/msg/Path"))]
    stray = Collector(client.session, "scott/ghost/plan")
    time.sleep(0.5)
    first = schemas.robot_path_msg("r1", "e2e", 0.0, "start", [[-2.475, -1.0], [-2.365, -1.0], [-2.255, -1.0]])
    replan = schemas.robot_path_msg("r1", "e2e", 4.0, "map_changed", [[-2.365, -1.0], [-2.365, -0.89]], replan=1,
                                    surplus=-0.2)
    for key, msg in ((keys.robot("lab", "r1", "path"), first), (keys.robot("lab", "ghost", "path"), first),
                     (keys.robot("lab", "r1", "path"), replan)):
        client.session.put(key, schemas.encode(msg), encoding=schemas.MSGPACK)
    for c in subs:
        assert c.wait(lambda s: _path(s) == replan["path"]), "the replanned path was not published"
        assert [_path(s) for s in c.samples][-2:] == [first["path"], replan["path"]]
        c.close()
    assert stray.samples == []
    stray.close()
    health = client.get_one(keys.health("ros2", "ros2-1"))["details"]
    assert health["robot_plans"]["r1"] == topic and health["counts"]["robot_paths"] >= 2
