"""planner: the entry point. A plan query returns a job handle at once; the work runs in the job store.

inputs:  get dt/<scene>/plan?start=X,Y;goal=X,Y;threshold=G[;method=M][;focus=x,y,r|...][;wait=S][;<param>=...]
         get dt/<scene>/ask (payload an `ask` message, or text=...)  a spoken request -> a plan job
         get dt/<scene>/jobs/<id>[/<part>|/result?wait=S|/cancel]   the job store (services/_jobs.py)
         dt/<scene>/gainmap                                 followed; start and goal are checked against it
         liveliness dt/<scene>/solvers/*                    solver tokens; known-good instances used round-robin
                                                            (services/planner/solvers.py)
         liveliness dt/vlm/sites/*, put / get dt/vlm/config the VLM sites, the active one, the failover order
outputs: reply job handle (or, with wait, the result when it comes within the wait), signed (errors too)
         put dt/<scene>/jobs/<id>/{progress,request,coarse,focus,path,result}
         get dt/<scene>/solve/<method>/@<instance>          one solve per solver-side job
         get dt/vlm/<site>/chat                             SCoTT's model calls (services/planner/vlm.py)
         get dt/<scene>/heatmap                             the image a vision model reads
Methods come from the registry (common/methods.py): solver-side ones go to a solver instance,
planner-side ones (SCoTT, SCoTT-DP-WA*) run here and call the VLM (services/planner/runs.py).
Nothing long holds a query open.

Jobs (services/_jobs.py) persist in `<state-dir>/planner-<scene>-jobs.sqlite`.  After a restart,
an unfinished solver-side job (A*, N-WA*, DP-WA*: cheap, deterministic) is resumed — re-run under
the same id — and an unfinished SCoTT, SCoTT-DP-WA* or spoken-request job is ended `interrupted`
(its VLM conversation is gone, and re-running it would spend the model's time twice unasked).
A plan or ask may carry `request_id` (and `client`): a retried submit returns the same job.
Beyond --max-queued queued-or-running jobs a submit is refused `busy` with a retry hint; VLM jobs
run in their own lane of --vlm-concurrency, round-robin across clients.  A job waits up to
--solver-wait for a solver to come back before it fails `no_solver`.
"""

import os
import sys
import urllib.parse
from pathlib import Path

from common import keys, methods, schemas, signing
from common.dtmap import cache_root
from common.errors import InputError, Unavailable
from services._jobdb import JobDB
from services._jobs import JobStore
from services._signed import sealed, signed_errors
from services._submit import request_identity
from services._runtime import MapFollower, Service, base_parser, msg_reply
from services.planner.runs import Runs
from services.planner.solvers import SolverPool
from services.planner.vlm import VlmSites

IDENTITY = ("request_id", "client")  # a submit's idempotency key, not a method parameter
# A solve's get timeout.  Zenoh keeps each get's timer task (~0.5 kB) until the timeout, however soon the
# answer came, so the planner holds jobs/s x this many: 600 s made its RSS climb for 10 minutes of a long
# run (benchmarks/results/load.md).  DP-WA*'s largest budget and a minute more bounds a solve.
SOLVE_TIMEOUT_S = methods.cli_params()["time_limit"].hi + 60.0


def submit_context(query, params: dict) -> bytes:
    """What the planner's signed reply to a submit is bound to: its request id (transport/client.py checks)."""
    return signing.request_context(params.get("request_id", "").encode())


