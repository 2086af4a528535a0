"""The thin boilerplate every service shares.

One Zenoh session with explicit connect endpoints (multicast scouting does not
work on loopback, and explicit is what a deployment wants anyway); a liveliness
token on dt/health/<service>/<instance> and a queryable on the same key with
version and uptime; queryables whose handlers can never take the process down;
clean shutdown on SIGTERM/SIGINT.

The session itself (config, put/get, liveliness, `guard`, the `REFUSED` tally) is the transport
layer's (transport/session.py); this module re-exports those names.

Nothing received is trusted: a query's payload is bounded before it is read (`too_large`),
subscriber callbacks are guarded (`guard`: bad input is logged and dropped, never raised into
Zenoh), log lines escape what they quote (services/_logs.py), and a gain map is adopted only
when the gainmap service signed it (`MapFollower`).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import importlib.metadata
import logging
import os
import signal
import socket
import threading
import time
from typing import Callable

import zenoh

from common import keys, schemas, signing
from common.errors import InputError, ScottError, Unavailable
from common.scenes import MAX_WAYPOINTS, load_scene
from services import _logs
# the transport layer's names, re-exported: services import them from here (issue 19)
from transport.flags import DEFAULT_CONNECT, add_connect_flags, endpoints  # noqa: F401
from transport.session import (REFUSED, Tally, alive, attachment, get_replies, guard, live_name,  # noqa: F401
                               open_session, put_msg, refuse, signed_reply, zenoh_config)

VERSION = importlib.metadata.version("scott-dt")
log = logging.getLogger("scott-dt")


@dataclasses.dataclass(frozen=True)
class Reply:
    payload: bytes
    encoding: str
    key: str | None = None  # None: the query's own key (it must then be concrete)
    attachment: bytes | None = None  # a service's signature (common/signing.py), where one is due


DEFERRED = object()  # a handler's answer meaning: it keeps the query and replies later (`send`, `send_error`)


def msg_reply(msg: dict, params: dict, key: str | None = None) -> Reply:
    encoding = schemas.reply_encoding(params)
    return Reply(schemas.encode(msg, encoding), encoding, key)


def send(query: zenoh.Query, reply: Reply) -> None:
    """Reply to a query and finalize it (the final reply goes out when the block ends)."""
    with query:
        query.reply(reply.key or str(query.key_expr), reply.payload, encoding=reply.encoding,
                    attachment=reply.attachment)


def send_error(query: zenoh.Query, params: dict, err: dict) -> None:
    """reply_err with an error message, in the encoding the query asked for, and finalize it."""
    encoding = schemas.JSON if params.get("encoding") == "json" else schemas.MSGPACK
    with query:
        query.reply_err(schemas.encode(err, encoding), encoding=encoding)


def base_parser(service: str, doc: str) -> argparse.ArgumentParser:
    """Flags every service takes; each defaults from the environment (SCOTT_DT_*)."""
    env = os.environ.get
    p = argparse.ArgumentParser(prog=f"python -m services.{service}", description=doc)
    add_connect_flags(p, service=True)
    p.add_argument("--instance", default=env("SCOTT_DT_INSTANCE") or f"{socket.gethostname()[:48]}-{os.getpid()}",
                   help="instance name, unique per service (env SCOTT_DT_INSTANCE)")
    p.add_argument("--scene", default=env("SCOTT_DT_SCENE", "lab"), help="scene name (env SCOTT_DT_SCENE)")
    p.add_argument("--log-level", default=env("SCOTT_DT_LOG_LEVEL", "INFO"))
    return p


class Service:
    """A running service: session, health token, queryables, shutdown."""

    def __init__(self, name: str, args: argparse.Namespace, *, details: Callable[[], dict] = dict,
                 config: zenoh.Config | None = None):
        _logs.install(args.log_level, f"%(asctime)s {name}/{args.instance} %(levelname)s %(message)s")
        self.name, self.instance, self.scene = name, keys.chunk(args.instance, "instance"), args.scene
        self.started = time.time()
        self._details = details
        self._checks: dict[str, Callable[[], dict]] = {}
        self._stop = threading.Event()
        self._pools: list[concurrent.futures.ThreadPoolExecutor] = []
        self._query = threading.local()  # when the query this worker thread answers arrived
        self._token = None
        self.key = signing.service_key()  # signs and checks what only a service may say
        self.session = zenoh.open(config or zenoh_config("client", connect=endpoints(args.connect),
                                                         file=getattr(args, "config", None)))

    # -- queries ----------------------------------------------------------
    def serve(self, key: str | list[str], handler: Callable[[zenoh.Query, dict], Reply], *, workers: int = 1,
              max_payload: int = schemas.MAX_QUERY_BYTES, precheck: Callable[[zenoh.Query], None] | None = None):
        """Declare complete queryable(s) on key(s) sharing one pool of `workers` threads.

        Complete: a BEST_MATCHING get then goes to one queryable, so a shared key gets exactly one answer.
        A query whose payload is over `max_payload` bytes is refused `too_large` before it is read.
        `precheck` (cheap: it runs on Zenoh's thread) refuses a bad query at once, with the InputError it
        raises, however long the pool's queue of good ones (a busy model must not make bad input wait)."""
        pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix=self.name)
        self._pools.append(pool)

        def arrived(q):
            if precheck is not None:
                try:
                    if q.payload is not None:
                        schemas.check_size(len(q.payload), max_payload, "query payload")
                    precheck(q)
                except InputError as e:
                    send_error(q, dict(q.parameters), schemas.error_from(e))
                    return
            pool.submit(self._answer, handler, q, time.monotonic(), max_payload)

        return [self.session.declare_queryable(k, arrived, complete=True)
                for k in ([key] if isinstance(key, str) else key)]

    def remaining(self, wait_s: float) -> float:
        """What is left of a wait once the query's time in the queue is counted: a handler that
        waits at most this long answers inside Zenoh's 10 s however busy its pool is."""
        return max(0.0, wait_s - (time.monotonic() - self._query.arrived))

    def _answer(self, handler, query: zenoh.Query, arrived: float, max_payload: int = schemas.MAX_QUERY_BYTES) -> None:
        """Run a handler and reply: its Reply, or the error it raised with its class kept; a handler
        that returns DEFERRED keeps the query and replies later.  Whatever happens, the query is
        finalized exactly once."""
        self._query.arrived = arrived
        params = {}
        try:
            params = dict(query.parameters)
            if query.payload is not None:
                schemas.check_size(len(query.payload), max_payload, "query payload")
            reply = handler(query, params)
            if reply is not DEFERRED:
                send(query, reply)
            return
        except ScottError as e:
            err = schemas.error_from(e)
        except NotImplementedError as e:
            err = schemas.error("unsupported", str(e) or f"not available in this {self.name} build")
        except Exception as e:  # a bug: log it, answer, stay up
            log.exception("query %s failed", query.selector)
            err = schemas.error("internal", f"{self.name}/{self.instance}: {type(e).__name__}: {e}", "internal")
        send_error(query, params, err)

    def health_check(self, name: str, check: Callable[[], dict]) -> None:
        """Add `name: check()` to the health reply's details: `{"state": "up", ...}`, or any other state
        with its `reason` (e.g. the job store's `failing`), which makes the reply's status `degraded`."""
        self._checks[name] = check

    def _health(self, query, params) -> Reply:
        checks = {name: check() for name, check in self._checks.items()}
        status = "up" if all(c["state"] == "up" for c in checks.values()) else "degraded"
        msg = schemas.health(self.name, self.instance, VERSION, self.started,
                             {"scene": self.scene, "pid": os.getpid(), "host": socket.gethostname(),
                              **({"refused": REFUSED.as_dict()} if REFUSED else {}), **self._details(), **checks},
                             status)
        return msg_reply(msg, params, keys.health(self.name, self.instance))

    # -- lifetime ---------------------------------------------------------
    def run(self) -> int:
        """Announce health (everything is declared by now, so healthy means ready), block until
        SIGTERM or SIGINT, then close everything."""
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self._stop.set())
        health_key = keys.health(self.name, self.instance)
        self.serve(health_key, self._health)
        self._token = self.session.liveliness().declare_token(health_key)
        log.info("up (version %s, scene %s, zid %s)", VERSION, self.scene, self.session.zid())
        self._stop.wait()
        log.info("stopping")
        self.close()
        return 0

    def close(self) -> None:
        self._stop.set()
        if self._token is not None:
            self._token.undeclare()
        for pool in self._pools:
            pool.shutdown(wait=False, cancel_futures=True)
        self.session.close()


