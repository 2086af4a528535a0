"""One job store for every service that runs long work (the planner's plans, the robot's drives).

Long work never holds a query: a submit answers with a job handle, the work runs in one of
the store's lanes (services/_lanes.py), and every part it produces is kept and put on the
job's keys.  Under the service's prefix P (e.g. `dt/<scene>/jobs`):

    get P?limit=N;after=<id>   the jobs it holds, newest first: a page of at most N (1-100, default
                               20) rows of id, kind, state, created, client; `next` is the `after`
                               of the next page (None on the last)
    get P/<id>                 the handle: state, keys, latest progress
    get P/<id>/<part>          a part (progress, result, or an intermediate one such as coarse);
                               `result?wait=S` long-polls until the job ends
    get P/<id>/cancel          cancel the job; answers the handle
    put P/<id>/<part>          every part as it is set
    put P/<id>/cancel          published once when a job is cancelled (remote workers stop on it)

A waiting query (`wait=S`) is answered from the job's completion, not from a blocked
thread (services/_waits.py): hundreds of waiters cost no threads and never delay each other.

No accepted job is lost.  With a database (services/_jobdb.py) every job is written before its
handle goes out, and again when it starts, when it sets a part other than progress, and when it
ends, so a restarted service answers for every job it accepted: a finished one with its stored
parts; an unfinished one is handed to the service's `resume(job)` — a work function re-runs it
under the same id, None ends it `interrupted` (class unavailable).  Finished jobs beyond `keep`
are pruned, from the database too (in batches); queued and running ones never are.

A database that takes no writes (an immutable file, a read-only mount) never takes the process
down: a submit is refused `Unavailable("job_store")` with the reason and nothing is queued; a job
already accepted goes on, its changes kept in memory and written once the database takes writes
again; the service's health says `job_store: failing` with the reason (status `degraded`) until
then.  Each submit, job change and health query tries again, so the store recovers by itself.

Back-pressure: beyond `max_active` queued-or-running jobs a submit raises `Busy` (code `busy`,
with a `retry_after_s` hint from the recent run times) and nothing is queued.  Each lane runs its
jobs round-robin across clients.  Idempotency: a submit with a (client, request id) the store
already holds returns that job, also after a restart.

The work function gets a `JobContext`: `should_stop()` (True once cancelled), `emit(part,
msg)` (keep and publish a part), `progress(stage, fraction, message)`.  It returns the
result message body; raising a `common.errors` error fails the job with that error,
`Cancelled` ends it as cancelled.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import logging
import threading
import time
import uuid
from typing import Callable

from common import keys, schemas
from common.errors import Busy, Cancelled, InputError, ScottError, Unavailable
from services._jobdb import JobDB, JobRecord
from services._lanes import Lane
from services._runtime import Service, msg_reply, put_msg
from services._submit import ANONYMOUS
from services._waits import Waiter, Waits

log = logging.getLogger("scott-dt")
FINAL = ("done", "failed", "cancelled")
PRUNE_BATCH = 32
class Job:
    def __init__(self, kind: str, request: dict, *, client: str = ANONYMOUS, request_id: str | None = None,
                 lane: str = "main", job_id: str | None = None, created: float | None = None):
        self.id = job_id or uuid.uuid4().hex[:12]
        self.kind, self.request = kind, request
        self.client, self.request_id, self.lane = client, request_id, lane
        self.created = created or time.time()
        self.parts: dict[str, dict] = {}
        self.state = "queued"
        self.ending = False  # finish() has begun: its writes and puts go out before the state changes
        self.stop = threading.Event()
        self.waiters: list[Waiter] = []

    @property
    def done(self) -> bool:
        return self.state in FINAL


@dataclasses.dataclass(frozen=True)
class JobContext:
    """What a job's work function sees of its job."""
    job: Job
    store: "JobStore"

    @property
    def id(self) -> str:
        return self.job.id

    def should_stop(self) -> bool:
        return self.job.stop.is_set()

    def emit(self, part: str, msg: dict) -> None:
        self.store.set_part(self.job, part, msg)

    def progress(self, stage: str, fraction: float, message: str = "") -> None:
        self.store.progress(self.job, stage, fraction, message)


