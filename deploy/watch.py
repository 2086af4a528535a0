"""Frozen-process detection for the launcher: who has stopped answering its health queryable.

A process can be alive (its pid exists, even its TCP session stays open for a while) and
still do nothing: SIGSTOPped, wedged in a native panic, deadlocked.  The launcher asks every
child's `dt/health/<service>/<instance>` every PING_S seconds; a child that answered once
since it was (re)started and has then been silent for `frozen_s` is frozen.

Silence is only counted while the hub (the router) answers: when the router itself is
silent (restarting, or frozen), nobody else can answer, and only the router is judged.
"""

from __future__ import annotations

import threading
import time

from common import keys

PING_S = 2.0          # one health round every this many seconds
PING_TIMEOUT_S = 2.0  # how long one round waits for answers
FROZEN_S = 6.0        # answered once, then silent this long while alive: frozen


class Silence:
    """When each instance last answered, and which have been silent too long.

    >>> s = Silence(frozen_s=6.0)
    >>> s.heard(0.0, {"router", "solver-1", "solver-2"})
    >>> s.heard(4.0, {"router", "solver-2"})
    >>> s.frozen(5.0)
    []
    >>> s.heard(8.0, {"router", "solver-2"})
    >>> s.frozen(8.0), round(s.silent_s("solver-1", 8.0), 1)
    (['solver-1'], 8.0)
    >>> s.started("solver-1")            # replaced: not judged again until it answers
    >>> s.heard(20.0, {"router", "solver-2"})
    >>> s.frozen(20.0)
    []
    >>> s.heard(30.0, {"solver-2"})      # the router is silent: only the router is judged
    >>> s.frozen(30.0)
    ['router']
    """

    def __init__(self, frozen_s: float = FROZEN_S, hub: str = "router"):
        self.frozen_s, self.hub = frozen_s, hub
        self.last: dict[str, float] = {}   # instance -> when it last answered (since its start)
        self.hub_ok_since: float | None = None
        self.lock = threading.Lock()

    def started(self, instance: str) -> None:
        """A (re)started process: no judgement until it has answered once."""
        with self.lock:
            self.last.pop(instance, None)
            if instance == self.hub:
                self.hub_ok_since = None

    def heard(self, now: float, answered: set[str]) -> None:
        """One health round's answers."""
        with self.lock:
            for instance in answered:
                self.last[instance] = now
            if self.hub not in answered:
                self.hub_ok_since = None
            elif self.hub_ok_since is None:
                self.hub_ok_since = now

    def silent_s(self, instance: str, now: float) -> float:
        """Seconds of silence that count against the instance (0 when it is not judged)."""
        with self.lock:
            if instance not in self.last:
                return 0.0
            if instance == self.hub:
                return now - self.last[instance]
            if self.hub_ok_since is None:
                return 0.0
            return now - max(self.last[instance], self.hub_ok_since)

    def frozen(self, now: float) -> list[str]:
        """The instances silent for longer than frozen_s, sorted."""
        return sorted(i for i in list(self.last) if self.silent_s(i, now) > self.frozen_s)


def health_round(session, timeout: float = PING_TIMEOUT_S) -> set[str]:
    """The instances that answered one get on dt/health/** within `timeout` (an empty set when the
    launcher's own session is cut off)."""
    answered = set()
    try:
        for reply in session.get(keys.HEALTH_ALL, timeout=timeout):
            if reply.ok is not None:
                try:
                    answered.add(keys.parse_health(str(reply.ok.key_expr))[1])
                except ValueError:
                    pass  # not a health key: ignore it
    except Exception:  # a closed or reconnecting session: nobody was heard this round
        return set()
    return answered


class Watch:
    """The background pinger: every PING_S, a health round into `silence` (only the `instances` watched:
    the launcher's own children), then `on_frozen(instance, silent_s)` for each frozen one (the launcher
    kills and replaces it)."""

    def __init__(self, session, silence: Silence, on_frozen, stopping: threading.Event, instances: set[str],
                 ping_s: float = PING_S):
        self.session, self.silence, self.on_frozen, self.stopping = session, silence, on_frozen, stopping
        self.instances, self.ping_s = set(instances), ping_s
        self.thread = threading.Thread(target=self._run, name="health-watch", daemon=True)

    def start(self) -> "Watch":
        self.thread.start()
        return self

    def _run(self) -> None:
        while not self.stopping.wait(self.ping_s):
            answered = health_round(self.session, min(PING_TIMEOUT_S, self.ping_s))
            if self.stopping.is_set():
                return
            now = time.monotonic()
            self.silence.heard(now, answered & self.instances)
            for instance in self.silence.frozen(now):
                self.on_frozen(instance, self.silence.silent_s(instance, now))