def scene_cells(scene: str) -> int:
    """Waypoints of the scene's grid: no array of its gain map may be bigger (MAX_WAYPOINTS for a scene
    this process cannot load).

    >>> scene_cells("lab")
    4416
    """
    try:
        _, (ny, nx) = load_scene(scene).grid()
        return ny * nx
    except (InputError, OSError, ValueError):
        return MAX_WAYPOINTS


def map_from_sample(sample, service_key: bytes, max_cells: int):
    """The gain map of a publication or reply, adopted only when it is what the gainmap service sent:
    its size bounded by the scene's grid before it is read, its signature (the service key's, over
    key and payload) checked before it is decoded, its arrays numeric and at most `max_cells`.
    InputError otherwise: `too_large`, `bad_signature`, `bad_message`.

    >>> import types
    >>> forged = types.SimpleNamespace(key_expr="dt/lab/gainmap", payload=zenoh.ZBytes(b"\\x80"),
    ...                                encoding=schemas.MSGPACK, attachment=None)
    >>> map_from_sample(forged, bytes(32), scene_cells("lab"))
    Traceback (most recent call last):
    ...
    common.errors.InputError: a gain map on dt/lab/gainmap without the gainmap service's signature
    """
    key = str(sample.key_expr)
    max_bytes = 16 * max_cells + (1 << 20)  # gain and gain_db as f8, and the rest
    schemas.check_size(len(sample.payload), max_bytes, f"a gain map on {key}")
    payload = sample.payload.to_bytes()
    if not signing.verify(service_key, key, payload, attachment(sample)):
        raise InputError("bad_signature", f"a gain map on {key} without the gainmap service's signature")
    msg = schemas.decode(payload, str(sample.encoding), max_bytes=max_bytes)
    return schemas.gainmap_from_msg(msg, max_cells=max_cells)


