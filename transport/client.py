"""A small client of the scott-dt key space (docs/KEYS.md), for the CLI, the web view, the ros2 service,
tests and other programs (the transport layer, issue 19: it imports only `common` and transport).

Every remote error arrives as the error the service replied with, its class kept
(common/errors.py: InputError, Unavailable, Busy, Timeout, InternalError, Cancelled); a key
nobody serves fails at once with `Unavailable` (code "unavailable"), never a hang.

Every submit (plan, ask, navigate) carries a fresh `request_id` (and this client's name as
`client`); a submit that timed out is sent again with the same id, so the service returns the
job the first one made rather than a second.  Following a job rides out a router or service
restart: the result fetch is retried with backoff until the job's deadline.

A service that has a session already borrows it (`Client.on(session)`): the same calls, and
closing the client leaves the session open.

Where this process has the service key (common/signing.py `existing_key`: SCOTT_DT_SERVICE_KEY,
SCOTT_DT_SERVICE_KEY_FILE, or the default file of `scott-dt up` on this host), a submit to the
planner (plan, ask) asks every queryable on the key and takes only the reply the planner signed over
this submit's request id: a duplicate plan queryable's forged handle, result or error is dropped
(`bad_planner` when only such replies came).  Without the key, the first reply is taken.
"""

from __future__ import annotations

import os
import re
import socket
import time
import uuid

import zenoh

from common import keys, schemas, signing
from common.errors import InputError, Timeout, Unavailable, from_reply_error
from transport.flags import DEFAULT_CONNECT
from transport.session import alive, attachment, open_session, put_msg


def point_param(p) -> str:
    """'x,y' for a selector, at full precision (what the planner parses is what was meant)."""
    return f"{float(p[0])!r},{float(p[1])!r}"


def client_name(host: str | None = None, pid: int | None = None) -> str:
    """This process's name as a client: what the services' queues are fair across.

    >>> client_name("lab-pc.local", 4711)
    'lab_pc_local_4711'
    """
    name = f"{host or socket.gethostname()}_{os.getpid() if pid is None else pid}"
    return re.sub(r"[^A-Za-z0-9_]", "_", name)[-40:]


def new_request_id(client: str) -> str:
    """A fresh request id of `client`: its name, '-', 16 random hex digits.

    >>> rid = new_request_id("alice"); rid.startswith("alice-"), len(rid)
    (True, 22)
    """
    return f"{client}-{uuid.uuid4().hex[:16]}"


