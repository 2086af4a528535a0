"""robot: the robot simulator (pybullet): drives planned paths in the twin and measures what the robots experienced.

inputs:  get dt/<scene>/robot/<id>/navigate     payload a navigate message (a path, or a planner job id, and
                                                 optionally its `truth`: TruthParams, common/twin/truth.py, and
                                                 `replan`: ReplanParams, common/twin/replan.py), or
                                                 selector job=<plan job id>[;reset=true][;threshold=G][;<RobotParams field>=...]
         get dt/<scene>/robot/<id>/trajectory   the robot's last finished drive
         get dt/<scene>/drives/<id>[/<part>|/result?wait=S|/cancel]   the drive jobs (services/_jobs.py)
         dt/<scene>/gainmap                     followed: a new map while idle reloads the world (its robots where they stand); while a
                                                 replanning drive runs, a version that breaks its plan's
                                                 promise asks for a new plan (services/robot/replan.py)
         get dt/<scene>/jobs/<id>/result        the path of a planner job named by navigate
         get dt/<scene>/plan                    a replanning drive's new plans (from the robot's waypoint,
                                                 with the trip's surplus), followed to their result
outputs: reply a drive job handle;  put dt/<scene>/robot/<id>/pose at >= 10 Hz of simulated time, and once
                                                 more when a drive ends (done, cancelled or failed):
                                                 where the robot stopped, speed and yaw rate 0
         put dt/<scene>/robot/<id>/gain         what it measures while it drives: the drive's radio truth at its
                                                 true pose at 10 Hz of simulated time, a measurements message
                                                 (schemas.measurements_msg) every 0.5 s of it, the rest at the end
         put dt/<scene>/robot/<id>/path         the path it follows: at a drive's start ("start") and at each
                                                 replan it adopts (schemas.robot_path_msg)
         put dt/<scene>/drives/<id>/{progress,result}  (a replanning drive's result keeps its `replans`)
One thread steps the physics while any drive runs; every robot of the scene shares one world.
Drive jobs persist in `<state-dir>/robot-<scene>-jobs.sqlite` (services/_jobs.py): after a restart
a finished drive still answers, an unfinished one is ended `interrupted` (the simulated world it
drove in is gone).  A navigate may carry `request_id` (and `client`): a retried one returns the
same drive job instead of starting another.  The radio truth's prior is the gainmap service's map
before calibration (`get dt/<scene>/gainmap?prior`, signed), fetched when the scene changes (else the
map itself, when that service gives none): a calibrated map rebuilds the world the robots check paths
on, never the truth they measure.
"""

from __future__ import annotations

import logging
import os
import queue
import sys
import threading

import math

from pathlib import Path

from common import keys, schemas
from common.dtmap import cache_root
from common.errors import Cancelled, InputError
from common.params import number
from common.robot.params import RobotParams
from common.robot.paths import check_path
from common.robot.world import World
from common.scenes import Scene, load_scene
from common.twin.replan import ReplanParams
from common.twin.truth import TruthParams
from services._jobdb import JobDB
from services._jobs import JobContext, JobStore
from services._submit import request_identity
from services._runtime import (MapFollower, Service, base_parser, get_replies, map_from_sample, msg_reply, put_msg,
                               scene_cells)
from services.robot.replan import Replanner

log = logging.getLogger("scott-dt")
SELECTOR = {"job", "reset", "threshold", "encoding", "_raw", "request_id", "client"}
TICK_S = 0.05  # wall seconds between a replanning drive's looks at its trip


