"""`scott-dt solve` and `scott-dt cases`: the planners on a map file, no services needed.

    scott-dt solve --map MAP.json --start X,Y --goal X,Y --gain G --method astar|nwastar|dpwastar
                   [--focus FOCUS.json] [--json]
    scott-dt cases [--map lab] [--scenarios FILE.json] [--figure out/cases.png]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from client.cli import add_method_flags, add_point_flags, load_map_arg, method_params, no_path, optimality
from common import methods

PROGRESS_AFTER_S = 1.0  # a long solve's progress: its first line after a second, ...
PROGRESS_EVERY_S = 0.9  # ... then at most this often (a little under DP-WA*'s heartbeat, which comes every second)


def register(sub) -> None:
    p = sub.add_parser("solve", help="plan one path on a map with one method")
    _map_argument(p)
    add_point_flags(p)
    gain = p.add_mutually_exclusive_group(required=True)
    gain.add_argument("--gain", "--threshold", dest="gain", type=float,
                      help="average-gain threshold G, normalized [0, 1]")
    gain.add_argument("--gain-db", type=float, help="the threshold in dB (converted with the map's normalization)")
    p.add_argument("--method", choices=methods.names("solver"), default=methods.DEFAULT)
    p.add_argument("--focus", metavar="FOCUS.json", help='focus areas {"areas": [{"center": [x, y], "radius": r}]}')
    add_method_flags(p, "solver")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("cases", help="the paper's scenarios with every solver-side planner, as a table")
    _map_argument(p)
    p.add_argument("--scenarios", default=None, metavar="FILE.json",
                   help="a scenarios file, or a bundled set's name (floor); default: the paper's")
    p.add_argument("--figure", type=Path, help="write one PNG with every scenario's paths side by side")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_cases)


def _map_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--map", default="lab", help="map file (.json/.npz) or a bundled scene name (default: lab)")


def cmd_solve(args) -> int:
    from common.dtmap import normalized_threshold
    from common.planners import PlanRequest, plan

    gmap = load_map_arg(args.map)
    G = normalized_threshold(gmap, args.gain, "norm") if args.gain is not None \
        else normalized_threshold(gmap, args.gain_db, "db")
    from common.focus import load_focus
    focus = tuple(load_focus(args.focus)) if args.focus else None
    params = method_params(args)
    res = plan(gmap, args.method, PlanRequest(args.start, args.goal, G, focus=focus, params=params),
               emit=progress_lines(args.method, params))
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        print(summary(res))
    return 0


def progress_lines(method: str, params: dict):
    """The planner's `emit` as lines on stderr: a search that runs past a second (counted from its first
    message, after the kernels are loaded) says what it is doing (the incumbent, the bounds; DP-WA*'s
    heartbeat, every second of its search: the labels settled), at most every second (client/follow.py)."""
    from client.follow import ProgressLines

    budget = getattr(methods.method(method).parse(params), "time_limit", None)
    label = method + (f" (time limit {budget:g} s)" if budget else "")
    held: list = []  # made at the first message: the time before it went to loading kernels, not searching

    def emit(part: str, msg: dict) -> None:
        if part != "progress":
            return
        if not held:
            held.append(ProgressLines(label, every_s=PROGRESS_EVERY_S, after_s=PROGRESS_AFTER_S))
        held[0](msg)
    return emit


def summary(res) -> str:
    lines = [f"{res.method}: G = {res.threshold:g}, {res.time_s * 1000:.1f} ms, {res.expanded} expanded"]
    if res.path is None:
        lines.append(f"  {no_path(res.infeasible, res.reason)}")
    else:
        lines.append(f"  length {res.length:.3f} m over {len(res.path)} waypoints, average gain {res.avg_gain:.3f}"
                     f", minimum {res.min_gain:.1f}")
        lines.append(f"  feasible: {'yes' if res.feasible else 'no'}, optimal: {optimality(res.optimal, res.lower_bound)}")
        if res.reason:
            lines.append(f"  note: {res.reason}")
    if res.search_space["reduction"] > 0:
        s = res.search_space
        lines.append(f"  focus: searched {s['nodes']} of {s['total']} waypoints ({100 * s['reduction']:.0f}% fewer)")
    return "\n".join(lines)


def cmd_cases(args) -> int:
    from client.cli import console_for_tables
    from client.tables import results_table
    from common.planners import PlanRequest, plan
    from common.scenarios import load_scenarios, render_scenarios_figure

    gmap = load_map_arg(args.map)
    scenarios = load_scenarios(args.scenarios).check_on(gmap)
    warm_s = warm_up(gmap, scenarios[0]) if len(scenarios) else 0.0
    rows = [(s, [plan(gmap, m, PlanRequest(s.start, s.goal, s.threshold)) for m in methods.names("solver")])
            for s in scenarios]
    if args.json:
        print(json.dumps([{"scenario": s.name, "results": [r.to_dict() for r in rs]} for s, rs in rows]))
    else:
        title = "The paper's scenarios" if args.scenarios is None else f"Scenarios of {args.scenarios}"
        console_for_tables().print(results_table(f"{title} on '{gmap.name or args.map}'",
                                                 [(s.name, s.threshold, r.to_dict(), {}) for s, rs in rows
                                                  for r in rs]))
        print(f"times without the one-off warm-up (compiled kernels loaded, the map's graph built): {warm_s:.2f} s")
    if args.figure:
        print(f"wrote {render_scenarios_figure(gmap, rows, args.figure)}")
    return 0


def warm_up(gmap, scenario) -> float:
    """Every solver-side method once on `scenario`, untimed, so that the first row's time is the search
    alone (numba's kernels are loaded or compiled on their first call); the seconds it took."""
    import time

    from common.planners import PlanRequest, plan

    t0 = time.perf_counter()
    for m in methods.names("solver"):
        plan(gmap, m, PlanRequest(scenario.start, scenario.goal, scenario.threshold))
    return time.perf_counter() - t0
