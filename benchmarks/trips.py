"""Random trips (issue 20 §5): DP-WA* and A* on the trips users make, not only the scenarios'.

Per map, `n` start/goal pairs (seeded) drawn uniformly among the waypoints of the map's
largest connected part, and per pair a G drawn uniformly between A*'s average gain on that
pair and `g_high`, the largest average gain among cheap simple paths: N-WA* over a sweep of
its weight λ.  No exact "largest feasible G" is computed (that is itself an NP-hard search);
`g_high` is a lower bound on it, so every drawn G is feasible (a path of N-WA* meets it) and
the hardest band, between g_high and the true largest G, is not sampled.  Per trip: DP-WA*'s
whole `plan` call (kernels warmed first) under its budget `limit`, proven or not, and A*'s.

With `ref` (a git revision), the same trips also run on that revision's planners: its
`common/` is extracted with `git archive` into a temporary folder (the checkout is not
touched) and a worker process (`--worker`) with that folder first on its path times them.

    .venv/bin/python -m benchmarks.trips [--trips N] [--maps lab,floor] [--ref REV] [--json PATH] [--out PATH]

`--out` also writes the table to a markdown file (benchmarks/results/trips.md), headed by the
command, the time and the load average at the start and the end.

>>> rows = [{"dp_s": t, "dp_proven": t < 3, "astar_s": 0.001} for t in (1, 2, 3, 4)]
>>> s = summary(rows)
>>> s["dp"]["median"], s["dp"]["worst"], s["proven"]
(2.5, 4, 2)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SEED = 205
NWA_LAMS = (0.1, 0.3, 1.0, 3.0, 10.0)  # N-WA*'s weights (m per waypoint) whose best average gain is g_high
LIMITS = {"lab": 5.0, "floor": 20.0}     # DP-WA*'s budget per trip (s); past it a trip counts unproven
GOALS = {"lab": {"median": 0.1, "worst": 2.0}, "floor": {"median": 1.0, "p99": 10.0, "astar": 0.2}}
ROOT = Path(__file__).parents[1]


def draw(gmap, n: int, seed: int = SEED) -> list[dict]:
    """n trips on `gmap`: start, goal (metres), A*'s and the N-WA* sweep's average gain, and G."""
    from common.planners import PlanRequest, plan
    from common.planners.base import full_graph
    from common.planners.certify import clusters

    g = full_graph(gmap)
    part = clusters(g.nbr, np.ones(g.n, np.bool_))
    nodes = np.flatnonzero(part == np.bincount(part).argmax())
    rng = np.random.default_rng(seed)
    trips = []
    while len(trips) < n:
        a, b = (int(v) for v in rng.choice(nodes, 2, replace=False))
        start, goal = gmap.point(*g.cells[a]), gmap.point(*g.cells[b])
        low = plan(gmap, "astar", PlanRequest(start, goal)).avg_gain
        high = max(plan(gmap, "nwastar", PlanRequest(start, goal, params={"lambda": lam})).avg_gain for lam in NWA_LAMS)
        G = float(rng.uniform(low, high)) if high > low else low
        trips.append({"start": list(start), "goal": list(goal), "g_astar": low, "g_high": high,
                      "G": round(min(1.0, G), 6)})
    return trips


def time_trips(gmap, trips: list[dict], limit: float) -> list[dict]:
    """DP-WA* (budget `limit` s) and A* on each trip: seconds, proven, length, expanded."""
    from common.planners import PlanRequest, plan
    from common.planners.dpwastar import warm_tables

    warm_tables()
    rows = []
    for t in trips:
        req = PlanRequest(tuple(t["start"]), tuple(t["goal"]), t["G"], params={"time_limit": limit})
        t0 = time.perf_counter()
        dp = plan(gmap, "dpwastar", req)
        dp_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        plan(gmap, "astar", PlanRequest(req.start, req.goal, req.threshold))
        rows.append({"dp_s": dp_s, "dp_proven": dp.optimal is True, "astar_s": time.perf_counter() - t0,
                     "length": dp.length, "expanded": dp.expanded, "feasible": dp.feasible})
    return rows


def _pct(values, q: float) -> float:
    return float(np.percentile(values, q, method="higher")) if values else float("nan")


def summary(rows: list[dict]) -> dict:
    """Median, p90, p99, worst of DP-WA*'s and A*'s seconds, and how many DP-WA* proved."""
    out = {"proven": sum(r["dp_proven"] for r in rows), "n": len(rows)}
    for key, field in (("dp", "dp_s"), ("astar", "astar_s")):
        v = sorted(r[field] for r in rows)
        out[key] = {"median": float(np.median(v)), "p90": _pct(v, 90), "p99": _pct(v, 99), "worst": v[-1]}
    return out


def run_ref(ref: str, maps: dict, trips: dict, limits: dict) -> dict:
    """The same trips timed on revision `ref`'s planners (a worker process over its `common/`)."""
    with tempfile.TemporaryDirectory(prefix="planners_ref_") as tmp:
        tree = Path(tmp) / "tree"
        tree.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "common"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        job = {"maps": {}, "trips": trips, "limits": limits, "out": str(Path(tmp) / "rows.json")}
        for key, gmap in maps.items():
            job["maps"][key] = str(gmap.save(Path(tmp) / f"{key}.npz"))
        (Path(tmp) / "job.json").write_text(json.dumps(job))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tree), str(ROOT)]))
        subprocess.run([sys.executable, "-m", "benchmarks.trips", "--worker", str(Path(tmp) / "job.json")],
                       cwd=tmp, env=env, check=True)
        return json.loads(Path(job["out"]).read_text())


