"""`scott-dt eval`: the paper's evaluation through the real services, with a report and figures.

    scott-dt eval [--scenario NAME ...] [--method M ...] [--runs N] [--vlm-site SITE ...] [--out DIR]
                  [--connect ENDPOINT] [--resume DIR] [--scenarios FILE] [--scott-param K=V ...]
                  [--temperature T] [--seed BASE]

Every scenario of the scenarios file with every method through the planner key: SCoTT methods N
runs on each VLM site (that site alone: no failover during a run), sampling (`--temperature`, default
0.7; run k with seed `--seed`+k, both stored in the run's record), classical methods once (they are
deterministic); the DP-WA* and SCoTT paths are driven by the robot.  Each run is stored as it ends
(DIR/runs/), so an interrupted evaluation keeps what finished.  The request (scenarios, methods, runs, VLM sites, SCoTT
parameters, sampling, robot) is stored when the evaluation starts (DIR/request.json), and `--resume DIR`
finishes that request: a flag given with it that says otherwise is an error naming it
(common/evaluation/request.py).  While a run's job runs, its progress (SCoTT's subtask and area) is
on stderr: a bar on a terminal, a line per new step at most every few seconds elsewhere
(client/follow.py, as for `plan`).  Writes DIR/report.md, DIR/report.json and the figures (each a PNG
with its PDF and SVG beside it).  `scott-dt demo` is the short one: one run each.

`--reference` (the demo's default) brings up the reference site beside the bundled model, as VLM site
"reference": it answers SCoTT's subtasks from DP-WA*'s proven optimum (benchmarks/reference/, not a
model), so the report shows the pipeline's ceiling next to what the model gets, in rows labelled
as a reference.  Only with the evaluation's own system (not with --connect).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import time
from pathlib import Path

from client.cli import add_connect_flags, console_for_tables
from client.cli_services import vlm_rows
from client.follow import follow
from common import keys, methods
from common.errors import Cancelled, InputError, ScottError, Unavailable

CLASSICAL_NOTE = "classical methods (A*, N-WA*, DP-WA*) are deterministic: run once"
TEMPERATURE = 0.7  # SCoTT runs sample: ten runs at temperature 0 would be one run ten times


DEFAULTS = {"runs": 10, "temperature": TEMPERATURE, "seed": 0, "robot": "r1", "reference": False, "out": Path("out")}


def register(sub) -> None:
    for name, doc in (("eval", "the paper's evaluation through the services: Tables I and II, report, figures"),
                      ("demo", "the short evaluation: every scenario and method once, on the bundled map and model")):
        d = {**DEFAULTS, "runs": 1, "reference": True} if name == "demo" else DEFAULTS
        # the request's flags default to None: `--resume` tells a flag given from one left out
        p = sub.add_parser(name, help=doc)
        p.add_argument("--scenario", action="append", default=None, help="a scenario's name (repeatable; default all)")
        p.add_argument("--method", action="append", default=None, choices=methods.NAMES,
                       help="a method (repeatable; default all)")
        p.add_argument("--runs", type=int, default=None,
                       help=f"runs of each SCoTT method per scenario and site (default {d['runs']})")
        p.add_argument("--vlm-site", action="append", default=None, help="VLM site(s) for SCoTT (default: every live one)")
        p.add_argument("--scenarios", default=None, metavar="FILE", help="a scenarios file (default: the paper's)")
        p.add_argument("--scott-param", action="append", default=None, metavar="K=V",
                       help="a SCoTT parameter for every SCoTT run, e.g. n_areas=5")
        p.add_argument("--temperature", type=float, default=None,
                       help=f"the VLM's sampling temperature for SCoTT runs (default {TEMPERATURE:g}: runs vary)")
        p.add_argument("--seed", type=int, default=None,
                       help="seed base: SCoTT run k samples with seed BASE+k (default 0)")
        p.add_argument("--out", type=Path, default=None, help="report folder (default out)")
        p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                       help="finish the evaluation stored in DIR (its request: flags that say otherwise are an error)")
        p.add_argument("--robot", default=None, help="the robot that drives the paths (default r1)")
        p.add_argument("--reference", action=argparse.BooleanOptionalAction, default=None,
                       help="also run SCoTT on the reference site, which answers from DP-WA*'s optimum (not a "
                            "model: the pipeline's ceiling; benchmarks/reference/), as VLM site 'reference' of the "
                            "evaluation's own system (not with --connect) (default: "
                            f"{'yes' if d['reference'] else 'no'})")
        add_connect_flags(p, bring_up=True)
        p.set_defaults(func=cmd_eval, defaults=d)


def given_request(args) -> dict:
    """The request fields the command line gave (the flags not left out), as the stored request holds them."""
    given = {"scenarios": args.scenario, "methods": args.method, "runs": args.runs, "sites": args.vlm_site,
             "scott_params": None if args.scott_param is None else dict(_kv(p) for p in args.scott_param),
             "temperature": args.temperature, "seed": args.seed, "robot": args.robot, "reference": args.reference,
             "scenarios_file": None if args.scenarios is None else str(Path(args.scenarios).resolve())}
    return {k: v for k, v in given.items() if v is not None}


def request_of(args):
    """What this command asks for, and its scenarios: with --resume the stored request (flags that say
    otherwise are an error), else the flags with their defaults (`sites` None until the live VLM sites
    are known)."""
    from common.evaluation.request import load_request, resumed
    from common.scenarios import load_scenarios

    given = given_request(args)
    if args.resume:
        if args.out is not None and Path(args.out).resolve() != Path(args.resume).resolve():
            raise InputError("bad_resume", f"--out {args.out} and --resume {args.resume}: a resumed evaluation "
                             "writes into its own folder")
        request = resumed(load_request(args.resume), given)
        return request, load_scenarios(request["scenarios_file"])
    scenarios = load_scenarios(given.get("scenarios_file"))
    request = {"scenarios_file": None, "scenarios": [s.name for s in scenarios], "methods": list(methods.NAMES),
               "sites": None, "scott_params": {},
               **{k: args.defaults[k] for k in ("runs", "temperature", "seed", "robot", "reference")}, **given}
    if request["runs"] < 1:
        raise InputError("bad_param", f"--runs must be at least 1, got {request['runs']}")
    for k in ("temperature", "seed"):
        if k in request["scott_params"]:
            raise InputError("bad_param", f"--scott-param {k}=… is set per run by the evaluation: use --{k}")
    methods.method("scott").parse({**request["scott_params"], **sampling(request, request["runs"] - 1)})
    for name in request["scenarios"]:
        scenarios[name]  # an unknown name: the scenarios' own error, before anything runs
    return request, scenarios


def cmd_eval(args) -> int:
    out = args.resume or args.out or args.defaults["out"]
    request, scenarios = request_of(args)
    console = console_for_tables()
    if args.connect:
        return _evaluate(args, out, scenarios, request, args.connect, console)
    from deploy.launcher import Launcher, free_port

    t0 = time.monotonic()
    listen = f"tcp/127.0.0.1:{free_port()}"
    with contextlib.ExitStack() as stack:
        cloud = stack.enter_context(reference_site(scenarios.scene, out / "logs")) if request["reference"] else None
        up = stack.enter_context(Launcher(scenarios.scene, listen, out / "logs", cloud=cloud,
                                          log=lambda m: console.print(f"[dim]launcher: {m}[/]")))
        console.print(f"system up on {listen} in {time.monotonic() - t0:.1f} s ({len(up.expected)} processes, "
                      f"logs in {out / 'logs'}){'; the reference site (not a model) beside the model' if cloud else ''}")
        code = _evaluate(args, out, scenarios, request, up.connect, console)
        if cloud:
            console.print(reference_summary(cloud["url"]))
        return code


@contextlib.contextmanager
def reference_site(scene: str, log_dir: Path):
    """The reference VLM site (`python -m benchmarks.reference --vision`, a process of its own) for the
    launcher's `cloud` option, as site "reference"; stopped on exit."""
    import subprocess
    import sys

    import httpx

    from deploy.launcher import free_port

    root = Path(__file__).resolve().parents[1]
    if not (root / "benchmarks" / "reference" / "server.py").is_file():
        raise InputError("no_reference", "the reference site runs from a checkout of the repository "
                         "(benchmarks/reference/); use --no-reference")
    port = free_port()
    log_dir.mkdir(parents=True, exist_ok=True)
    with open(log_dir / "reference.log", "ab") as log:
        child = subprocess.Popen([sys.executable, "-m", "benchmarks.reference", "--port", str(port), "--scene", scene,
                                  "--vision"], cwd=root, stdout=log, stderr=subprocess.STDOUT)
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{url}/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if child.poll() is not None or time.monotonic() > deadline:
                raise Unavailable("no_reference", f"the reference site did not start (log: {log_dir / 'reference.log'})")
            time.sleep(0.2)
        yield {"url": f"{url}/v1", "model": "reference-optimum", "vision": True, "site": "reference"}
    finally:
        child.terminate()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()


