"""One stored run, recomputed: what its path really is, whether it is the model's own, and whether
it succeeded — from the stored cells, the stored repairs and the scenario, never from a service's claim.

A run is checked against its scenario's own start, goal and G (a result that planned from
elsewhere, or against a lower G, does not meet the scenario).  `model_route` is recomputed from
the stored repairs: no point moved or dropped, no A* detour, no loop cut, nothing unreachable,
and a legal path.  Success needs a complete pipeline (every subtask answered, no error) and is
counted at three stages (`stages`): on the model's first answers, after the rule re-asks, and
after the G rounds.  For SCoTT-DP-WA*, a run that fell back to full DP-WA* or whose focus areas
had to be widened is no success of the model's areas.

Wall clearance: a path the robot cannot drive without touching a wall is not a valid path.  A run
whose drive collided (`drive` "collision") is neither valid nor meets G — no success, out of every
mean of the paths — and is counted apart (`drive_outcome`); its path stays legal on the grid
(`legal`, what the model route is judged on).  A drive that did not reach the goal, or gave no
result, is a failed drive too (out of the robot's means) but says nothing against the path.
"""

from __future__ import annotations

import hashlib
import json

from common import methods
from common.planners.base import check_path, path_metrics

SCOTT_METHODS = methods.having("needs_vlm")  # the methods a VLM site takes part in
DRIVEN = methods.having("driven")  # the methods whose paths the robot drives
EXACT = methods.having("exact")  # the evaluation's optimum: proven shortest paths that meet G
FOCUSED = methods.having("focused")  # searches in SCoTT's focus areas: they report fallback and widening
SUBTASKS = ("coarse", "focus", "refine", "g_rounds")  # "refine" without the G rounds' calls
G_ROUND = "G round"
NO_METRICS = {"length": None, "avg_gain": None, "min_gain": None, "valid": False, "meets": False}


def title(method: str) -> str:
    """The paper's name of a method, from the one registry.

    >>> title("scott-dpwastar"), title("nwastar")
    ('SCoTT-DP-WA*', 'N-WA*')
    """
    try:
        return methods.method(method).title
    except Exception:  # a run of a method this version does not know: shown by its stored name
        return str(method)


def is_reference(model: str | None) -> bool:
    """A VLM site's stand-in that answers from DP-WA*'s optimum, not a model.

    >>> is_reference("reference-optimum-sigma0.3"), is_reference("smollm2-135m-instruct"), is_reference(None)
    (True, False, False)
    """
    return bool(model) and str(model).lower().startswith("reference")


def recompute(gmap, result: dict | None, scenario=None) -> dict:
    """Length, average and minimum gain and legality of a stored path, from its cells alone; with a
    `scenario` (anything with start, goal and threshold) against its own start, goal and G.

    >>> import numpy as np
    >>> from common.gainmap import GainMap
    >>> g = GainMap(1.0, (0.0, 0.0), np.array([[0.2, 0.2, 0.2], [0.9, 0.9, 0.9]]))
    >>> recompute(g, {"cells": [[0, 0], [1, 1], [2, 0]], "threshold": 0.4})
    {'length': 2.828427, 'avg_gain': 0.433333, 'min_gain': 0.2, 'valid': True, 'meets': True}
    >>> from types import SimpleNamespace
    >>> s = SimpleNamespace(start=(0.0, 0.0), goal=(2.0, 1.0), threshold=0.4)  # its goal is elsewhere
    >>> recompute(g, {"cells": [[0, 0], [1, 1], [2, 0]], "threshold": 0.1}, s)["valid"]
    False
    """
    cells = (result or {}).get("cells")
    if not cells:
        return dict(NO_METRICS)
    try:
        cells = [(int(c[0]), int(c[1])) for c in cells]
    except (TypeError, ValueError, IndexError):
        return dict(NO_METRICS)
    ny, nx = gmap.shape
    if not all(0 <= i < nx and 0 <= j < ny for i, j in cells):
        return dict(NO_METRICS)
    m = path_metrics(gmap, cells)
    if scenario is not None:
        start, goal = gmap.snap(*scenario.start, what="start"), gmap.snap(*scenario.goal, what="goal")
        G = float(scenario.threshold)
    else:
        start = goal = None
        G = float((result or {}).get("threshold", 0.0))
    valid = not check_path(gmap, cells, start, goal)
    return {"length": round(m["length"], 6), "avg_gain": round(m["avg_gain"], 6), "min_gain": round(m["min_gain"], 6),
            "valid": valid, "meets": valid and m["avg_gain"] >= G - 1e-9}


