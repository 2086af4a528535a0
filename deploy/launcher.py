"""The local bring-up: the router and every service as separate processes, supervised.

Each child gets its own session (start_new_session), so Ctrl-C reaches only the
launcher, which then stops services before the router; a child that exits is
restarted with exponential backoff; each instance logs to <log_dir>/<instance>.log;
health is what the services' liveliness tokens say.  A child that is alive but has stopped
answering its health queryable for `frozen_s` (SIGSTOPped, wedged) is reported `frozen`,
SIGKILLed and restarted the same way (deploy/watch.py); `get dt/launcher/status` answers
every child's state (up, starting, frozen, restarting) and its faults, for `scott-dt status`.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from common import keys, schemas
from deploy.secure.launch import confine_secrets, make_secure
from deploy.services import CLOUD_VLM, ROUTER, SERVICES, ServiceSpec, common_env, expand, launch_env
from deploy.watch import FROZEN_S, Silence, Watch
from services._runtime import alive, zenoh_config
from transport.flags import DEFAULT_LISTEN, http_url, loopback

BACKOFF_MIN_S, BACKOFF_MAX_S = 0.5, 10.0
STABLE_S = 30.0   # up this long: the next crash starts the backoff from the minimum again
STOP_GRACE_S = 5.0


@dataclasses.dataclass
class Child:
    spec: ServiceSpec
    instance: str
    env: dict
    proc: subprocess.Popen | None = None
    started: float = 0.0
    restarts: int = 0
    backoff: float = BACKOFF_MIN_S
    due: float = 0.0  # when a crashed child is started again
    frozen: int = 0   # times it was found frozen and replaced
    last_fault: dict | None = None  # {"fault": "exited"|"frozen", "at": unix time, ...}
    killed_frozen: bool = False  # the current process was SIGKILLed as frozen (its exit is that)
    replacing: bool = False  # found frozen, and its replacement has not answered yet: status says `frozen`


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Launcher:
    """The router and every service of deploy/services.py; `cloud` = {"url", "model"[, "vision", "site"]} adds
    a cloud VLM site (named "cloud" unless `site` says otherwise; its API key from the environment,
    SCOTT_VLM_API_KEY or SCOTT_VLM_API_KEY_FILE)."""

    def __init__(self, scene: str = "lab", listen: str = DEFAULT_LISTEN, log_dir: str | Path = "out/logs",
                 replicas: dict[str, int] | None = None, log=print, cloud: dict | None = None,
                 state_dir: str | Path | None = None, frozen_s: float | None = None, secure: bool = False):
        self.frozen_s = float(frozen_s or os.environ.get("SCOTT_DT_FROZEN_S") or FROZEN_S)
        self.silence = Silence(self.frozen_s)
        self.scene, self.listen, self.connect = scene, listen, loopback(listen)
        self.log_dir, self.log = Path(log_dir), log
        self.lock = threading.Lock()
        self.stopping = threading.Event()
        # the services' local ports (the edge model server's, the web page's): free on this host, unless the
        # environment names one (SCOTT_DT_WEB_PORT=8088); every service's, also one with no instance here
        values = {**os.environ, **{v: os.environ.get(v) or str(free_port()) for s in SERVICES for v in s.free_ports}}
        page = next((s for s in SERVICES if s.page), None)  # the web view (services/web)
        self.web_url = page and http_url(*expand(page.launch_env[page.page], values).rpartition(":")[::2])
        self.state_dir = Path(state_dir or self.log_dir.parent / "state")
        base = {**os.environ, **common_env(self.connect, scene), "PYTHONUNBUFFERED": "1",
                "SCOTT_DT_STATE_DIR": str(self.state_dir)}
        self.children = [Child(ROUTER, ROUTER.name, {**base, "SCOTT_DT_LISTEN": listen, "SCOTT_DT_ROUTERS": "",
                                                       "SCOTT_DT_INSTANCE": ROUTER.name})]
        for spec in SERVICES:
            n = (replicas or {}).get(spec.name, spec.replicas)
            for instance in spec.instances(n):
                self.children.append(Child(spec, instance, {**base, **launch_env(spec, values),
                                                            "SCOTT_DT_INSTANCE": instance}))
        if cloud:  # {"url", "model"[, "vision": bool, "site"]}: a hosted VLM reads images unless told otherwise
            site = cloud.get("site", "cloud")
            self.children.append(Child(CLOUD_VLM, f"vlm-{site}", {
                **base, **CLOUD_VLM.env, "SCOTT_VLM_URL": cloud["url"], "SCOTT_VLM_MODEL": cloud["model"],
                "SCOTT_VLM_VISION": "true" if cloud.get("vision", True) else "false", "SCOTT_VLM_SITE": site,
                "SCOTT_DT_INSTANCE": f"vlm-{site}"}))
        self.session: zenoh.Session | None = None
        self.zenoh_file: str | None = None  # the launcher's own Zenoh config (the secure profile's identity)
        self.pki = None
        confine_secrets(self.children)  # a secret (the VLM API key) reaches the services that declare it only
        if secure:  # TLS with client certificates and access control (deploy/secure, docs/SECURITY.md)
            up = make_secure(base["SCOTT_DT_STATE_DIR"], self.listen, scene, self.children)
            self.listen, self.connect, self.zenoh_file, self.pki = up.listen, up.connect, up.zenoh_file, up.pki
            for child in self.children:
                child.env.update(up.env[child.instance])

    @property
    def expected(self) -> set[tuple[str, str]]:
        return {(c.spec.name, c.instance) for c in self.children}

    # -- processes --------------------------------------------------------
    def spawn(self, child: Child) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        with open(self.log_dir / f"{child.instance}.log", "ab") as out:
            out.write(f"--- launcher: starting {child.instance} ({' '.join(child.spec.command)})\n".encode())
            out.flush()
            child.proc = subprocess.Popen([sys.executable, *child.spec.command[1:]], env=child.env, stdout=out,
                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        child.started = time.monotonic()
        child.killed_frozen = False
        self.silence.started(child.instance)

    def start(self, timeout: float = 60.0) -> None:
        """Router first (services fail fast without one), then every service; returns when all are healthy."""
        self.spawn(self.children[0])
        self.session = self._open_session(timeout)
        for child in self.children[1:]:
            self.spawn(child)
        threading.Thread(target=self._supervise, name="supervisor", daemon=True).start()
        self._status_queryable = self.session.declare_queryable(keys.LAUNCHER_STATUS, self._answer_status)
        Watch(self.session, self.silence, self._on_frozen, self.stopping, {c.instance for c in self.children}).start()
        self.wait_healthy(timeout)

    def _open_session(self, timeout: float) -> zenoh.Session:
        deadline = time.monotonic() + timeout
        while True:
            try:
                return zenoh.open(zenoh_config("client", connect=[self.connect], file=self.zenoh_file))
            except zenoh.ZError:
                if time.monotonic() > deadline or self.children[0].proc.poll() is not None:
                    raise RuntimeError(f"the router did not come up on {self.listen}; see "
                                       f"{self.log_dir / 'router.log'}") from None
                time.sleep(0.1)

    def _supervise(self) -> None:
        while not self.stopping.wait(0.1):
            now = time.monotonic()
            with self.lock:
                for c in self.children:
                    if c.proc is not None and c.proc.poll() is not None:
                        code, c.proc = c.proc.returncode, None
                        if now - c.started > STABLE_S:
                            c.backoff = BACKOFF_MIN_S
                        c.due = now + c.backoff
                        if not c.killed_frozen:
                            c.last_fault = {"fault": "exited", "code": code, "at": time.time()}
                        self.log(f"{c.instance} {'was killed as frozen' if c.killed_frozen else 'exited'} with "
                                 f"code {code}; restart {c.restarts + 1} in {c.backoff:.1f} s")
                        c.backoff = min(2 * c.backoff, BACKOFF_MAX_S)
                    elif c.proc is None and now >= c.due and not self.stopping.is_set():
                        c.restarts += 1
                        self.spawn(c)

    def _on_frozen(self, instance: str, silent_s: float) -> None:
        """A child alive but silent for frozen_s: report it, SIGKILL it; the supervisor restarts it."""
        with self.lock:
            c = next((c for c in self.children if c.instance == instance), None)
            if c is None or c.proc is None or c.proc.poll() is not None or c.killed_frozen or self.stopping.is_set():
                return
            c.frozen += 1
            c.killed_frozen = c.replacing = True
            c.last_fault = {"fault": "frozen", "silent_s": round(silent_s, 1), "pid": c.proc.pid, "at": time.time()}
            self.log(f"{instance} is frozen: alive (pid {c.proc.pid}) but silent for {silent_s:.1f} s; "
                     "SIGKILL and restart")
            c.proc.kill()

    def report(self) -> list[dict]:
        """One row per child: instance, service, pid, state (up | starting | frozen | restarting),
        restarts, frozen (times replaced as frozen), last_fault.  `frozen` lasts from the finding
        until the replacement process has answered its health get."""
        now = time.monotonic()
        rows = []
        with self.lock:
            for c in self.children:
                alive_now = c.proc is not None and c.proc.poll() is None
                if c.replacing and alive_now and c.instance in self.silence.last and not c.killed_frozen:
                    c.replacing = False  # the replacement has answered
                if c.replacing:
                    state = "frozen"
                elif not alive_now:
                    state = "restarting"
                elif c.instance in self.silence.last:
                    state = "up"
                else:
                    state = "starting"
                rows.append({"service": c.spec.name, "instance": c.instance, "state": state,
                             "pid": c.proc.pid if alive_now else None, "restarts": c.restarts, "frozen": c.frozen,
                             "silent_s": round(self.silence.silent_s(c.instance, now), 1),
                             "last_fault": c.last_fault})
        return rows

    def _answer_status(self, query) -> None:
        msg = {"v": schemas.V, "kind": "launcher_status", "frozen_s": self.frozen_s, "children": self.report()}
        encoding = schemas.JSON if dict(query.parameters).get("encoding") == "json" else schemas.MSGPACK
        try:
            with query:
                query.reply(keys.LAUNCHER_STATUS, schemas.encode(msg, encoding), encoding=encoding)
        except Exception:  # a closing session: nothing to answer
            pass

    # -- health -----------------------------------------------------------
    def healthy(self) -> set[tuple[str, str]]:
        return set(alive(self.session))

    def wait_healthy(self, timeout: float = 60.0) -> float:
        t0 = time.monotonic()
        while True:
            missing = self.expected - self.healthy()
            if not missing:
                return time.monotonic() - t0
            if time.monotonic() - t0 > timeout:
                raise RuntimeError(f"not healthy after {timeout:g} s: {', '.join(i for _, i in sorted(missing))}; "
                                   f"see the logs in {self.log_dir}")
            time.sleep(0.1)

    def pid(self, instance: str) -> int | None:
        with self.lock:
            child = next(c for c in self.children if c.instance == instance)
            return None if child.proc is None else child.proc.pid

    # -- shutdown ---------------------------------------------------------
    def stop(self) -> None:
        """SIGTERM services (then the router), wait, SIGKILL whatever is left."""
        self.stopping.set()
        with self.lock:
            if self.session is not None:
                if getattr(self, "_status_queryable", None) is not None:
                    self._status_queryable.undeclare()
                self.session.close()
            for group in (self.children[1:], self.children[:1]):
                procs = [c.proc for c in group if c.proc is not None]
                for p in procs:
                    p.send_signal(signal.SIGTERM)
                deadline = time.monotonic() + STOP_GRACE_S
                for p in procs:
                    try:
                        p.wait(max(0.0, deadline - time.monotonic()))
                    except subprocess.TimeoutExpired:
                        p.kill()
                        p.wait()

    def __enter__(self):
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc):
        self.stop()


def run_forever(launcher: Launcher) -> int:
    """`scott-dt up`: bring everything up, report health changes, stop cleanly on Ctrl-C or SIGTERM."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    t0 = time.monotonic()
    with launcher:
        launcher.log(f"all {len(launcher.expected)} processes healthy in {time.monotonic() - t0:.1f} s; "
                     f"router on {launcher.listen}, logs in {launcher.log_dir}/, state in {launcher.state_dir}/ "
                     f"(Ctrl-C stops)")
        launcher.log(f"the twin in a browser: {launcher.web_url} (`scott-dt view` opens it)")
        seen = launcher.expected
        while not stop.wait(0.5):
            now = launcher.healthy()
            for service, instance in sorted(seen - now):
                launcher.log(f"{instance} is gone")
            for service, instance in sorted((now - seen) & launcher.expected):
                launcher.log(f"{instance} is back")
            seen = now
        launcher.log("stopping")
    return 0
