"""`scott-dt navigate` (or `drive`): drive a planned path with a simulated robot in the twin (the robot service).

    scott-dt navigate --job ID | --path FILE [--robot r1] [--noise σ] [--json] [--figure out.png]
                      [--truth FILE|JSON] [--truth-off AP[@FRACTION] ...] [--replan [K=V ...]]

FILE is what `scott-dt plan --json` or `scott-dt solve --json` writes.  `--truth` is the radio truth the
robot measures (common/twin/truth.py's TruthParams: shadowing_db, noise_db, events, ...), `--truth-off 0@0.3`
adds an event: access point 0 switched off at 30 % of the planned path (no fraction: from the start).
`--replan` lets the robot replan as the calibrated map changes or its gain falls short (K=V: ReplanParams,
common/twin/replan.py: method, tolerance, window_m, ...); each replan is printed when the drive ends.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from client.cli import add_connect_flags, console_for_tables
from common import keys
from client.follow import follow
from common.errors import InputError, from_reply_error


def register(sub) -> None:
    p = sub.add_parser("navigate", aliases=["drive"], help="drive a path with a simulated robot (Ctrl-C stops it)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--job", help="a planner job id whose path to drive")
    src.add_argument("--path", type=Path, metavar="FILE", help="a result file from `plan --json` or `solve --json`")
    p.add_argument("--robot", default="r1", help="robot id (default r1)")
    p.add_argument("--noise", type=float, default=None, metavar="σ",
                   help="wheel-odometry noise, m^0.5 (RobotParams.odom_noise; default 0)")
    p.add_argument("--seed", type=int, default=None, help="the simulation's seed")
    p.add_argument("--stay", action="store_true", help="drive from where the robot stands, not from the path's start")
    p.add_argument("--truth", metavar="FILE|JSON", default=None,
                   help="the radio truth the robot measures: TruthParams as a JSON object or a file holding one")
    p.add_argument("--truth-off", action="append", default=[], metavar="AP[@FRACTION]",
                   help="a truth event: access point AP off from FRACTION of the planned path (default 0; repeatable)")
    p.add_argument("--replan", nargs="*", default=None, metavar="K=V",
                   help="replan as the twin learns; K=V: common/twin/replan.py's ReplanParams (e.g. tolerance=0.1)")
    p.add_argument("--scene", default=os.environ.get("SCOTT_DT_SCENE", "lab"))
    add_connect_flags(p)
    p.add_argument("--json", action="store_true", help="print the drive's result message as JSON")
    p.add_argument("--figure", type=Path, default=None, help="planned vs executed over the heatmap, with the gain")
    p.set_defaults(func=cmd_navigate)


def path_from_file(path: Path) -> tuple[list, float | None]:
    """The path (and G) in what `plan --json` (a job result) or `solve --json` (a plan result) wrote."""
    from common.files import read_json_file  # here: building the parser loads no numpy (test_cold_start)

    data = read_json_file(path, "bad_path", "path file")
    result = data.get("result") if isinstance(data, dict) and data.get("kind") == "result" else data
    if not isinstance(result, dict) or not result.get("path"):
        raise InputError("bad_path", f"path file '{path}' holds no path (write one with `scott-dt plan --json` "
                         "or `scott-dt solve --json`)")
    return result["path"], result.get("threshold")


def truth_from_args(text: str | None, offs: list[str]) -> dict | None:
    """The truth mapping of --truth (JSON text or a file) and the --truth-off events, checked (TruthParams);
    None when neither is given (the robot measures the map as it is).

    >>> truth_from_args('{"noise_db": 1}', ["0@0.25", "1"])["events"]
    [{'ap': 0, 'kind': 'off', 'at_fraction': 0.25}, {'ap': 1, 'kind': 'off', 'at_s': 0.0}]
    >>> truth_from_args(None, ["x@1"])
    Traceback (most recent call last):
    ...
    common.errors.InputError: --truth-off must be AP[@FRACTION] (an access point's index, a fraction in [0, 1]), got 'x@1'
    """
    if text is None and not offs:
        return None
    from common.files import read_json_file
    from common.twin.truth import TruthParams

    truth = {}
    if text is not None:
        try:
            truth = json.loads(text) if text.lstrip().startswith("{") else read_json_file(text, "bad_param", "truth file")
        except ValueError as e:
            raise InputError("bad_param", f"--truth is not a JSON object: {e}") from None
        if not isinstance(truth, dict):
            raise InputError("bad_param", "--truth must be a JSON object of truth parameters")
    events = list(truth.get("events") or [])
    for off in offs:
        ap, _, fraction = off.partition("@")
        try:
            events.append({"ap": int(ap), "kind": "off", **({"at_fraction": float(fraction)} if fraction else
                                                            {"at_s": 0.0})})
        except ValueError:
            raise InputError("bad_param", f"--truth-off must be AP[@FRACTION] (an access point's index, a fraction "
                             f"in [0, 1]), got {off!r}") from None
    truth = {**truth, "events": events}
    TruthParams.from_dict(truth)  # a bad truth fails here, before a drive starts
    return truth


def replan_from_args(pairs: list[str] | None) -> dict | None:
    """--replan's K=V pairs as the navigate message's `replan` mapping (numbers and true/false read as such),
    checked (common/twin/replan.py's ReplanParams); None without --replan, {} for --replan alone (the defaults).

    >>> replan_from_args(["window_m=2", "tolerance=0.05", "on_map_change=false", "method=astar"]), replan_from_args([])
    ({'window_m': 2, 'tolerance': 0.05, 'on_map_change': False, 'method': 'astar'}, {})
    """
    if pairs is None:
        return None
    out = {}
    for pair in pairs:
        key, eq, value = pair.partition("=")
        if not eq or not key:
            raise InputError("bad_param", f"--replan takes K=V pairs, got {pair!r}")
        out[key] = _value(value)
    from common.twin.replan import ReplanParams

    ReplanParams.from_dict(out)  # a bad setting fails here, before a drive starts
    return out


def _value(text: str):
    """A K=V value as typed: a whole number, a finite number, true/false, else the text.

    >>> [_value(v) for v in ("3", "+.5", "true", "nan", "astar")]
    [3, 0.5, True, 'nan', 'astar']
    """
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            v = kind(text)
        except ValueError:
            continue
        if kind is int or math.isfinite(v):
            return v
    return text


def cmd_navigate(args) -> int:
    from client.zenoh_client import Client
    from common import schemas

    params = {k: v for k, v in (("odom_noise", args.noise), ("seed", args.seed)) if v is not None}
    path, threshold = path_from_file(args.path) if args.path else (None, None)
    loop = {k: v for k, v in (("truth", truth_from_args(args.truth, args.truth_off)),
                              ("replan", replan_from_args(args.replan))) if v is not None}
    with Client(args.connect, config=args.config) as client:
        handle = client.navigate(args.scene, args.robot, path, job=args.job, threshold=threshold, params=params,
                                 reset=not args.stay, **loop)
        msg = follow(client, handle, bar=not args.json, label="drive")
        if args.figure and msg["state"] == "done":
            _figure(client, args, msg["result"])
    if args.json:
        print(json.dumps(schemas.jsonable(msg), indent=2))
    elif msg["state"] == "done":
        _print(msg["result"], args.figure)
    if msg["state"] != "done":
        raise from_reply_error(msg["error"])
    return 0


def _figure(client, args, result: dict) -> None:
    from common import schemas
    from common.render import save_png
    from common.robot.figure import render_drive
    from common.robot.result import DriveResult

    gmap = schemas.gainmap_from_msg(client.get_one(keys.gainmap(args.scene)))
    fields = DriveResult.__dataclass_fields__
    img = render_drive(gmap, result["path"], DriveResult(**{k: v for k, v in result.items() if k in fields}),
                       title=f"robot {result['robot_id']}: planned vs executed")
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    save_png(img, args.figure)


def _print(r: dict, figure) -> None:
    console = console_for_tables()
    verdict = "[green]reached the goal[/]" if r["reached"] else f"[red]did not arrive[/] ({r['message']})"
    g = r["experienced_gain"]
    console.print(f"robot {r['robot_id']}: {verdict} in {r['sim_time_s']:.1f} s simulated "
                  f"({r['wall_time_s']:.1f} s wall, {r['real_time_factor']:.0f}x real time), "
                  f"{r['collision_count']} collision(s)")
    console.print(f"driven {r['driven_length']:.3f} m of {r['planned_length']:.3f} m planned; tracking error RMS "
                  f"{r['tracking_error_rms']:.3f} m, max {r['tracking_error_max']:.3f} m")
    console.print(f"experienced gain {'-' if g is None else f'{g:.3f}'} (planned {r['planned_gain']:.3f}"
                  + (f", G = {r['threshold']:g})" if r.get("threshold") is not None else ")"))
    for c in r["collisions"][:5]:
        console.print(f"  collision at t = {c['t']:.1f} s, ({c['x']:.2f}, {c['y']:.2f}) with {c['with']}")
    m = r.get("measurements")
    if m:
        console.print(f"measured the path gain {m['count']} times (mean {m['mean_db']} dB)")
    replans = r.get("replans") or []
    if r.get("replans") is not None:
        console.print(f"{len(replans)} replan(s)" + (":" if replans else ""))
    for p in replans:
        console.print(f"  replan {p.get('replan', '?')} at t = {p.get('t', 0.0):.1f} s: {p.get('why', '?')}, surplus "
                      f"{p.get('surplus', 0.0):+.2f}" + (f", map {p['map_version']}" if p.get("map_version") else ""))
    if figure:
        console.print(f"figure: {figure}")