class RobotService:
    def __init__(self, args):
        self.args = args
        self.ids = [keys.chunk(r.strip(), "robot id") for r in args.robots.split(",") if r.strip()]
        self.last: dict[str, dict] = {}       # robot id -> its last finished drive
        self.busy: set[str] = set()
        self.lock = threading.Lock()
        self.wake = threading.Event()
        self.out: queue.SimpleQueue = queue.SimpleQueue()  # (key, msg) from the stepping thread
        self.svc = Service("robot", args, details=self.details)
        self.world: World | None = None
        self.pending_map = None
        self.prior: tuple[str, object] | None = None  # (scene hash, the radio truth's prior map)
        self.maps = MapFollower(self.svc, on_change=self.on_map)
        self.on_map(self.maps.wait(args.map_timeout))
        self.jobs = JobStore(self.svc, keys.drives(args.scene), parts=keys.DRIVE_PARTS, workers=max(2, len(self.ids)),
                             db=JobDB(Path(args.state_dir) / f"robot-{args.scene}-jobs.sqlite"))
        self.svc.serve([keys.robot(args.scene, "*", "navigate"), keys.robot(args.scene, "*", "trajectory")],
                       self.query, workers=2)
        for target in (self.physics, self.publish):
            threading.Thread(target=target, name=target.__name__, daemon=True).start()

    def details(self) -> dict:
        with self.lock:
            poses = {r: [round(v, 3) for v in self.world.pose(r)] for r in self.world.robots} if self.world else {}
        return {"robots": self.ids, "busy": sorted(self.busy), "poses": poses, "map_version": self.maps.version}

    # -- the world ------------------------------------------------------------
    def on_map(self, gmap) -> None:
        """A new map (or scene) while idle rebuilds the world; while robots drive, after they stop."""
        with self.lock:
            if self.busy:
                self.pending_map = gmap
                return
            self._rebuild(gmap)

    def _rebuild(self, gmap) -> None:
        scene = self.scene()
        if self.prior is None or self.prior[0] != scene.content_hash():
            self.prior = (scene.content_hash(), self.prior_map(gmap))
        old, self.world = self.world, World(scene, gmap, prior=self.prior[1])
        if old is not None:
            for robot_id in old.robots:  # a new map (a calibration, a moved AP) moves no robot
                try:
                    self.world.add_robot(robot_id, *old.pose(robot_id))
                except InputError as e:  # its place is a box now (a scene update): it goes
                    log.warning("robot %s left the world: %s", robot_id, e.message)
            old.close()
        self.pending_map = None
        log.info("world built for map %s (%d boxes)", gmap.version, len(scene.boxes))

    def scene(self) -> Scene:
        """The scene as the gainmap service holds it now (its walls and obstacles), else the bundled one."""
        for reply in self.svc.session.get(keys.scene_config(self.args.scene), timeout=3.0):
            try:
                return Scene.from_dict(schemas.from_reply(reply)["scene"])
            except (InputError, KeyError) as e:
                log.warning("scene from the gainmap service unusable (%s); using the bundled one", e)
        return load_scene(self.args.scene)

    def prior_map(self, gmap):
        """The gainmap service's map before calibration (signed), else `gmap` (an older service, none up)."""
        for reply in get_replies(self.svc.session, f"{keys.gainmap(self.args.scene)}?prior", timeout=3.0):
            try:
                if reply.ok is not None:
                    return map_from_sample(reply.ok, self.svc.key, scene_cells(self.args.scene))
            except InputError as e:
                log.warning("prior map from the gainmap service unusable (%s)", e.message)
        log.warning("no prior map from the gainmap service: the radio truth starts from map %s", gmap.version)
        return gmap

    def physics(self) -> None:
        """The one stepping thread: runs while any drive does, sleeps otherwise."""
        while True:
            self.wake.wait()
            self.wake.clear()
            while self.world is not None and self.world.step():
                pass

    def publish(self) -> None:
        """Zenoh puts for what the stepping thread emitted (it must not block on the network)."""
        while True:
            key, msg = self.out.get()
            put_msg(self.svc.session, key, msg)

    # -- queries --------------------------------------------------------------
    def query(self, query, params):
        robot_id, part = keys.parse_robot(self.args.scene, str(query.key_expr))
        if robot_id not in self.ids:
            raise InputError("unknown_robot", f"no robot '{robot_id}' in scene '{self.args.scene}' "
                             f"(robots: {', '.join(self.ids)})")
        if part == "trajectory":
            if robot_id not in self.last:
                raise InputError("not_ready", f"robot '{robot_id}' has not finished a drive yet")
            return msg_reply(self.last[robot_id], params)
        client, request_id = request_identity(params)
        held = request_id and self.jobs.find(client, request_id)
        if held:  # a retried navigate: the drive it started, not a second one
            return msg_reply(self.jobs.handle(held), params)
        msg = schemas.from_sample(query) if query.payload is not None else self.selector(params)
        if msg.get("kind") != "navigate":
            raise InputError("bad_message", f"expected a 'navigate' message, got '{msg.get('kind')}'")
        path, threshold, planner_job = self.resolve_path(msg)
        robot = RobotParams.from_dict(msg.get("params") or {})
        replan = replan_params(msg.get("replan"), threshold)
        # the robot measures when the drive asks (its truth, or a replanning drive): a drive that does not
        # leaves the twin's map as it is (the paper's evaluation plans every run on the same map)
        truth = None if msg.get("truth") is None and not replan else TruthParams.from_dict(msg.get("truth") or {})
        with self.lock:
            if robot_id in self.busy:
                raise InputError("robot_busy", f"robot '{robot_id}' is driving: cancel its drive first")
            self.busy.add(robot_id)
        try:
            mission, progress, gains = self.start(robot_id, path, robot, truth, threshold, bool(msg.get("reset")))
        except BaseException:
            self.idle(robot_id)
            raise
        request = {"robot": robot_id, "path": path, "threshold": threshold, "plan_job": planner_job,
                   "params": robot.to_dict(), "truth": truth and truth.to_dict(), "map_version": self.maps.version,
                   **({"replan": replan.to_dict()} if replan else {})}
        replanner = replan and Replanner(self, robot_id, mission, path, threshold, replan)
        try:
            job = self.jobs.submit("navigate", request,
                                   lambda ctx: self.follow(ctx, robot_id, mission, progress, request, replanner),
                                   client=client, request_id=request_id)
        except BaseException:  # the drive could not be recorded: stop it, nobody could follow it
            mission.cancel()
            self.idle(robot_id)
            raise
        gains.named(job.id)
        if replanner:
            replanner.drive = job.id
        self.out.put((keys.robot(self.args.scene, robot_id, "path"),
                      schemas.robot_path_msg(robot_id, job.id, 0.0, "start", path, map_version=self.maps.version)))
        return msg_reply(self.jobs.handle(job), params)

    def selector(self, params: dict) -> dict:
        """A navigate message from `job=<id>[;reset=true][;threshold=G][;<RobotParams field>=...]`."""
        if not params.get("job"):
            raise InputError("missing_param", "navigate needs a path (a navigate message as payload) or job=<plan job id>")
        robot = RobotParams.typed({k: v for k, v in params.items() if k not in SELECTOR})
        threshold = None if params.get("threshold") is None else number(params["threshold"], "parameter 'threshold'")
        return schemas.navigate(job=params["job"], reset=params.get("reset") == "true", params=robot,
                                threshold=threshold)

    def resolve_path(self, msg: dict) -> tuple[list, float | None, str | None]:
        """The path to drive: the message's own, or a finished planner job's."""
        threshold = msg.get("threshold")
        if msg.get("path") is not None:
            return msg["path"], threshold, None
        job = keys.chunk(str(msg.get("job")), "job id")
        replies = get_replies(self.svc.session, keys.job(self.args.scene, job, "result"), timeout=5.0)
        if not replies:
            raise InputError("unknown_job", f"no planner answered for job '{job}': is the planner up?")
        result = schemas.from_reply(replies[0])
        plan = result.get("result") or {}
        if result.get("state") != "done" or not plan.get("path"):
            raise InputError("no_path", f"planner job '{job}' has no path to drive (state {result.get('state')})")
        return plan["path"], plan.get("threshold") if threshold is None else threshold, job

    def start(self, robot_id: str, path, robot: RobotParams, truth: TruthParams | None, threshold, reset: bool):
        world = self.world
        points = check_path(world.gmap, path, world.scene.bounds, world.geometry.body_radius)  # before anything moves
        if robot_id not in world.robots or reset:
            if robot_id in world.robots:
                world.remove_robot(robot_id)
            world.add_robot(robot_id, float(points[0][0]), float(points[0][1]), _heading(points))
        pose_key = keys.robot(self.args.scene, robot_id, "pose")
        progress: dict = {}  # the latest progress message, read by the drive job
        gains = GainStream(self.out, keys.robot(self.args.scene, robot_id, "gain"))
        emitted = {"pose": lambda m: self.out.put((pose_key, schemas.pose(m))),
                   "progress": progress.update, "gain": gains.put}
        mission = world.start(robot_id, path, robot, threshold=threshold, truth=truth,
                              emit=lambda part, m: emitted.get(part, _drop)(m))
        self.wake.set()
        return mission, progress, gains

    def follow(self, ctx: JobContext, robot_id: str, mission, progress: dict, request: dict,
               replanner: Replanner | None = None) -> dict:
        """The drive job: progress while the robot drives (and its replans), then its result (a cancel stops
        the robot)."""
        try:
            while not mission.done:
                if ctx.should_stop():
                    mission.cancel()
                p = dict(progress)
                if p:
                    ctx.progress("drive", min(0.99, p["fraction"]), f"t = {p['t']:.1f} s, "
                                 f"{p['distance_to_goal']:.2f} m to go, {p['collisions']} collision(s)")
                if replanner:
                    replanner.tick()
                mission.wait(TICK_S if replanner else 0.2)
            result = {**mission.result.to_dict(), "path": request["path"], "plan_job": request["plan_job"],
                      "map_version": request["map_version"],
                      **({"replans": replanner.close()} if replanner else {})}
            self.last[robot_id] = {"v": schemas.V, "kind": "drive", **result}
            if mission.result.reason == "cancelled" and ctx.should_stop():
                raise Cancelled("cancelled", f"drive of robot '{robot_id}' cancelled at t = "
                                f"{mission.result.sim_time_s:.1f} s")
            verdict = "reached the goal" if mission.result.reached else f"did not arrive: {mission.result.message}"
            return {"result": result, "message": f"robot {robot_id} {verdict}"}
        finally:
            self.idle(robot_id)

    def idle(self, robot_id: str) -> None:
        with self.lock:
            self.busy.discard(robot_id)
            if not self.busy and self.pending_map is not None:
                self._rebuild(self.pending_map)