def _worker(job_path: str) -> None:
    """Time a job's trips with whichever `common` comes first on the path (the reference's)."""
    from common.gainmap import GainMap

    job = json.loads(Path(job_path).read_text())
    rows = {key: time_trips(GainMap.load(path), job["trips"][key], job["limits"][key])
            for key, path in job["maps"].items()}
    Path(job["out"]).write_text(json.dumps(rows))


def report_lines(results: dict, ref: str | None) -> tuple[list[str], list[tuple]]:
    """The markdown section and the target checks: per map, this tree's and `ref`'s distribution."""
    lines = ["## Random trips (issue 20 §5)", "",
             f"Pairs drawn uniformly over each map's largest connected part (seed {SEED}); G uniform between "
             "A*'s average gain and the best average gain of N-WA* over λ = "
             f"{', '.join(f'{v:g}' for v in NWA_LAMS)} m (a feasible lower bound on the largest feasible G: the "
             "band above it is not sampled).  DP-WA*'s budget per trip: "
             f"{', '.join(f'{k} {v:g} s' for k, v in LIMITS.items())}; a trip not proven within it counts at "
             "its budget.  Seconds per whole `plan` call, kernels warmed.", "",
             "| map | planners | trips | DP-WA* proven | DP-WA* median / p90 / p99 / worst s | "
             "A* median / p99 / worst s |", "|---|---|---|---|---|---|"]
    checks = []
    for key, r in results.items():
        for name, rows in (("this tree", r["rows"]), (f"ref {ref}", r.get("ref"))):
            if rows is None:
                continue
            s = summary(rows)
            d, a = s["dp"], s["astar"]
            lines.append(f"| {key} | {name} | {s['n']} | {s['proven']} | {d['median']:.3f} / {d['p90']:.3f} / "
                         f"{d['p99']:.3f} / {d['worst']:.3f} | {a['median']:.3f} / {a['p99']:.3f} / {a['worst']:.3f} |")
        s, goal = summary(r["rows"]), GOALS[key]
        d = s["dp"]
        if key == "lab":
            checks.append((f"lab trips: DP-WA* proven, median, worst", f"{s['proven']}/{s['n']}, {d['median']:.3f} s, "
                           f"{d['worst']:.3f} s", f"all, <= {goal['median']:g} s, <= {goal['worst']:g} s",
                           s["proven"] == s["n"] and d["median"] <= goal["median"] and d["worst"] <= goal["worst"]))
        else:
            checks.append((f"floor trips: DP-WA* proven, median, p99", f"{s['proven']}/{s['n']}, {d['median']:.3f} s, "
                           f"{d['p99']:.3f} s", f"all, <= {goal['median']:g} s, <= {goal['p99']:g} s",
                           s["proven"] == s["n"] and d["median"] <= goal["median"] and d["p99"] <= goal["p99"]))
            checks.append(("floor trips: A* median", f"{s['astar']['median']:.3f} s", f"<= {goal['astar']:g} s",
                           s["astar"]["median"] <= goal["astar"]))
    return lines + [""], checks


def run(maps: dict, n: int, ref: str | None = None) -> dict:
    """Draw n trips per map (a dict key -> GainMap), time them here and, with `ref`, on that revision."""
    trips = {key: draw(gmap, n) for key, gmap in maps.items()}
    results = {key: {"trips": trips[key], "rows": time_trips(gmap, trips[key], LIMITS[key])}
               for key, gmap in maps.items()}
    if ref:
        for key, rows in run_ref(ref, maps, trips, {k: LIMITS[k] for k in maps}).items():
            results[key]["ref"] = rows
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trips", type=int, default=200, help="pairs per map (default 200)")
    ap.add_argument("--maps", default="lab,floor", help="which maps (default lab,floor)")
    ap.add_argument("--ref", help="also time the same trips on this git revision's planners (e.g. HEAD)")
    ap.add_argument("--json", type=Path, help="also write every trip and its figures here")
    ap.add_argument("--out", type=Path, help="also write the table here, with the command and the load (markdown)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        _worker(args.worker)
        return 0
    from common.dtmap import default_gainmap

    maps = {key: default_gainmap(key) for key in args.maps.split(",")}
    load, started = os.getloadavg()[0], time.strftime("%Y-%m-%d %H:%M")
    results = run(maps, args.trips, args.ref)
    if args.json:
        args.json.write_text(json.dumps(results))
    lines, checks = report_lines(results, args.ref)
    text = "\n".join(lines + ["| check | measured | goal | met |", "|---|---|---|---|"]
                     + [f"| {a} | {b} | {c} | {'yes' if ok else 'NO'} |" for a, b, c, ok in checks])
    print(text)
    if args.out:
        command = " ".join(["python -m benchmarks.trips"] + (argv if argv is not None else sys.argv[1:]))
        args.out.write_text(f"# Random trips\n\n`{command}`, {started}; load average (1 min) at start / end: "
                            f"{load:.2f} / {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (other work shares "
                            f"this machine: compare within a run).\n\n{text}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
