"""ros2: the twin to ROS 2 on the same Zenoh: goals in, nav_msgs/Path out, the maps as OccupancyGrids.

inputs:  put dt/<scene>/jobs/*/result              every finished plan job (its path is published)
         dt/<scene>/gainmap                        followed: each version republishes both grids
         put dt/<scene>/robot/*/pose               the simulated robots' poses (forwarded at --pose-rate)
         put dt/<scene>/robot/*/path               the path each robot follows: a drive's first, then each
                                                   replan (schemas.robot_path_msg), of the robots of --robots
         ROS <ns>/[<robot>/][g<NN>/]goal_pose       geometry_msgs/PoseStamped: a plan from that robot's current
                                                   pose (default --robot) with G = NN/100 (default --threshold)
         ROS <ns>/compute_path_to_pose             nav2_msgs/action/ComputePathToPose: send_goal, get_result,
                                                   cancel_goal (planner_id = method; use_start or the robot's pose)
outputs: ROS <ns>/plan                              nav_msgs/Path of every finished plan (frame map, poses facing
                                                   along the path, the last one the goal's orientation if known)
         ROS <ns>/<robot>/plan                      nav_msgs/Path the robot follows, republished at each replan
                                                   (Nav2's per-robot `plan` in a robot's namespace)
         ROS <ns>/map, <ns>/gain_map               nav_msgs/OccupancyGrid, TRANSIENT_LOCAL: obstacles (100/0) and
                                                   gain (round(100 g), -1 = obstacle), origin at the cell corner
         ROS <ns>/<robot>/pose, <ns>/<robot>/odom   geometry_msgs/PoseStamped and nav_msgs/Odometry (a drive's
                                                   last, once the robot stopped: zero twist)
         ROS <ns>/compute_path_to_pose/_action/status   action_msgs/GoalStatusArray, TRANSIENT_LOCAL
         get dt/<scene>/plan, dt/<scene>/jobs/<id>/{result?wait=8,cancel}   the planner, for goals, as the CLI
                                                   asks it (transport.client.Client: request ids, a retried
                                                   submit makes one job, following rides out a restart)
Every ROS entity lives in each convention of --conventions (zenoh-bridge-ros2dds keys `scott/plan`,
rmw_zenoh keys `0/scott/plan/nav_msgs::msg::dds_::Path_/RIHS01_...` with its liveliness tokens and
attachments): docs/KEYS.md, "ROS 2".  Payloads are CDR (common/ros).
"""

from __future__ import annotations

import concurrent.futures
import logging
import os
import sys
import threading
import time

from common import keys, schemas
from common.errors import InputError, ScottError
from common.ros import convert, naming, nav2
from common.ros.types import decode, encode
from services._runtime import MapFollower, Service, base_parser, get_replies, guard
from services.ros2.action import PathAction
from services.ros2.bus import RosNode
from transport.client import Client
from transport.session import REFUSED

log = logging.getLogger("scott-dt")
PATH, GRID, POSE = "nav_msgs/msg/Path", "nav_msgs/msg/OccupancyGrid", "geometry_msgs/msg/PoseStamped"
ODOM = "nav_msgs/msg/Odometry"
GOAL = "a ROS goal"  # what a goal that starts no plan is counted as in REFUSED (health: `refused`)
ROBOT_PATH = "a robot path"  # a followed path that is not published (bad, too large, an unknown robot)
MAX_ROBOT_PATH_BYTES = 1 << 20  # schemas.MAX_PATH_POINTS points, in JSON too


