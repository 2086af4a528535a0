"""gainmap: serves the DT's gain map, the prior calibrated by the robots' measurements.

inputs:  put dt/<scene>/config        scene_update: move access points -> a new prior map, measurements dropped
                                      calibration_reset: forget the measurements -> the prior again
         put dt/<scene>/robot/*/gain  a robot's measurements (common/schemas/twin.py) -> a calibrated map
outputs: get dt/<scene>/gainmap       the current map (gainmap message, with its `source`), signed;
                                      `?uncertainty`: its posterior std in dB (gainmap_uncertainty), signed;
                                      `?prior`: the prior map (gainmap), signed
         put dt/<scene>/gainmap       every new version, for the planner, solvers and heatmap, signed
                                      (the service key's HMAC in the attachment: followers adopt no other map)
         get dt/<scene>/config        the current scene (scene message)
The prior is the shipped map (common.dtmap.default_gainmap).  A changed scene is remade
the way the prior was made — its `source`: backend and sample count — unless
--backend / --samples (env SCOTT_DT_BACKEND, SCOTT_DT_SAMPLES) say otherwise, and cached on
disk by content hash.  An update that changes nothing keeps the map and its version.

Measurements: every batch first updates which access points the twin believes on (common/twin/aps.py,
judged on the newest few readings); a change of that state is a new world: the measurements before it are
dropped, the base map becomes the prior with those access points off, and a recalibration runs at once (not
after CALIBRATE_EVERY_S), so the planner hears of a failed access point within a batch.  The base map is then
kriged with the measurements kept (common/twin/calibrate.py): the newest MAX_SAMPLES samples are kept (older ones go first:
the newest describe the world as it is now); 5,000 samples bound a calibration to at most 5,000 cells
(one drive's ~120 cells take 30 ms, all 3,845 free cells of the lab 4 s on two shared cores).  A batch
asks for a recalibration; batches that arrive within CALIBRATE_EVERY_S of the last one are merged into
the next, so a robot publishing at any rate makes at most one new map version per CALIBRATE_EVERY_S:
the services following the map keep its last 4 versions (services/_runtime.py MapFollower), so a job
pinned to a version still finds it 8 s later.  A new prior (a scene update) drops the measurements:
they measured the old world.  A bad batch is dropped and counted (health `refused`), logged at the
1st, 2nd, 4th, 8th, ... of them.
--no-calibrate (env SCOTT_DT_CALIBRATE=false) keeps the prior whatever is measured: a twin that does not
learn (benchmarks/replan.py's stale map); the batches are still checked, and dropped.
Health details: map_version, prior_version, measurements, scene_hash, access_points_off, map_source, and the
recipe updates use.
"""

import argparse
import concurrent.futures
import dataclasses
import logging
import os
import sys
import threading
import time

import numpy as np

from common import keys, schemas
from common.dtmap import default_gainmap, recipe, updated_gainmap
from common.errors import InputError
from common.propagation import BACKENDS, sionna_rt
from common.scenes import load_scene
from common.twin.aps import WINDOW, estimate, names_off, predicted_map
from common.twin.calibrate import calibrate, uncalibrated, uncertainty_msg
from services._runtime import REFUSED, Service, base_parser, guard, msg_reply, put_msg, refuse, signed_reply

log = logging.getLogger("scott-dt")
MAX_UPDATE_BYTES = 64 << 10  # a scene update: a few access-point moves
MAX_GAIN_BYTES = 128 << 10   # a batch of measurements: MAX_BATCH samples of 4 numbers, in JSON too
MAX_SAMPLES = 5000           # measurements kept (the newest)
CALIBRATE_EVERY_S = 2.0      # at most one recalibration (one new map version) per this many seconds
RESET = "calibration_reset"
WHAT = "a measurement batch"