def model_route(scott: dict | None, valid: bool) -> bool:
    """Whether the path is the model's own route, from the stored repairs (not the service's flag):
    nothing beyond snapping changed it.  Missing repairs prove nothing, so they count as repaired.

    >>> rep = {"moved": {"points": 0}, "dropped": {"points": 0}, "detour_m": 0.0, "loops_removed": 0,
    ...        "unreachable": 0, "snapped": {"points": 4}}
    >>> model_route({"repairs": rep, "model_route": True}, True)
    True
    >>> model_route({"repairs": {**rep, "moved": {"points": 1}}, "model_route": True}, True)
    False
    >>> model_route({"model_route": True}, True), model_route({"repairs": rep}, False)
    (False, False)
    """
    rep = (scott or {}).get("repairs")
    if not valid or not isinstance(rep, dict):
        return False
    try:
        return (int((rep.get("moved") or {})["points"]) == 0 and int((rep.get("dropped") or {})["points"]) == 0
                and float(rep["detour_m"]) == 0 and int(rep["loops_removed"]) == 0 and int(rep["unreachable"]) == 0)
    except (KeyError, TypeError, ValueError):
        return False


def usage(calls: list[dict] | None) -> dict:
    """Latency (s), tokens in and out and calls per subtask, the G rounds' calls apart, and in total.

    >>> u = usage([{"subtask": "coarse", "latency_s": 5.0, "tokens_in": 900, "tokens_out": 100},
    ...            {"subtask": "refine", "label": "G round", "latency_s": 2.0, "tokens_in": 50, "tokens_out": 5}])
    >>> u["coarse"]["latency_s"], u["g_rounds"]["tokens_in"], u["total"]["calls"], u["focus"]["calls"]
    (5.0, 50, 2, 0)
    """
    out = {k: {"latency_s": 0.0, "tokens_in": 0, "tokens_out": 0, "calls": 0} for k in SUBTASKS + ("total",)}
    for c in calls or []:
        part = "g_rounds" if c.get("label") == G_ROUND else c.get("subtask")
        for key in ([part] if part in out else []) + ["total"]:
            u = out[key]
            u["latency_s"] = round(u["latency_s"] + float(c.get("latency_s") or 0.0), 4)
            u["tokens_in"] += int(c.get("tokens_in") or 0)
            u["tokens_out"] += int(c.get("tokens_out") or 0)
            u["calls"] += 1
    return out


def path_digest(result: dict | None) -> str | None:
    """A short digest of a stored path's cells: runs with the same digest drew the same path.

    >>> path_digest({"cells": [[0, 0], [1, 1]]}) == path_digest({"cells": [[0, 0], [1, 1]]}), path_digest({})
    (True, None)
    """
    cells = (result or {}).get("cells")
    return hashlib.sha1(json.dumps(cells).encode()).hexdigest()[:12] if cells else None


