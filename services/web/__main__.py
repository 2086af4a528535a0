"""web: the twin in a browser — the map, every plan, SCoTT's focus areas, the robots and the services, live.

inputs:  dt/<scene>/gainmap                followed (subscription + get): the map the page draws
         dt/<scene>/jobs/*/*               every plan job's parts (progress, request, coarse, focus, path, result)
         dt/<scene>/drives/*/*             every drive job's parts (progress, result: trajectory, experienced gain)
         dt/<scene>/robot/*/pose           every robot's pose
         dt/<scene>/robot/*/gain           every robot's measurements (the newest drawn as dots)
         dt/<scene>/robot/*/path           every robot's followed path: a drive's first, then each replan
         liveliness dt/health/**           the services, up and down
         put dt/vlm/config, get at start   the planner's active VLM site; liveliness dt/vlm/sites/*: the live sites
         HTTP GET /, /events (server-sent events), /api/state, /api/heatmap.png, /api/uncertainty;
         POST /api/{plan,navigate,cancel,vlm}
outputs: HTTP on --listen (default 127.0.0.1:8088): the page and its event stream (services/web/server.py), to
         requests naming the view's own address only (services/web/hosts.py, --allowed-hosts), on bounded
         connections (services/web/httpd.py, --max-connections)
         the page's actions as the CLI's calls (transport.client.Client): get dt/<scene>/plan,
         get dt/<scene>/robot/<id>/navigate, get <job key>/cancel, put dt/vlm/config, get dt/<scene>/heatmap,
         get dt/<scene>/gainmap?uncertainty
Every update reaches the browsers from a Zenoh subscription; nothing polls.  The service keeps the latest
state of recent jobs and robots (services/web/state.py), so a page opened later shows the present.
"""

from __future__ import annotations

import logging
import os
import queue
import sys
import threading

import zenoh

from common import keys, methods, schemas
from common.errors import InputError, ScottError
from common.render_style import LEVEL_RGB, PATH_BGR
from services._runtime import MapFollower, Service, base_parser, guard
from services.web.httpd import MAX_CONNECTIONS, WebServer
from services.web.server import Actions, handler_class, method_catalogue
from services.web.hub import Hub
from services.web.state import MAX_MEASURED, TwinState
from transport.client import Client
from transport.flags import http_url

log = logging.getLogger("scott-dt")
MAX_BYTES = {"on_gain": 128 << 10, "on_path": 1 << 20}  # a measurements batch (as the gain-map service takes
# it) and a followed path (MAX_PATH_POINTS points, in JSON too); poses: the wire's bound


def listen_address(text: str) -> tuple[str, int]:
    """'HOST:PORT' (or ':PORT', or 'PORT') -> (host, port).

    >>> listen_address("0.0.0.0:8088"), listen_address("9000")
    (('0.0.0.0', 8088), ('127.0.0.1', 9000))
    """
    host, _, port = text.rpartition(":")
    try:
        return host.strip("[]") or "127.0.0.1", int(port)
    except ValueError:
        raise InputError("bad_param", f"--listen must be HOST:PORT, got '{text}'") from None


def page_url(host: str, port: int) -> str:
    """The URL a browser on this host opens for a listen address (transport.flags.http_url).

    >>> page_url("0.0.0.0", 8088)
    'http://127.0.0.1:8088/'
    """
    return http_url(host, port)