class SceneMap:
    """The scene, its prior map, the measurements kept and the map they calibrate (no networking).

    >>> state = SceneMap("lab")
    >>> state.backend, state.samples, state.update([(0, -2.9, 4.9, None)])  # the AP put back where it is
    ('sionna', 100000000, False)
    >>> state.add([-2.5, -2.4], [-1.0, -1.0], [-70.0, -70.0]), state.recalibrate(), state.gmap.source["calibrated_from"]
    (2, True, 2)
    >>> state.reset(), state.gmap is state.prior
    (True, True)
    """

    def __init__(self, scene: str, backend: str | None = None, samples: int | None = None,
                 max_samples: int = MAX_SAMPLES):
        self.scene = load_scene(scene)
        self.prior = default_gainmap(scene)
        self.backend, self.samples = recipe(self.prior, backend, samples)
        self.on = (True,) * len(self.scene.access_points)  # the access points the twin believes on
        self.base = self.prior                              # the prior with those off switched off
        self.cal = uncalibrated(self.prior)
        self.max_samples = max_samples
        self.measured = np.empty((0, 3))  # x, y, gain_db
        self.lock = threading.Lock()      # measurements arrive on Zenoh's threads, the rest on the worker's

    @property
    def gmap(self):
        return self.cal.gmap

    def update(self, moves) -> bool:
        """Apply access-point moves [(index, x, y, z)]: a new prior, the measurements dropped; True when the
        map changed."""
        scene = self.scene
        for index, x, y, z in moves:
            scene = scene.move_access_point(index, x, y, z)
        prior = updated_gainmap(self.prior, self.scene, scene, backend=self.backend, samples=self.samples)
        self.scene = scene
        if prior is self.prior:
            return False
        self.prior = prior
        self.reset()
        return True

    def add(self, x, y, gain_db) -> int:
        """Keep a batch of measurements (the newest max_samples in all); the number kept."""
        with self.lock:
            self.measured = np.vstack([self.measured, np.column_stack([x, y, gain_db])])[-self.max_samples:]
            return len(self.measured)

    def observe(self) -> bool:
        """Judge which access points are on from the newest measurements; True when that changed (the
        measurements before the newest few are then dropped: they measured another world).

        >>> state = SceneMap("lab-2ap")
        >>> from common.twin.aps import predicted_db
        >>> off = predicted_db(state.scene, state.prior, [True, False])
        >>> j, i = np.unravel_index(np.nanargmax(state.prior.gain_db - off), off.shape)  # where ap1 serves most
        >>> x, y = state.prior.point(i, j)
        >>> state.add([x] * 3, [y] * 3, [off[j, i]] * 3), state.observe(), state.on
        (3, True, (True, False))
        >>> state.base.source["access_points_off"], state.recalibrate(), state.gmap.source["access_points_off"]
        (['ap1'], True, ['ap1'])
        """
        with self.lock:
            x, y, gain_db = self.measured.T
            on = estimate(self.scene, self.prior, x, y, gain_db, self.on)
        if on == self.on:
            return False
        base = predicted_map(self.scene, self.prior, on)
        with self.lock:  # the state, its base map and the measurements of the new world change together
            self.on, self.base, self.measured = on, base, self.measured[-WINDOW:]
        log.info("the measurements say access points %s are off", names_off(self.scene, on) or "none")
        return True

    def recalibrate(self) -> bool:
        """The base map calibrated by the measurements kept; True when the map changed."""
        with self.lock:
            (x, y, gain_db), base = self.measured.T, self.base
        cal = calibrate(base, x, y, gain_db)
        if base is not self.prior:
            cal = dataclasses.replace(cal, gmap=cal.gmap.replace(source={
                **cal.gmap.source, "prior_version": self.prior.version,
                "access_points_off": base.source["access_points_off"]}))
        return self._adopt(cal)

    def reset(self) -> bool:
        """Forget the measurements: the prior again, every access point on; True when the map changed."""
        with self.lock:
            self.measured = np.empty((0, 3))
            self.on, self.base = (True,) * len(self.scene.access_points), self.prior
        return self._adopt(uncalibrated(self.prior))

    def _adopt(self, cal) -> bool:
        changed = cal.gmap.version != self.gmap.version
        self.cal = cal
        return changed

    def details(self) -> dict:
        return {"map_version": self.gmap.version, "prior_version": self.prior.version,
                "measurements": len(self.measured), "scene_hash": self.scene.content_hash(),
                "access_points_off": names_off(self.scene, self.on),
                "map_source": self.gmap.source, "update_backend": self.backend, "update_samples": self.samples}