def reference_summary(url: str) -> str:
    """One line on what the reference site answered and what its images showed (its /v1/reference/stats)."""
    import httpx

    try:
        st = httpx.get(url.removesuffix("/v1") + "/v1/reference/stats", timeout=5.0).json()
    except (httpx.HTTPError, ValueError) as e:
        return f"reference site: no stats ({e})"
    answered = ", ".join(f"{n} {k}" for k, n in st["answered"].items())
    return (f"reference site (not a model): answered {answered}; refused {st['rejected']}; "
            f"{st['marks_match']} of {st['images']} heatmaps showed start and goal where the request said")


def sampling(request: dict, k: int) -> dict:
    """The sampling parameters of SCoTT run k: the request's temperature and the seed BASE+k.

    >>> sampling({"temperature": 0.7, "seed": 100}, 2)
    {'temperature': 0.7, 'seed': 102}
    """
    return {"temperature": float(request["temperature"]), "seed": int(request["seed"]) + k}


def _kv(text: str) -> tuple[str, str]:
    k, sep, v = text.partition("=")
    if not sep or not k:
        raise InputError("bad_param", f"--scott-param takes K=V, got '{text}'")
    return k, v


def _evaluate(args, out: Path, scenarios, request: dict, connect, console) -> int:
    from client.zenoh_client import Client
    from common import schemas
    from common.evaluation.request import planned_runs, save_request
    from common.evaluation.runs import RunStore, run_key
    from common.evaluation.write import figures_line, print_report, write_report

    store = RunStore(out)
    with Client(connect, config=args.config) as client:
        config = client.get_one(keys.VLM_CONFIG)
        if not args.resume:  # a new evaluation: its request stored before its first run (default sites: the live)
            request = {**request, "sites": request["sites"] or config["live"] or [config["active"]]}
            save_request(out, request)
        todo = planned_runs(request)
        skipped = sum(store.has(run_key(*run)) for run in todo)
        console.print(f"{len(todo)} runs ({skipped} done before){'; ' + CLASSICAL_NOTE if skipped < len(todo) else ''}"
                      f"; SCoTT runs sample at temperature {request['temperature']:g}, run k with seed "
                      f"{request['seed']}+k")
        before = (config["active"], config["order"])
        try:
            for n, (name, m, site, k) in enumerate(todo, 1):
                key = run_key(name, m, site, k)
                if store.has(key):
                    continue
                console.print(f"[{n}/{len(todo)}] {name} {m}{f' on {site}' if site else ''}"
                              f"{f' run {k + 1}' if site else ''} …")
                record = _run(client, request, scenarios.scene, scenarios[name], m, site, k, console)
                store.save({"key": key, **record})
        except (KeyboardInterrupt, Cancelled):  # a followed job is cancelled on its service first (follow)
            raise Cancelled("cancelled", f"interrupted: the finished runs are in {out / 'runs'}; "
                            f"go on with `scott-dt eval --resume {out}`") from None
        finally:  # the planner's own choice back (its state file keeps it): an evaluated site is no default
            if any(site for _, _, site, _ in todo):
                client.use_vlm(*before)
        gmap = schemas.gainmap_from_msg(client.get_one(keys.gainmap(scenarios.scene)))
        chosen = [scenarios[n] for n in request["scenarios"]]
        report = write_report(out, gmap, scenarios, chosen, request["methods"], request["sites"], store.load_all(),
                              vlm_rows(client)[1])
    print_report(report, console)
    console.print(f"report: {out / 'report.md'}, {out / 'report.json'}; figures: {figures_line(report['figures'], out)}")
    return 0