class Ros2Service:
    def __init__(self, args):
        self.args = args
        self.ns = naming.namespace(args.namespace)
        self.robots = [keys.chunk(r.strip(), "robot id") for r in args.robots.split(",") if r.strip()]
        self.robot = args.robot or (self.robots[0] if self.robots else "r1")
        self.threshold = args.threshold
        self.counts = {"plans": 0, "goals": 0, "poses": 0, "maps": 0, "robot_paths": 0}  # refused: REFUSED[...]
        self.last_error: str | None = None
        self.final_yaw: dict[str, float | None] = {}   # plan job -> the goal's orientation
        self.poses: dict[str, dict] = {}               # robot -> latest pose message
        self.sent: dict[str, dict] = {}                # robot -> its last forwarded pose message
        self.pose_pubs: dict[str, tuple] = {}
        self.lock = threading.Lock()
        self.pool = concurrent.futures.ThreadPoolExecutor(4, thread_name_prefix="goal")
        self.svc = Service("ros2", args, details=self.details)
        self.client = Client.on(self.svc.session, name=f"ros2-{self.svc.instance[-35:]}")  # the planner's client
        self.node = RosNode(self.svc.session, self._conventions(args))
        self.topics = topics(args, self.ns)
        self.publish_plan = self.node.publisher(self.topics["plan"], PATH)
        self.publish_map = self.node.publisher(self.topics["map"], GRID, naming.LATCHED)
        self.publish_gain = self.node.publisher(self.topics["gain_map"], GRID, naming.LATCHED)
        self.robot_plan_topics = robot_plan_topics(self.robots, args.robot_plan_topic, self.ns)
        self.robot_plans = {r: self.node.publisher(name, PATH)  # declared up front, as a robot's Nav2 stack does
                            for r, name in self.robot_plan_topics.items()}
        leaf = self.topics["goal"].rsplit("/", 1)[1]
        goal_pattern = f"{self.ns.rstrip('/')}/**/{leaf}"
        self.node.subscription(goal_pattern, POSE, self.on_goal,
                               announce=(self.topics["goal"],
                                         *(naming.resolve(f"{r}/{leaf}", self.ns) for r in self.robots)))
        self.action = PathAction(self.node, self.topics["action"], self.plan_goal, self.cancel_job, frame=args.frame)
        session = self.svc.session
        self.subs = [session.declare_subscriber(keys.job_results(args.scene), guard(self.on_result, "a job result")),
                     session.declare_subscriber(keys.robot_poses(args.scene), guard(self.on_pose, "a robot pose")),
                     session.declare_subscriber(keys.robot_paths(args.scene), guard(self.on_robot_path, ROBOT_PATH))]
        self.maps = MapFollower(self.svc, on_change=self.on_map)
        threading.Thread(target=self.forward_poses, name="poses", daemon=True).start()

    def _conventions(self, args) -> list:
        return [naming.convention(n, domain_id=args.domain_id, prefix=naming.namespace(args.bridge_namespace),
                                  zid=str(self.svc.session.zid()), node=args.node, node_namespace=self.ns)
                for n in convention_names(args.conventions)]

    def details(self) -> dict:
        keys_of = {t: self.node.keys(n, GRID if "map" in t else PATH if t == "plan" else POSE)
                   for t, n in self.topics.items() if t != "action"}
        return {"conventions": [b.conv.name for b in self.node.buses], "namespace": self.ns, "topics": self.topics,
                "robot_plans": self.robot_plan_topics, "keys": keys_of, "last_error": self.last_error,
                "counts": {**self.counts, "goals_refused": REFUSED[GOAL], "robot_paths_refused": REFUSED[ROBOT_PATH]},
                "map_version": self.maps.version if hasattr(self, "maps") else None,
                "action": self.action.details() if hasattr(self, "action") else None}

    # -- outputs ------------------------------------------------------------------
    def on_result(self, sample) -> None:
        """A finished plan job: its path on <ns>/plan."""
        try:
            msg = schemas.from_sample(sample)
        except InputError as e:
            log.warning("ignored a bad job result: %s", e.message)
            return
        path = convert.plan_path(msg)
        final_yaw = self.final_yaw.pop(str(msg.get("job")), None)
        if len(self.final_yaw) > 1000:  # jobs that ended before their goal's orientation was noted
            self.final_yaw.clear()
        if path is None:
            return
        self.publish_plan(encode(convert.path_msg(path, frame=self.args.frame, t=time.time(), final_yaw=final_yaw),
                                 PATH))
        self.counts["plans"] += 1

    def on_robot_path(self, sample) -> None:
        """A path a robot follows (its drive's first or a replan): on <ns>/<robot>/plan, for the robots of
        --robots only (a topic per name any client puts would grow without bound); the rest is refused."""
        robot, _ = keys.parse_robot(self.args.scene, str(sample.key_expr))
        msg = schemas.robot_path_from_msg(schemas.from_sample(sample, max_bytes=MAX_ROBOT_PATH_BYTES))
        publish = self.robot_plans.get(robot)
        if publish is None or msg["robot"] != robot:
            REFUSED.note(ROBOT_PATH, f"a path of robot {schemas.shown(msg['robot'])} on {schemas.shown(robot)}'s key"
                         if publish else f"robot {schemas.shown(robot)} is not one of --robots ({','.join(self.robots)})")
            return
        publish(encode(convert.path_msg(msg["path"], frame=self.args.frame, t=time.time()), PATH))
        self.counts["robot_paths"] += 1

    def on_map(self, gmap) -> None:
        now = time.time()
        self.publish_map(encode(convert.occupancy_grid(gmap, frame=self.args.frame, t=now), GRID))
        self.publish_gain(encode(convert.gain_grid(gmap, frame=self.args.frame, t=now), GRID))
        self.counts["maps"] += 1

    def on_pose(self, sample) -> None:
        try:
            robot, _ = keys.parse_robot(self.args.scene, str(sample.key_expr))
            msg = schemas.from_sample(sample)
        except InputError as e:
            log.warning("ignored a pose: %s", e.message)
            return
        with self.lock:
            self.poses[robot] = msg

    def forward_poses(self) -> None:
        """The latest pose of each robot, at most --pose-rate times a second (the simulator may run
        much faster than real time).  A drive's last pose, at rest, may share its t with the one
        before it: a pose is new when it is another message, not another t."""
        period = 1.0 / self.args.pose_rate
        while True:
            time.sleep(period)
            with self.lock:
                fresh = {r: m for r, m in self.poses.items() if self.sent.get(r) is not m}
            for robot, msg in fresh.items():
                try:
                    pose_pub, odom_pub = self._pose_publishers(robot)
                    now = time.time()
                    pose_pub(encode(convert.robot_pose(msg, frame=self.args.frame, t=now), POSE))
                    odom_pub(encode(convert.odometry(msg, frame=self.args.frame, child_frame=f"{robot}/base_link",
                                                     t=now), ODOM))
                    self.counts["poses"] += 1
                except (InputError, KeyError, TypeError) as e:
                    if robot not in self.pose_pubs:
                        log.warning("poses of robot %s not forwarded: %s", robot, e)
                        self.pose_pubs[robot] = (_drop, _drop)
                self.sent[robot] = msg

    def _pose_publishers(self, robot: str) -> tuple:
        if robot not in self.pose_pubs:
            self.pose_pubs[robot] = (
                self.node.publisher(naming.resolve(f"{robot}/{self.args.pose_topic}", self.ns), POSE),
                self.node.publisher(naming.resolve(f"{robot}/{self.args.odom_topic}", self.ns), ODOM))
        return self.pose_pubs[robot]

    # -- goals --------------------------------------------------------------------
    def on_goal(self, topic: str, payload: bytes) -> None:
        self.pool.submit(self._goal, topic, payload)

    def _goal(self, topic: str, payload: bytes) -> None:
        self.counts["goals"] += 1
        try:
            robot, threshold = nav2.goal_topic(topic, self.ns, self.topics["goal"].rsplit("/", 1)[1], self.robots)
            x, y, yaw = convert.goal_point(decode(payload, POSE), self.args.frame)
            start = self.start_of(robot or self.robot)
            handle = self.submit(start, (x, y), self.threshold if threshold is None else threshold, self.args.method)
            self.final_yaw[handle["job"]] = yaw
            log.info("goal on %s: (%g, %g) from %s at (%g, %g): plan job %s", topic, x, y, robot or self.robot,
                     *start, handle["job"])
        except ScottError as e:
            self.last_error = f"{topic}: {e.code}: {e.message}"
            REFUSED.note(GOAL, f"{topic}: {e.message}")

    def plan_goal(self, goal, on_job) -> dict:
        """One ComputePathToPose goal: submit its plan, then follow the job to its result."""
        x, y, yaw = convert.goal_point(goal.goal, self.args.frame)
        start = convert.goal_point(goal.start, self.args.frame)[:2] if goal.use_start else self.start_of(self.robot)
        handle = self.submit(start, (x, y), self.threshold, nav2.method_of(goal.planner_id) or self.args.method)
        self.final_yaw[handle["job"]] = yaw
        on_job(handle["job"])
        return self.follow(handle)

    def start_of(self, robot: str) -> tuple[float, float]:
        """The robot's current pose: the simulator's world as its health reports it (it also knows a robot
        that has not driven since this service started), else the latest pose it published."""
        for reply in get_replies(self.svc.session, keys.health("robot"), timeout=2.0):
            try:
                pose = schemas.from_reply(reply)["details"]["poses"].get(robot)
            except (ScottError, KeyError, AttributeError):
                continue
            if pose:
                return float(pose[0]), float(pose[1])
        with self.lock:
            msg = self.poses.get(robot)
        if msg is not None:
            return float(msg["x"]), float(msg["y"])
        raise InputError("no_pose", f"start: robot '{robot}' has no pose yet (it appears once it has driven: "
                         "scott-dt navigate), or give the goal a start (use_start)")

    # -- the planner ----------------------------------------------------------------
    def submit(self, start, goal, threshold: float, method: str | None) -> dict:
        """A plan job's handle (a fresh request id: a submit that timed out is sent again, one job)."""
        return self.client.submit(self.args.scene, start, goal, threshold, method)

    def follow(self, handle: dict) -> dict:
        """The job's result message, riding out a planner or router restart (Client.follow)."""
        return self.client.follow(handle)

    def cancel_job(self, job_id: str) -> None:
        self.client.cancel(keys.job(self.args.scene, job_id))


