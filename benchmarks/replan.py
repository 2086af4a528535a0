"""The plan follows: path1 in lab-2ap with the access point that serves DP-WA*'s route switched off a third of
the way, driven by the real services (launcher), without replanning, replanning on a stale map, and
replanning on the calibrated map.

    .venv/bin/python -m benchmarks.replan [--seeds N] [--threshold G] [--variants V ...] [--out PATH]
                                          [--no-realtime]

Variants (common/evaluation/replan.py for the scenario):
- none: the drive as planned, no replanning;
- stale: replanning (ReplanParams defaults) with a gain-map service that does not calibrate
  (--no-calibrate, SCOTT_DT_CALIBRATE=false): the planner keeps planning on the prior;
- calibrated: replanning with the gain-map service fusing the robot's measurements (a new version at most
  every 2 s of wall time); its calibration is reset before each drive, so every drive starts from the prior.
Each seed draws the truth's shadowing (4 dB, L = 1 m) and its 1 dB measurement noise; the same seed gives
the same truth in every variant.  Drives are paced to the wall clock (RobotParams.realtime), so sim time
runs as wall time and a planning second is a driving second.  A trip meets G when its experienced average
(the waypoints passed, at their measured levels: DriveResult.trip) reaches G; it counts as still feasible
when DP-WA* on the truth after the failure finds a rest from the robot's waypoint at the failure with the
surplus measured so far (from the `none` drive).  Failure to new path: from the first measurement after the
AP went off to the sim time the mission adopted the first replan after it (and the wall seconds of that
plan); split in two: failure to the twin knows (the first replan on a map whose calibration has the access
point off: the gain-map service judges it on the newest readings, common/twin/aps.py, so this waits until
the readings differ from the prior by about 12 dB), and the twin knows to on the new path.  Writes benchmarks/results/replan.md and replan.png (seed 0, calibrated); every drive's record to
out/replan-bench-G<G>/drive-<variant>-<seed>.json.

--threshold replaces path1's G (0.7).  At 0.7 the trip after the failure is, on the twin's best knowledge
(ap1 known off, the shadowing not), not feasible: DP-WA* on the prior with ap1 off, from a third of the
route, finds no rest in 120 s, while at 0.6 it proves one of 15.4 m in 0.6 s; lab-2ap's prior spans only
17.6 dB (two access points), so where ap1 alone served, the map with it off reads about 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

import cv2

from client.zenoh_client import Client
from common import keys, schemas
from common.dtmap import default_gainmap
from common.evaluation.replan import SCENE, failure_truth, feasible_after, figure, serving_ap
from common.scenarios import load_scenarios
from common.scenes import load_scene
from common.twin.calibrate import reset_msg
from deploy.launcher import Launcher, free_port
from deploy.services import SERVICES
from transport.session import put_msg

RESULTS = Path(__file__).parent / "results" / "replan.md"
ONLY = {s.name: 0 for s in SERVICES} | {"gainmap": 1, "solver": 1, "planner": 1, "robot": 1}
VARIANTS = ("none", "stale", "calibrated")


def system(calibrate: bool, logs: Path):
    os.environ["SCOTT_DT_CALIBRATE"] = "true" if calibrate else "false"
    return Launcher(SCENE, f"tcp/127.0.0.1:{free_port()}", logs, replicas=ONLY, log=lambda m: None,
                    state_dir=logs / "state")


def reset(client: Client, prior) -> None:
    """The calibration forgotten: the prior back on the map key before the next drive."""
    put_msg(client.session, keys.scene_config(SCENE), reset_msg())
    deadline = time.monotonic() + 30
    while schemas.gainmap_from_msg(client.get_one(keys.gainmap(SCENE))).version != prior.version:
        if time.monotonic() > deadline:
            raise RuntimeError("the gain map did not return to the prior")
        time.sleep(0.2)


def one(client: Client, route, sc, ap: int, seed: int, replan: bool, realtime: bool) -> dict:
    msg = client.drive(SCENE, "r1", route, threshold=sc.threshold, reset=True, truth=failure_truth(ap, seed),
                       params={"realtime": realtime}, replan={} if replan else None)
    d = msg["result"]
    off = d["measurements"]["truth"]["events"][0]["at_s"]
    seen = min(t for t in d["measurements"]["t"] if t >= off)  # the first measurement after the failure
    after = [r for r in d.get("replans") or [] if r["adopted_t"] is not None and r["t"] >= off]
    knows = [r for r in d.get("replans") or [] if r.get("access_points_off")]  # replans on a map with it off
    row = {"seed": seed, "gain": d["trip"]["experienced_gain"], "meets": d["trip"]["meets"],
           "length": d["driven_length"], "reached": d["reached"], "replans": len(d.get("replans") or []),
           "adopted": sum(r["adopted_t"] is not None for r in d.get("replans") or []), "off": off,
           "to_path_s": round(after[0]["adopted_t"] - seen, 3) if after else None,
           "plan_s": after[0]["plan_s"] if after else None, "why": after[0]["why"] if after else None,
           "knows_s": round(knows[0]["t"] - seen, 3) if knows else None,
           "knows_to_path_s": round(knows[0]["adopted_t"] - knows[0]["t"], 3)
           if knows and knows[0]["adopted_t"] is not None else None, "drive": d}
    print(f"  seed {seed}: gain {row['gain']:.3f} meets {row['meets']} length {row['length']:.2f} m "
          f"replans {row['replans']} to path {row['to_path_s']} s (plan {row['plan_s']} s, {row['why']}; "
          f"twin knows after {row['knows_s']} s, on its path {row['knows_to_path_s']} s later)", flush=True)
    return row


def table(rows: dict, feasible: dict, G: float) -> list[str]:
    lines = ["| variant | meets G (of feasible) | meets G (all) | exp. gain (median) | trip length m (median) | "
             "replans (median, adopted) | failure -> new path, sim s (median, max) | its plan, wall s (median) | "
             "failure -> the twin knows, sim s (median, max) | twin knows -> on the new path, sim s (median, max) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for v in VARIANTS:
        rs = rows.get(v) or []
        if not rs:
            continue
        ok = [r for r in rs if feasible.get(r["seed"])]
        lat = [r["to_path_s"] for r in rs if r["to_path_s"] is not None]
        plans = [r["plan_s"] for r in rs if r["plan_s"] is not None]
        med = statistics.median
        lines.append(f"| {v} | {sum(r['meets'] for r in ok)}/{len(ok)} | {sum(r['meets'] for r in rs)}/{len(rs)} | "
                     f"{med(r['gain'] for r in rs):.3f} (G = {G:g}) | {med(r['length'] for r in rs):.2f} | "
                     f"{med(r['replans'] for r in rs):g}, {med(r['adopted'] for r in rs):g} | "
                     + (f"{med(lat):.2f}, {max(lat):.2f} ({len(lat)} drives) | {med(plans):.2f} |" if lat else "- | - |")
                     + "".join(f" {med(xs):.2f}, {max(xs):.2f} ({len(xs)}) |" if xs else " - |" for xs in (
                         [r[k] for r in rs if r.get(k) is not None] for k in ("knows_s", "knows_to_path_s"))))
    return lines


def main(argv=None) -> None:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument("--seeds", type=int, default=10)
    ap_.add_argument("--threshold", type=float, default=None, help="G instead of path1's")
    ap_.add_argument("--variants", nargs="+", choices=VARIANTS, default=VARIANTS)
    ap_.add_argument("--out", type=Path, default=RESULTS)
    ap_.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=True)
    args = ap_.parse_args(argv)
    scene, prior, sc = load_scene(SCENE), default_gainmap(SCENE), load_scenarios()["path1"]
    if args.threshold is not None:
        sc = dataclasses.replace(sc, threshold=args.threshold)
    logs = Path("out") / f"replan-bench-G{sc.threshold:g}"
    rows: dict[str, list] = {v: [] for v in VARIANTS}
    feasible, notes = {}, {}
    t0 = time.time()
    for calibrate, variants in ((True, ("none", "calibrated")), (False, ("stale",))):
        with system(calibrate, logs / ("calibrating" if calibrate else "stale")) as up, Client(up.connect) as c:
            route = c.plan(SCENE, sc.start, sc.goal, sc.threshold, "dpwastar")["result"]["path"]
            ap = serving_ap(scene, route)
            for seed in range(args.seeds):
                for v in (v for v in variants if v in args.variants):
                    print(f"{v}:", flush=True)
                    if calibrate:
                        reset(c, prior)
                    rows[v].append(one(c, route, sc, ap, seed, v != "none", args.realtime))
                    (logs / f"drive-{v}-{seed}.json").write_text(json.dumps(rows[v][-1]["drive"]))
                    if v == "none":
                        d = rows[v][-1]["drive"]
                        f = feasible_after(scene, prior, failure_truth(ap, seed), rows[v][-1]["off"],
                                           d["measurements"], sc.goal, sc.threshold)
                        feasible[seed], notes[seed] = f["feasible"], f
                    if v == "calibrated" and seed == 0:
                        cal = schemas.gainmap_from_msg(c.get_one(keys.gainmap(SCENE)))
                        image = figure(prior, cal, rows[v][-1]["drive"], route,
                                       f"path1, ap{ap} off at 1/3, seed 0, replanning on the calibrated map")
                        cv2.imwrite(str(args.out.with_suffix(".png")), image[..., ::-1])
                write(args, rows, feasible, notes, sc, ap, t0)


def write(args, rows, feasible, notes, sc, ap, t0) -> None:
    flags = f" --threshold {args.threshold:g}" if args.threshold is not None else ""
    lines = ["# The plan follows: an access point off a third of the way", "",
             f"`python -m benchmarks.replan --seeds {args.seeds}{flags}`{'' if args.realtime else ' --no-realtime'}, "
             f"{time.strftime('%Y-%m-%d %H:%M')}, {time.time() - t0:.0f} s.  path1 (G = {sc.threshold:g}) in "
             f"{SCENE}, DP-WA*'s route on the prior, ap{ap} (its serving access point) off at 1/3 of the planned "
             "drive; truth: 4 dB shadowing (L = 1 m), 1 dB noise, seed = the row's.  "
             + ("Drives paced to the wall clock." if args.realtime else
                "Drives not paced: sim time runs faster than wall time."), "",
             *table(rows, feasible, sc.threshold), "",
             "Feasible after the failure (DP-WA* on the truth from the robot's waypoint with the measured surplus, "
             "60 s; and on the twin's best knowledge -- the prior with the access point off, no shadowing --, 20 s): "
             + ", ".join(f"seed {s}: {'yes' if f else 'no'} (S = {notes[s]['surplus']:+.1f}; twin: "
                         f"{'yes' if notes[s]['twin_feasible'] else 'no'})" for s, f in feasible.items()), "",
             "Per drive: variant, seed, experienced gain, meets G, trip length, replans (adopted), failure -> new "
             "path [sim s], its plan [wall s], why; failure -> the twin knows, twin knows -> on its path [sim s].", ""]
    for v in VARIANTS:
        for r in rows[v]:
            lines.append(f"- {v} {r['seed']}: {r['gain']:.3f} {'meets' if r['meets'] else 'misses'} "
                         f"{r['length']:.2f} m, {r['replans']} ({r['adopted']}), {r['to_path_s']}, {r['plan_s']}, "
                         f"{r['why']}; {r['knows_s']}, {r['knows_to_path_s']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
