"""What a plan job runs: one solve on a solver instance, SCoTT with the VLM, SCoTT-DP-WA*, a spoken request.

Each `run_*` takes the job's context and returns the job's body: {"result", "message", "timing"}.  A
planner-side method runs by its spec's `runner` (common/methods.py), checked when the planner starts;
SCoTT's results are typed (common/scott/report.py) and become dicts only in the job's body.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time

from common import keys, methods, schemas, signing
from common.errors import InputError, Timeout, Unavailable
from common.focus import parse_focus
from common.planners.base import PlanRequest
from common.scenes import load_scene
from common.scott import ScottDPWAStarResult, ScottResult, parse_request, plan_scott
from common.text import printable
from services._jobs import JobContext
from services._runtime import attachment, get_replies
from services.planner.solvers import UNKNOWN_TRIES
from services.planner.vlm import SiteAsk, unanswered

_name = functools.partial(printable, limit=64)  # a peer-chosen name, made safe for one log line

log = logging.getLogger("scott-dt")
VANISH_SETTLE_S = 0.5  # after an instance vanished, before the next try: liveliness catches up


class Runs:
    def __init__(self, planner):
        self.p = planner  # the PlannerService: session, maps, solvers, sites, args
        for spec in methods.METHODS:  # a planner-side method this planner cannot run: fail at start, naming it
            if spec.runs_on == "planner" and not callable(getattr(self, spec.runner or "", None)):
                raise SystemExit(f"planner: method {spec.name} names runner {spec.runner!r}, which is no "
                                 f"method of services/planner/runs.py Runs")

    # -- solver-side methods ------------------------------------------------
    def solve(self, ctx: JobContext, request: dict, fraction: float = 0.1, what: str = "") -> tuple[dict, str, float]:
        """One solve on the pool's next instance (services/planner/solvers.py), with its answer's signature checked.

        Known-good instances first, at most UNKNOWN_TRIES others per job; an instance that gives no valid
        answer (none, an unsigned or forged answer or error) goes to the pool's quarantine and the job asks
        the next.  No instance to ask: wait up to --solver-wait for one.  A known-good instance that
        vanishes mid-solve twice (a request that kills solvers?): `no_solver`; silent for the whole
        --solve-timeout: `timeout`.  A solver's signed error is the job's.  Only forged answers: `bad_solver`.
        `fraction` and `what` (default: the method's name): the job's progress while it solves."""
        p = self.p
        payload = schemas.encode(dict(request, job=ctx.id))
        context = signing.request_context(payload)
        deadline = time.monotonic() + p.args.solver_wait
        tried: list[str] = []  # instances that gave this job no valid answer
        forged: list[str] = []  # of those, the ones that answered without a valid signature
        vanished: list[str] = []  # of those, known-good ones that went silent
        unknown = 0
        while True:
            instance = p.solvers.pick(exclude=tried, unknown=unknown < UNKNOWN_TRIES)
            if instance is None:
                if p.solvers.wait(deadline, ctx.should_stop, exclude=tried, unknown=unknown < UNKNOWN_TRIES):
                    continue
                break
            good = p.solvers.is_good(instance)
            unknown += not good
            ctx.progress("solve", fraction, f"{what or request['method']} on solver {instance}")
            t0 = time.perf_counter()
            key = keys.solve_instance(p.svc.scene, instance, request["method"])
            replies = get_replies(p.svc.session, key, payload=payload, timeout=p.args.solve_timeout,
                                  should_stop=ctx.should_stop)
            elapsed = time.perf_counter() - t0
            reply = next((r for r in replies if _signed(p.svc.key, key, r, context)), None)
            if reply is not None:
                p.solvers.answered(instance)
                return schemas.from_reply(reply), instance, elapsed  # a signed error raises: the job's
            p.solvers.failed(instance)
            tried.append(instance)
            if replies:
                log.warning("solver %s gave an unsigned or forged answer for job %s: ignored", _name(instance),
                            ctx.id)
                forged.append(instance)
                continue
            if not good:  # a token with no solver behind it, or one that never answered: the next
                continue
            if elapsed >= 0.95 * p.args.solve_timeout:  # silent all along: a timeout, no second copy
                raise Timeout("timeout", f"solver {_name(instance)} did not answer within "
                              f"{p.args.solve_timeout:g} s")
            vanished.append(instance)
            if len(vanished) >= 2:
                raise Unavailable("no_solver", f"the solver vanished during the solve twice "
                                  f"({', '.join(map(_name, vanished))}); not tried again")
            log.warning("solver %s vanished during job %s; handing it to another", _name(instance), ctx.id)
            settle = time.monotonic() + VANISH_SETTLE_S  # the pool hears of the loss (a router's: of all)
            while time.monotonic() < settle and not ctx.should_stop():
                time.sleep(0.05)
            tried.remove(instance)  # it may come back (restarted): the pool's back-off says when
            deadline = time.monotonic() + p.args.solver_wait
        if forged:
            raise Unavailable("bad_solver", f"no solver gave a validly signed answer (ignored: "
                              f"{', '.join(map(_name, forged[:8]))}{', ...' if len(forged) > 8 else ''}); "
                              f"is the service key shared?")
        raise Unavailable("no_solver", f"no solver instance of scene '{p.svc.scene}' answered within "
                          f"{p.args.solver_wait:g} s ({len(tried)} gave no valid answer)")

    def run_solver(self, ctx: JobContext, request: dict | None = None) -> dict:
        request = request or ctx.job.request
        result, instance, elapsed = self.solve(ctx, request)
        return {"result": result, "message": f"solved by {instance}",
                "timing": {"solve_call_s": round(elapsed, 6), "solver_s": result["time_s"]}}

    # -- SCoTT ----------------------------------------------------------------
    def _scott(self, ctx: JobContext, request: dict, params, until: str) -> ScottResult:
        """The SCoTT pipeline on the job's map with the VLM sites; its result carries the map and the VLM report.
        Image mode when the first site reads images (`auto`); a failover to one that reads none re-plans
        the rest for text (common/scott/pipeline.py).  No site answered at all: the job fails `no_vlm`."""
        p = self.p
        gmap = p.maps.get(request["map_version"])
        ask = SiteAsk(p.svc.session, p.sites, p.args.vlm_timeout, ctx.should_stop)
        site = ask.first_site()
        png = None
        if params.text_mode == "image" or (params.text_mode == "auto" and p.sites.vision(site)):
            start, goal = (gmap.position(*gmap.snap(*request[k])) for k in ("start", "goal"))

            def png(path=None):  # start and goal marked, and subtask 2's coarse path
                return self.heatmap_png(start, goal, path)
        ctx.progress("scott", 0.05, f"SCoTT on VLM site {site} ({'image' if png else 'text'} mode)")
        top = 0.6 if until == "focus" else 0.95  # SCoTT-DP-WA*'s searches come after the focus areas

        def progress(subtask: str, fraction: float, message: str) -> None:  # the run's fraction as the job's
            ctx.progress(subtask, 0.05 + (top - 0.05) * fraction, f"SCoTT: {message}")  # the site may fail over
        result = plan_scott(gmap, request["start"], request["goal"], request["threshold"], ask, params,
                            heatmap_png=png, should_stop=ctx.should_stop, emit=ctx.emit, until=until,
                            progress=progress)
        vlm = ask.report()
        failure = unanswered(vlm)
        if failure is not None:
            raise failure
        return dataclasses.replace(result, map_version=gmap.version, map_source=gmap.source, vlm=vlm)

    def heatmap_png(self, start, goal, path=None) -> bytes:
        """The VLM's image from the heatmap service: start and goal marked, `path` [[x, y], ...] drawn."""
        marks = f";start={start[0]:.4f},{start[1]:.4f};goal={goal[0]:.4f},{goal[1]:.4f}"
        if path:
            marks += ";path=" + ",".join(f"{x:.4f},{y:.4f}" for x, y in path)
        key = f"{keys.heatmap(self.p.svc.scene)}?width=800{marks}"
        for reply in get_replies(self.p.svc.session, key, timeout=8.0):
            if reply.ok:
                return reply.ok.payload.to_bytes()
            schemas.from_reply(reply)
        raise Unavailable("no_heatmap", "the heatmap service did not answer: is it up?")

    def run_scott(self, ctx: JobContext, request: dict | None = None) -> dict:
        request = request or ctx.job.request
        params = methods.method(request["method"]).parse(request["params"])
        result = self._scott(ctx, request, params, "path")
        vlm = result.vlm
        verdict = "meets G" if result.feasible else f"does not meet G ({result.reason})"
        failover = f"; failed over from {', '.join(f['site'] for f in vlm['failovers'])}" if vlm["failovers"] else ""
        return {"result": result.to_dict(), "message": f"SCoTT via {', '.join(vlm['sites']) or 'no site'}: "
                f"{verdict}{'' if result.scott['model_route'] else ' (repaired)'}{failover}"}

    def run_scott_dpwastar(self, ctx: JobContext, request: dict | None = None) -> dict:
        """DP-WA* restricted to SCoTT's focus areas (widened when they admit no feasible path, then full
        DP-WA* as the fallback, each reported), with full DP-WA* beside it on the same map."""
        request = request or ctx.job.request
        params = methods.method(request["method"]).parse(request["params"])
        scott = self._scott(ctx, request, params.scott(), "focus")
        focus = scott.scott.get("focus") or {}
        areas = (focus.get("areas") or []) + ([focus["corridor"]] if focus.get("corridor") and focus.get("areas") else [])
        base = PlanRequest(tuple(request["start"]), tuple(request["goal"]), request["threshold"],
                           params={"time_limit": params.time_limit})

        def dpwastar(req: PlanRequest, fraction: float = 0.8) -> dict:
            what = "DP-WA* in the focus areas" if req.focus else "full DP-WA*"
            return self.solve(ctx, schemas.plan_request_msg("dpwastar", req, request["map_version"]), fraction, what)[0]

        full = dpwastar(base, 0.65) if params.compare else None
        focused, scale = self._in_focus(dpwastar, base, areas, params.widen)
        fallback = params.fallback and (focused is None or not focused["feasible"])
        if fallback and full is None:
            full = dpwastar(base, 0.9)
        result = ScottDPWAStarResult.on(full if fallback else focused, scott, fallback=fallback,
                                        widened=scale if focused is not None else None, scott_time_s=scott.time_s,
                                        focused=focused and _brief(focused), full_dpwastar=full and _brief(full))
        why = ("SCoTT gave no focus areas" if focused is None else "" if focused["feasible"]
               else f"the focus areas admit no feasible path (widened {params.widen} times)")
        if focused is not None and not fallback:
            # proven within the areas; over the whole map only where full DP-WA* agrees
            agrees = bool(full and focused["feasible"] and full["optimal"]
                          and abs(focused["length"] - full["length"]) < 1e-9)
            result = dataclasses.replace(result, optimal_in_focus=focused["optimal"],
                                         optimal=bool(focused["optimal"] and agrees) if full else None)
        if why:
            result = dataclasses.replace(result, reason=f"{why}: full DP-WA*'s path (fallback)" if fallback else why)
        grown = f", radii x{scale:g}" if focused is not None and scale > 1 else ""
        discs = sum("center" in a for a in areas)
        message = (f"DP-WA* in {discs} focus areas and the corridor along the coarse path{grown} "
                   f"({100 * result.search_space['reduction']:.0f}% "
                   f"fewer waypoints)" + (f"; {why}, fell back to full DP-WA*" if fallback else ""))
        return {"result": result.to_dict(), "message": message, "timing": {"scott_s": scott.time_s}}

    @staticmethod
    def _in_focus(dpwastar, base: PlanRequest, areas: list, widen: int) -> tuple[dict | None, float]:
        """DP-WA* in the focus search space (the areas and the corridor); while it admits no feasible path,
        radii x1.5, up to `widen` times.  Returns (the last restricted result with every search's time
        summed, the radius scale used)."""
        result, scale, spent = None, 1.0, 0.0
        for k in range(widen + 1 if areas else 0):
            scale = 1.5 ** k
            focus = tuple(parse_focus([{**a, "radius": scale * float(a["radius"])} for a in areas]))
            result = dpwastar(PlanRequest(base.start, base.goal, base.threshold, focus=focus, params=base.params))
            spent += result["time_s"]
            if result["feasible"]:
                break
        return (None if result is None else {**result, "time_s": spent}), round(scale, 4)

    # -- natural language -----------------------------------------------------
    def run_ask(self, ctx: JobContext) -> dict:
        """Map a spoken request onto start, goal, G and method with the VLM, then plan it."""
        p = self.p
        ask = SiteAsk(p.svc.session, p.sites, p.args.vlm_timeout, ctx.should_stop)
        places = dict(load_scene(p.svc.scene).places)
        mapped = parse_request(ctx.job.request["text"], places, ask, methods=methods.NAMES,
                               should_stop=ctx.should_stop)
        if mapped.get("question"):
            raise InputError("need_clarification", mapped["question"])
        gmap = p.maps.current()
        req = PlanRequest(tuple(mapped["start_xy"]), tuple(mapped["goal_xy"]), mapped["threshold"])
        request = schemas.plan_request_msg(mapped["method"], req, gmap.version)
        ctx.emit("request", {"v": schemas.V, "kind": "request", "mapping": mapped["mapping"],
                             "repaired": mapped.get("repaired", []), "plan_request": request,
                             "vlm": ask.report(), "explanation": mapped.get("explanation")})
        ctx.progress("plan", 0.2, mapped["mapping"])
        body = self.run(ctx, request)
        body["result"]["request"] = {"text": ctx.job.request["text"], "mapping": mapped["mapping"],
                                     "repaired": mapped.get("repaired", [])}
        return body

    def run(self, ctx: JobContext, request: dict | None = None) -> dict:
        """The work of one plan request, by the method's spec in the registry: a solve, or its `runner`."""
        request = request or ctx.job.request
        spec = methods.method(request["method"])
        if spec.runs_on == "solver":
            return self.run_solver(ctx, request)
        return getattr(self, spec.runner)(ctx, request)


def _signed(service_key: bytes, key: str, reply, context: bytes) -> bool:
    """Whether a solver's reply on `key` carries the service key's signature: an answer in its attachment,
    an error in its message (services/_signed.py)."""
    if reply.ok is not None:
        return signing.verify(service_key, str(reply.ok.key_expr), reply.ok.payload.to_bytes(), attachment(reply.ok),
                              context)
    try:
        msg = schemas.decode(reply.err.payload.to_bytes(), str(reply.err.encoding), max_bytes=schemas.MAX_QUERY_BYTES)
    except InputError:
        return False
    return signing.verify_message(service_key, key, msg, context)


def _brief(r: dict) -> dict:
    return {k: r.get(k) for k in ("length", "avg_gain", "feasible", "optimal", "lower_bound", "time_s", "expanded",
                                  "search_space")}