class GainStream:
    """A drive's "gain" batches as measurements messages on its robot's key, each naming the drive: held
    until the drive job has its id (`named`), since the mission starts, and may measure, before it."""

    def __init__(self, out: queue.SimpleQueue, key: str):
        self.out, self.key = out, key
        self.drive: str | None = None
        self.held: list[dict] = []
        self.lock = threading.Lock()

    def put(self, batch: dict) -> None:
        with self.lock:
            if self.drive is None:
                self.held.append(batch)
            else:
                self._send(batch)

    def named(self, drive: str) -> None:
        with self.lock:
            self.drive = drive
            for batch in self.held:
                self._send(batch)
            self.held.clear()

    def _send(self, b: dict) -> None:
        self.out.put((self.key, schemas.measurements_msg(b["robot"], self.drive, b["t"], b["x"], b["y"],
                                                         b["gain_db"])))


def replan_params(raw, threshold) -> ReplanParams | None:
    """A navigate's `replan` (None: no replanning); replanning needs the drive's G."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise InputError("bad_param", f"replan must be a mapping of its parameters, got {type(raw).__name__}")
    if threshold is None:
        raise InputError("missing_param", "a replanning drive needs its gain threshold G (threshold)")
    return ReplanParams.from_dict(raw)


def _drop(msg) -> None:
    """Parts nobody publishes (the lidar's scans, the final result: the job carries it)."""


def _heading(path) -> float:
    (x0, y0), (x1, y1) = path[0], path[1] if len(path) > 1 else path[0]
    return math.atan2(y1 - y0, x1 - x0)


def main(argv=None) -> int:
    env = os.environ.get
    p = base_parser("robot", __doc__.splitlines()[0])
    p.add_argument("--robots", default=env("SCOTT_DT_ROBOTS", "r1,r2"), help="robot ids (env SCOTT_DT_ROBOTS)")
    p.add_argument("--map-timeout", type=float, default=float(env("SCOTT_DT_MAP_TIMEOUT", "60")),
                   help="seconds to wait for the first gain map (env SCOTT_DT_MAP_TIMEOUT)")
    p.add_argument("--state-dir", default=env("SCOTT_DT_STATE_DIR") or str(cache_root() / "state"),
                   help="where the robot keeps its drive jobs across restarts (env SCOTT_DT_STATE_DIR)")
    return RobotService(p.parse_args(argv)).svc.run()


if __name__ == "__main__":
    sys.exit(main())
