"""The simulated room: one pybullet client (DIRECT, no GUI), the scene's boxes, any number of robots.

The static world is built from the same `Scene` the gain map was computed from: every
wall and obstacle as a solid box from the floor to its height (tables included -- the
robot cannot pass under them), the room's four walls around its bounds, and a floor.

Threads: the service runs one thread that calls `step()` while `active`; `add_robot`,
`start`, `remove_robot` and `close` may come from other threads (one lock guards the
physics client; `step` holds it for one control period and paces, when asked to, outside
it), and `Mission.cancel()` from anywhere.  `emit` and `should_stop` run in the stepping
thread under that lock: keep them quick (queue the message, read a flag).

All robots share the physics and control rates of the missions that run: a mission whose
`physics_hz` or `control_hz` differ from the running ones' is refused (`rate_conflict`);
an idle world adopts the next mission's.  Real-time pacing holds while any running
mission asks for it.  A robot whose mission ends (reached, cancelled or failed) stops
where it is and stands still until its next one; the mission's last pose message says
so (`Mission.rest`).  Same scene, robots, paths and seeds: the same trajectories.

The radio truth a robot measures (common/twin/truth.py) is the `prior` map's -- by default
the map the world was built from -- changed as each drive's `truth` says; the map the
robots plan and check paths on may move on (a calibrated map) while the prior stays.
"""

from __future__ import annotations

import math
import threading
import time
from functools import partial

import numpy as np
import pybullet as pb

from common.errors import InputError
from common.gainmap import GainMap
from common.robot.body import GEOMETRY, MOTOR_TORQUE, lidar_scan, load_body
from common.robot.mission import Mission
from common.robot.params import RobotParams
from common.robot.paths import Polyline, as_points, check_path
from common.scenes import Scene
from common.twin.truth import RadioTruth, TruthParams, check_grid

# A map keeps every free waypoint, and every move the planners allow, r/2 + clearance from
# any box; the body must fit into that with this much left for tracking error [m].
TRACKING_MARGIN = 0.015
ROOM_WALL = 0.2   # thickness of the room's walls, outside its bounds [m]
ON_PATH = 0.01    # a robot this close to a path's first point starts on it [m]
LIDAR_START = 0.002     # rays begin this far outside the body [m]
SOLVER_ITERATIONS = 20  # pybullet's default is 50; 20 steps 1.6x faster, contact slip a few mm either way