def stages(gmap, record: dict, scenario, metrics: dict) -> dict:
    """A SCoTT run's facts: complete, the recomputed model route, re-asks, G rounds, fallback and
    widening, and success at each stage (first answer, after rule re-asks, after G rounds).

    >>> from common.dtmap import default_gainmap
    >>> from common.planners import PlanRequest, plan
    >>> from common.scenarios import PAPER_SCENARIOS
    >>> g, s = default_gainmap("lab"), PAPER_SCENARIOS["path3"]
    >>> r = plan(g, "dpwastar", PlanRequest(s.start, s.goal, s.threshold)).to_dict()
    >>> run = {"method": "scott", "state": "done", "result": {**r, "scott": {"complete": False, "model_route": True}}}
    >>> facts = stages(g, run, s, recompute(g, r, s))
    >>> facts["complete"], facts["model_route"], facts["success"]  # incomplete, and no repairs stored: no success
    (False, False, {'first': False, 'reasked': False, 'g_rounds': False})
    """
    method, result = record["method"], record.get("result") or {}
    scott = result.get("scott") or {}
    calls = scott.get("calls") or []
    complete = (record.get("state") == "done" and scott.get("complete") is True and not scott.get("errors")
                and (method not in FOCUSED or result.get("focused") is not None))
    route = model_route(scott, metrics.get("legal", metrics["valid"]))
    reasks = sum(int(c.get("round") or 0) > 0 and c.get("label") != G_ROUND for c in calls)
    g_rounds = scott.get("g_rounds") or []
    adopted = sum(bool(g.get("adopted")) for g in g_rounds)
    out = {"complete": complete, "model_route": route, "reasks": reasks, "g_rounds": len(g_rounds),
           "g_adopted": adopted, "fallback": None, "widened": None}
    if method in FOCUSED:
        out["fallback"] = bool(result.get("fallback"))
        out["widened"] = result.get("widened")
        # the model's areas, as they were: no fallback, no widening, and a complete pipeline
        own = not out["fallback"] and out["widened"] is not None and float(out["widened"]) == 1.0
        final = bool(complete and own and metrics["valid"] and metrics["meets"])
        before_g = final
    else:
        final = bool(complete and route and metrics["valid"] and metrics["meets"])
        if adopted:  # the path before the adopted G rounds; unknown (no success) when not stored
            pre = scott.get("pre_g_cells", result.get("pre_g_cells"))
            m = recompute(gmap, {"cells": pre}, scenario) if pre else NO_METRICS
            before_g = bool(complete and route and m["valid"] and m["meets"])
        else:
            before_g = final
    out["success"] = {"first": bool(before_g and reasks == 0), "reasked": before_g, "g_rounds": final}
    return out


def focus_reduction(gmap, result: dict, scenario) -> float | None:
    """The share of the map's free waypoints that SCoTT-DP-WA*'s restricted search did not see,
    recomputed from the stored focus areas at the radius scale it used (start and goal included)."""
    from common.focus import FocusArea, focus_mask

    areas = ((result.get("scott") or {}).get("focus") or {}).get("areas") or []
    scale = result.get("widened")
    if not areas or scale is None or result.get("fallback"):
        return None
    mask = focus_mask(gmap, [FocusArea(float(a["center"][0]), float(a["center"][1]), float(scale) * float(a["radius"]))
                             for a in areas]) & gmap.free
    for p in (scenario.start, scenario.goal):
        i, j = gmap.snap(*p)
        mask[j, i] = True
    return round(1.0 - int(mask.sum()) / gmap.n_free, 4)


def sampling(record: dict) -> tuple[float | None, int | None]:
    """The temperature and seed a SCoTT run sampled with: what the evaluation sent (stored in the
    record), else what the result's parameters say.  Seed None = none (-1).

    >>> sampling({"temperature": 0.7, "seed": 3}), sampling({"result": {"scott": {"params": {"temperature": 0.0}}}})
    ((0.7, 3), (0.0, None))
    """
    params = ((record.get("result") or {}).get("scott") or {}).get("params") or {}
    t = record["temperature"] if "temperature" in record else params.get("temperature")
    seed = record["seed"] if "seed" in record else params.get("seed")
    return (None if t is None else float(t)), (None if seed is None or int(seed) < 0 else int(seed))


