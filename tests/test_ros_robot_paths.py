"""The ros2 service's followed paths (issue 22): each path a robot puts on dt/<scene>/robot/<id>/path (a drive's
first, then each replan) comes out as a nav_msgs/Path on <ns>/<robot>/plan, for the robots of --robots only.
No router: the service without its bus, its publishers recorded (the real bus: tests/e2e/test_ros2.py)."""

import math
import types

import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

from common import schemas
from common.errors import InputError
from common.ros import naming
from services.ros2.__main__ import ROBOT_PATH, Ros2Service, robot_plan_topics
from transport.session import REFUSED, guard

ROS = get_typestore(Stores.ROS2_JAZZY)  # a stock store decodes what the service encoded


def sample(robot_key: str, msg: dict):
    return types.SimpleNamespace(key_expr=f"dt/lab/robot/{robot_key}/path", payload=zenoh.ZBytes(schemas.encode(msg)),
                                 encoding=schemas.MSGPACK)


@pytest.fixture
def ros2():
    """The service with r1 and r2 configured, each robot's `plan` publisher recording its payloads."""
    svc = Ros2Service.__new__(Ros2Service)
    svc.args = types.SimpleNamespace(scene="lab", frame="map")
    svc.robots, svc.counts = ["r1", "r2"], {"robot_paths": 0}
    svc.published = {r: [] for r in svc.robots}
    svc.robot_plans = {r: svc.published[r].append for r in svc.robots}
    return svc


def test_each_followed_path_is_a_nav_msgs_path_on_the_robots_plan_topic(ros2):
    first = schemas.robot_path_msg("r1", "d1", 0.0, "start", [[-2.475, -1.0], [-2.365, -1.0], [-2.365, -0.89]])
    replan = schemas.robot_path_msg("r1", "d1", 6.5, "map_changed", [[-1.0, 0.0], [-1.0, 0.11]], map_version="ab",
                                    surplus=-0.4, replan=1)
    ros2.on_robot_path(sample("r1", first))
    ros2.on_robot_path(sample("r1", replan))
    assert ros2.published["r2"] == [] and ros2.counts["robot_paths"] == 2
    paths = [ROS.deserialize_cdr(p, "nav_msgs/msg/Path") for p in ros2.published["r1"]]
    assert [[[q.pose.position.x, q.pose.position.y] for q in p.poses] for p in paths] == [first["path"], replan["path"]]
    assert all(p.header.frame_id == "map" for p in paths)
    q = paths[0].poses[0].pose.orientation  # the first pose faces the second, as Nav2's planners orient them
    assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(0.0)


def test_a_path_of_an_unknown_robot_or_on_another_robots_key_is_refused_and_counted(ros2):
    before = REFUSED[ROBOT_PATH]
    ros2.on_robot_path(sample("fake7", schemas.robot_path_msg("fake7", "d1", 0.0, "start", [[0, 0], [1, 0]])))
    ros2.on_robot_path(sample("r2", schemas.robot_path_msg("r1", "d1", 0.0, "start", [[0, 0], [1, 0]])))
    assert REFUSED[ROBOT_PATH] == before + 2 and ros2.published == {"r1": [], "r2": []}


def test_a_bad_path_message_is_refused_by_the_guard_and_the_service_goes_on(ros2, caplog):
    guarded = guard(ros2.on_robot_path, ROBOT_PATH)
    good = schemas.robot_path_msg("r1", "d1", 0.0, "start", [[0, 0], [1, 0]])
    before = REFUSED[ROBOT_PATH]
    for bad in ({**good, "why": "whim"}, {**good, "path": []}, {**good, "path": [[0, float("nan")]]},
                {**good, "path": [[0, 0]] * (schemas.MAX_PATH_POINTS + 1)}):
        guarded(sample("r1", bad))
    assert REFUSED[ROBOT_PATH] == before + 4 and ros2.published["r1"] == []
    assert "why must be one of start, map_changed, shortfall" in caplog.text
    guarded(sample("r1", good))
    assert len(ros2.published["r1"]) == 1


def test_robot_plan_topics_are_nav2s_per_robot_plan_in_both_conventions():
    topics = robot_plan_topics(["r1", "r2", "bad-id"], "plan", "/scott")
    assert topics == {"r1": "/scott/r1/plan", "r2": "/scott/r2/plan"}
    assert naming.Bridge().topic_key(topics["r1"], "nav_msgs/msg/Path") == "scott/r1/plan"
    assert naming.RmwZenoh(0).topic_key(topics["r1"], "nav_msgs/msg/Path").startswith(
        "0/scott/r1/plan/nav_msgs::msg::dds_::Path_/RIHS01_")
    with pytest.raises(InputError):
        naming.resolve("bad-id/plan", "/scott")
