"""The fault-injection kit shared by tests/e2e/test_fault_suite.py and benchmarks/faults.py.

A *workload* (a burst of plan queries, a SCoTT job, a robot run) runs in threads while one
fault is injected (kill -9 of an instance, a router restart, a misbehaving VLM server, a
SIGSTOP); every job is followed to its end across the fault, the way a patient client
would: a job key nobody answers (its service is restarting) is polled again until a
deadline.  Each job ends in one of:

    completed        state done
    failed clearly   state failed/cancelled with a specific error code
    refused          the submit itself was refused with a specific code (never accepted)
    lost             accepted but never answered within the deadline, or answered
                     `unknown_job`, or failed with the catch-all `internal` code

and a fault's *recovery time* is from the injection until the faulted instance is live
again and answers its health queryable.
"""

from __future__ import annotations

import dataclasses
import statistics
import threading
import time
from typing import Callable

from common import keys
from common.errors import InputError, ScottError

UNCLEAR = ("internal", "unknown_job", "unknown")  # codes that say nothing: a job with one is lost
FOLLOW_S = 60.0  # how long a client keeps following a job across a fault


@dataclasses.dataclass
class Outcome:
    """How one job ended: kind (completed | failed | refused | lost) and the error code if any."""

    kind: str
    code: str | None = None
    what: str = ""
    notes: tuple = ()  # a completed SCoTT job's recorded VLM failures (failover and subtask error codes)

    @property
    def accepted(self) -> bool:
        return self.kind != "refused"


def classify_result(msg: dict, what: str = "") -> Outcome:
    """A job's final message -> its Outcome.

    >>> classify_result({"state": "done"}).kind
    'completed'
    >>> classify_result({"state": "failed", "error": {"error": "interrupted", "class": "unavailable"}})
    Outcome(kind='failed', code='interrupted', what='', notes=())
    >>> classify_result({"state": "failed", "error": {"error": "internal", "class": "internal"}}).kind
    'lost'
    """
    if msg.get("state") == "done":
        r = msg.get("result") or {}
        notes = [f.get("error") for f in (r.get("vlm") or {}).get("failovers", [])]
        notes += [e.get("error") for e in (r.get("scott") or {}).get("errors", [])]
        return Outcome("completed", None, what, tuple(notes))
    code = (msg.get("error") or {}).get("error", "unknown")
    return Outcome("lost" if code in UNCLEAR else "failed", code, what)


def follow_through(client, handle: dict, deadline_s: float = FOLLOW_S, what: str = "") -> Outcome:
    """Follow a job to its end across a fault: `unavailable` (nobody answers the job's keys now) and
    timeouts are polled again until the deadline; `unknown_job` is a lost job."""
    if handle.get("kind") == "result":
        return classify_result(handle, what)
    deadline = time.monotonic() + deadline_s
    while True:
        try:
            return classify_result(client.follow(handle, timeout=max(1.0, deadline - time.monotonic())), what)
        except InputError as e:
            if e.code != "not_ready":
                return Outcome("lost", e.code, what)
        except ScottError as e:
            if e.code in UNCLEAR:
                return Outcome("lost", e.code, what)
            # unavailable / timeout: the service is restarting; keep following
        if time.monotonic() > deadline:
            return Outcome("lost", "no_answer", what)
        time.sleep(0.25)


def run_job(client, submit: Callable[[], dict], what: str, deadline_s: float = FOLLOW_S) -> Outcome:
    """Submit (a refusal with a code is `refused`, not accepted) and follow through."""
    try:
        handle = submit()
    except ScottError as e:
        return Outcome("lost" if e.code in UNCLEAR else "refused", e.code, what)
    return follow_through(client, handle, deadline_s, what)


class Workload:
    """Jobs started in threads at given offsets (seconds from `start()`); `join()` -> their Outcomes."""

    def __init__(self, client, deadline_s: float = FOLLOW_S):
        self.client, self.deadline_s = client, deadline_s
        self.jobs: list[tuple[float, str, Callable[[], dict]]] = []
        self.outcomes: list[Outcome] = []
        self.lock = threading.Lock()
        self.threads: list[threading.Thread] = []

    def add(self, at_s: float, what: str, submit: Callable[[], dict]) -> "Workload":
        self.jobs.append((at_s, what, submit))
        return self

    def start(self) -> "Workload":
        t0 = time.monotonic()
        for at_s, what, submit in self.jobs:
            t = threading.Thread(target=self._one, args=(t0 + at_s, what, submit), daemon=True)
            t.start()
            self.threads.append(t)
        return self

    def _one(self, when: float, what: str, submit) -> None:
        time.sleep(max(0.0, when - time.monotonic()))
        try:
            outcome = run_job(self.client, submit, what, self.deadline_s)
        except Exception as e:  # a bug in the kit, or the client: count it, never hide it
            outcome = Outcome("lost", f"client:{type(e).__name__}", what)
        with self.lock:
            self.outcomes.append(outcome)

    def join(self) -> list[Outcome]:
        for t in self.threads:
            t.join(self.deadline_s + 30)
        with self.lock:
            return list(self.outcomes)


