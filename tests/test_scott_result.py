"""SCoTT's typed result (common/scott/report.py): `to_dict()` gives the keys the dict results had before
the type (recorded from run_scott and the planner's runs with a scripted model), the planner edits it
with dataclasses.replace, and a planner-side method runs by its spec's `runner`, checked at start-up."""

import dataclasses
import types

import pytest

from common import methods, schemas
from common.dtmap import default_gainmap
from common.planners import PlanRequest, PlanResult, plan
from common.scott import ScottDPWAStarResult, ScottResult, plan_scott, run_scott
from common.scott.calls import replay
from common.scott.report import PLAN_FIELDS
from services.planner import runs as runs_module
from services.planner.runs import Runs

START, GOAL, G = (-2.5, -1.0), (-1.5, -1.0), 0.1
SCOT = {"strategy": "straight on", "reasoning": ["the direct route is short"]}
ANSWERS = ({**SCOT, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]},
           {**SCOT, "areas": [{"x": -2.2, "y": -1.0, "explanation": "the middle"}]},
           {**SCOT, "waypoints": [{"id": "p1", "explanation": "first"}]})
NO_AREAS = (ANSWERS[0], {**SCOT, "areas": []})
PARAMS = {"n_areas": 1, "max_rounds": 0}

# the keys of the dict results before the type, in their order
PLAN = ["method", "path", "cells", "length", "avg_gain", "min_gain", "feasible", "optimal", "lower_bound", "time_s",
        "expanded", "reason", "search_space", "threshold", "infeasible"]
SCOTT = PLAN + ["scott"]
PLANNER_SCOTT = SCOTT + ["map_version", "map_source", "vlm"]
DP_ANSWER = ["v", "kind"] + PLAN + ["map_version", "map_source", "solver"]
DP_TAIL = ["scott", "vlm", "fallback", "widened", "scott_time_s", "focused", "full_dpwastar"]
DP_FOCUSED = DP_ANSWER + ["optimal_in_focus"] + DP_TAIL
DP_FALLBACK = DP_ANSWER + DP_TAIL
DP_STUB = ["path", "cells", "feasible", "search_space", "method", "scott", "vlm", "fallback", "widened", "scott_time_s",
           "focused", "full_dpwastar", "reason", "infeasible"]


@pytest.fixture(scope="module")
def lab():
    return default_gainmap("lab")


def test_the_result_mirrors_plan_result_and_is_frozen(lab):
    assert [f.name for f in dataclasses.fields(PlanResult)] == PLAN == list(PLAN_FIELDS)
    assert [f.name for f in dataclasses.fields(ScottResult)][:len(PLAN)] == PLAN
    r = plan_scott(lab, START, GOAL, G, replay(*ANSWERS), PARAMS)
    assert isinstance(r, ScottResult) and r.method == "scott" and r.feasible
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.reason = "edited by key"
    placed = dataclasses.replace(r, map_version=lab.version, map_source=lab.source, vlm={"sites": ["edge"]})
    assert list(placed.to_dict()) == PLANNER_SCOTT and placed.to_dict()["map_source"] == lab.source


@pytest.mark.parametrize("until, answers", [("path", ANSWERS), ("focus", ANSWERS[:2])])
def test_run_scott_is_the_typed_result_as_the_dict_it_was(lab, until, answers):
    d = run_scott(lab, START, GOAL, G, replay(*answers), PARAMS, until=until)
    assert list(d) == SCOTT
    typed = plan_scott(lab, START, GOAL, G, replay(*answers), PARAMS, until=until).to_dict()
    assert list(typed) == SCOTT and typed["path"] == d["path"] and typed["scott"]["coarse"] == d["scott"]["coarse"]
    assert all(isinstance(c, list) for c in d["cells"])


# -- the planner's runs, with a scripted model and a local solve ------------------------------------------
class Ask:
    """The planner's SiteAsk with a scripted model and one site."""

    def __init__(self, answers):
        self.ask = replay(*answers)

    def first_site(self):
        return "edge"

    def __call__(self, *a, **k):
        return self.ask(*a, **k)

    def report(self):
        return {"sites": ["edge"], "failovers": [], "order": ["edge", "cloud"]}


def runs(monkeypatch, lab, answers=ANSWERS, focused_feasible=True) -> Runs:
    monkeypatch.setattr(runs_module, "SiteAsk", lambda *a: Ask(answers))
    planner = types.SimpleNamespace(maps=types.SimpleNamespace(get=lambda v: lab), sites=None,
                                    svc=types.SimpleNamespace(session=None, scene="lab"),
                                    args=types.SimpleNamespace(vlm_timeout=5.0))
    r = Runs(planner)

    def solve(ctx, msg, *progress):  # a solver's answer (A*'s path: the keys, not the search, are under test)
        _, req, _ = schemas.plan_request_from_msg(msg)
        answer = dict(schemas.plan_result_msg(plan(lab, "astar", PlanRequest(req.start, req.goal, req.threshold,
                                                                               focus=req.focus)), lab, "s1"),
                      method="dpwastar", optimal=True)
        if req.focus and not focused_feasible:
            answer["feasible"] = False
        return answer, "s1", 0.01

    r.solve = solve
    return r


