"""The web view's HTTP side (stdlib http.server): the page, its event stream, and the actions.

    GET  /                      the page (static/index.html; its script and style beside it)
    GET  /events                server-sent events: hello, snapshot, then map, job, drive, pose, robot,
                                health and vlm as the Zenoh messages come
    GET  /api/state             the snapshot as JSON
    GET  /api/hello             the page's settings (the event stream's first message) as JSON
    GET  /?static               the page drawn from one /api/hello and /api/state, no event stream: a headless
                                browser's screenshot (`chromium --headless --screenshot --window-size=1400,900
                                'http://HOST:PORT/?static'`) does not wait on an open stream
    GET  /api/heatmap.png       the heatmap service's PNG (`width`, `job=<id>|<id>`), passed through
    GET  /api/uncertainty       the calibrated map's std per cell (`get dt/<scene>/gainmap?uncertainty`, taken
                                only signed by the gain-map service), for the page's uncertainty layer
    POST /api/plan              {start: [x, y], goal: [x, y], threshold, method, params}  -> the job handle
    POST /api/navigate          {robot, job, reset, params}                                -> the drive's handle
    POST /api/cancel            {kind: plan|drive, job}                                    -> the job's handle
    POST /api/vlm               {site}                                                     -> the VLM config put

Each action is one call the CLI makes too (`transport.client.Client`), and answers with its
reply or its error: `{error, class, message}` with the HTTP status of the class.  A POST needs a
Content-Length of at most MAX_BODY bytes, checked before a byte of the body is read (none, or chunked:
411; not one whole number: 400; more: 413), and `Content-Type: application/json` (a plain cross-site
form cannot send one); in read-only mode every such POST is refused with 403.  Every request must name
the view's own address in `Host`, and in `Origin` when it sends one (services/web/hosts.py; 403
otherwise: DNS rebinding).  The connections' bounds are services/web/httpd.py's.
"""

from __future__ import annotations

import json
import logging
import queue
import urllib.parse
from pathlib import Path

from common import keys, methods, schemas, signing
from common.errors import InputError, ScottError, Unavailable
from common.schemas import error, error_from, jsonable
from common.twin.calibrate import uncertainty_from_msg
from services._runtime import scene_cells
from services.web.httpd import BoundedHandler
from services.web.views import uncertainty_view
from transport.session import attachment

log = logging.getLogger("scott-dt")
STATIC = Path(__file__).resolve().parent / "static"
FILES = {"/": "index.html", "/index.html": "index.html", "/app.js": "app.js", "/draw.js": "draw.js",
         "/style.css": "style.css"}
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8"}
STATUS = {"input": 400, "unavailable": 503, "timeout": 504, "cancelled": 409, "internal": 500}
CSP = "default-src 'self'; img-src 'self' data:; style-src 'self'; script-src 'self'; connect-src 'self'"
MAX_BODY = 64 * 1024
KEEPALIVE_S = 15.0


def http_status(err: dict) -> int:
    """The HTTP status of an error message, by its class.

    >>> http_status({"error": "no_solver", "class": "unavailable", "message": "..."})
    503
    >>> http_status({"error": "read_only", "class": "forbidden", "message": "..."})
    403
    """
    return 403 if err.get("class") == "forbidden" else STATUS.get(err.get("class"), 500)


def refusal(method: str, read_only: bool, content_type: str | None) -> dict | None:
    """Why a request is refused before anything runs, or None.

    >>> refusal("POST", True, "application/json")["error"]
    'read_only'
    >>> refusal("POST", False, "text/plain")["error"]
    'bad_content_type'
    >>> refusal("GET", True, None) is None
    True
    """
    if method != "POST":
        return None
    if read_only:
        return error("read_only", "this view is read-only: it shows the twin and takes no actions", "forbidden")
    if (content_type or "").split(";")[0].strip() != "application/json":
        return error("bad_content_type", "actions take a JSON body (Content-Type: application/json)")
    return None


def method_catalogue() -> list[dict]:
    """The methods and their parameters, from the registry (common/methods.py), for the plan form.

    >>> [m["name"] for m in method_catalogue()][:3]
    ['astar', 'nwastar', 'dpwastar']
    """
    out = []
    for m in methods.METHODS:
        params = [{"name": p.name, "type": p.type.__name__, "default": p.default, "lo": p.lo, "hi": p.hi,
                   "help": p.help, "choices": list(p.choices) if p.choices else None} for p in m.parameters]
        out.append({"name": m.name, "title": m.title, "needs_vlm": m.needs_vlm, "params": params})
    return out


