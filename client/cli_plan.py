"""`scott-dt plan | cancel | ask`: jobs on the planner over Zenoh, followed to their end (docs/KEYS.md).

`plan` submits a task and `ask` a spoken request (the model's mapping printed as soon as the job has it);
both follow the job with a progress bar, print the result in words and leave with the job's error class
(Ctrl-C cancels the job).  `cancel` cancels any job by its id or key.

>>> print(scott_summary({"method": "scott", "vlm": {"sites": ["edge"]}, "scott": {"models": ["qwen"],
...     "mode": "image", "template": "v3", "model_route": True, "errors": [], "repairs": {
...     "snapped": {"points": 1}, "moved": {"points": 0, "total_m": 0.0}, "dropped": {"points": 0}},
...     "usage": {"coarse": {"calls": 1, "tokens_in": 900, "tokens_out": 40, "latency_s": 2.5}}}}))
  VLM edge (qwen), image mode, template v3; model's own route: yes
  repairs: 1 point(s) snapped, 0 moved out of obstacles (0.00 m), 0 dropped, 0.00 m of A* detour, 0 loop(s) cut
  calls: coarse 1x 900->40 tok 2.5 s
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from client.cli import (add_connect_flags, add_method_flags, add_point_flags, console_for_tables, method_params,
                        no_path, optimality)
from client.follow import follow, job_key
from common import keys, methods
from common.errors import from_reply_error


def register(sub) -> None:
    scene = dict(default=os.environ.get("SCOTT_DT_SCENE", "lab"), help="scene (env SCOTT_DT_SCENE)")

    p = sub.add_parser("plan", help="plan a path through the planner key (Ctrl-C cancels the job)")
    add_point_flags(p)
    p.add_argument("--gain", "--threshold", dest="gain", type=float, required=True,
                   help="average-gain threshold G in [0, 1]")
    p.add_argument("--method", default=None, choices=methods.NAMES, help="default: the planner's")
    p.add_argument("--focus", default=None, metavar="x,y,r|x,y,r", help="focus areas (discs, metres)")
    add_method_flags(p)
    p.add_argument("--scene", **scene)
    add_connect_flags(p)
    p.add_argument("--json", action="store_true", help="print the result message as JSON")
    p.add_argument("--figure", type=Path, default=None, help="write a PNG of the path (via the heatmap service)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("cancel", help="cancel a job (a plan's id, or any job's key)")
    p.add_argument("job", help="a plan job's id, or a job key such as dt/lab/jobs/<id>")
    p.add_argument("--scene", **scene)
    add_connect_flags(p)
    p.set_defaults(func=cmd_cancel)

    p = sub.add_parser("ask", help='plan from a spoken request: "navigate from the door to the window with G 0.7"')
    p.add_argument("text")
    p.add_argument("--scene", **scene)
    add_connect_flags(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_ask)


# -- plan -----------------------------------------------------------------
def cmd_plan(args) -> int:
    from client.zenoh_client import Client, point_param
    from common import schemas

    focus = schemas.parse_focus_param(args.focus) if args.focus else None
    with Client(args.connect, config=args.config) as client:
        t0 = time.perf_counter()
        handle = client.submit(args.scene, args.start, args.goal, args.gain, args.method, focus=focus,
                               params=method_params(args))
        msg = follow(client, handle, bar=not args.json)
        elapsed = time.perf_counter() - t0
        if args.figure and msg["state"] == "done" and msg["result"]["path"]:
            args.figure.parent.mkdir(parents=True, exist_ok=True)
            args.figure.write_bytes(client.heatmap(args.scene, job=msg["job"], start=point_param(args.start),
                                                   goal=point_param(args.goal), title=f"{msg['result']['method']}, "
                                                   f"G = {args.gain:g}"))
    if args.json:
        print(json.dumps(schemas.jsonable(msg), indent=2))
    else:
        _print_result(msg, elapsed, args.figure)
    if msg["state"] != "done":
        raise from_reply_error(msg["error"])
    return 0


def cmd_cancel(args) -> int:
    from client.zenoh_client import Client

    key = args.job if "/" in args.job else keys.job(args.scene, args.job)
    with Client(args.connect, config=args.config) as client:
        handle = client.cancel(key)
        deadline = time.monotonic() + 5.0
        while handle["state"] not in ("done", "failed", "cancelled") and time.monotonic() < deadline:
            time.sleep(0.1)
            handle = client.get_one(key)
    print(f"job {handle['job']}: {handle['state']}")
    return 0


def _print_result(msg: dict, elapsed: float, figure) -> None:
    console = console_for_tables()
    if msg["state"] != "done":
        return
    r = msg["result"]
    verdict = "[green]feasible[/]" if r["feasible"] else f"[red]infeasible[/] ({r['reason']})"
    if r["path"] is None:
        console.print(f"{r['method']}: {no_path(r.get('infeasible'), r['reason'])}")
        return
    console.print(f"{r['method']}: {verdict}, length {r['length']:.3f} m over {len(r['path'])} waypoints, "
                  f"average gain {r['avg_gain']:.3f} (G = {r['threshold']:g}), minimum {r['min_gain']:.1f}")
    console.print(f"  optimal: {optimality(r['optimal'], r.get('lower_bound'))}")
    who = f"solver {r['solver']}" if r.get("solver") else "planner"
    console.print(f"  {who} {r['time_s'] * 1e3:.1f} ms, round trip {elapsed * 1e3:.1f} ms; job {msg['job']}; "
                  f"map {r['map_version']}")
    if r.get("scott"):
        console.print(scott_summary(r))
    if figure:
        console.print(f"  figure: {figure}")


def scott_summary(r: dict) -> str:
    """What the model did and what repair changed, in a few lines (never the repaired route as the model's)."""
    s, vlm = r["scott"], r.get("vlm") or {}
    rep = s["repairs"]
    usage = s["usage"]
    lines = [f"  VLM {', '.join(vlm.get('sites', [])) or '-'} ({', '.join(s['models']) or '-'}), {s['mode']} mode, "
             f"template {s['template']}; model's own route: {'yes' if s['model_route'] else 'no (repaired)'}"]
    lines.append(f"  repairs: {rep['snapped']['points']} point(s) snapped, {rep['moved']['points']} moved out of "
                 f"obstacles ({rep['moved']['total_m']:.2f} m), {rep['dropped']['points']} dropped, "
                 f"{rep.get('detour_m', 0):.2f} m of A* detour, {rep.get('loops_removed', 0)} loop(s) cut")
    lines.append("  calls: " + ", ".join(f"{k} {u['calls']}x {u['tokens_in']}->{u['tokens_out']} tok "
                                          f"{u['latency_s']:.1f} s" for k, u in usage.items()))
    if r["method"] in methods.having("focused"):  # a search in the focus areas: its space, fallback
        full, focused, space = r.get("full_dpwastar"), r.get("focused"), r["search_space"]
        lines.append(f"  DP-WA* in SCoTT's {len((s.get('focus') or {}).get('areas') or [])} focus areas: "
                     f"{space['nodes']} of {space['total']} waypoints ({100 * space['reduction']:.0f}% fewer)"
                     + (f", {focused['time_s']:.3f} s" if focused else "")
                     + (f"; full DP-WA* beside it: {full['length']:.3f} m, {full['time_s']:.3f} s" if full else "")
                     + ("; FELL BACK to full DP-WA*" if r.get("fallback") else ""))
    for f in vlm.get("failovers", []):
        lines.append(f"  failed over from {f['site']}: {f['message']}")
    for e in s["errors"]:
        lines.append(f"  {e['subtask']} failed: {e['message']}")
    return "\n".join(lines)


# -- ask ------------------------------------------------------------------
def cmd_ask(args) -> int:
    from client.zenoh_client import Client
    from common import schemas

    with Client(args.connect, config=args.config) as client:
        t0 = time.perf_counter()
        handle = client.ask(args.scene, args.text)
        shown = []

        def mapping(sample):
            if not shown and not args.json:
                m = schemas.from_sample(sample)
                shown.append(m)
                print(f"understood: {m['mapping']}" + (f" (repaired: {'; '.join(map(str, m['repaired']))})"
                                                       if m["repaired"] else ""), flush=True)

        sub = client.session.declare_subscriber(f"{job_key(handle)}/request", mapping)
        try:
            msg = follow(client, handle, bar=not args.json)
        finally:
            sub.undeclare()
        elapsed = time.perf_counter() - t0
    if args.json:
        print(json.dumps(schemas.jsonable(msg), indent=2))
    elif msg["state"] == "done":
        if not shown:
            print(f"understood: {msg['result']['request']['mapping']}")
        _print_result(msg, elapsed, None)
    if msg["state"] != "done":
        raise from_reply_error(msg["error"])
    return 0