def answers_health(client, service: str, instance: str) -> bool:
    """The instance is live and answers its health queryable now."""
    try:
        msgs = client.get_all(keys.health(service, instance), timeout=1.0)
    except ScottError:
        return False
    return any(m.get("instance") == instance for m in msgs)


def wait_recovered(client, service: str, instance: str, since: float, timeout: float = 60.0,
                   old_pid: int | None = None) -> float | None:
    """Seconds from `since` (a monotonic time) until the instance answers its health get again
    (with a pid other than `old_pid` when given); None past the timeout."""
    while time.monotonic() - since < timeout:
        try:
            msgs = client.get_all(keys.health(service, instance), timeout=1.0)
        except ScottError:
            msgs = []
        for m in msgs:
            if m.get("instance") == instance and (old_pid is None or m.get("details", {}).get("pid") != old_pid):
                return time.monotonic() - since
        time.sleep(0.1)
    return None


@dataclasses.dataclass
class Tally:
    """One fault's row of the table, summed over its injections."""

    fault: str
    injected: int = 0
    outcomes: list = dataclasses.field(default_factory=list)
    recovery_s: list = dataclasses.field(default_factory=list)
    unrecovered: int = 0

    def add(self, outcomes: list[Outcome], recovery_s: float | None | str = "n/a") -> None:
        self.injected += 1
        self.outcomes.extend(outcomes)
        if recovery_s is None:
            self.unrecovered += 1
        elif recovery_s != "n/a":
            self.recovery_s.append(recovery_s)

    def count(self, kind: str) -> int:
        return sum(o.kind == kind for o in self.outcomes)

    @property
    def accepted(self) -> int:
        return sum(o.accepted for o in self.outcomes)

    def codes(self, kind: str) -> dict[str, int]:
        """'what:code' -> count, for the outcomes of one kind (for completed ones: their notes)."""
        out: dict[str, int] = {}
        for o in self.outcomes:
            if o.kind == kind:
                for code in ([o.code] if kind != "completed" else ["+".join(o.notes)] if o.notes else []):
                    out[f"{o.what}:{code}"] = out.get(f"{o.what}:{code}", 0) + 1
        return out

    def row(self) -> list[str]:
        rec = sorted(self.recovery_s)
        p50 = f"{statistics.median(rec):.1f}" if rec else "-"
        p99 = f"{rec[min(len(rec) - 1, int(0.99 * len(rec)))]:.1f}" if rec else "-"
        codes = {**{f"done {k}": v for k, v in self.codes("completed").items()}, **self.codes("failed"), **{f"refused {k}": v for k, v in self.codes("refused").items()},
                 **{f"LOST {k}": v for k, v in self.codes("lost").items()}}
        return [self.fault, str(self.injected), str(self.accepted), str(self.count("completed")),
                str(self.count("failed")), str(self.count("refused")), str(self.count("lost")),
                p50, p99 + (f" ({self.unrecovered} never)" if self.unrecovered else ""),
                ", ".join(f"{k} x{v}" for k, v in sorted(codes.items())) or "-"]


HEADER = ["fault", "injected", "accepted", "completed", "failed clearly", "refused", "lost", "recovery p50 (s)",
          "recovery p99 (s)", "codes (job:code)"]


def table(tallies: list[Tally]) -> str:
    """The fault table as plain text (fixed-width columns).

    >>> t = Tally("kill -9 solver"); t.add([Outcome("completed", None, "plan")], 1.5)
    >>> print(table([t]).splitlines()[2].split()[:8])
    ['kill', '-9', 'solver', '1', '1', '1', '0', '0']
    """
    rows = [HEADER] + [t.row() for t in tallies]
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join([lines[0], "  ".join("-" * w for w in widths)] + lines[1:])