class World:
    """A room with robots; `start` missions, `step` them, `close` at the end.

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> world = World(load_scene("lab"), default_gainmap("lab"))
    >>> world.add_robot("r1", -2.475, -1.0, 0.0)
    >>> mission = world.start("r1", [[-2.475, -1.0], [-2.255, -1.0]])
    >>> while world.step():
    ...     pass
    >>> mission.result.reached, mission.result.collision_count, mission.result.sim_time_s < 3
    (True, 0, True)
    >>> world.close()
    """

    def __init__(self, scene: Scene, gmap: GainMap, *, prior: GainMap | None = None):
        check_grid(scene, gmap)
        if prior is not None:
            check_grid(scene, prior)
        room = scene.resolution / 2 + scene.clearance
        if GEOMETRY.body_radius + TRACKING_MARGIN > room + 1e-9:
            raise InputError("robot_too_big", f"the map keeps paths {room:.3f} m from boxes, but the robot needs "
                             f"{GEOMETRY.body_radius + TRACKING_MARGIN:.3f} m (body radius {GEOMETRY.body_radius:g} m "
                             f"+ {TRACKING_MARGIN:g} m tracking margin): compute the map with clearance >= "
                             f"{GEOMETRY.body_radius + TRACKING_MARGIN - scene.resolution / 2:.3f} m")
        self.scene, self.gmap = scene, gmap
        self.prior = gmap if prior is None else prior  # the radio truth's map
        self.geometry = GEOMETRY
        self._lock = threading.RLock()
        self._client = pb.connect(pb.DIRECT)
        self._names: dict[int, str] = {}      # body id -> name, for collisions
        self._robots: dict[str, tuple[int, tuple[int, int]]] = {}
        self._missions: dict[str, Mission] = {}
        self._rates = (240.0, 60.0)
        self._pace = None                      # (wall, sim) time when real-time pacing began
        self.t = 0.0                           # simulated time [s]
        self.physics_steps = 0
        self._build()

    # -- the static world --------------------------------------------------------
    def _build(self) -> None:
        c = self._client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=1 / self._rates[0], deterministicOverlappingPairs=1,
                                     numSolverIterations=SOLVER_ITERATIONS,
                                     physicsClientId=c)
        self._floor = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c),
                                         physicsClientId=c)
        xmin, xmax, ymin, ymax = self.scene.bounds
        h, w = self.scene.height, ROOM_WALL
        room = [("room-west", (xmin - w, ymin - w), (xmin, ymax + w)),
                ("room-east", (xmax, ymin - w), (xmax + w, ymax + w)),
                ("room-south", (xmin, ymin - w), (xmax, ymin)), ("room-north", (xmin, ymax), (xmax, ymax + w))]
        for name, lo, hi, height in [(b.name, b.min, b.max, b.height) for b in self.scene.boxes] + \
                                    [(n, lo, hi, h) for n, lo, hi in room]:
            half = [(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, height / 2]
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
            body = pb.createMultiBody(0, shape, basePosition=[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, height / 2],
                                      physicsClientId=c)
            self._names[body] = name

    # -- robots ------------------------------------------------------------------
    def add_robot(self, robot_id: str, x: float, y: float, yaw: float = 0.0) -> None:
        """Place a robot, wheels on the floor; InputError if the place is taken, off the map or in a box."""
        if not (isinstance(robot_id, str) and robot_id):
            raise InputError("bad_robot", f"a robot id must be a non-empty string, got {robot_id!r}")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (x, y, yaw)):
            raise InputError("bad_pose", f"robot pose must be finite numbers, got ({x!r}, {y!r}, {yaw!r})")
        with self._lock:
            if robot_id in self._robots:
                raise InputError("robot_exists", f"there is already a robot '{robot_id}'")
            self._check_place(robot_id, x, y)
            for other in self._robots:
                ox, oy, _ = self.pose(other)
                if math.hypot(x - ox, y - oy) < 2 * self.geometry.body_radius:
                    raise InputError("robot_overlap", f"robot '{robot_id}' at ({x:g}, {y:g}) would overlap "
                                     f"robot '{other}' at ({ox:.3f}, {oy:.3f})")
            body, wheels = load_body(self._client, x, y, yaw)
            self._robots[robot_id] = (body, wheels)
            self._names[body] = f"robot:{robot_id}"

    def _check_place(self, robot_id: str, x: float, y: float) -> None:
        self.gmap.snap(x, y, f"robot '{robot_id}' at")
        xmin, xmax, ymin, ymax = self.scene.bounds
        gap = min(x - xmin, xmax - x, y - ymin, ymax - y)
        if gap < self.geometry.body_radius:
            raise InputError("at_wall", f"robot '{robot_id}' at ({x:g}, {y:g}) is {max(gap, 0):.3f} m from the "
                             f"room's wall; its body needs {self.geometry.body_radius:g} m")

    def remove_robot(self, robot_id: str) -> None:
        """Take a robot out of the room (not while it drives a mission)."""
        with self._lock:
            body, _ = self._robot(robot_id)
            if robot_id in self._missions:
                raise InputError("robot_busy", f"robot '{robot_id}' is driving a mission: cancel it first")
            pb.removeBody(body, physicsClientId=self._client)
            del self._robots[robot_id], self._names[body]

    @property
    def robots(self) -> list[str]:
        return list(self._robots)

    def pose(self, robot_id: str) -> tuple[float, float, float]:
        """The robot's true (x, y, yaw)."""
        with self._lock:
            body, _ = self._robot(robot_id)
            (x, y, _), q = pb.getBasePositionAndOrientation(body, physicsClientId=self._client)
            return x, y, pb.getEulerFromQuaternion(q)[2]

    def _robot(self, robot_id: str):
        try:
            return self._robots[robot_id]
        except KeyError:
            raise InputError("unknown_robot", f"no robot '{robot_id}' (robots: {', '.join(self._robots) or 'none'})") \
                from None

    # -- missions ----------------------------------------------------------------
    def start(self, robot_id: str, path, params: RobotParams | None = None, *, threshold: float | None = None,
              emit=None, should_stop=None, validate: bool = True, truth: TruthParams | None = None) -> Mission:
        """Check the path, then send the robot along it from where it stands.

        The path is refused before anything moves: `empty_path`, `bad_path`, `off_map`,
        `path_in_obstacle`, `path_at_wall`.  A robot more than ON_PATH from the first point
        drives there first, and that leg is checked too.  `threshold` is G, reported back
        with the gains.  `truth`: what the robot measures (None: it measures nothing;
        `TruthParams()`: the prior as it is, no noise); its events' `at_fraction` resolve against
        the planned path's nominal drive time, its length at max_speed.  `validate=False` drives the path unchecked: for
        experiments that mean to hit something, never for requests.
        """
        params = params or RobotParams()
        planned = as_points(path)
        radio = None if truth is None else RadioTruth(  # built before the lock: an event's model maps take time
            self.scene, self.prior, truth.resolved(Polyline(planned).length / params.max_speed))
        if threshold is not None and not (isinstance(threshold, (int, float)) and not isinstance(threshold, bool)
                                          and 0.0 <= threshold <= 1.0):
            raise InputError("bad_threshold", f"gain threshold G must lie in [0, 1], got {threshold!r}")
        with self._lock:
            body, wheels = self._robot(robot_id)
            if robot_id in self._missions:
                raise InputError("robot_busy", f"robot '{robot_id}' is already driving a mission")
            rates = (params.physics_hz, params.control_hz)
            if self._missions and rates != self._rates:
                raise InputError("rate_conflict", f"running missions use physics_hz {self._rates[0]:g} and control_hz "
                                 f"{self._rates[1]:g}; this one asks for {rates[0]:g} and {rates[1]:g}")
            x, y, yaw = self.pose(robot_id)
            tracked = self._tracked(planned, x, y, "the path's start" if validate else None)
            if not self._missions and rates != self._rates:
                self._rates = rates
                pb.setPhysicsEngineParameter(fixedTimeStep=1 / rates[0], physicsClientId=self._client)
            mission = Mission(robot_id, planned, tracked, params, self.geometry, self.gmap, self.scene, (x, y, yaw),
                              self._wheel_angles(body, wheels), threshold=threshold, emit=emit,
                              should_stop=should_stop, truth=radio)
            self._missions[robot_id] = mission
            return mission

    def switch(self, robot_id: str, path, on_adopted=None) -> None:
        """Hand a driving robot a new path (a replan), checked as `start` checks one, with the leg from where the
        robot stands to its start; the mission takes it over at its next control period (`Mission.switch`)."""
        planned = as_points(path)
        with self._lock:
            mission = self._missions.get(robot_id)
            if mission is None:
                raise InputError("not_driving", f"robot '{robot_id}' is not driving a mission")
            x, y, _ = self.pose(robot_id)
            mission.switch(planned, self._tracked(planned, x, y, "the new path's start"), on_adopted)

    def _tracked(self, planned: np.ndarray, x: float, y: float, start: str | None) -> np.ndarray:
        """The path the robot tracks from (x, y): `planned`, led by the leg to its start when it stands more
        than ON_PATH away; both checked (naming `start` for the leg) unless `start` is None."""
        tracked = planned if math.hypot(*(planned[0] - (x, y))) <= ON_PATH else np.vstack([[x, y], planned])
        if start is not None:
            check_path(self.gmap, planned, self.scene.bounds, self.geometry.body_radius)
            if len(tracked) > len(planned):
                try:
                    check_path(self.gmap, tracked[:2], self.scene.bounds, self.geometry.body_radius)
                except InputError as e:
                    raise InputError(e.code, f"from the robot's position to {start}: {e.message}") from None
        return tracked

    @property
    def active(self) -> bool:
        """Whether any mission is running (the service steps while this is true)."""
        return bool(self._missions)

    def step(self) -> bool:
        """Advance every running mission one control period; returns whether any is still running."""
        with self._lock:
            if not self._missions:
                self._pace = None
                return False
            c, (physics_hz, control_hz) = self._client, self._rates
            running = list(self._missions.items())
            for robot_id, m in running:
                body, wheels = self._robots[robot_id]
                (x, y, _), q = pb.getBasePositionAndOrientation(body, physicsClientId=c)
                lin, ang = pb.getBaseVelocity(body, physicsClientId=c)
                yaw = pb.getEulerFromQuaternion(q)[2]
                p = m.params
                scan = partial(lidar_scan, c, x, y, yaw, p.lidar_beams, p.lidar_range,
                               self.geometry.body_radius + LIDAR_START) if p.lidar else None
                omega = m.control((x, y, yaw), (lin[0] * math.cos(yaw) + lin[1] * math.sin(yaw), ang[2]),
                                  self._wheel_angles(body, wheels), scan)
                if m.done:
                    self._stop(body, wheels)
                    m.rest()
                self._drive(body, wheels, omega or (0.0, 0.0))
            substeps = int(round(physics_hz / control_hz))
            for k in range(substeps):
                pb.stepSimulation(physicsClientId=c)
                for robot_id, m in running:
                    if not m.done:
                        m.touch(m.t + (k + 1) / physics_hz, self._contacts(self._robots[robot_id][0]))
            self.physics_steps += substeps
            self.t += 1 / control_hz
            for robot_id, m in running:
                if m.done:
                    del self._missions[robot_id]
                else:
                    m.advance(1 / control_hz)
            pace = any(m.params.realtime for _, m in running)
            if not pace:
                self._pace = None
            elif self._pace is None:
                self._pace = (time.perf_counter(), self.t)
            wake = None if self._pace is None else self._pace[0] + (self.t - self._pace[1])
            still = bool(self._missions)
        if wake is not None:
            delay = wake - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # far behind (a slow machine): pace from here rather than rush
                self._pace = None
        return still

    def run(self) -> None:
        """Step until no mission runs."""
        while self.step():
            pass

    def close(self) -> None:
        """Cancel every mission and free the physics client."""
        with self._lock:
            for m in self._missions.values():
                m.cancel()
            if self._client is not None and self._missions:
                self.step()
            if self._client is not None:
                pb.disconnect(physicsClientId=self._client)
                self._client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- pybullet details ----------------------------------------------------------
    def _wheel_angles(self, body: int, wheels) -> tuple[float, float]:
        states = pb.getJointStates(body, wheels, physicsClientId=self._client)
        return states[0][0], states[1][0]

    def _stop(self, body: int, wheels) -> None:
        """A robot whose mission just ended stands still from here, where it is (a simulated instant
        stop: braking from top speed would take it ~0.1 s and a few mm further)."""
        c = self._client
        pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=c)
        for joint, (angle, *_) in zip(wheels, pb.getJointStates(body, wheels, physicsClientId=c)):
            pb.resetJointState(body, joint, angle, 0.0, physicsClientId=c)

    def _drive(self, body: int, wheels, omega) -> None:
        pb.setJointMotorControlArray(body, wheels, pb.VELOCITY_CONTROL, targetVelocities=list(omega),
                                     forces=[MOTOR_TORQUE, MOTOR_TORQUE], physicsClientId=self._client)

    def _contacts(self, body: int) -> dict:
        """{name: (x, y)} of the bodies other than the floor that the robot touches now."""
        touching = {}
        for cp in pb.getContactPoints(bodyA=body, physicsClientId=self._client):
            if cp[2] != self._floor and cp[8] <= 0.0:
                touching.setdefault(self._names.get(cp[2], f"body:{cp[2]}"), cp[5][:2])
        return touching


