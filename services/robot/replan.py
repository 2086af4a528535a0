"""The robot service's replanning (issue 22 §3): one `Replanner` per drive that asked for it (`replan` in its
navigate message: common/twin/replan.py ReplanParams).

The drive job's loop calls `tick()` a few times a second of wall time.  From the mission's measurements it
keeps the trip's accounting (the waypoints passed, their experienced levels, the surplus S) and asks
`common.twin.replan` whether to replan: a new map version (dt/<scene>/gainmap, the service's MapFollower)
that breaks the current path's promise, or a shortfall of the experienced gain against it.  A map on which
the twin believes a different set of access points off (common/twin/aps.py) is judged at once, without
waiting min_interval_s: the world changed, and the robot should not drive on into where it went dark.  A replan is a
plan on the planner key (transport/client.py, signed replies) from the waypoint the robot is at, to the
drive's goal, with the drive's G and PlanRequest.surplus = S; it runs in a thread of its own, and the robot
keeps driving its current path meanwhile.  The new path, joined where the robot is by then
(`from_nearest`), is handed to the World (`World.switch`), which checks it; the mission takes it over at
its next control period, and the service puts it on dt/<scene>/robot/<id>/path (robot_path_msg).  A replan
that fails (no path meets G from here, the planner down or refusing, the path refused, the drive over) is
recorded with its error and the robot drives on: nothing here raises into the service.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from common import keys, methods, schemas
from common.errors import InputError, ScottError
from common.robot.result import nearest_free
from common.twin.replan import (ReplanParams, from_nearest, passed, promise_broken, rest_of_path, shortfall,
                                surplus)
from transport.client import Client

log = logging.getLogger("scott-dt")
JOIN_MARGIN_M = 0.3  # how much further than it drove during the plan the robot may be along the new path


def off(gmap) -> list:
    """The access points a map's twin believes off (the gain-map service's calibration says so in `source`)."""
    return (gmap.source or {}).get("access_points_off") or []


class Replanner:
    """One drive's replanning; `records` is the drive result's `replans` (at most max_replans entries)."""

    def __init__(self, service, robot_id: str, mission, path, threshold: float, params: ReplanParams):
        self.svc, self.robot_id, self.mission, self.params = service, robot_id, mission, params
        self.world, self.maps, self.scene = service.world, service.maps, service.args.scene
        self.goal, self.threshold = [float(v) for v in path[-1]], float(threshold)
        self.client = Client.on(service.svc.session, name=f"robot-{service.svc.instance}",
                                service_key=service.svc.key, timeout=30.0)
        self.drive: str | None = None
        self.records: list[dict] = []
        self.lock = threading.Lock()
        self.busy, self.closed, self.last_t = False, False, -np.inf
        self.judged_off = off(self.maps.current())  # the access points off on the last map a replan was judged on
        self._follow(path, self.maps.current())

    def _follow(self, path, gmap) -> None:
        """The path now followed and the map whose levels it promised."""
        i, j = nearest_free(self.world.gmap, np.asarray(path, float))
        self.cells, self.plan_map = np.stack([i, j], axis=1), gmap

    def tick(self) -> None:
        """Replan when the trip calls for it (not while a replan is in flight, not too soon after the last)."""
        p, m, gmap = self.params, self.mission, self.maps.current()
        new_world = off(gmap) != self.judged_off  # the twin found an access point off (or back on): at once, once
        with self.lock:
            if self.busy or self.closed or len(self.records) >= p.max_replans or \
                    (m.t - self.last_t < p.min_interval_s and not new_world):
                return
        samples = m.samples()
        if not samples:
            return
        t, x, y, db = (np.asarray(c) for c in zip(*samples))
        trip = passed(self.world.gmap, x, y, db, m.truth.norm)
        S, here = surplus(trip.levels, self.threshold), tuple(int(v) for v in trip.cells[-1])
        why = None
        if p.on_map_change and gmap.version != self.plan_map.version:
            rest = rest_of_path(self.cells, here)
            if promise_broken(gmap.level[rest[:, 1], rest[:, 0]], S, self.threshold):
                why = "map_changed"
        if why is None and shortfall(trip, self.plan_map.level[trip.cells[:, 1], trip.cells[:, 0]], p.window_m,
                                     p.tolerance):
            why = "shortfall"
        if why is None:
            return
        record = {"t": round(float(t[-1]), 4), "why": why, "map_version": gmap.version, "access_points_off": off(gmap),
                  "surplus": S,
                  "from": [round(v, 5) for v in self.world.gmap.point(*here)], "waypoints": len(trip),
                  "plan_s": None, "adopted_t": None, "path": None, "job": None, "optimal": None}
        with self.lock:
            self.busy, self.last_t, self.judged_off = True, m.t, off(gmap)
            self.records.append(record)
        threading.Thread(target=self._replan, args=(record, gmap), name=f"replan-{self.robot_id}",
                         daemon=True).start()

    def _replan(self, record: dict, gmap) -> None:
        t0 = time.perf_counter()
        try:
            spec = methods.method(self.params.method)  # a method with a budget (DP-WA*) gets the replan's
            budget = {"time_limit": self.params.time_limit} if any(p.name == "time_limit" for p in spec.parameters) \
                else None
            msg = self.client.plan(self.scene, record["from"], self.goal, self.threshold, self.params.method,
                                   params=budget, surplus=record["surplus"], reconnect_s=2.0,
                                   map_version=record["map_version"])  # the map that called for it
            record["plan_s"], record["job"] = round(time.perf_counter() - t0, 4), msg.get("job")
            result = msg.get("result") or {}
            record["optimal"] = result.get("optimal")  # False: the budget's best path, not proven
            if msg.get("state") != "done" or not result.get("path"):
                error = (msg.get("error") or {}).get("message") or result.get("reason") or msg.get("state")
                raise InputError("no_path", f"no new path: {error}")
            x, y, _ = self.world.pose(self.robot_id)
            driven = self.mission.t - record["t"]
            path = from_nearest(result["path"], (x, y), driven * self.mission.params.max_speed + JOIN_MARGIN_M)
            record["path"] = path
            self.world.switch(self.robot_id, path, lambda t: self._adopted(record, t, path, gmap))
        except ScottError as e:
            record["plan_s"] = record["plan_s"] or round(time.perf_counter() - t0, 4)
            record["error"] = f"{e.code}: {e.message}"
            log.info("robot %s: replan at t = %.1f s (%s) failed: %s", self.robot_id, record["t"], record["why"],
                     record["error"])
        except Exception as e:  # never into the service: the robot drives on
            log.exception("robot %s: replan failed", self.robot_id)
            record["error"] = f"internal: {e}"
        finally:
            with self.lock:
                self.busy = False

    def _adopted(self, record: dict, t: float, path, gmap) -> None:
        """In the stepping thread: the mission took the new path over at sim time t (keep it quick)."""
        record["adopted_t"] = t
        self._follow(path, gmap)
        self.put_path(t, record["why"], path, gmap.version, record["surplus"], len(self.records))

    def put_path(self, t: float, why: str, path, map_version: str | None, surplus_: float, replan: int) -> None:
        """The path followed from sim time t on, on dt/<scene>/robot/<id>/path."""
        self.svc.out.put((keys.robot(self.scene, self.robot_id, "path"),
                          schemas.robot_path_msg(self.robot_id, self.drive, t, why, path, map_version=map_version,
                                                 surplus=surplus_, replan=replan)))

    def close(self) -> list[dict]:
        """The drive ended: no more replans (one in flight is recorded, not adopted); the records as they are."""
        with self.lock:
            self.closed = True
            return [dict(r) for r in self.records]