def point(value, what: str) -> tuple[float, float]:
    """A point of a JSON body: [x, y] or "x,y".

    >>> point([-2.5, -1], "start"), point("2.5,4.5", "goal")
    ((-2.5, -1.0), (2.5, 4.5))
    """
    from common.schemas import parse_point

    if isinstance(value, str):
        return parse_point(value, what)
    try:
        x, y = value
        return parse_point(f"{float(x)!r},{float(y)!r}", what)
    except (TypeError, ValueError):
        raise InputError("bad_param", f"{what} must be [x, y] in metres, got {value!r}") from None


class Actions:
    """The POSTs, as the client calls the CLI makes (`client` is a transport.client.Client), and the
    gets behind the page's images; `service_key`: what the gain-map service signs with (None: unchecked)."""

    def __init__(self, client, scene: str, hub, service_key: bytes | None = None):
        self.client, self.scene, self.hub, self.service_key = client, scene, hub, service_key

    def plan(self, body: dict) -> dict:
        threshold = body.get("threshold")
        if isinstance(threshold, bool) or not isinstance(threshold, (int, float, str)):
            raise InputError("bad_threshold", f"threshold (G) must be a number in [0, 1], got {threshold!r}")
        params = body.get("params") or {}
        if not isinstance(params, dict):
            raise InputError("bad_param", "params must be a mapping of method parameters")
        return self.client.submit(self.scene, point(body.get("start"), "start"), point(body.get("goal"), "goal"),
                                  float(threshold), body.get("method") or None,
                                  params={str(k): v for k, v in params.items()})

    def navigate(self, body: dict) -> dict:
        robot, job = keys.chunk(str(body.get("robot") or ""), "robot id"), body.get("job")
        if not job:
            raise InputError("missing_param", "navigate needs a finished plan job to drive")
        handle = self.client.navigate(self.scene, robot, job=keys.chunk(str(job), "job id"),
                                      reset=bool(body.get("reset", True)), params=body.get("params") or None)
        self.hub.update("on_drive_started", handle["job"], robot, job)
        return handle

    def cancel(self, body: dict) -> dict:
        prefix = {"plan": keys.jobs(self.scene), "drive": keys.drives(self.scene)}.get(body.get("kind"))
        if prefix is None:
            raise InputError("bad_param", "kind must be plan or drive")
        return self.client.cancel(keys.job_key(prefix, keys.chunk(str(body.get("job") or ""), "job id")))

    def vlm(self, body: dict) -> dict:
        site = keys.vlm_site_name(str(body.get("site") or ""))
        current = self.client.get_one(keys.VLM_CONFIG)
        self.client.use_vlm(site, current.get("order"))
        return {"active": site, "order": [site] + [s for s in current.get("order", []) if s != site]}

    def heatmap(self, query: dict) -> bytes:
        allowed = {k: v for k, v in query.items() if k in ("width", "job")}
        return self.client.heatmap(self.scene, **allowed)

    def uncertainty(self) -> dict:
        """The current map's std (views.uncertainty_view) from the first reply the gain-map service signed;
        its size bounded by the scene's grid before it is read (as services._runtime.map_from_sample)."""
        key, cells = keys.gainmap(self.scene), scene_cells(self.scene)
        max_bytes = 8 * cells + (1 << 16)
        for reply in self.client.session.get(f"{key}?uncertainty", timeout=self.client.timeout):
            if reply.err is not None:
                schemas.from_reply(reply)  # raises the service's error
            sample = reply.ok
            schemas.check_size(len(sample.payload), max_bytes, f"an uncertainty reply on {key}")
            payload = sample.payload.to_bytes()
            if self.service_key is not None and not signing.verify(self.service_key, str(sample.key_expr), payload,
                                                                   attachment(sample)):
                log.warning("ignored an uncertainty reply on %s without the gain-map service's signature", key)
                continue
            msg = schemas.decode(payload, str(sample.encoding), max_bytes=max_bytes)
            return uncertainty_view(uncertainty_from_msg(msg, max_cells=cells))
        raise Unavailable("unavailable", f"no signed answer on {key}?uncertainty (is the gainmap service up?)")