class WebService:
    def __init__(self, args):
        self.args = args
        self.scene = args.scene
        host, port = listen_address(args.listen)
        self.hub = Hub(TwinState(args.scene, robots=[r.strip() for r in args.robots.split(",") if r.strip()]))
        self.svc = Service("web", args, details=self.details)
        self.client = Client(args.connect, config=args.config)
        self.tasks: queue.SimpleQueue = queue.SimpleQueue()  # gets that must not run in a Zenoh callback
        threading.Thread(target=self.worker, name="web-gets", daemon=True).start()
        session, scene = self.svc.session, args.scene
        self.subs = [
            session.declare_subscriber(f"{keys.jobs(scene)}/*/*", guard(self.on_job, "a job part")),
            session.declare_subscriber(f"{keys.drives(scene)}/*/*", guard(self.on_drive, "a drive part")),
            session.declare_subscriber(keys.robot_poses(scene), guard(self.on_pose, "a robot pose")),
            session.declare_subscriber(keys.robot_gains(scene), guard(self.on_gain, "a measurements batch")),
            session.declare_subscriber(keys.robot_paths(scene), guard(self.on_path, "a robot path")),
            session.declare_subscriber(keys.VLM_CONFIG, guard(self.on_vlm_config, "a VLM config")),
            session.liveliness().declare_subscriber(keys.HEALTH_ALL, guard(self.on_health, "a health token"),
                                                    history=True),
            session.liveliness().declare_subscriber(keys.vlm_sites(), guard(self.on_vlm_site, "a VLM site token"),
                                                    history=True),
        ]
        self.maps = MapFollower(self.svc, on_change=lambda gmap: self.hub.update("on_map", _view(gmap)))
        self.tasks.put(self.fetch_vlm_config)
        self.tasks.put(self.backfill_jobs)
        self.tasks.put(self.backfill_drives)
        self.httpd = WebServer((host, port), handler_class(self.hub, Actions(self.client, scene, self.hub, self.svc.key), {
            "scene": scene, "read_only": args.read_only, "methods": method_catalogue(),
            "robots": sorted(self.hub.state.robots), "default_method": args.default_method,
            "path_rgb": [list(c[::-1]) for c in PATH_BGR], "max_measured": MAX_MEASURED}, args.read_only),
            url=args.url, allowed=args.allowed_hosts.split(","), max_connections=args.max_connections)
        self.url = args.url or page_url(host, self.httpd.server_address[1])
        threading.Thread(target=self.httpd.serve_forever, name="http", daemon=True).start()
        log.info("serving the twin's view on %s%s", self.url, " (read-only)" if args.read_only else "")

    def details(self) -> dict:
        with self.hub.lock:
            counts = dict(self.hub.state.counts)
            clients = len(self.hub.clients)
        return {"url": self.url, "read_only": self.args.read_only, "browsers": clients, "events": counts,
                "map_version": self.maps.version, "connections": {"served": self.httpd.serving,
                                                                  "waiting": self.httpd.lobby.waiting()}}

    # -- Zenoh in -----------------------------------------------------------
    def on_job(self, sample: zenoh.Sample) -> None:
        self._part(sample, keys.jobs(self.scene), keys.JOB_PARTS, "on_job")

    def on_drive(self, sample: zenoh.Sample) -> None:
        self._part(sample, keys.drives(self.scene), keys.DRIVE_PARTS, "on_drive")

    def _part(self, sample, prefix: str, parts, method: str) -> None:
        try:
            job, part = keys.parse_job_key(prefix, str(sample.key_expr), parts)
            if part is None or part == keys.CANCEL:
                return
            self.hub.update(method, job, part, schemas.from_sample(sample))
        except ScottError as e:
            log.warning("ignored %s: %s", sample.key_expr, e.message)

    def on_pose(self, sample: zenoh.Sample) -> None:
        self._robot(sample, "on_pose")

    def on_gain(self, sample: zenoh.Sample) -> None:
        self._robot(sample, "on_gain")

    def on_path(self, sample: zenoh.Sample) -> None:
        self._robot(sample, "on_path")

    def _robot(self, sample, method: str) -> None:
        try:
            robot, _ = keys.parse_robot(self.scene, str(sample.key_expr))
            bound = {"max_bytes": MAX_BYTES[method]} if method in MAX_BYTES else {}
            self.hub.update(method, robot, schemas.from_sample(sample, **bound))
        except ScottError as e:
            log.warning("ignored %s: %s", sample.key_expr, e.message)

    def on_health(self, sample: zenoh.Sample) -> None:
        try:
            service, instance = keys.parse_health(str(sample.key_expr))
        except InputError:
            return
        alive = sample.kind == zenoh.SampleKind.PUT
        self.hub.update("on_health", service, instance, alive)
        if service == "planner" and alive:  # a (re)started planner: its VLM choice may come from its state file
            self.tasks.put(self.fetch_vlm_config)
            self.tasks.put(self.backfill_jobs)
        if service == "robot" and alive:
            self.tasks.put(self.backfill_drives)

    def on_vlm_site(self, sample: zenoh.Sample) -> None:
        try:
            self.hub.update("on_vlm_site", keys.parse_vlm_site(str(sample.key_expr)),
                            sample.kind == zenoh.SampleKind.PUT)
        except InputError:
            pass

    def on_vlm_config(self, sample: zenoh.Sample) -> None:
        try:
            self.hub.update("on_vlm_config", schemas.vlm_config_from_msg(schemas.from_sample(sample)))
        except InputError as e:
            log.warning("ignored a VLM config: %s", e.message)

    def fetch_vlm_config(self) -> None:
        try:
            self.hub.update("on_vlm_config", self.client.get_one(keys.VLM_CONFIG, timeout=3.0))
        except ScottError as e:
            log.info("no VLM config yet (%s)", e.message)

    def backfill_jobs(self) -> None:
        self.backfill(keys.jobs(self.scene), keys.JOB_PARTS, "on_job", self.hub.state.keep_jobs)

    def backfill_drives(self) -> None:
        self.backfill(keys.drives(self.scene), keys.DRIVE_PARTS, "on_drive", self.hub.state.keep_drives)

    def backfill(self, prefix: str, parts, method: str, keep: int) -> None:
        """The job store's latest `keep` jobs, part by part, for a view started after them (or after a
        restart of the planner): from the store's listing (`get <prefix>?limit=N`), oldest first so the
        newest stay newest.  A job the view already has from live samples is left as they made it."""
        try:
            rows = self.client.jobs(prefix, limit=min(keep, 100))["jobs"]
        except ScottError as e:
            log.info("no job listing under %s yet (%s)", prefix, e.message)
            return
        known = self.hub.state.jobs if method == "on_job" else self.hub.state.drives
        for row in reversed(rows):
            if row["id"] in known:
                continue
            for part in parts:
                try:
                    msg = self.client.get_one(keys.job_key(prefix, row["id"], part, parts), timeout=3.0)
                except ScottError:  # a part the job has not set (not_ready), or a store that went meanwhile
                    continue
                self.hub.update(method, row["id"], part, msg)

    def worker(self) -> None:
        while True:
            self.tasks.get()()

    def close(self) -> None:
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()
        self.client.close()