class MapFollower:
    """The scene's gain map, kept current from dt/<scene>/gainmap publications (and a get at start).

    Only maps signed with the service key are adopted (`map_from_sample`): a forged map from any
    client on the router is logged and dropped, and the current version stays."""

    KEEP = 4  # recent versions, so requests made just before a change still resolve
    WHAT = "a gain map"  # what a dropped map is counted as in REFUSED (health: `refused`)

    def __init__(self, service: Service, on_change: Callable[[object], None] | None = None):
        self._session, self._key = service.session, keys.gainmap(service.scene)
        self._service_key, self._max_cells = service.key, scene_cells(service.scene)
        self._maps: dict = {}
        self._current = None
        self._lock = threading.Lock()
        self._on_change = on_change
        self._refused_before = REFUSED[self.WHAT]  # `refused` counts from here, in the process's one tally
        self._guarded = guard(self._on_sample, self.WHAT)
        self._sub = self._session.declare_subscriber(self._key, self._guarded)
        self.fetch()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self._add(map_from_sample(sample, self._service_key, self._max_cells))  # InputError: `guard` refuses it

    def _add(self, gmap) -> None:
        with self._lock:
            changed = self._current is None or self._current.version != gmap.version
            self._maps[gmap.version] = self._current = gmap
            while len(self._maps) > self.KEEP:
                self._maps.pop(next(iter(self._maps)))
        if changed:
            log.info("gain map version %s", gmap.version)
            if self._on_change:
                self._on_change(gmap)

    def fetch(self, timeout: float = 3.0) -> None:
        for reply in self._session.get(self._key, timeout=timeout):
            if reply.ok:
                self._guarded(reply.ok)

    def current(self):
        if self._current is None:
            self.fetch()
        if self._current is None:
            raise Unavailable("no_map", f"no gain map on {self._key} yet: is the gainmap service up?")
        return self._current

    def wait(self, timeout: float):
        """The current map, waiting for the gainmap service up to `timeout` seconds."""
        deadline = time.monotonic() + timeout
        while self._current is None and time.monotonic() < deadline:
            self.fetch(timeout=1.0)
            time.sleep(0.2)
        return self.current()

    @property
    def refused(self) -> int:
        """Maps dropped since this follower started (forged, unsigned, malformed, too large): the
        process's REFUSED tally, not a second count."""
        return REFUSED[self.WHAT] - self._refused_before

    @property
    def version(self) -> str | None:
        return None if self._current is None else self._current.version

    def get(self, version: str):
        """The map of that version; fetches the current one when it is not known yet."""
        if version not in self._maps:
            self.fetch()
        try:
            return self._maps[version]
        except KeyError:
            raise InputError("stale_map", f"gain map version {version} is no longer served "
                             f"(current: {self.version})") from None