def handler_class(hub, actions: Actions, hello: dict, read_only: bool):
    """The request handler, bound to this service's hub and actions."""

    class Handler(BoundedHandler):
        protocol_version = "HTTP/1.1"
        server_version = "scott-dt-web"

        def log_message(self, fmt, *args):  # the access log goes to debug, not to the service log
            log.debug("%s %s", self.address_string(), fmt % args)

        def parse_request(self) -> bool:
            """The request line and headers, then who calls: a request naming another site is refused."""
            if not super().parse_request():
                return False
            host = self.headers.get_all("Host") or []
            refused = self.server.hosts.refusal(host[0] if len(host) == 1 else None, self.headers.get("Origin"))
            if refused is None:
                return True
            self.close_connection = True
            self.send_json(http_status(refused), refused)
            return False

        def do_GET(self):
            url = urllib.parse.urlsplit(self.path)
            if url.path in FILES:
                return self.static(FILES[url.path])
            if url.path == "/events":
                return self.events()
            if url.path == "/api/state":
                return self.send_json(200, hub.snapshot())
            if url.path == "/api/hello":
                return self.send_json(200, hello)
            if url.path == "/api/uncertainty":
                return self.run(actions.uncertainty)
            if url.path == "/api/heatmap.png":
                query = dict(urllib.parse.parse_qsl(url.query))
                return self.run(lambda: actions.heatmap(query), png=True)
            self.send_json(404, error("not_found", f"no page {url.path}"))

        def do_POST(self):
            n = self.body_length()
            if n is None:
                return
            data = self.rfile.read(n)
            if len(data) < n:  # the client went before its body was whole
                self.close_connection = True
                return
            refused = refusal("POST", read_only, self.headers.get("Content-Type"))
            if refused is not None:
                return self.send_json(http_status(refused), refused)
            name = urllib.parse.urlsplit(self.path).path.removeprefix("/api/")
            action = getattr(actions, name, None) if name in ("plan", "navigate", "cancel", "vlm") else None
            if action is None:
                return self.send_json(404, error("not_found", f"no action {self.path}"))
            body = self.body(data)
            if body is not None:
                self.run(lambda: action(body))

        # -- helpers --------------------------------------------------------
        def run(self, call, png: bool = False):
            try:
                out = call()
            except ScottError as e:
                return self.send_json(http_status(error_from(e)), error_from(e))
            except Exception as e:  # a bug: log it, answer, stay up
                log.exception("%s %s failed", self.command, self.path)
                return self.send_json(500, error("internal", f"web: {type(e).__name__}: {e}", "internal"))
            if png:
                return self.send_bytes(200, out, "image/png")
            self.send_json(200, out)

        def body_length(self) -> int | None:
            """The body's Content-Length, checked before a byte of the body is read; None after answering why
            it cannot be taken (the connection then closes: what follows on it is no request)."""
            values = [v.strip() for v in self.headers.get_all("Content-Length") or []]
            if "Transfer-Encoding" in self.headers or not values:
                problem = 411, error("length_required", "an action's body needs a Content-Length "
                                     "(chunked bodies are not taken)")
            elif len(set(values)) > 1 or not (values[0].isascii() and values[0].isdigit()):
                problem = 400, error("bad_length", f"Content-Length must be one whole number of bytes, "
                                     f"got {', '.join(values)[:80]!r}")
            elif len(values[0].lstrip("0")) > 9 or int(values[0]) > MAX_BODY:
                problem = 413, error("too_large", f"a body of at most {MAX_BODY} bytes, got {values[0][:20]}")
            else:
                return int(values[0])
            self.close_connection = True
            self.send_json(*problem)
            return None

        def body(self, data: bytes) -> dict | None:
            try:
                body = json.loads(data or b"{}")
            except ValueError as e:
                self.send_json(400, error("bad_message", f"the body is not JSON: {e}"))
                return None
            if not isinstance(body, dict):
                self.send_json(400, error("bad_message", "the body must be a JSON object"))
                return None
            return body

        def static(self, name: str):
            self.send_bytes(200, (STATIC / name).read_bytes(), TYPES[Path(name).suffix])

        def send_json(self, status: int, msg):
            data = json.dumps(jsonable(msg), separators=(",", ":"), allow_nan=False).encode()
            self.send_bytes(status, data, "application/json")

        def send_bytes(self, status: int, data: bytes, ctype: str):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Cache-Control", "no-cache")
            self.send_header("Content-Security-Policy", CSP)
            self.end_headers()
            self.wfile.write(data)

        def events(self):
            """The event stream: hello and the snapshot, then live events; every queued event at once."""
            q = hub.connect(hello)
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-cache")
            self.send_header("X-Accel-Buffering", "no")
            self.end_headers()
            self.close_connection = True
            try:
                self.wfile.write(b"retry: 1000\n\n")
                while True:
                    try:
                        chunk = [q.get(timeout=KEEPALIVE_S)]
                    except queue.Empty:
                        chunk = [b": keep-alive\n\n"]
                    while chunk[-1] is not None and len(chunk) < 500:
                        try:
                            chunk.append(q.get_nowait())
                        except queue.Empty:
                            break
                    data = b"".join(c for c in chunk if c is not None)
                    if data:
                        self.wfile.write(data)
                        self.wfile.flush()
                    if chunk[-1] is None:
                        return
            except (BrokenPipeError, ConnectionResetError, TimeoutError):
                return
            finally:
                hub.disconnect(q)

    return Handler