def ctx():
    return types.SimpleNamespace(id="j1", progress=lambda *a: None, should_stop=lambda: False, emit=lambda *a: None)


def request(lab, method, **params):
    return {"method": method, "start": list(START), "goal": list(GOAL), "threshold": G, "map_version": lab.version,
            "params": {"text_mode": "text", **PARAMS, **params}}


def test_the_planners_scott_job_result_keeps_its_keys(monkeypatch, lab):
    body = runs(monkeypatch, lab).run(ctx(), request(lab, "scott"))
    assert list(body) == ["result", "message"] and body["message"] == "SCoTT via edge: meets G"
    assert list(body["result"]) == PLANNER_SCOTT and body["result"]["map_version"] == lab.version
    assert body["result"]["vlm"]["sites"] == ["edge"]


@pytest.mark.parametrize("case, kw, params, keys", [
    ("focused", {}, {}, DP_FOCUSED),
    ("focused, no comparison", {}, {"compare": False}, DP_FOCUSED),
    ("fallback", {"focused_feasible": False}, {}, DP_FALLBACK),
    ("infeasible, no fallback", {"focused_feasible": False}, {"fallback": False}, DP_FOCUSED),
    ("no areas, fallback", {"answers": NO_AREAS}, {}, DP_FALLBACK),
])
def test_the_planners_scott_dpwastar_result_keeps_its_keys(monkeypatch, lab, case, kw, params, keys):
    body = runs(monkeypatch, lab, **kw).run(ctx(), request(lab, "scott-dpwastar", **params))
    r = body["result"]
    assert list(body) == ["result", "message", "timing"] and list(r) == keys, case
    assert r["method"] == "scott-dpwastar" and r["v"] == schemas.V and r["solver"] == "s1"
    assert r["fallback"] == ("fallback" in case and "no fallback" not in case)
    if keys is DP_FOCUSED:
        assert r["optimal_in_focus"] is True
        assert r["optimal"] == (None if "no comparison" in case else r["feasible"])
    assert r["full_dpwastar"] is None if "no comparison" in case else r["full_dpwastar"]["feasible"]


def test_no_areas_and_no_fallback_is_the_stub_it_was(monkeypatch, lab):
    body = runs(monkeypatch, lab, answers=NO_AREAS).run(ctx(), request(lab, "scott-dpwastar", fallback=False,
                                                                        compare=False))
    r = body["result"]
    assert sorted(r) == sorted(DP_STUB) and r["reason"] == "SCoTT gave no focus areas"
    assert r["path"] is None and r["feasible"] is False and r["widened"] is None and r["focused"] is None


def test_the_typed_dpwastar_result_is_edited_by_replace():
    scott = ScottResult(method="scott", path=None, cells=None, length=None, avg_gain=None, min_gain=None,
                        feasible=False, optimal=None, lower_bound=None, time_s=1.5, expanded=0, reason="",
                        search_space={"nodes": 3, "total": 9, "reduction": 0.6667}, threshold=0.5,
                        infeasible="not_found", scott={},
                        vlm={"sites": []})
    r = ScottDPWAStarResult.on(None, scott, fallback=False, scott_time_s=scott.time_s)
    assert r.method == "scott-dpwastar" and r.search_space == scott.search_space and r.threshold == 0.5
    assert dataclasses.replace(r, reason="why").to_dict()["reason"] == "why"
    assert "v" not in r.to_dict() and "optimal_in_focus" not in r.to_dict()


# -- dispatch by the spec's runner ----------------------------------------------------------------------
def test_a_planner_side_method_runs_by_its_runner(monkeypatch):
    r = Runs(types.SimpleNamespace())
    ran = []
    monkeypatch.setattr(r, "run_scott_dpwastar", lambda ctx, req: ran.append(req["method"]) or {"result": {}})
    r.run(ctx(), {"method": "scott-dpwastar"})
    assert ran == ["scott-dpwastar"] and methods.method("scott-dpwastar").runner == "run_scott_dpwastar"


def test_a_runner_that_is_no_runs_method_fails_at_start_naming_it(monkeypatch):
    spec = dataclasses.replace(methods.method("scott"), name="scott-beam", runner="run_scott_beam")
    monkeypatch.setattr(methods, "METHODS", methods.METHODS + (spec,))
    with pytest.raises(SystemExit, match="scott-beam.*run_scott_beam"):
        Runs(types.SimpleNamespace())