class GainmapService:
    def __init__(self, args):
        self.args, self.state = args, SceneMap(args.scene, args.backend, args.samples)
        self.svc = Service("gainmap", args, details=self.state.details)
        self.map_key, self.config_key = keys.gainmap(args.scene), keys.scene_config(args.scene)
        # one recomputation at a time, in order: the last put wins
        self.worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="recompute")
        self.pending, self.last_calibration, self.bad_batches = False, -CALIBRATE_EVERY_S, 0
        self.lock, self.now = threading.Lock(), threading.Event()
        self.svc.serve(self.map_key, self.current_map)
        self.svc.serve(self.config_key, self.scene_info, max_payload=MAX_UPDATE_BYTES)
        self.sub = self.svc.session.declare_subscriber(self.config_key, guard(self.on_config, "a scene update"))
        self.gains = self.svc.session.declare_subscriber(keys.robot_gains(args.scene), guard(self.on_gain, WHAT))
        st = self.state
        log.info("map %s made by %s; scene updates recompute with %s%s", st.gmap.version, st.gmap.source,
                 st.backend, f" ({st.samples:,} rays per access point)" if st.samples else "")
        if st.backend == "sionna" and not sionna_rt.available():
            log.warning("scene updates need sionna-rt, which is not installed: start with --backend model")
        self.publish()

    def current_map(self, query, params):
        """The current map, signed: a follower adopts it as it adopts a publication; `?uncertainty`: its std,
        `?prior`: the map before calibration (the robot simulator's truth starts from it)."""
        st = self.state
        msg = (uncertainty_msg(st.cal) if "uncertainty" in params else
               schemas.gainmap_msg(st.prior if "prior" in params else st.gmap))
        return signed_reply(self.svc.key, query, msg_reply(msg, params, self.map_key))

    def scene_info(self, query, params):
        st = self.state
        msg = schemas.scene_msg(st.scene.to_dict(), st.scene.content_hash(), st.gmap.version)
        return msg_reply(msg, params, self.config_key)

    def on_config(self, sample):
        try:
            msg = schemas.from_sample(sample, max_bytes=MAX_UPDATE_BYTES)
            if msg.get("kind") == RESET:
                self.worker.submit(self.change, self.state.reset, "the measurements were reset")
                return
            moves = schemas.scene_update_moves(msg)
        except InputError as e:
            refuse("a scene update", e.message)
            return
        self.worker.submit(self.change, lambda: self.state.update(moves), "a scene update")

    def on_gain(self, sample):
        """A robot's batch: kept, and a recalibration asked for (at most one per CALIBRATE_EVERY_S)."""
        try:
            m = schemas.measurements_from_msg(schemas.from_sample(sample, max_bytes=MAX_GAIN_BYTES))
        except InputError as e:
            self.bad_batches += 1
            REFUSED.note(WHAT, e.message if self.bad_batches & (self.bad_batches - 1) == 0 else None)
            return
        if not self.args.calibrate:
            return
        self.state.add(m.x, m.y, m.gain_db)
        if self.state.observe():
            self.now.set()  # a new world: recalibrate without waiting
        with self.lock:
            if self.pending:
                return  # the next recalibration takes this batch too
            self.pending = True
        self.worker.submit(self.recalibrate)

    def recalibrate(self):
        with self.lock:
            wait = self.last_calibration + CALIBRATE_EVERY_S - time.monotonic()
        self.now.wait(max(0.0, wait))  # batches arriving meanwhile join this recalibration
        with self.lock:
            self.pending, self.last_calibration = False, time.monotonic()
            self.now.clear()
        self.change(self.state.recalibrate, "a recalibration")

    def change(self, step, what: str):
        """Run a step that may change the map (on the worker), and publish the map it made."""
        try:
            changed = step()
        except InputError as e:
            log.warning("rejected %s: %s", what, e.message)
            return
        except Exception:
            log.exception("%s failed", what)
            return
        gmap = self.state.gmap
        if not changed:
            log.info("%s changed nothing: map version %s kept", what, gmap.version)
            return
        log.info("%s: scene %s -> map version %s (%s)", what, self.state.scene.content_hash(), gmap.version,
                 gmap.source)
        self.publish()

    def publish(self):
        put_msg(self.svc.session, self.map_key, schemas.gainmap_msg(self.state.gmap), sign_with=self.svc.key)


def parser():
    p = base_parser("gainmap", __doc__.splitlines()[0])
    env = os.environ.get
    p.add_argument("--backend", default=env("SCOTT_DT_BACKEND") or None, choices=BACKENDS,
                   help="backend for changed scenes (env SCOTT_DT_BACKEND; default: the current map's)")
    p.add_argument("--samples", type=int, default=env("SCOTT_DT_SAMPLES") or None,
                   help="sionna rays per access point (env SCOTT_DT_SAMPLES; default: the current map's)")
    p.add_argument("--calibrate", action=argparse.BooleanOptionalAction,
                   default=env("SCOTT_DT_CALIBRATE", "true").lower() not in ("false", "0", "no"),
                   help="fuse the robots' measurements into the map (env SCOTT_DT_CALIBRATE; default: yes)")
    return p


def main(argv=None) -> int:
    service = GainmapService(parser().parse_args(argv))
    code = service.svc.run()
    service.worker.shutdown(wait=False, cancel_futures=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