class PlannerService:
    def __init__(self, args):
        self.args = args
        self.svc = Service("planner", args, details=lambda: {
            "map_version": self.maps.version, "solvers": self.solvers.listing(), "jobs": len(self.jobs.jobs),
            "jobs_active": self.jobs.active,
            "vlm": self.sites.message()})
        self.maps = MapFollower(self.svc)
        self.solvers = SolverPool(args.scene, self.svc.key).follow(self.svc.session)
        self.sites = VlmSites(self.svc, Path(args.state_dir) / f"planner-{args.scene}-vlm.json",
                              [s.strip() for s in args.vlm_order.split(",") if s.strip()])
        self.runs = Runs(self)
        self.jobs = JobStore(self.svc, keys.jobs(args.scene), keep=args.keep,
                             lanes={"main": args.job_workers, "vlm": args.vlm_concurrency},
                             db=JobDB(Path(args.state_dir) / f"planner-{args.scene}-jobs.sqlite"),
                             max_active=args.max_queued, resume=self.resume)
        self.svc.serve(keys.plan(args.scene), signed_errors(self.svc.key, self.plan, submit_context), workers=4)
        self.svc.serve(keys.ask(args.scene), signed_errors(self.svc.key, self.ask, submit_context), workers=2)

    # -- queries ----------------------------------------------------------
    def plan(self, query, params):
        client, request_id = request_identity(params)
        q = schemas.parse_plan_params({k: v for k, v in params.items() if k not in IDENTITY},
                                      self.args.default_method)
        spec = methods.method(q.method)
        held = request_id and self.jobs.find(client, request_id)
        if held:  # a retried submit: the same job, whatever changed since
            return self.answer(query, params, held, q.wait_s)
        gmap = self.maps.get(q.map_version) if q.map_version else self.maps.current()
        gmap.snap(*q.request.start, what="start")
        gmap.snap(*q.request.goal, what="goal")
        schemas.focus_on_map(gmap, q.request.focus)  # refused here, not after the job is accepted
        if spec.needs_vlm and not self.sites.candidates():
            raise Unavailable("no_vlm", f"method {spec.name} needs a VLM site, and none is live "
                              f"(configured: {' > '.join(self.sites.config['order'])}; see `scott-dt vlm status`)")
        job = self.jobs.submit(q.method, schemas.plan_request_msg(q.method, q.request, gmap.version),
                               self.runs.run, client=client, request_id=request_id,
                               lane="vlm" if spec.needs_vlm else "main")  # Busy: refused, signed, with its hint
        return self.answer(query, params, job, q.wait_s)

    def resume(self, job):
        """The work that re-runs an unfinished job found after a restart: solver-side methods only."""
        if job.kind in methods.NAMES and methods.method(job.kind).runs_on == "solver":
            return self.runs.run
        return None

    def ask(self, query, params):
        """A spoken request: `text` (payload `{"kind": "ask", "text": ...}`, or a percent-encoded selector)."""
        if query.payload is not None:
            text = schemas.from_sample(query).get("text")
        else:
            text = urllib.parse.unquote(params.get("text") or "")
        if not isinstance(text, str) or not text.strip() or len(text) > 2000:
            raise InputError("missing_param", "ask needs the request as text (1-2000 characters)")
        client, request_id = request_identity(params)
        held = request_id and self.jobs.find(client, request_id)
        if held:
            return self.answer(query, params, held, schemas.parse_wait(params.get("wait")))
        if not self.sites.candidates():
            raise Unavailable("no_vlm", "a spoken request needs a VLM site, and none is live")
        job = self.jobs.submit("ask", {"text": text}, self.runs.run_ask, client=client, request_id=request_id,
                               lane="vlm")
        return self.answer(query, params, job, schemas.parse_wait(params.get("wait")))

    def answer(self, query, params, job, wait_s: float):
        """The job's handle, or with a wait its result when it ends within the wait: signed with the service
        key, bound to the submit's request id (a client with the key takes only the planner's answer)."""
        def seal(out):
            return sealed(self.svc.key, query, out, submit_context(query, params))

        if wait_s:
            return self.jobs.defer(query, params, job, self.svc.remaining(wait_s),
                                   lambda j: seal(self.jobs.result_or_error(j, params)),
                                   lambda j: seal(msg_reply(self.jobs.handle(j), params)))
        return seal(msg_reply(self.jobs.handle(job), params))


def main(argv=None) -> int:
    env = os.environ.get
    p = base_parser("planner", __doc__.splitlines()[0])
    p.add_argument("--default-method", default=env("SCOTT_DT_METHOD", methods.DEFAULT), choices=methods.NAMES)
    p.add_argument("--job-workers", type=int, default=int(env("SCOTT_DT_JOB_WORKERS", "16")),
                   help="jobs run at a time (env SCOTT_DT_JOB_WORKERS)")
    p.add_argument("--max-queued", type=int, default=int(env("SCOTT_DT_MAX_QUEUED", "256")),
                   help="queued + running jobs beyond which a plan is refused `busy` (env SCOTT_DT_MAX_QUEUED)")
    p.add_argument("--vlm-concurrency", type=int, default=int(env("SCOTT_DT_VLM_CONCURRENCY", "4")),
                   help="SCoTT and spoken-request jobs run at a time, fair across clients: the VLM sites' "
                        "capacity (a VLM service answers 4 at a time by default; env SCOTT_DT_VLM_CONCURRENCY)")
    p.add_argument("--solver-wait", type=float, default=float(env("SCOTT_DT_SOLVER_WAIT", "30")),
                   help="seconds a job waits for a solver to come back before failing no_solver "
                        "(env SCOTT_DT_SOLVER_WAIT)")
    p.add_argument("--keep", type=int, default=int(env("SCOTT_DT_KEEP_JOBS", "1000")),
                   help="finished jobs kept for later fetching (env SCOTT_DT_KEEP_JOBS)")
    p.add_argument("--solve-timeout", type=float, default=float(env("SCOTT_DT_SOLVE_TIMEOUT", SOLVE_TIMEOUT_S)),
                   help=f"seconds a solve may take (default {SOLVE_TIMEOUT_S:g}: DP-WA*'s largest budget and a "
                        f"minute more; each solve's get holds ~0.5 kB in Zenoh for this long, answered or not; "
                        f"env SCOTT_DT_SOLVE_TIMEOUT)")
    p.add_argument("--vlm-order", default=env("SCOTT_VLM_ORDER", "edge,cloud"),
                   help="VLM sites, active first, then the failover order, until a put on dt/vlm/config "
                        "(kept in --state-dir) says otherwise (env SCOTT_VLM_ORDER)")
    p.add_argument("--vlm-timeout", type=float, default=float(env("SCOTT_VLM_TIMEOUT", "120")),
                   help="seconds one model call may take (env SCOTT_VLM_TIMEOUT)")
    p.add_argument("--state-dir", default=env("SCOTT_DT_STATE_DIR") or str(cache_root() / "state"),
                   help="where the planner keeps state across restarts: the VLM choice, the jobs "
                        "(env SCOTT_DT_STATE_DIR)")
    return PlannerService(p.parse_args(argv)).svc.run()


if __name__ == "__main__":
    sys.exit(main())
