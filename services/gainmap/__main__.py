"""gainmap: serves the DT's gain map and publishes a new version when the scene changes.

inputs:  put dt/<scene>/config        scene_update: move access points -> recompute the map
outputs: get dt/<scene>/gainmap       the current map (gainmap message, with its `source`), signed
         put dt/<scene>/gainmap       every new version, for the planner, solvers and heatmap, signed
                                      (the service key's HMAC in the attachment: followers adopt no other map)
         get dt/<scene>/config        the current scene (scene message)
The first map is the shipped one (common.dtmap.default_gainmap).  A changed scene is remade
the way the current map was made — its `source`: backend and sample count — unless
--backend / --samples (env SCOTT_DT_BACKEND, SCOTT_DT_SAMPLES) say otherwise, and cached on
disk by content hash.  An update that changes nothing keeps the map and its version.
Health details: map_version, scene_hash, map_source, and the recipe updates use.
"""

import concurrent.futures
import logging
import os
import sys

from common import keys, schemas
from common.dtmap import default_gainmap, recipe, updated_gainmap
from common.errors import InputError
from common.propagation import BACKENDS, sionna_rt
from common.scenes import load_scene
from services._runtime import Service, base_parser, guard, msg_reply, put_msg, refuse, signed_reply

log = logging.getLogger("scott-dt")
MAX_UPDATE_BYTES = 64 << 10  # a scene update: a few access-point moves


class SceneMap:
    """The scene, its map, and how a scene update remakes the map (no networking).

    >>> state = SceneMap("lab")
    >>> state.backend, state.samples, state.update([(0, -2.9, 4.9, None)])  # the AP put back where it is
    ('sionna', 100000000, False)
    """

    def __init__(self, scene: str, backend: str | None = None, samples: int | None = None):
        self.scene = load_scene(scene)
        self.gmap = default_gainmap(scene)
        self.backend, self.samples = recipe(self.gmap, backend, samples)

    def update(self, moves) -> bool:
        """Apply access-point moves [(index, x, y, z)]; True when the map changed."""
        scene = self.scene
        for index, x, y, z in moves:
            scene = scene.move_access_point(index, x, y, z)
        gmap = updated_gainmap(self.gmap, self.scene, scene, backend=self.backend, samples=self.samples)
        changed = gmap is not self.gmap
        self.scene, self.gmap = scene, gmap
        return changed

    def details(self) -> dict:
        return {"map_version": self.gmap.version, "scene_hash": self.scene.content_hash(),
                "map_source": self.gmap.source, "update_backend": self.backend, "update_samples": self.samples}


class GainmapService:
    def __init__(self, args):
        self.state = SceneMap(args.scene, args.backend, args.samples)
        self.svc = Service("gainmap", args, details=self.state.details)
        self.map_key, self.config_key = keys.gainmap(args.scene), keys.scene_config(args.scene)
        # one recomputation at a time, in order: the last put wins
        self.worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="recompute")
        self.svc.serve(self.map_key, self.current_map)
        self.svc.serve(self.config_key, self.scene_info, max_payload=MAX_UPDATE_BYTES)
        self.sub = self.svc.session.declare_subscriber(self.config_key, guard(self.on_config, "a scene update"))
        st = self.state
        log.info("map %s made by %s; scene updates recompute with %s%s", st.gmap.version, st.gmap.source,
                 st.backend, f" ({st.samples:,} rays per access point)" if st.samples else "")
        if st.backend == "sionna" and not sionna_rt.available():
            log.warning("scene updates need sionna-rt, which is not installed: start with --backend model")
        self.publish()

    def current_map(self, query, params):
        """The current map, signed: a follower adopts it as it adopts a publication."""
        return signed_reply(self.svc.key, query, msg_reply(schemas.gainmap_msg(self.state.gmap), params, self.map_key))

    def scene_info(self, query, params):
        st = self.state
        msg = schemas.scene_msg(st.scene.to_dict(), st.scene.content_hash(), st.gmap.version)
        return msg_reply(msg, params, self.config_key)

    def on_config(self, sample):
        try:
            moves = schemas.scene_update_moves(schemas.from_sample(sample, max_bytes=MAX_UPDATE_BYTES))
        except InputError as e:
            refuse("a scene update", e.message)
            return
        self.worker.submit(self.apply, moves)

    def apply(self, moves):
        try:
            changed = self.state.update(moves)
        except InputError as e:
            log.warning("rejected a scene update: %s", e.message)
            return
        except Exception:
            log.exception("recomputing the gain map failed")
            return
        gmap = self.state.gmap
        if not changed:
            log.info("a scene update changed nothing: map version %s kept", gmap.version)
            return
        log.info("scene %s -> map version %s (%s)", self.state.scene.content_hash(), gmap.version, gmap.source)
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
    return p


def main(argv=None) -> int:
    service = GainmapService(parser().parse_args(argv))
    code = service.svc.run()
    service.worker.shutdown(wait=False, cancel_futures=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