def drive(scene: Scene, gmap: GainMap, path, params: RobotParams | None = None, *, threshold: float | None = None,
          start_pose=None, emit=None, should_stop=None, validate: bool = True, truth: TruthParams | None = None):
    """Drive one robot along one path in a fresh world, to the end: a DriveResult.

    The robot starts at `start_pose` (x, y, yaw), by default on the path's first point
    facing along its first segment; it measures `truth` (World.start).

    >>> from common.dtmap import default_gainmap
    >>> from common.scenes import load_scene
    >>> r = drive(load_scene("lab"), default_gainmap("lab"), [[-2.475, -1.0], [-2.255, -1.0], [-2.145, -0.89]])
    >>> r.reached, r.collision_count, r.tracking_error_max < 0.01
    (True, 0, True)
    """
    points = as_points(path)
    if start_pose is None:
        step = next((q - points[0] for q in points[1:] if np.hypot(*(q - points[0])) > 1e-9), np.array([1.0, 0.0]))
        start_pose = (float(points[0][0]), float(points[0][1]), math.atan2(step[1], step[0]))
    with World(scene, gmap) as world:
        world.add_robot("robot", *start_pose)
        mission = world.start("robot", points, params, threshold=threshold, emit=emit, should_stop=should_stop,
                              validate=validate, truth=truth)
        world.run()
        return mission.result