def _run(client, request: dict, scene: str, s, method: str, site: str | None, k: int, console) -> dict:
    """One plan (and, for DP-WA* and SCoTT, one drive); failures are recorded, not raised."""
    if site:  # this site only: a failover would put another site's answers in this site's row
        client.use_vlm(site, [site])
        _wait_active(client, site)
    from common.evaluation.recompute import drive_outcome

    vlm = methods.method(method).needs_vlm
    params = {**request["scott_params"], **sampling(request, k)} if vlm else {}
    record = {"scenario": s.name, "method": method, "site": site, "run": k, "threshold": s.threshold,
              "when": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), "params": params}
    if vlm:  # what this run sampled with, as the evaluation sent it
        record.update(temperature=params["temperature"], seed=params["seed"])
    t0 = time.perf_counter()
    try:
        msg = client.submit(scene, s.start, s.goal, s.threshold, method, params=params, wait=True)
    except ScottError as e:  # a refused query is a failed run, kept in the report
        record.update(state="failed", error=e.to_dict())
        console.print(f"    failed: {e.message}")
        return record
    if msg["kind"] == "job":  # its progress on stderr (client/follow.py); Ctrl-C cancels it: Cancelled
        msg = follow(client, msg, label="    plan")
    record.update(state=msg["state"], job=msg["job"], result=msg.get("result"), timing=msg.get("timing"),
                  error=msg.get("error"), wall_s=round(time.perf_counter() - t0, 3))
    r = msg.get("result") or {}
    if methods.method(method).driven and r.get("path"):
        drive = client.drive(scene, request["robot"], job=msg["job"], reset=True)
        record["drive"] = drive.get("result") if drive["state"] == "done" else None
        record["drive_error"] = drive.get("error")
    widened = f" (areas widened x{r['widened']:g})" if (r.get("widened") or 1) > 1 else ""
    fallback = " (fallback: full DP-WA*)" if r.get("fallback") else ""
    verdict = "—" if not r.get("path") else f"{r['length']:.2f} m, gain {r['avg_gain']:.3f}" \
        f"{'' if r.get('feasible') else ' (misses G)'}{fallback}{widened}"
    driven = drive_outcome(record)  # a drive that touched a wall: a failed drive, and no valid path
    console.print(f"    {msg['state']}: {verdict} in {record['wall_s']:.1f} s"
                  f"{'' if driven is None else '; drive ' + ('ok' if driven == 'ok' else 'failed: ' + driven)}")
    return record


def _wait_active(client, site: str) -> None:
    deadline = time.monotonic() + 10
    while client.get_one(keys.VLM_CONFIG)["active"] != site:
        if time.monotonic() > deadline:
            raise InputError("unknown_site", f"the planner did not switch to VLM site '{site}'")
        time.sleep(0.1)
