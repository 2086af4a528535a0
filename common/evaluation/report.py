"""The paper's evaluation tables, computed from stored runs (never from what a service claimed).

A run is one plan of one scenario by one method (on one VLM site for SCoTT methods), and for
DP-WA* and SCoTT paths also the robot's drive of it.  Every number is recomputed from the stored
path cells on the map against the scenario's own start, goal and G (`recompute.run_row`).

Table I (the paper's): per scenario and method (the paper's names), how many runs, how many
distinct paths, how many had no path (and how many of those the solver proved infeasible),
finished every subtask, fell back or were widened (and by how much); average gain, length and the
gain and length gaps to DP-WA*'s optimum as means with their spread over the runs that meet G (with
the count); time; the robot's drives: how many failed (a collision, the goal not reached) and its
experienced gain and tracking error over the drives that succeeded.  A run whose drive touched a wall
has no valid path (`recompute`: wall clearance): it meets no G and stands in no mean of the paths.
SCoTT-DP-WA*'s runs that fell back
to full DP-WA* are summarised apart (`fallback`): full DP-WA*'s path is not the method's.  Runs on
a reference site (a stand-in answering from DP-WA*'s optimum) are rows of their own, never a
model's.  The paper's own rows stand per scenario beside ours (`paper`).
Table II (the paper's): SCoTT per VLM site and model: success on the first answer, after the rule
re-asks and after the G rounds (each needing a complete pipeline), the sampling (temperature,
seeds).  `subtasks`: latency and tokens per subtask (coarse, focus, refine, G rounds, total).

>>> mean_spread([1.0, 2.0, 3.0])
(2.0, 1.0)
>>> mean_spread([]), mean_spread([5.0])
((None, None), (5.0, None))
"""

from __future__ import annotations

import statistics

from common.evaluation.paper import paper_rows
from common.evaluation.recompute import (EXACT, SCOTT_METHODS, SUBTASKS, is_reference, model_route,  # noqa: F401
                                         recompute, run_row, title)


def mean_spread(values) -> tuple[float | None, float | None]:
    """Mean and sample standard deviation (None for one value: one run has no spread; None, None for none)."""
    v = [float(x) for x in values if x is not None]
    if not v:
        return None, None
    return statistics.fmean(v), (statistics.stdev(v) if len(v) > 1 else None)


def _gap(value, best):
    return None if value is None or not best else value / best - 1.0


def paths_summary(rows: list[dict], optimum: dict | None) -> dict:
    """Path numbers of a set of runs: counts, means with spread over the runs that meet G, gaps to
    DP-WA*'s optimum ({"length", "avg_gain"}), and all runs with a path for what misses G."""
    meeting = [r for r in rows if r["valid"] and r["meets"]]
    drivable = [r for r in rows if r.get("drive") != "collision"]  # a path that hit a wall: in no mean
    driven = [r for r in rows if r.get("drive") is not None]
    out = {"n": len(rows), "valid": sum(bool(r["valid"]) for r in rows), "meets": len(meeting),
           "avg_gain": mean_spread(r["avg_gain"] for r in meeting), "length": mean_spread(r["length"] for r in meeting),
           "all_gain": mean_spread(r["avg_gain"] for r in drivable),
           "all_length": mean_spread(r["length"] for r in drivable),
           "drives": len(driven), "drives_failed": sum(r["drive"] != "ok" for r in driven),
           "collided": sum(r["drive"] == "collision" for r in driven)}
    opt = optimum or {}
    for key, name in (("gain_gap", "avg_gain"), ("length_gap", "length")):
        out[key] = mean_spread(_gap(r[name], opt.get(name)) for r in meeting) if optimum else (None, None)
    for name in ("time_s", "whole_s", "reduction", "full_time_s"):
        out[name] = mean_spread(r.get(name) for r in rows)
    for name in ("experienced_gain", "tracking_rms"):  # the robot's numbers: over the drives that succeeded
        out[name] = mean_spread(r.get(name) for r in driven if r["drive"] == "ok")
    t, tf = out["time_s"][0], out["full_time_s"][0]
    out["time_saving"] = None if t is None or not tf else 1.0 - t / tf
    out["proven_optimal"] = all(r.get("optimal") is True for r in rows) if rows else None
    return out


