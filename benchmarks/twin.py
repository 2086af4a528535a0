"""The twin learns: one drive across the lab with an access point switched off, the prior map against the
map calibrated from that drive's measurements, both against the truth, along and near the route.

    .venv/bin/python -m benchmarks.twin [--seeds N] [--out PATH]

The twin believes in two access points: the lab's ap0 and an `ap1` at (2.9, -1.4) (the shipped lab has
one; with it switched off no signal would be left).  The prior is the model backend's map of that
scene; the truth (common/twin/truth.py, the robot simulator's) is the prior with ap1 switched off from
t = 0, log-normal shadowing and 1 dB measurement noise.  The route is DP-WA*'s optimum of path1
(common/data/scenarios.json) on the prior: what the planner would send the robot.  The robot is not
simulated: the truth is sampled every 0.1 s of sim time (the robot's pose rate) at the robot's top
speed (common/robot/params.py) along the route, and the map is calibrated (common/twin/calibrate.py,
its default kernel) from those samples.  Errors: RMS over the free cells within 0.5 m and within 1 m
of the route, in dB and in gain levels (10 g, both maps under the prior's normalization); medians
over the seeds (each seed: its own shadowing field and noise).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from common.dtmap import compute_gainmap
from common.planners import PlanRequest, plan
from common.robot.params import RobotParams
from common.scenarios import load_scenarios
from common.scenes import AccessPoint, load_scene
from common.twin import calibrate as cal
from common.twin.truth import RadioTruth, TruthParams

RESULTS = Path(__file__).parent / "results" / "twin.md"
AP1 = AccessPoint("ap1", 2.9, -1.4, 2.5, 2.4, 20.0)
POSE_S = 0.1
CASES = (("no shadowing", 0.0, 1.0), ("shadowing 4 dB, L = 1 m", 4.0, 1.0), ("shadowing 6 dB, L = 2 m", 6.0, 2.0))


def samples_along(path, speed: float, every_s: float):
    """(t, x, y) every `every_s` seconds along the polyline at `speed` m/s, from its start to its end."""
    p = np.asarray(path, float)
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    t = np.arange(0.0, s[-1] / speed, every_s)
    return t, np.interp(t * speed, s, p[:, 0]), np.interp(t * speed, s, p[:, 1])


def one_drive(scene, prior, route, shadowing_db: float, correlation_m: float, seed: int) -> dict:
    params = TruthParams(shadowing_db=shadowing_db, correlation_m=correlation_m, noise_db=1.0, seed=seed,
                         events=[{"ap": 1, "kind": "off", "at_s": 0.0}])
    truth = RadioTruth(scene, prior, params)
    t, x, y = samples_along(route, RobotParams().max_speed, POSE_S)
    z = truth.sample(x, y, 0.0)
    t0 = time.perf_counter()
    calibrated = cal.calibrate(prior, x, y, z)
    row = {"samples": len(t), "cells_visited": calibrated.cells, "calibrate_s": time.perf_counter() - t0}
    truth_map = truth.truth_map(0.0)
    for within in (0.5, 1.0):
        mask = cal.near_route(prior, route, within)
        for label, gmap in (("prior", prior), ("calibrated", calibrated.gmap)):
            e = cal.map_error(gmap, truth_map, mask)
            row[(label, within, "db")], row[(label, within, "levels")] = e["rms_db"], e["rms_levels"]
            row[("cells", within)] = e["cells"]
    return row


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    lab = load_scene("lab")
    scene = dataclasses.replace(lab, access_points=lab.access_points + (AP1,))
    prior = compute_gainmap(scene, "model")
    sc = load_scenarios()["path1"]
    optimum = plan(prior, "dpwastar", PlanRequest(tuple(sc.start), tuple(sc.goal), sc.threshold))
    route = optimum.path
    speed = RobotParams().max_speed
    lines = [
        "# The twin learns: one drive, one access point switched off", "",
        f"`python -m benchmarks.twin --seeds {args.seeds}`, {time.strftime('%Y-%m-%d %H:%M')}.  Route: DP-WA*'s "
        f"optimum of path1 on the prior ({optimum.length:.2f} m, avg gain {optimum.avg_gain:.3f} on the prior), "
        f"sampled every {POSE_S:g} s at {speed:g} m/s with 1 dB noise; kernel: {cal.KERNEL}, l = "
        f"{cal.DEFAULT_CORRELATION_M:g} m, sigma_f = {cal.DEFAULT_SIGMA_DB:g} dB, "
        f"sigma_n = {cal.DEFAULT_NOISE_DB:g} dB (the defaults).  RMS error against the truth, medians over "
        f"{args.seeds} seeds.", "",
        "| truth | within | cells | prior dB | calibrated dB | prior levels | calibrated levels |",
        "|---|---|---|---|---|---|---|",
    ]
    timing = []
    for label, shadowing, corr in CASES:
        rows = [one_drive(scene, prior, route, shadowing, corr, seed) for seed in range(args.seeds)]
        timing += [(r["samples"], r["cells_visited"], r["calibrate_s"]) for r in rows]
        for within in (0.5, 1.0):
            med = {k: statistics.median(r[k] for r in rows) for k in rows[0] if isinstance(k, tuple)}
            lines.append(f"| {label} | {within:g} m | {med[('cells', within)]:.0f} | "
                         f"{med[('prior', within, 'db')]:.2f} | {med[('calibrated', within, 'db')]:.2f} | "
                         f"{med[('prior', within, 'levels')]:.2f} | {med[('calibrated', within, 'levels')]:.2f} |")
    n, cells, secs = timing[0][0], timing[0][1], statistics.median(t[2] for t in timing)
    lines += ["", f"{n} samples in {cells} cells per drive; one calibration takes {secs * 1000:.0f} ms (median)."]
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
