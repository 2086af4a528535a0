"""heatmap: renders the gain map as a PNG on demand, with overlays; cached per map version.

inputs:  dt/<scene>/gainmap                 followed (subscription + get)
         get dt/<scene>/heatmap?width=800;job=<id>|<id>;start=X,Y;goal=X,Y;path=x1,y1,x2,y2,...;
                                focus=x,y,r|...;title=...
         get dt/<scene>/jobs/<id>/result    the paths of the jobs named by job=
outputs: reply image/png
Parameters are checked before anything is drawn or fetched: width in the renderer's range
(schemas.HEATMAP_WIDTH), start, goal, every path point (at most 64) and focus discs on the map,
job ids that are valid names.  start and goal are drawn labelled; path is SCoTT's coarse path
(black, "coarse path" in the legend): with width, start, goal and path alone the reply is
exactly `common.vlm_image.vlm_heatmap_png`, the image a VLM sees.
"""

import collections
import sys
import threading
import time

from common import keys, schemas
from common.errors import InputError
from common.evaluation.figures import focus_of
from common.render import encode_png, overlays_from_results, render_heatmap
from common.vlm_image import coarse_overlay
from common.schemas.params import path_on_map
from services._runtime import MapFollower, Reply, Service, base_parser

CACHE_SIZE = 64
JOB_FETCH_S = 5.0  # all job results of one heatmap query, inside Zenoh's 10 s


class HeatmapService:
    def __init__(self, args):
        self.cache: collections.OrderedDict[tuple, bytes] = collections.OrderedDict()
        self.lock = threading.Lock()
        self.stats = {"rendered": 0, "cache_hits": 0}
        self.svc = Service("heatmap", args, details=lambda: {"map_version": self.maps.version, **self.stats})
        self.maps = MapFollower(self.svc)
        self.key = keys.heatmap(args.scene)
        self.svc.serve(self.key, self.render, workers=2)

    def render(self, query, params):
        q = schemas.parse_heatmap_params(params)
        for job_id in q.jobs:
            keys.chunk(job_id, "job id")
        gmap = self.maps.current()
        schemas.on_map(gmap, q.start, "start")
        schemas.on_map(gmap, q.goal, "goal")
        path_on_map(gmap, q.path)
        schemas.focus_on_map(gmap, q.focus)
        # q (path included) is hashable; a finished job's result never changes, so its id is enough
        cache_key = (gmap.version, q)
        with self.lock:
            png = self.cache.get(cache_key)
            if png is not None:
                self.cache.move_to_end(cache_key)
                self.stats["cache_hits"] += 1
                return Reply(png, schemas.PNG, self.key)
        deadline = time.monotonic() + JOB_FETCH_S  # one budget for all the job fetches
        results = [self.job_result(job_id, max(0.1, deadline - time.monotonic())) for job_id in q.jobs]
        paths = overlays_from_results(results) + ([coarse_overlay(q.path)] if q.path else [])
        focus = list(q.focus) or [a for r in results for a in focus_of(r)]  # a SCoTT job's own areas
        img = render_heatmap(gmap, width=q.width, paths=paths, focus=focus,
                             start=q.start, goal=q.goal, title=q.title or None)
        png = encode_png(img)
        with self.lock:
            self.cache[cache_key] = png
            while len(self.cache) > CACHE_SIZE:
                self.cache.popitem(last=False)
            self.stats["rendered"] += 1
        return Reply(png, schemas.PNG, self.key)

    def job_result(self, job_id: str, timeout: float) -> dict:
        key = keys.job(self.svc.scene, job_id, "result")
        for reply in self.svc.session.get(key, timeout=timeout):
            msg = schemas.from_reply(reply)
            if msg.get("result") is None:
                raise InputError("no_path", f"job {job_id} has no path to draw ({msg.get('state')})")
            return msg["result"]
        raise InputError("unavailable", f"no answer on {key}: is the planner up?")


def main(argv=None) -> int:
    return HeatmapService(base_parser("heatmap", __doc__.splitlines()[0]).parse_args(argv)).svc.run()


if __name__ == "__main__":
    sys.exit(main())