def drive_outcome(record: dict) -> str | None:
    """How a run's drive went: None (not driven), "ok", "collision" (it touched a wall or a box),
    "not reached (REASON)", or "no result" (the drive failed to run).

    >>> ok = {"reached": True, "collision_count": 0, "reason": ""}
    >>> drive_outcome({}), drive_outcome({"drive": ok}), drive_outcome({"drive": {**ok, "collision_count": 1}})
    (None, 'ok', 'collision')
    >>> drive_outcome({"drive": {**ok, "reached": False, "reason": "time_limit"}}), drive_outcome({"drive": None})
    ('not reached (time_limit)', 'no result')
    """
    if "drive" not in record:
        return None
    drive = record["drive"]
    if not drive:
        return "no result"
    if drive.get("collision_count"):
        return "collision"
    return "ok" if drive.get("reached") else f"not reached ({drive.get('reason') or '?'})"


def run_row(gmap, record: dict, scenario) -> dict:
    """One run's numbers as the report uses them, recomputed from its stored path against `scenario`.

    >>> from common.dtmap import default_gainmap
    >>> from common.planners import PlanRequest, plan
    >>> from common.scenarios import PAPER_SCENARIOS
    >>> g, s = default_gainmap("lab"), PAPER_SCENARIOS["path3"]
    >>> r = plan(g, "dpwastar", PlanRequest(s.start, s.goal, s.threshold)).to_dict()
    >>> row = run_row(g, {"scenario": "path3", "method": "dpwastar", "run": 0, "state": "done",
    ...                   "result": {**r, "avg_gain": 1.0}}, s)  # a claimed gain is not what the path has
    >>> row["title"], row["valid"], row["meets"], row["optimal"], round(row["avg_gain"], 3)
    ('DP-WA*', True, True, True, 0.6)
    """
    result = record.get("result") or {}
    method = record["method"]
    r = recompute(gmap, result, scenario)
    r["legal"], drive = r["valid"], drive_outcome(record)
    if drive == "collision":  # a path the robot cannot drive without touching a wall is not a valid path
        r.update(valid=False, meets=False)
    scott = result.get("scott") or {}
    lower = result.get("lower_bound")
    row = {"scenario": record["scenario"], "method": method, "title": title(method), "site": record.get("site"),
           "run": record["run"], "state": record.get("state"), "has_path": bool(result.get("cells")), **r,
           # without a path: the solver's word, "proven" (no path meets G: its reason is the proof) or "not_found"
           "infeasible": None if result.get("cells") else result.get("infeasible"),
           "path_digest": path_digest(result), "time_s": result.get("time_s"),
           # the whole method's time: SCoTT-DP-WA*'s model calls come on top of its restricted search
           "whole_s": None if result.get("time_s") is None else result["time_s"] + (result.get("scott_time_s") or 0.0),
           "total_s": (record.get("timing") or {}).get("total_s"),
           # proven optimal: the solver's proof, and its bound agrees with the stored path's length
           "optimal": bool(result.get("optimal") is True and lower is not None and r["length"] is not None
                           and r["length"] <= float(lower) + 1e-6) if method in EXACT else None}
    if method in SCOTT_METHODS:
        models = sorted({c["model"] for c in scott.get("calls") or [] if c.get("model")}) or \
            sorted(scott.get("models") or [])
        temperature, seed = sampling(record)
        row.update(stages(gmap, record, scenario, r), model=", ".join(models) or None,
                   reference=any(map(is_reference, models)), temperature=temperature, seed=seed,
                   usage=usage(scott.get("calls")))
    if method in FOCUSED:
        full = result.get("full_dpwastar") or {}
        row.update(reduction=focus_reduction(gmap, result, scenario), full_time_s=full.get("time_s"))
    row["drive"] = drive
    if record.get("drive"):
        d = record["drive"]
        row.update(drive_reached=d["reached"], experienced_gain=d["experienced_gain"],
                   tracking_rms=d["tracking_error_rms"], collisions=d["collision_count"])
    return row