def topics(args, ns: str) -> dict[str, str]:
    """The fully qualified ROS names the flags give."""
    return {"plan": naming.resolve(args.plan_topic, ns), "map": naming.resolve(args.map_topic, ns),
            "gain_map": naming.resolve(args.gain_topic, ns), "goal": naming.resolve(args.goal_topic, ns),
            "action": naming.resolve(args.action, ns)}


def robot_plan_topics(robots, leaf: str, ns: str) -> dict[str, str]:
    """Each robot's followed-path topic, `<ns>/<robot>/<leaf>` (Nav2's `plan` in a robot's namespace); a robot
    id that is no ROS name (ids may hold '-' and '.') gets none, with a warning.

    >>> robot_plan_topics(["r1", "r-2"], "plan", "/scott")
    {'r1': '/scott/r1/plan'}
    """
    out = {}
    for robot in robots:
        try:
            out[robot] = naming.resolve(f"{robot}/{leaf}", ns)
        except InputError as e:
            log.warning("robot %s's paths are not published on ROS: %s", robot, e.message)
    return out


def convention_names(text: str) -> list[str]:
    """`bridge,rmw_zenoh` -> the conventions, each known and named once.

    >>> convention_names("rmw_zenoh, bridge")
    ['rmw_zenoh', 'bridge']
    """
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names or len(set(names)) != len(names) or not set(names) <= set(naming.CONVENTIONS):
        raise InputError("bad_param", f"--conventions must list {' and/or '.join(naming.CONVENTIONS)}, each once "
                         f"(got '{text}')")
    return names