class JobStore:
    """`lanes`: lane name -> workers (default one lane "main" of `workers`); `db`: where jobs persist
    (None: in memory only); `max_active`: queued + running jobs beyond which a submit is refused
    `busy`; `resume(job)`: the work function for an unfinished job found at start, or None."""

    def __init__(self, svc: Service, prefix: str, *, parts: tuple[str, ...] = keys.JOB_PARTS, keep: int = 1000,
                 workers: int = 16, lanes: dict[str, int] | None = None, db: JobDB | None = None,
                 max_active: int | None = None, resume: Callable[[Job], Callable | None] | None = None):
        self.svc, self.prefix, self.parts, self.keep = svc, prefix, parts, keep
        self.db, self.max_active = db, max_active
        self.jobs: dict[str, Job] = {}
        self.finished: collections.OrderedDict[str, None] = collections.OrderedDict()  # oldest first
        self.by_request: dict[tuple[str, str], str] = {}
        self.prune_due: list[str] = []  # forgotten finished jobs still on disk (deleted in batches)
        self.unsaved: dict[str, None] = {}  # jobs whose latest change a failing database did not take
        self.active = 0                 # queued + running
        self.run_s: dict[str, float] = {}  # recent run time of a job per lane (moving average), for the busy hint
        self.lock = threading.Lock()
        self.submit_lock = threading.Lock()
        self.lanes = {name: Lane(f"job-{name}", n, self._run) for name, n in (lanes or {"main": workers}).items()}
        self.waits = Waits(self.lock)
        self._restore(resume or (lambda job: None))
        svc.serve(f"{prefix}/**", self._query, workers=4)
        svc.health_check("job_store", self.health)

    def key(self, job: Job, part: str | None = None) -> str:
        return keys.job_key(self.prefix, job.id, part, self.parts)

    # -- jobs -------------------------------------------------------------
    def submit(self, kind: str, request: dict, work: Callable[[JobContext], dict], *, client: str = ANONYMOUS,
               request_id: str | None = None, lane: str = "main") -> Job:
        """Queue `work`; returns the job at once (its handle: `handle(job)`): the job already held
        for (client, request_id) if there is one.  Raises Busy at capacity."""
        with self.submit_lock:
            if request_id is not None:
                held = self.find(client, request_id)
                if held is not None:
                    return held
            with self.lock:
                if self.max_active is not None and self.active >= self.max_active:
                    retry = self._retry_after()
                    raise Busy(f"{self.svc.name} is at capacity: {self.active} jobs queued or running "
                               f"(at most {self.max_active}); nothing was queued, retry after {retry:g} s", retry)
                self.active += 1
            job = Job(kind, request, client=client, request_id=request_id, lane=lane)
            job.parts["progress"] = schemas.progress(job.id, "queued", "queued", 0.0)
            try:
                if self.db is not None:
                    self.db.insert(JobRecord(job.id, kind, lane, client, request_id, request, "queued",
                                             dict(job.parts), job.created, job.created))
            except Unavailable as e:
                with self.lock:
                    self.active -= 1
                raise Unavailable(e.code, f"the {self.svc.name} accepts no job while its job database takes no "
                                  f"writes ({e.message}); nothing was queued: submit again later") from None
            with self.lock:
                self.jobs[job.id] = job
                if request_id is not None:
                    self.by_request[(client, request_id)] = job.id
        put_msg(self.svc.session, self.key(job, "progress"), job.parts["progress"])
        self.lanes[lane].put(client, (job, work))
        return job

    def find(self, client: str, request_id: str) -> Job | None:
        """The job submitted with this client and request id, if the store still holds it."""
        with self.lock:
            return self.jobs.get(self.by_request.get((client, request_id), ""))

    def _retry_after(self) -> float:
        """Seconds until the next slot is likely free: one over the rate at which the lanes' busy workers
        end jobs (a lane of 1 s A* jobs frees a slot sooner than one of 2-minute SCoTT jobs)."""
        busy = collections.Counter(j.lane for j in self.jobs.values() if not j.done)
        rate = sum(min(lane.workers, busy[name]) / self.run_s.get(name, 1.0) for name, lane in self.lanes.items())
        return round(min(60.0, max(0.5, 1.0 / rate if rate else 1.0)), 1)

    def _run(self, item) -> None:
        job, work = item
        with self.lock:
            if job.done:  # cancelled while queued
                return
            job.state = "running"
        self._save(job, parts=False)
        t0 = time.time()
        self.progress(job, "started", 0.0)
        try:
            body = work(JobContext(job, self))
            timing = {"queue_s": round(t0 - job.created, 6), "total_s": round(time.time() - job.created, 6),
                      **body.pop("timing", {})}
            self.finish(job, "done", schemas.job_result(job.id, "done", result=body.get("result"), timing=timing,
                                                        request=job.request), body.get("message", ""))
        except Cancelled as e:
            self.end(job, "cancelled", schemas.error_from(e))
        except ScottError as e:
            self.end(job, "failed", schemas.error_from(e))
        except Exception as e:
            log.exception("job %s failed", job.id)
            self.end(job, "failed", schemas.error("internal", f"{type(e).__name__}: {e}", "internal"))
        took = time.time() - t0
        self.run_s[job.lane] = took if job.lane not in self.run_s else 0.9 * self.run_s[job.lane] + 0.1 * took

    def end(self, job: Job, state: str, error: dict) -> None:
        self.finish(job, state, schemas.job_result(job.id, state, error=error, request=job.request), error["message"])

    def finish(self, job: Job, state: str, result: dict, message: str) -> None:
        """End the job.  Its result and last progress are written to the database (inside the lock),
        then put, and only then can a query see the job ended: whoever saw it end finds it ended after
        a restart too, however soon the process dies (while the database takes no writes, the end is
        kept in memory and written once it does), and has been sent the puts before its reply."""
        with self.lock:
            if job.done or job.ending:
                return
            job.ending = True
            parts = {**job.parts, "result": result, "progress": schemas.progress(job.id, state, state, 1.0, message)}
            self._write(job.id, state, parts, self._pruned(job))
        # the last progress first: one session's puts arrive in order, so whoever has the result has had it
        put_msg(self.svc.session, self.key(job, "progress"), parts["progress"])
        put_msg(self.svc.session, self.key(job, "result"), result)
        with self.lock:
            job.parts, job.state = parts, state  # readers without the lock see the ending only now
            waiters, job.waiters = job.waiters, []
            self.active -= 1
        for w in waiters:
            self.waits.answer(job, w, w.on_done)

    def _pruned(self, job: Job) -> list[str]:
        """With the lock held: note `job` as finished; forget the oldest finished beyond `keep`.
        Returns the ids to delete from the database now: in batches of PRUNE_BATCH (one delete
        of many rows costs about what one of a single row does)."""
        self.finished[job.id] = None
        while len(self.finished) > self.keep:
            old = self.jobs.pop(self.finished.popitem(last=False)[0], None)
            if old is not None:
                self.prune_due.append(old.id)
                if old.request_id is not None:
                    self.by_request.pop((old.client, old.request_id), None)
        if len(self.prune_due) < PRUNE_BATCH:
            return []
        pruned, self.prune_due = self.prune_due, []
        return pruned

    def _save(self, job: Job, parts: bool = True) -> None:
        """Write the job's state (and its parts) to the database, inside the lock: a write made from
        an older look at the job can never land after a newer one."""
        with self.lock:
            self._write(job.id, job.state, dict(job.parts) if parts else None)

    def _write(self, job_id: str, state: str, parts: dict | None, pruned: list[str] = ()) -> None:
        """With the lock held: one job's row (and the ids in `pruned` dropped), after any the database
        failed to take before.  A failed write does not stop the job: it is written whole with the
        next write that succeeds (`_flush`)."""
        if self.db is None:
            return
        try:
            self._flush()
            self.db.update(job_id, state, parts, prune=list(pruned))
        except Unavailable:  # logged by the database when it starts failing
            self.unsaved[job_id] = None
            self.prune_due.extend(pruned)

    def _flush(self) -> None:
        """With the lock held: write each job whose change a failing database did not take, as it is now."""
        for job_id in list(self.unsaved):
            job = self.jobs.get(job_id)
            if job is not None:  # a pruned one is deleted with prune_due
                self.db.update(job_id, job.state, dict(job.parts))
            del self.unsaved[job_id]

    def health(self) -> dict:
        """The job store's part of the service's health: `{"state": "up"}`, or while its database takes
        no writes `{"state": "failing", "reason", "since", "unsaved"}`.  A failing store tries again
        here (the jobs it could not write, or a write that changes nothing)."""
        if self.db is None:
            return {"state": "up"}
        with self.lock:
            if self.db.failing is not None:
                with contextlib.suppress(Unavailable):
                    self._flush()
                    self.db.probe()
            failing, since, unsaved = self.db.failing, self.db.since, len(self.unsaved)
        if failing is None:
            return {"state": "up"}
        return {"state": "failing", "reason": failing, "since": since, "unsaved": unsaved}

    def _restore(self, resume) -> None:
        """Every job of the database back in memory; the unfinished ones resumed or ended `interrupted`."""
        if self.db is None:
            return
        unfinished = []
        for rec in self.db.load():
            job = Job(rec.kind, rec.request, client=rec.client, request_id=rec.request_id,
                      lane=rec.lane if rec.lane in self.lanes else next(iter(self.lanes)), job_id=rec.id,
                      created=rec.created)
            job.parts = rec.parts
            self.jobs[job.id] = job
            if rec.request_id is not None:
                self.by_request[(rec.client, rec.request_id)] = job.id
            if rec.state in FINAL:
                job.state = rec.state
                self.finished[job.id] = None
            else:
                self.active += 1
                unfinished.append((job, rec.state))
        pruned = []
        while len(self.finished) > self.keep:  # `keep` may have been lowered since
            pruned.append(self.finished.popitem(last=False)[0])
            self.jobs.pop(pruned[-1], None)
        try:
            self.db.delete(pruned)
        except Unavailable:  # a database that takes no writes: deleted with a later batch
            self.prune_due.extend(pruned)
        for job, was in unfinished:
            work = resume(job)
            if work is None:
                log.warning("job %s was %s when the %s stopped: ended interrupted", job.id, was, self.svc.name)
                self.end(job, "failed", schemas.error(
                    "interrupted", f"job {job.id} was {was} when the {self.svc.name} stopped, and this kind of "
                    f"job ({job.kind}) is not resumed: submit it again", "unavailable"))
            else:
                log.info("job %s was %s when the %s stopped: resumed", job.id, was, self.svc.name)
                self.progress(job, "resumed", 0.0, f"resumed after a restart of the {self.svc.name} (it was {was})")
                self.lanes[job.lane].put(job.client, (job, work))

    def cancel(self, job: Job) -> None:
        """Ask the job to stop; a queued job ends at once, a running one when its work notices."""
        with self.lock:
            if job.done or job.stop.is_set():
                return
            job.stop.set()
            queued = job.state == "queued"
        put_msg(self.svc.session, self.key(job, "cancel"), schemas.progress(job.id, job.state, "cancel", 0.0))
        if queued:
            self.end(job, "cancelled", schemas.error("cancelled", "cancelled before it started", "cancelled"))

    def set_part(self, job: Job, part: str, msg: dict) -> None:
        """Keep and publish a part; a work function's plain dict becomes a message of kind `part`.
        Every part but progress is written to the database too (the result is, when the job ends)."""
        if "v" not in msg:
            msg = {"v": schemas.V, "kind": part, "job": job.id, **msg}
        job.parts[part] = msg
        if part != "progress":
            self._save(job)
        put_msg(self.svc.session, self.key(job, part), msg)

    def progress(self, job: Job, stage: str, fraction: float, message: str = "") -> None:
        msg = schemas.progress(job.id, job.state, stage, fraction, message)
        self.set_part(job, "progress", dict(msg, method=job.kind))  # what runs: a running job's method

    def handle(self, job: Job) -> dict:
        msg = schemas.job_handle(job.id, job.kind, job.state,
                                 {part: self.key(job, part) for part in ("progress", "result", "cancel")})
        msg["progress"] = job.parts.get("progress")
        if job.request_id is not None:
            msg["request_id"] = job.request_id
        return msg

    def listing(self, limit: int = schemas.PAGE_DEFAULT, after: str | None = None) -> dict:
        """A page of the jobs the store holds (unfinished ones and the last `keep` finished), newest
        first: at most `limit` rows after the job `after` (None: from the newest)."""
        with self.lock:
            held = list(reversed(self.jobs.values()))  # the dict is in submit order (the restored ones first)
        start = 0
        if after is not None:
            start = next((k + 1 for k, job in enumerate(held) if job.id == after), None)
            if start is None:
                raise InputError("unknown_job", f"no job '{after}' under {self.prefix} to list after (finished jobs "
                                 f"are kept for the last {self.keep}): list again from the first page")
        page = held[start:start + limit]
        more = start + limit < len(held)
        return schemas.job_list([schemas.job_row(j.id, j.kind, j.state, j.created, j.client) for j in page],
                                page[-1].id if more else None, len(held))

    def get(self, job_id: str) -> Job:
        with self.lock:
            job = self.jobs.get(job_id)
        if job is None:
            raise InputError("unknown_job", f"no job '{job_id}' under {self.prefix} "
                             f"(finished jobs are kept for the last {self.keep})")
        return job

    def defer(self, query, params: dict, job: Job, wait_s: float, on_done, on_timeout):
        """Answer `query` when the job ends (`on_done(job)`) or after wait_s (`on_timeout(job)`), each a
        Reply or an error dict (services/_waits.py).  Returns DEFERRED for the handler to return."""
        return self.waits.defer(query, params, job, wait_s, on_done, on_timeout)

    def result_or_error(self, job: Job, params: dict):
        """A finished job's result as a Reply, or its error as an error dict."""
        result = job.parts["result"]
        if result["state"] != "done":
            return result["error"]
        return msg_reply(result, params)

    # -- the job keys -----------------------------------------------------
    def _query(self, query, params):
        if str(query.key_expr) == self.prefix:
            return msg_reply(self.listing(*schemas.parse_page_params(params)), params)
        job_id, part = keys.parse_job_key(self.prefix, str(query.key_expr), self.parts)
        job = self.get(job_id)
        if part is None:
            return msg_reply(self.handle(job), params)
        if part == "cancel":
            self.cancel(job)
            return msg_reply(self.handle(job), params)
        if part == "result" and params.get("wait"):
            wait = self.svc.remaining(schemas.parse_wait(params.get("wait")))

            def not_ready(job):
                return schemas.error("not_ready", f"job {job.id} has not ended yet (state: {job.state})")

            return self.defer(query, params, job, wait, lambda j: msg_reply(j.parts["result"], params), not_ready)
        if part not in job.parts:
            raise InputError("not_ready", f"job {job_id} has no {part} yet (state: {job.state})")
        return msg_reply(job.parts[part], params)