def summary(rows: list[dict], optimum: dict | None) -> dict:
    """A row of Table I or II: counts over every run, path numbers over the method's own runs (a
    SCoTT-DP-WA* run that fell back is summarised apart, under `fallback`)."""
    n = len(rows)
    digests = {r["path_digest"] for r in rows if r["path_digest"]}
    own, fell = [r for r in rows if not r.get("fallback")], [r for r in rows if r.get("fallback")]
    out = {"runs": n, "errors": sum(r["state"] != "done" for r in rows),
           "no_path": sum(not r["has_path"] for r in rows), "distinct_paths": len(digests),
           "no_path_proven": sum(not r["has_path"] and r["infeasible"] == "proven" for r in rows),
           "identical": n > 1 and len(digests) <= 1, **paths_summary(own, optimum),
           "fallback": {"runs": len(fell), **paths_summary(fell, optimum)} if fell else None}
    scott = [r for r in rows if r["method"] in SCOTT_METHODS]
    if scott:
        seeds = [r["seed"] for r in scott]
        out.update(complete=sum(r["complete"] for r in scott), fallbacks=len(fell),
                   widened=sorted(float(r["widened"]) for r in scott if r["widened"] not in (None, 1, 1.0)),
                   success={k: sum(r["success"][k] for r in scott) for k in ("first", "reasked", "g_rounds")},
                   reasks=sum(r["reasks"] for r in scott), g_rounds=sum(r["g_rounds"] for r in scott),
                   model_route=sum(r["model_route"] for r in scott),
                   temperatures=sorted({r["temperature"] for r in scott if r["temperature"] is not None}),
                   seeds=seeds,
                   # sampled: every run at a temperature above 0 with a seed of its own
                   sampled=all((r["temperature"] or 0) > 0 for r in scott)
                   and None not in seeds and len(set(seeds)) == len(seeds),
                   usage={k: {"latency_s": mean_spread(r["usage"][k]["latency_s"] for r in scott),
                              "tokens": mean_spread(r["usage"][k]["tokens_in"] + r["usage"][k]["tokens_out"]
                                                    for r in scott),
                              "calls": mean_spread(r["usage"][k]["calls"] for r in scott)}
                          for k in SUBTASKS + ("total",)})
        out["success_rate"] = out["success"]["g_rounds"] / n if n else None
    return out


def _optimum(rows: list[dict]) -> dict | None:
    """DP-WA*'s optimum of a scenario: its shortest stored path that is legal and meets G."""
    dp = [r for r in rows if r["method"] in EXACT and r["valid"] and r["meets"]]
    best = min(dp, key=lambda r: r["length"], default=None)
    return None if best is None else {"length": best["length"], "avg_gain": best["avg_gain"]}


def label(method: str, reference: bool = False) -> str:
    """A row's name: the paper's method name; a reference site's runs say they are not a model's.

    >>> label("scott"), label("scott-dpwastar", reference=True)
    ('SCoTT', 'SCoTT-DP-WA* — reference (not a model)')
    """
    return f"{title(method)} — reference (not a model)" if reference else title(method)


def build_report(gmap, scenarios, records: list[dict], methods: list[str], sites: list[str],
                 paper_times_s: dict | None = None) -> dict:
    """Table I, Table II and the per-subtask table from the stored runs of `scenarios` (each run
    checked against its own scenario), with the paper's rows per scenario (its per-method times in
    `paper_times_s`).

    >>> from common.dtmap import default_gainmap
    >>> from common.planners import PlanRequest, plan
    >>> from common.scenarios import PAPER_SCENARIOS
    >>> g, s = default_gainmap("lab"), PAPER_SCENARIOS["path3"]
    >>> r = plan(g, "dpwastar", PlanRequest(s.start, s.goal, s.threshold)).to_dict()
    >>> report = build_report(g, [s], [{"scenario": "path3", "method": "dpwastar", "run": 0, "state": "done",
    ...                                 "result": r}], ["dpwastar"], [], PAPER_SCENARIOS.paper_times_s)
    >>> t = report["table1"][0]
    >>> t["label"], t["runs"], t["meets"], t["proven_optimal"], [p["title"] for p in report["paper"]][:2]
    ('DP-WA*', 1, 1, True, ['A*', 'N-WA*'])
    """
    by_name = {s.name: s for s in scenarios}
    rows = [run_row(gmap, r, by_name[r["scenario"]]) for r in records if r["scenario"] in by_name]
    table1, table2, subtasks, paper = [], [], [], []
    for s in scenarios:
        mine = [r for r in rows if r["scenario"] == s.name]
        optimum = _optimum(mine)
        for m in methods:
            sel = [r for r in mine if r["method"] == m]
            p = s.paper.get(m)
            for reference in (False, True):
                part = [r for r in sel if bool(r.get("reference")) is reference]
                if part:
                    table1.append({"scenario": s.name, "method": m, "title": title(m), "label": label(m, reference),
                                   "reference": reference, **summary(part, None if m in EXACT else optimum),
                                   "paper_length": p.length_m if p else None, "paper_gain": p.avg_gain if p else None,
                                   "paper_time_s": (paper_times_s or {}).get(m)})
            if m not in SCOTT_METHODS:
                continue
            for site in sites:
                by_site = [r for r in sel if r["site"] == site]
                if by_site:
                    models = sorted({x for r in by_site if r["model"] for x in r["model"].split(", ")})
                    reference = any(r.get("reference") for r in by_site)
                    entry = {"scenario": s.name, "method": m, "title": title(m), "site": site,
                             "model": ", ".join(models), "reference": reference, **summary(by_site, optimum)}
                    table2.append(entry)
                    subtasks.append({k: entry[k] for k in ("scenario", "method", "title", "site", "model", "reference",
                                                           "runs", "usage")})
        paper += paper_rows(s, paper_times_s or {})
    return {"runs": rows, "table1": table1, "table2": table2, "subtasks": subtasks, "paper": paper}


# the printed tables, with the report they print (as before the tables moved to their own module)
from common.evaluation.tables import markdown_table, table1_rows, table2_rows  # noqa: E402,F401