def _drop(payload: bytes) -> None:
    """The publisher of a robot whose id is no ROS name."""


def _threshold(value: float) -> float:
    if not 0.0 <= value <= 1.0:
        raise InputError("bad_threshold", f"--threshold must lie in [0, 1], got {value:g}")
    return value


def main(argv=None) -> int:
    env = os.environ.get
    p = base_parser("ros2", __doc__.splitlines()[0])
    p.add_argument("--conventions", default=env("SCOTT_ROS2_CONVENTIONS", "bridge,rmw_zenoh"),
                   help="bridge (zenoh-bridge-ros2dds) and/or rmw_zenoh, comma-separated (env SCOTT_ROS2_CONVENTIONS)")
    p.add_argument("--domain-id", type=int, default=int(env("ROS_DOMAIN_ID") or 0), help="rmw_zenoh's ROS_DOMAIN_ID")
    p.add_argument("--namespace", default=env("SCOTT_ROS2_NAMESPACE", "/scott"),
                   help="ROS namespace of the node and its names (env SCOTT_ROS2_NAMESPACE)")
    p.add_argument("--bridge-namespace", default=env("SCOTT_ROS2_BRIDGE_NAMESPACE", "/"),
                   help="the zenoh-bridge-ros2dds `namespace` setting, its keys' prefix "
                        "(env SCOTT_ROS2_BRIDGE_NAMESPACE)")
    p.add_argument("--node", default=env("SCOTT_ROS2_NODE", "scott_dt"), help="node name (rmw_zenoh tokens)")
    p.add_argument("--frame", default=env("SCOTT_ROS2_FRAME", convert.MAP_FRAME), help="the map frame")
    p.add_argument("--robots", default=env("SCOTT_DT_ROBOTS", "r1,r2"), help="robot ids (env SCOTT_DT_ROBOTS)")
    p.add_argument("--robot", default=env("SCOTT_ROS2_ROBOT", ""), help="whose pose starts plans (default: the first)")
    p.add_argument("--threshold", type=float, default=float(env("SCOTT_ROS2_THRESHOLD", "0.7")),
                   help="G for goals that name none (env SCOTT_ROS2_THRESHOLD)")
    p.add_argument("--method", default=env("SCOTT_ROS2_METHOD") or None, help="method (default: the planner's)")
    p.add_argument("--pose-rate", type=float, default=float(env("SCOTT_ROS2_POSE_RATE", "10")),
                   help="poses forwarded per robot and second at most")
    for flag, default in (("plan-topic", "plan"), ("map-topic", "map"), ("gain-topic", "gain_map"),
                          ("goal-topic", "goal_pose"), ("action", "compute_path_to_pose"), ("pose-topic", "pose"),
                          ("odom-topic", "odom"), ("robot-plan-topic", "plan")):
        p.add_argument(f"--{flag}", default=default, help=f"ROS name, relative to the namespace (default {default})")
    args = p.parse_args(argv)
    try:  # bad flags end here, before any session opens
        convention_names(args.conventions)
        topics(args, naming.namespace(args.namespace))
        naming.namespace(args.bridge_namespace)
        naming.RmwZenoh(args.domain_id, node=args.node)
        _threshold(args.threshold)
    except InputError as e:
        p.error(e.message)
    if not args.pose_rate > 0:
        p.error("--pose-rate must be positive")
    return Ros2Service(args).svc.run()


if __name__ == "__main__":
    sys.exit(main())
