"""One robot driving one path: odometry, control, recording and the end of the drive.

A Mission knows nothing of pybullet: each control period the World hands it the
wheel encoders and the true pose, and gets wheel speeds back; after each physics
step it hands it the bodies the robot touches.  Control sees only the estimate:
odometry from the encoders, started at the true pose, replaced by a localizer's
noisy fix localization_hz times a second; the true pose goes into the record and
into the localizer's fixes.  The World calls these under its lock; `cancel` may
be called from any thread.

Messages through `emit(part, msg)`: "pose" at pose_hz, "progress" every simulated
second, "scan" at pose_hz when the lidar is on, "gain" (what the receiver measures: the
drive's radio truth, common/twin/truth.py, sampled at the true pose at GAIN_HZ) in batches
of MEASURE_BATCH samples and the rest at the end, "result" once, at the end, then a last
"pose" once the World has stopped the robot (`rest`: the trajectory's last point, speed
and yaw rate 0), whether the drive reached its goal, was cancelled or failed.  A batch is
{robot, t, x, y, gain_db}, equal-length lists (schemas.measurements_msg adds the drive).
A contact with a body counts as a new collision when the robot had not touched
that body for COLLISION_GAP simulated seconds (scraping along a wall is one).

Replanning (common/twin/replan.py): whoever drives the mission reads what it measured (`samples`) and may
hand it a new path (`switch`, from any thread): the mission keeps following its current path until its next
control period, then follows the new one from where it is (speed kept), and records it in `paths`.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

import numpy as np

from common.gainmap import GainMap
from common.robot.body import Geometry, Odometry
from common.robot.control import PurePursuit
from common.robot.params import RobotParams
from common.robot.paths import Polyline
from common.robot.result import (GAIN_HZ, DriveResult, clearance, gains_at, measurement_record, path_gain,
                                 tracking_errors)
from common.twin.replan import passed, trip_summary
from common.twin.truth import RadioTruth

Emit = Callable[[str, dict], None]
COLLISION_GAP = 0.5   # s without touching a body before touching it again is a new collision
PROGRESS_PERIOD = 1.0  # s between progress messages
MEASURE_BATCH = 3      # measurements per "gain" message: 0.3 s of simulated time at GAIN_HZ (the twin judges
                       # its access points on the newest 3: common/twin/aps.py WINDOW)


def _ignore(part: str, msg: dict) -> None:
    """The default emit: nobody listens."""


class Mission:
    """Handle of a running drive: `done`, `result`, `wait(timeout)`, `cancel()`.

    Created by `World.start`.  Without pybullet, a perfect kinematic robot (its wheels
    turn exactly as commanded) on a 0.22 m line:

    >>> from common.dtmap import default_gainmap
    >>> from common.robot.body import GEOMETRY
    >>> from common.scenes import load_scene
    >>> line = np.array([[-2.475, -1.0], [-2.255, -1.0]])
    >>> m = Mission("r", line, line, RobotParams(localization_hz=0), GEOMETRY, default_gainmap("lab"),
    ...             load_scene("lab"), (-2.475, -1.0, 0.0), (0.0, 0.0))
    >>> phi = 0.0
    >>> while not m.done:
    ...     x = -2.475 + phi * GEOMETRY.wheel_radius
    ...     omega = m.control((x, -1.0, 0.0), (0.0, 0.0), (phi, phi))
    ...     phi += (omega or (0.0,))[0] / 60
    ...     m.advance(1 / 60)
    >>> m.result.reached, m.result.tracking_error_max, round(m.result.sim_time_s, 2)
    (True, 0.0, 1.02)
    """

    def __init__(self, robot_id: str, planned: np.ndarray, tracked: np.ndarray, params: RobotParams,
                 geometry: Geometry, gmap: GainMap, scene, pose, wheel_angles, *, threshold=None,
                 emit: Emit | None = None, should_stop: Callable[[], bool] | None = None,
                 truth: RadioTruth | None = None):
        self.robot_id, self.params, self.gmap, self.scene = robot_id, params, gmap, scene
        self.truth = truth                      # what the robot measures (None: it measures nothing)
        self.planned = planned                  # the path as given
        self.polyline = Polyline(tracked)      # what is driven: the robot's position first, if it was off the path
        self.threshold = threshold
        self.geometry = geometry
        self.emit, self.should_stop = emit or _ignore, should_stop
        self.controller = PurePursuit(self.polyline, params, geometry.track)
        self.odometry = Odometry(pose, wheel_angles, geometry, params.odom_noise, params.odom_drift,
                                 np.random.default_rng(params.seed))
        self.result: DriveResult | None = None
        self._cancel = threading.Event()
        self._done = threading.Event()
        self._wall0 = time.perf_counter()
        self.t = 0.0
        self._next_pose = self._next_gain = self._next_progress = 0.0
        self._next_fix = 1.0 / params.localization_hz if params.localization_hz else math.inf
        self._trajectory, self._estimated, self._gain_xy, self._gain_t = [], [], [], []
        self._measured, self._sent = [], 0       # (t, x, y, gain_db) samples; how many went out
        self._collisions, self._touching = [], {}  # body name -> last time touched
        self._true = tuple(float(v) for v in pose)
        self._v = self._w = 0.0
        self._segments = [(0, self.polyline)]    # (first trajectory sample, polyline followed from there)
        self._paths = [{"t": 0.0, "k": 0, "points": np.asarray(planned, float).round(5).tolist()}]
        self._pending = None                     # a path handed over by `switch`, adopted at the next period

    # -- the caller's side ---------------------------------------------------
    @property
    def done(self) -> bool:
        return self._done.is_set()

    def cancel(self) -> None:
        """Ask the mission to end at the next control period (reason "cancelled"); thread-safe."""
        self._cancel.set()

    def wait(self, timeout: float | None = None) -> DriveResult | None:
        """The result once the mission ended (None if it has not within timeout seconds)."""
        self._done.wait(timeout)
        return self.result

    def samples(self) -> list[tuple[float, float, float, float]]:
        """What the receiver measured so far, (t, x, y, gain_db) at the true pose (a copy; thread-safe)."""
        return self._measured[:]

    def switch(self, planned, tracked, on_adopted: Callable[[float], None] | None = None) -> None:
        """Follow `tracked` (the new path `planned`, from the robot's position if it is off its start) from the
        next control period on; `on_adopted(t)` is told the sim time it took over.  Thread-safe (World.switch
        checks the path first)."""
        self._pending = (np.asarray(planned, float), np.asarray(tracked, float), on_adopted)

    # -- the World's side ------------------------------------------------------
    def control(self, true_pose, true_velocity, wheel_angles, scan: Callable | None = None):
        """One control period: returns (omega_left, omega_right) [rad/s], or None when the mission ended."""
        p = self.params
        self._true, (self._v, self._w) = tuple(true_pose), true_velocity
        est = self.odometry.update(*wheel_angles)
        if p.localization_hz and self.t >= self._next_fix - 1e-9:
            self._next_fix += 1.0 / p.localization_hz
            (x, y, yaw), rng = self._true, self.odometry.rng
            self.odometry.correct(x + p.localization_sigma * rng.standard_normal(),
                                  y + p.localization_sigma * rng.standard_normal(),
                                  yaw + p.localization_sigma_yaw * rng.standard_normal())
            est = self.odometry.pose
        self._record(est, scan)
        if self._cancel.is_set():
            return self._finish("cancelled", "cancelled on request")
        if self.should_stop is not None and self.should_stop():
            return self._finish("stopped", "stopped: should_stop() returned true")
        if p.stop_on_collision and self._collisions:
            c = self._collisions[0]
            return self._finish("collision", f"stopped at a collision with '{c['with']}' at t = {c['t']:g} s")
        if self.t >= p.time_limit:
            return self._finish("time_limit", f"the goal was not reached within the time limit of "
                                f"{p.time_limit:g} s (simulated)")
        if self._pending is not None:
            self._adopt(*self._pending)
        v, w, arrived = self.controller.command(*est, 1.0 / p.control_hz)
        if arrived:
            return self._finish_at_goal()
        r, b = self.geometry.wheel_radius, self.geometry.track
        return (v - w * b / 2) / r, (v + w * b / 2) / r

    def touch(self, t_physics: float, contacts: dict) -> None:
        """Bodies touched after a physics step: {name: (x, y) of a contact point on the robot}."""
        for name, (x, y) in contacts.items():
            last = self._touching.get(name)
            if last is None or t_physics - last > COLLISION_GAP:
                self._collisions.append({"t": round(t_physics, 4), "x": round(x, 4), "y": round(y, 4), "with": name})
            self._touching[name] = t_physics

    def advance(self, dt: float) -> None:
        self.t += dt

    def _adopt(self, planned: np.ndarray, tracked: np.ndarray, on_adopted) -> None:
        """The new path takes over: a controller on it, at the speed the robot has."""
        self._pending = None
        old, self.polyline = self.controller, Polyline(tracked)
        self.controller = PurePursuit(self.polyline, self.params, self.geometry.track)
        self.controller.v, self.controller.w = old.v, old.w
        k = len(self._trajectory)
        self._segments.append((k, self.polyline))
        self._paths.append({"t": round(self.t, 4), "k": k, "points": planned.round(5).tolist()})
        if on_adopted is not None:
            on_adopted(round(self.t, 4))

    # -- recording and the end ---------------------------------------------------
    def _record(self, est, scan) -> None:
        t, (x, y, yaw), p = self.t, self._true, self.params
        if t >= self._next_gain - 1e-9:
            self._gain_t.append(t)
            self._gain_xy.append((x, y))
            self._next_gain += 1.0 / GAIN_HZ
            if self.truth is not None:
                self._measure(t, x, y)
        if t >= self._next_pose - 1e-9:
            self._next_pose += 1.0 / p.pose_hz
            self._trajectory.append([round(t, 4), round(x, 5), round(y, 5), round(yaw, 5)])
            self._estimated.append([round(t, 4)] + [round(v, 5) for v in est])
            self._emit_pose(t, est)
            if scan is not None:
                ranges = scan()
                self.emit("scan", {"robot": self.robot_id, "t": round(t, 4), "angle_min": 0.0,
                                   "angle_increment": 2 * math.pi / p.lidar_beams, "range_max": p.lidar_range,
                                   "ranges": [round(float(v), 4) for v in ranges]})
        if t >= self._next_progress - 1e-9:
            self._next_progress += PROGRESS_PERIOD
            self._progress(est)

    def _measure(self, t: float, x: float, y: float) -> None:
        """One measurement at the true position and time, rounded as recorded (sim time adds up 1 / control_hz:
        the sample at 2 s must see an event at 2 s), sent when a batch is full."""
        t, x, y = round(t, 4), round(x, 5), round(y, 5)
        self._measured.append((t, x, y, round(self.truth.sample(x, y, t), 3)))
        if len(self._measured) - self._sent >= MEASURE_BATCH:
            self._emit_gain()

    def _emit_gain(self) -> None:
        batch, self._sent = self._measured[self._sent:], len(self._measured)
        if batch:
            t, x, y, g = (list(c) for c in zip(*batch))
            self.emit("gain", {"robot": self.robot_id, "t": t, "x": x, "y": y, "gain_db": g})

    def _emit_pose(self, t: float, est) -> None:
        (x, y, yaw) = self._true
        self.emit("pose", {"robot": self.robot_id, "t": round(t, 4), "x": x, "y": y, "yaw": yaw,
                           "est_x": est[0], "est_y": est[1], "est_yaw": est[2], "v": self._v, "w": self._w,
                           "gain": float(gains_at(self.gmap, [(x, y)])[0])})

    def rest(self) -> None:
        """The World has stopped the robot where its drive ended: the last "pose", at the trajectory's last
        point, with speed and yaw rate 0 (whoever follows the poses sees the robot stop)."""
        self._v = self._w = 0.0
        self._emit_pose(self.t, self.odometry.pose)

    def _progress(self, est, reached: bool = False) -> None:
        goal = self.polyline.end
        self.emit("progress", {"robot": self.robot_id, "t": round(self.t, 4),
                               "fraction": 1.0 if reached else round(self.controller.progress, 4),
                               "remaining": round(self.polyline.length - self.controller.s, 4),
                               "distance_to_goal": round(math.hypot(est[0] - goal[0], est[1] - goal[1]), 4),
                               "collisions": len(self._collisions)})

    def _finish_at_goal(self):
        goal, (x, y, _) = self.polyline.end, self._true
        error = math.hypot(x - goal[0], y - goal[1])
        if error <= self.params.goal_tolerance:
            return self._finish("", "")
        return self._finish("goal_missed", f"the robot's estimate reached the goal, but its true pose is "
                            f"{error:.3f} m from it (tolerance {self.params.goal_tolerance:g} m)")

    def _trip(self) -> dict:
        """The trip as measured (common/twin/replan.py): waypoints passed, their experienced mean, against G."""
        _, x, y, db = (zip(*self._measured) if self._measured else ([], [], [], []))
        return trip_summary(passed(self.gmap, x, y, db, self.truth.norm), self.threshold)

    def _finish(self, reason: str, message: str):
        if self.done:
            return None
        t, (x, y, yaw) = self.t, self._true
        est = self.odometry.pose
        if not self._trajectory or self._trajectory[-1][0] < round(t, 4):  # always end with the final pose
            self._trajectory.append([round(t, 4), round(x, 5), round(y, 5), round(yaw, 5)])
            self._estimated.append([round(t, 4)] + [round(v, 5) for v in est])
        self._progress(est, reached=reason == "")
        self._emit_gain()
        traj = np.array(self._trajectory)[:, 1:3]
        gains = gains_at(self.gmap, self._gain_xy) if self._gain_xy else np.array([])
        rms, worst = tracking_errors(traj, self._segments)
        goal = self.polyline.end
        wall = time.perf_counter() - self._wall0
        self.result = DriveResult(
            robot_id=self.robot_id, reached=reason == "", reason=reason, message=message,
            sim_time_s=round(t, 4), wall_time_s=round(wall, 4),
            real_time_factor=round(t / wall, 2) if wall > 0 else float("inf"),
            final_error=round(math.hypot(x - goal[0], y - goal[1]), 5),
            collisions=list(self._collisions), tracking_error_rms=rms, tracking_error_max=worst,
            min_clearance=clearance(traj, self.scene.boxes, self.scene.bounds, self.geometry.body_radius),
            driven_length=round(float(np.hypot(*np.diff(traj, axis=0).T).sum()), 5),
            planned_length=round(Polyline(self.planned).length, 5),
            trajectory=self._trajectory, estimated=self._estimated,
            gain_samples=[[round(a, 4), round(float(g), 2)] for a, g in zip(self._gain_t, gains)],
            experienced_gain=round(float(gains.mean()), 6) if len(gains) else None,
            measurements=None if self.truth is None else measurement_record(self._measured,
                                                                            self.truth.params.to_dict()),
            trip=None if self.truth is None else self._trip(),
            paths=self._paths,
            executed_path_gain=path_gain(self.gmap, traj),
            planned_gain=path_gain(self.gmap, self.planned),
            threshold=self.threshold, params=self.params.to_dict())
        self.emit("result", self.result.to_dict())
        self._done.set()
        return None