class Client:
    """A Zenoh session and the calls a client makes (`config`: a Zenoh json5 file under the flags;
    `name`: the client's name in its requests, default `client_name()`; `session`: a session to
    borrow instead of opening one, see `on`; `service_key`: the key the planner's replies are checked
    with, default `signing.existing_key()`, None for no check)."""

    def __init__(self, connect: str = DEFAULT_CONNECT, timeout: float = 10.0, config: str | None = None,
                 name: str | None = None, *, session: zenoh.Session | None = None, service_key=...):
        self.timeout = timeout
        self.service_key = signing.existing_key() if service_key is ... else service_key
        self.name = keys.chunk(name or client_name(), "client name")
        self._owned = session is None  # a borrowed session (`on`) stays open when the client closes
        self.session = open_session(connect, config) if session is None else session

    @classmethod
    def on(cls, session: zenoh.Session, *, name: str | None = None, timeout: float = 10.0,
           service_key: bytes | None = None) -> "Client":
        """A client on a session that is not its own (a service's): `close()` leaves it open; the planner's
        replies are checked only with the `service_key` given (the service's own).

        >>> class Session:
        ...     def close(self): raise AssertionError("a borrowed session was closed")
        >>> with Client.on(Session(), name="ros2-1") as c:
        ...     c.name
        'ros2-1'
        """
        return cls(timeout=timeout, name=name, session=session, service_key=service_key)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self._owned:
            self.session.close()

    # -- queries ----------------------------------------------------------
    def get_all(self, selector: str, *, payload: bytes | None = None, timeout: float | None = None) -> list[dict]:
        """Every reply's message; the first error reply raises (Zenoh's own query timeout as Timeout)."""
        timeout = timeout or self.timeout
        try:
            replies = list(self.session.get(selector, payload=payload, timeout=timeout))
            return [schemas.from_reply(r) for r in replies]
        except InputError as e:
            if e.code == "remote" and "timeout" in e.message.lower():
                raise Timeout("timeout", f"{selector.split('?')[0]} did not answer within {timeout:g} s") from None
            raise
        except zenoh.ZError as e:
            raise Unavailable("unreachable", f"the query on {selector.split('?')[0]} failed: {e}") from None

    def get_one(self, selector: str, **kw) -> dict:
        msgs = self.get_all(selector, **kw)
        if not msgs:
            raise Unavailable("unavailable", f"nothing answers {selector.split('?')[0]} "
                              "(is that service up? see `scott-dt status`)")
        return msgs[0]

    def get_bytes(self, selector: str, timeout: float | None = None) -> bytes:
        for reply in self.session.get(selector, timeout=timeout or self.timeout):
            if reply.err is not None:
                schemas.from_reply(reply)
            return reply.ok.payload.to_bytes()
        raise Unavailable("unavailable", f"nothing answers {selector.split('?')[0]} (see `scott-dt status`)")

    # -- the planner ------------------------------------------------------
    def submit(self, scene: str, start, goal, threshold: float, method: str | None = None, *, focus=None,
               params: dict | None = None, wait: bool = False, request_id: str | None = None,
               surplus: float = 0.0, map_version: str | None = None) -> dict:
        """Query the plan key: a job handle, or with `wait` the result if it came within the planner's wait.
        `request_id` (default: a fresh one) makes a repeated submit return the same job; `surplus`: the
        credit of a trip's rest (PlanRequest.surplus); `map_version`: plan on that map, not the planner's
        current one (stale_map when the planner can no longer get it)."""
        p = {"start": point_param(start), "goal": point_param(goal), "threshold": repr(float(threshold)),
             "client": self.name, "request_id": request_id or new_request_id(self.name)}
        if surplus:
            p["surplus"] = repr(float(surplus))
        if map_version:
            p["map"] = map_version
        if method:
            p["method"] = method
        if focus:
            p["focus"] = "|".join(f"{float(a.x)!r},{float(a.y)!r},{float(a.radius)!r}" for a in focus)
        if wait:
            p["wait"] = "true"
        p.update({k: repr(float(v)) if isinstance(v, float) else str(v) for k, v in (params or {}).items()})
        return self.submit_once(f"{keys.plan(scene)}?{';'.join(f'{k}={v}' for k, v in p.items())}",
                                signed_for=p["request_id"])

    def submit_once(self, selector: str, payload: bytes | None = None, retries: int = 2, *,
                    signed_for: str | None = None) -> dict:
        """A submit whose selector carries its request id: sent again, up to `retries` times, when it
        timed out (it may have arrived: the service answers the retry with the job it made).
        `signed_for`: the request id of a planner submit, whose reply must be signed (`planner_reply`)."""
        for attempt in range(retries + 1):
            try:
                if signed_for is not None and self.service_key is not None:
                    return self.planner_reply(selector, signed_for, payload)
                return self.get_one(selector, payload=payload)
            except Timeout as e:
                if e.code != "timeout" or attempt == retries:
                    raise
            time.sleep(0.2 * 2 ** attempt)
        raise AssertionError("unreachable")

    def planner_reply(self, selector: str, request_id: str, payload: bytes | None = None) -> dict:
        """The reply to a planner submit that carries the planner's signature over its key and `request_id`
        (an error one raises), asked of every queryable on the key; others are dropped."""
        key, context = selector.split("?")[0], signing.request_context(request_id.encode())
        dropped = 0
        try:
            for reply in self.session.get(selector, payload=payload, timeout=self.timeout,
                                          target=zenoh.QueryTarget.ALL):
                if reply.ok is not None:
                    if signing.verify(self.service_key, str(reply.ok.key_expr), reply.ok.payload.to_bytes(),
                                      attachment(reply.ok), context):
                        return schemas.from_sample(reply.ok)
                else:
                    try:
                        msg = schemas.decode(reply.err.payload.to_bytes(), str(reply.err.encoding),
                                             max_bytes=schemas.MAX_QUERY_BYTES)
                    except InputError:  # not a message: Zenoh's own query timeout, or garbage
                        if "timeout" in reply.err.payload.to_string().lower():
                            raise Timeout("timeout", f"{key} did not answer within {self.timeout:g} s") from None
                        msg = None
                    if msg is not None and signing.verify_message(self.service_key, key, msg, context):
                        raise from_reply_error(msg)
                dropped += 1
        except zenoh.ZError as e:
            raise Unavailable("unreachable", f"the query on {key} failed: {e}") from None
        if dropped:
            raise Unavailable("bad_planner", f"{dropped} repl{'y' if dropped == 1 else 'ies'} on {key} without the "
                              f"planner's signature (a duplicate queryable? is this the deployment's service key?)")
        raise Unavailable("unavailable", f"nothing answers {key} (is that service up? see `scott-dt status`)")

    def follow(self, handle: dict, on_progress=None, timeout: float = 3600.0, unreachable_s: float = 120.0) -> dict:
        """Wait for any job's result (a planner's plan, a robot's drive), from its handle's keys,
        reporting its progress messages as they come.

        The end is noticed by long polls on the result key, not by the progress stream: a
        subscription takes a moment to reach the publisher.  While the job's service (or the
        router) is unreachable, the poll is retried with backoff, for at most `unreachable_s` at a
        stretch and never past the job's deadline (`timeout`): a restart does not lose the result."""
        job_keys = handle["keys"]
        sub = None
        if on_progress:
            sub = self.session.declare_subscriber(job_keys["progress"], lambda s: on_progress(schemas.from_sample(s)))
        try:
            deadline = time.monotonic() + timeout
            selector = f"{job_keys['result']}?wait={schemas.WAIT_MAX_S:g}"
            lost, backoff = None, 0.2
            while True:
                try:
                    return self.get_one(selector)
                except InputError as e:
                    if e.code != "not_ready" or time.monotonic() > deadline:
                        raise
                    lost, backoff = None, 0.2
                except (Unavailable, Timeout) as e:
                    now = time.monotonic()
                    lost = lost or now
                    if e.code not in ("unavailable", "unreachable", "timeout") or now + backoff > deadline \
                            or now - lost > unreachable_s:
                        raise
                    time.sleep(backoff)
                    backoff = min(2 * backoff, 3.0)
        finally:
            if sub is not None:
                sub.undeclare()

    def jobs(self, prefix: str, *, limit: int | None = None, after: str | None = None) -> dict:
        """A page of a job store's jobs, newest first: `prefix` is `keys.jobs(scene)` (the planner's plans)
        or `keys.drives(scene)` (the robot's drives); at most `limit` rows (1-100, the store's default
        20) after the job `after`.  A `job_list` message: `jobs` (id, kind, state, created, client),
        `next` (the `after` of the next page, None on the last) and `total`."""
        params = {"limit": None if limit is None else int(limit), "after": after}
        query = ";".join(f"{k}={v}" for k, v in params.items() if v is not None)
        return self.get_one(f"{prefix}?{query}" if query else prefix)

    def cancel(self, job_key: str) -> dict:
        """Cancel a job by its key (`dt/<scene>/jobs/<id>`, or any job store's); returns its handle."""
        return self.get_one(f"{job_key}/{keys.CANCEL}")

    def plan(self, scene: str, start, goal, threshold: float, method: str | None = None, *, focus=None,
             params: dict | None = None, on_progress=None, request_id: str | None = None,
             reconnect_s: float = 15.0, surplus: float = 0.0, map_version: str | None = None) -> dict:
        """Submit and follow to the end: the job's result message (state done, failed or cancelled).

        Asks the planner to wait, so a job that ends within its wait comes back in one round trip.
        A planner or router that does not answer is asked again (same request id) for `reconnect_s`.

        With `scott-dt up` running (so skipped as a doctest):

        >>> with Client("tcp/127.0.0.1:7447") as c:   # doctest: +SKIP
        ...     msg = c.plan("lab", (-2.5, -1), (2.5, 4.5), 0.7, "dpwastar")
        ...     round(msg["result"]["length"], 3), msg["result"]["optimal"]
        (9.741, True)
        """
        request_id = request_id or new_request_id(self.name)
        give_up, backoff = time.monotonic() + reconnect_s, 0.2
        while True:  # the same request id each time: a submit that did arrive is not made twice
            try:
                msg = self.submit(scene, start, goal, threshold, method, focus=focus, params=params, wait=True,
                                  request_id=request_id, surplus=surplus, map_version=map_version)
                break
            except Unavailable as e:
                if e.code not in ("unavailable", "unreachable") or time.monotonic() + backoff > give_up:
                    raise
                time.sleep(backoff)
                backoff = min(2 * backoff, 3.0)
        if msg["kind"] == "result":
            return msg
        if on_progress:
            on_progress(msg["progress"])
        return self.follow(msg, on_progress)

    # -- the robot simulator ----------------------------------------------
    def navigate(self, scene: str, robot: str, path=None, *, job: str | None = None, threshold: float | None = None,
                 params: dict | None = None, reset: bool = False, truth: dict | None = None,
                 replan: dict | None = None) -> dict:
        """Send a robot along a path (or a planner job's path): the drive job's handle (follow it).  `truth`:
        what it measures (TruthParams fields); `replan`: replan while driving (ReplanParams fields; needs
        `threshold`)."""
        msg = schemas.navigate(None if path is None else [[float(x), float(y)] for x, y in path], job=job,
                               threshold=threshold, params=params, reset=reset, truth=truth, replan=replan)
        rid = new_request_id(self.name)
        return self.submit_once(f"{keys.robot(scene, robot, 'navigate')}?client={self.name};request_id={rid}",
                                payload=schemas.encode(msg))

    def drive(self, scene: str, robot: str, path=None, *, on_progress=None, **kw) -> dict:
        """Navigate and follow to the end: the drive job's result message."""
        return self.follow(self.navigate(scene, robot, path, **kw), on_progress)

    # -- other services ---------------------------------------------------
    def heatmap(self, scene: str, **params) -> bytes:
        """PNG bytes; params: width, job ('id|id'), start, goal ('X,Y'), focus, title."""
        query = ";".join(f"{k}={v}" for k, v in params.items() if v not in (None, ""))
        return self.get_bytes(f"{keys.heatmap(scene)}?{query}" if query else keys.heatmap(scene))

    def move_access_point(self, scene: str, index: int, x: float, y: float, z: float | None = None) -> None:
        update = schemas.scene_update([{"index": index, "x": x, "y": y, "z": z}])
        put_msg(self.session, keys.scene_config(scene), update)

    def use_vlm(self, active: str, order: list[str] | None = None) -> None:
        """Switch the planner's active VLM site (a put on dt/vlm/config); `order` the failover after it
        (default: the planner's current order, so the other sites stay failover)."""
        if order is None:
            order = self.get_one(keys.VLM_CONFIG)["order"]
        put_msg(self.session, keys.VLM_CONFIG, schemas.vlm_config(active, order))

    def ask(self, scene: str, text: str) -> dict:
        """A spoken request to the planner: a job handle; its `request` part is the mapping it made."""
        rid = new_request_id(self.name)
        return self.submit_once(f"{keys.ask(scene)}?client={self.name};request_id={rid}",
                                payload=schemas.encode({"v": schemas.V, "kind": "ask", "text": text}), signed_for=rid)

    def status(self, timeout: float = 2.0) -> list[dict]:
        """One row per live service instance (from liveliness), with its health info where it answered."""
        live = alive(self.session, timeout=timeout)
        info = {}
        for reply in self.session.get(keys.HEALTH_ALL, timeout=timeout):
            if reply.ok:
                msg = schemas.from_sample(reply.ok)
                info[(msg["service"], msg["instance"])] = msg
        return [info.get(si, {"service": si[0], "instance": si[1]}) for si in live]