def _view(gmap) -> dict:
    from services.web.views import map_view

    return map_view(gmap, LEVEL_RGB)


def build_parser():
    env = os.environ.get
    p = base_parser("web", __doc__.splitlines()[0])
    p.add_argument("--listen", default=env("SCOTT_DT_WEB_LISTEN") or
                   f"{env('SCOTT_DT_WEB_HOST', '127.0.0.1')}:{env('SCOTT_DT_WEB_PORT', '8088')}",
                   help="HOST:PORT of the page (env SCOTT_DT_WEB_LISTEN, or SCOTT_DT_WEB_HOST and SCOTT_DT_WEB_PORT; "
                        "default 127.0.0.1:8088)")
    p.add_argument("--url", default=env("SCOTT_DT_WEB_URL") or None,
                   help="the URL to announce in health (behind a proxy or a published container port)")
    p.add_argument("--allowed-hosts", default=env("SCOTT_DT_WEB_ALLOWED_HOSTS", ""),
                   help="more names requests may call the page by, NAME (any port) or NAME:PORT, comma-separated: a "
                        "reverse proxy's (env SCOTT_DT_WEB_ALLOWED_HOSTS; the listen address, --url's host and, for "
                        "0.0.0.0, this machine's names and addresses are allowed without it)")
    p.add_argument("--max-connections", type=int, default=env("SCOTT_DT_WEB_MAX_CONNECTIONS", str(MAX_CONNECTIONS)),
                   help=f"connections served at once, the open pages' event streams included; more are answered "
                        f"503 (env SCOTT_DT_WEB_MAX_CONNECTIONS, default {MAX_CONNECTIONS})")
    p.add_argument("--read-only", action="store_true", default=env("SCOTT_DT_WEB_READ_ONLY", "") == "true",
                   help="for audiences: no forms, every POST refused with 403 (env SCOTT_DT_WEB_READ_ONLY=true)")
    p.add_argument("--robots", default=env("SCOTT_DT_ROBOTS", "r1,r2"), help="robot ids (env SCOTT_DT_ROBOTS)")
    p.add_argument("--default-method", default=env("SCOTT_DT_METHOD", methods.DEFAULT),
                   help="the plan form's preselected method (env SCOTT_DT_METHOD)")
    return p


def main(argv=None) -> int:
    web = WebService(build_parser().parse_args(argv))
    try:
        return web.svc.run()
    finally:
        web.close()


if __name__ == "__main__":
    sys.exit(main())
