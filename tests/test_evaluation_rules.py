"""§3, tables that cannot flatter: each rule of the evaluation's report, on real paths of the bundled lab map.

Every test here builds stored runs (tests/evaluation_runs.py) and checks what the report makes of them:
the numbers, and the printed rows."""

import argparse

import pytest

from common.evaluation.report import build_report, table1_rows, table2_rows
from common.scenarios import PAPER_SCENARIOS
from tests.evaluation_runs import (S, call, calls, classical, dp_result, gainmap, paths, planned, record,
                                   scott_result)

ALL = ["astar", "nwastar", "dpwastar", "scott", "scott-dpwastar"]


@pytest.fixture(scope="module")
def gmap():
    return gainmap()


@pytest.fixture(scope="module")
def p():
    return paths()


def report_of(gmap, records, methods=ALL, sites=("edge",)):
    return build_report(gmap, [S], classical() + records, list(methods), list(sites), PAPER_SCENARIOS.paper_times_s)


def entry(report, method, table="table1"):
    return next(t for t in report[table] if t["method"] == method and not t.get("reference"))


def printed(rows, label):
    return next(r for r in rows if r[1] == label)


# -- fallbacks, widenings, no path, complete: counted per row; a fallback's path is not the method's ----------------

def scott_dpwastar_runs(p):
    return [record("scott-dpwastar", dp_result(p["DP"]), run=0),                   # its own areas: the optimum
            record("scott-dpwastar", dp_result(p["NW"], widened=3.375), run=1),    # areas widened x3.375
            record("scott-dpwastar", dp_result(p["DP75"], fallback=True), run=2),  # fell back: full DP-WA*'s path
            record("scott-dpwastar", None, run=3, state="failed"),                 # no path at all
            record("scott-dpwastar", dp_result(p["A"], complete=False), run=4)]    # a subtask gave no answer


def test_rows_count_fallbacks_widenings_runs_without_a_path_and_complete_runs(gmap, p):
    report = report_of(gmap, scott_dpwastar_runs(p))
    t = entry(report, "scott-dpwastar")
    assert (t["runs"], t["fallbacks"], t["widened"], t["no_path"], t["complete"]) == (5, 1, [3.375], 1, 3)
    row = printed(table1_rows(report), "SCoTT-DP-WA*")
    header = ("runs", "no path", "complete", "fallbacks", "widened")
    from common.evaluation.tables import TABLE1_HEADER
    assert [row[TABLE1_HEADER.index(h)] for h in header] == ["5 (4 distinct paths)", "1", "3", "1", "1 (×3.375)"]
    t2 = entry(report, "scott-dpwastar", "table2")
    assert (t2["fallbacks"], t2["widened"], t2["no_path"], t2["complete"]) == (1, [3.375], 1, 3)


def test_a_fallback_path_never_stands_in_scott_dpwastar_row(gmap, p):
    report = report_of(gmap, scott_dpwastar_runs(p))
    t = entry(report, "scott-dpwastar")
    # the row's paths: runs 0 and 1 meet G (run 4's misses it); the fallback's DP-WA* path is not among them
    assert t["meets"] == 2 and t["length"][0] == pytest.approx((p["DP"]["length"] + p["NW"]["length"]) / 2, abs=1e-5)
    fell = t["fallback"]
    assert fell["runs"] == 1 and fell["meets"] == 1
    assert fell["length"] == (pytest.approx(p["DP75"]["length"], abs=1e-5), None)
    rows = table1_rows(report)
    assert printed(rows, "SCoTT-DP-WA*")[7] == "2/5"
    line = printed(rows, "SCoTT-DP-WA* fallback: full DP-WA*'s path")
    assert line[7] == "1/1" and line[9] == f"{p['DP75']['length']:.3f}"


def test_a_widened_run_is_no_success_of_the_model_areas(gmap, p):
    report = report_of(gmap, scott_dpwastar_runs(p))
    assert entry(report, "scott-dpwastar", "table2")["success_rate"] == pytest.approx(1 / 5)  # run 0 alone
    runs = {r["run"]: r for r in report["runs"] if r["method"] == "scott-dpwastar"}
    assert runs[1]["valid"] and runs[1]["meets"] and runs[1]["widened"] == 3.375
    assert [runs[k]["success"]["g_rounds"] for k in range(5)] == [True, False, False, False, False]


# -- means over the runs that meet G, with the count; the gain gap beside the length gap -----------------------------

def test_means_and_gaps_are_over_the_runs_that_meet_g_with_the_count(gmap, p):
    runs = [record("scott", scott_result(p[k]), run=n) for n, k in enumerate(("NW", "DP75", "A"))]
    report = report_of(gmap, runs)
    t = entry(report, "scott")
    dp = p["DP"]
    assert t["meets"] == 2 and t["runs"] == 3
    assert t["length"][0] == pytest.approx((p["NW"]["length"] + p["DP75"]["length"]) / 2, abs=1e-5)
    gains = [p[k]["avg_gain"] / dp["avg_gain"] - 1 for k in ("NW", "DP75")]
    lengths = [p[k]["length"] / dp["length"] - 1 for k in ("NW", "DP75")]
    assert t["gain_gap"][0] == pytest.approx(sum(gains) / 2, abs=1e-5)
    assert t["length_gap"][0] == pytest.approx(sum(lengths) / 2, abs=1e-5)
    row = printed(table1_rows(report), "SCoTT")
    assert row[7] == "2/3" and row[10].startswith(f"{100 * sum(gains) / 2:+.1f} %")
    # a method none of whose runs meets G shows its own numbers, marked: no mean stands for it
    assert printed(table1_rows(report), "A*")[8] == f"({p['A']['avg_gain']:.3f}: misses G)"


# -- success needs a complete pipeline, and is counted at each stage ----------------------------------------------

def test_success_needs_a_complete_pipeline_and_is_counted_at_each_stage(gmap, p):
    reasked = calls()[:1] + [call("coarse", round_=1)] + calls()[1:]
    g_round = calls() + [call("refine", area=1, label="G round")]
    adopted = [{"area": 1, "before": round(p["A"]["avg_gain"], 4), "after": 0.7, "adopted": True}]
    runs = [record("scott", scott_result(p["DP"]), run=0),                           # first answers
            record("scott", scott_result(p["DP"], the_calls=reasked), run=1),        # after a rule re-ask
            record("scott", scott_result(p["DP"], the_calls=g_round, g_rounds=adopted, pre_g=p["A"]["cells"]),
                   run=2),                                                          # after a G round
            record("scott", scott_result(p["DP"], the_calls=g_round, g_rounds=adopted), run=3),  # pre-G path unknown
            record("scott", scott_result(p["DP"], complete=False), run=4)]           # incomplete: no success
    report = report_of(gmap, runs)
    assert entry(report, "scott", "table2")["success_rate"] == pytest.approx(4 / 5)  # the incomplete run fails
    stages = [tuple(r["success"].values()) for r in report["runs"] if r["method"] == "scott"]
    assert stages == [(True, True, True), (False, True, True), (False, False, True), (False, False, True),
                      (False, False, False)]
    t = entry(report, "scott", "table2")
    assert t["success"] == {"first": 1, "reasked": 2, "g_rounds": 4} and t["complete"] == 4
    from common.evaluation.tables import TABLE2_HEADER
    row = table2_rows(report)[0]
    at = [TABLE2_HEADER.index(h) for h in ("success: first answer", "after rule re-asks", "after G rounds")]
    assert [row[k] for k in at] == ["1/5 (20 %)", "2/5 (40 %)", "4/5 (80 %)"]


# -- recomputed with the scenario's own start, goal and G, and the route from the stored repairs ---------------------

def test_runs_are_checked_against_the_scenario_not_the_result(gmap, p):
    lowered = {**scott_result(p["A"]), "threshold": 0.3}        # misses path1's G = 0.7, "meets" its own 0.3
    elsewhere = scott_result(planned("dpwastar", start=(S.start[0] + 0.11, S.start[1])))  # legal, wrong start
    report = report_of(gmap, [record("scott", lowered, run=0), record("scott", elsewhere, run=1)])
    rows = [r for r in report["runs"] if r["method"] == "scott"]
    assert [(r["valid"], r["meets"]) for r in rows] == [(True, False), (False, False)]
    assert entry(report, "scott")["meets"] == 0 and entry(report, "scott", "table2")["success_rate"] == 0


def test_the_model_route_is_recomputed_from_the_stored_repairs(gmap, p):
    moved = scott_result(p["DP"], claimed_route=True)
    moved["scott"]["repairs"]["moved"]["points"] = 2               # the service claims the model's route anyway
    detour = scott_result(p["DP"], claimed_route=True)
    detour["scott"]["repairs"]["detour_m"] = 0.4
    clean = scott_result(p["DP"], claimed_route=False)            # claims repaired; its repairs say otherwise
    report = report_of(gmap, [record("scott", r, run=k) for k, r in enumerate((moved, detour, clean))])
    rows = [r for r in report["runs"] if r["method"] == "scott"]
    assert [r["model_route"] for r in rows] == [False, False, True]
    assert [r["success"]["g_rounds"] for r in rows] == [False, False, True]
    assert entry(report, "scott", "table2")["model_route"] == 1


# -- runs vary: the evaluation samples, records temperature and seed; spread and repeats are shown -----------------

class FakeClient:
    def __init__(self):
        self.sent = []

    def use_vlm(self, site, order=None):
        pass

    def get_one(self, key):
        return {"active": "edge"}

    def submit(self, scene, start, goal, threshold, method, params=None, wait=True):
        self.sent.append(dict(params))
        return {"kind": "result", "state": "done", "job": "j", "result": {"method": method, "path": None}}


def test_the_evaluation_samples_each_scott_run_with_its_own_seed_and_records_both():
    import io

    from rich.console import Console

    from client import cli_eval
    sub = argparse.ArgumentParser().add_subparsers()
    cli_eval.register(sub)
    request, _ = cli_eval.request_of(sub.choices["eval"].parse_args(["--seed", "100", "--scott-param", "n_areas=2"]))
    assert request["temperature"] > 0  # by default
    client, console = FakeClient(), Console(file=io.StringIO())
    runs = [cli_eval._run(client, request, "lab", S, "scott", "edge", k, console) for k in range(3)]
    runs.append(cli_eval._run(client, request, "lab", S, "astar", None, 0, console))
    assert [(r.get("temperature"), r.get("seed")) for r in runs] == [(0.7, 100), (0.7, 101), (0.7, 102), (None, None)]
    assert client.sent == [{"n_areas": "2", "temperature": 0.7, "seed": 100 + k} for k in range(3)] + [{}]


def test_identical_runs_are_shown_as_one_path_and_spread_is_shown(gmap, p):
    same = [record("scott", scott_result(p["NW"], temperature=0.0), run=k, temperature=0.0, seed=-1)
            for k in range(3)]
    varied = [record("scott", scott_result(p[x]), run=k, site="cloud", seed=10 + k)
              for k, x in enumerate(("NW", "DP75"))]
    report = report_of(gmap, same + varied, sites=("edge", "cloud"))
    edge, cloud = report["table2"]
    assert (edge["identical"], edge["distinct_paths"], edge["sampled"]) == (True, 1, False)
    assert (cloud["identical"], cloud["distinct_paths"], cloud["sampled"]) == (False, 2, True)
    rows = table2_rows(report)
    assert rows[0][4] == "3 (all one path)" and rows[0][5] == "T 0, no seed (not sampled: runs may repeat)"
    assert rows[1][4] == "2 (2 distinct paths)" and rows[1][5] == "T 0.7, seeds 10–11"
    assert rows[0][16] == f"{p['NW']['length']:.3f} ± 0.000"  # three runs: their spread is shown, even when 0


# -- latency and tokens per subtask ------------------------------------------------------------------------------

def test_latency_and_tokens_are_reported_per_subtask(gmap, p):
    timed = [call("coarse", 5.0, 900, 100), call("focus", 7.0, 700, 80), call("refine", 7.5, 300, 40, area=0),
             call("refine", 7.5, 300, 40, area=1), call("refine", 2.0, 100, 10, area=1, label="G round")]
    slower = [dict(c, latency_s=2 * c["latency_s"]) for c in timed]
    report = report_of(gmap, [record("scott", scott_result(p["DP"], the_calls=c), run=k)
                              for k, c in enumerate((timed, slower))])
    u = report["subtasks"][0]["usage"]
    means = {k: u[k]["latency_s"][0] for k in ("coarse", "focus", "refine", "g_rounds", "total")}
    assert means == {"coarse": 7.5, "focus": 10.5, "refine": 22.5, "g_rounds": 3.0, "total": 43.5}
    assert u["coarse"]["tokens"] == (1000, 0.0) and u["total"]["tokens"][0] == 2570
    from common.evaluation.tables import subtask_rows
    assert subtask_rows(report)[0][5:] == ("7.50 ± 3.54 s, 1000 ± 0 tok", "10.50 ± 4.95 s, 780 ± 0 tok",
                                           "22.50 ± 10.61 s, 680 ± 0 tok", "3.00 ± 1.41 s, 110 ± 0 tok",
                                           "43.50 ± 20.51 s, 2570 ± 0 tok")


# -- the paper's names, its rows, reference sites ------------------------------------------------------------------

def test_tables_use_the_paper_method_names_and_show_the_paper_rows(gmap, p):
    report = report_of(gmap, [record("scott", scott_result(p["DP"])), record("scott-dpwastar", dp_result(p["DP"]))])
    rows = table1_rows(report)
    names = {r[1] for r in rows}
    assert {"A*", "N-WA*", "DP-WA*", "SCoTT", "SCoTT-DP-WA*"} <= names
    assert not {"astar", "nwastar", "dpwastar", "scott", "scott-dpwastar"} & ({c for r in rows for c in r} |
                                                                             {r[1] for r in table2_rows(report)})
    paper = [r for r in rows if r[1].startswith("paper: ")]
    assert [r[1] for r in paper] == [f"paper: {m}" for m in ("A*", "N-WA*", "DP-WA*", "SCoTT", "SCoTT-DP-WA*")]
    assert (paper[0][8], paper[0][9], paper[0][12]) == ("0.34", "7.43", "2.2 (per method)")
    assert (paper[2][9], paper[2][12]) == ("9.15", "76 (per method)")


def test_a_reference_site_is_never_shown_as_a_model(gmap, p):
    from common.evaluation.tables import model_label
    ref = record("scott", scott_result(p["DP"], model="reference-optimum-sigma0.3"), site="ref")
    own = record("scott", scott_result(p["A"]), site="edge")
    report = report_of(gmap, [ref, own], sites=("edge", "ref"))
    labels = [t["label"] for t in report["table1"] if t["method"] == "scott"]
    assert labels == ["SCoTT", "SCoTT — reference (not a model)"]
    assert entry(report, "scott")["meets"] == 0  # the model's row: the reference's optimum is not in it
    assert [model_label(t) for t in report["table2"]] == ["m", "reference (not a model): reference-optimum-sigma0.3"]
    from common.evaluation.figures import captions, path_label
    assert (path_label(ref), path_label(ref, short=True)) == ("SCoTT (reference, not a model)", "reference SCoTT")
    assert captions([ref, own]) == ["reference SCoTT: SCoTT on a reference site: a stand-in answering from "
                                    "DP-WA*'s optimum, not a model"]


def test_the_paper_table_ii_models_stand_as_reference_rows(gmap, p, monkeypatch):
    from common.evaluation import paper
    report = report_of(gmap, [record("scott", scott_result(p["DP"]))])
    assert len(table2_rows(report)) == 1  # none bundled: no row pretends to be the paper's
    monkeypatch.setattr(paper, "PAPER_TABLE2", ({"model": "a model of the paper", "avg_gain": 0.74, "length": 9.0},))
    rows = table2_rows(report)
    assert rows[-1][:4] == ("paper", "SCoTT", "—", "a model of the paper") and rows[-1][15:17] == ("0.74", "9.00")


# -- figures: the paper's names, a fallback labelled as the fallback -----------------------------------------------

def test_figures_name_paths_by_the_paper_and_label_the_fallback(gmap, p):
    from common.evaluation.figures import bar_series, captions, drawn_paths
    runs = classical() + [record("scott", scott_result(p["NW"])),
                          record("scott-dpwastar", dp_result(p["DP"], fallback=True))]
    drawn = drawn_paths(gmap, runs)  # the heatmap's legend: about 12 characters a name, spelled out below it
    assert [d["method"] for d in drawn] == ["A*", "N-WA*", "DP-WA*", "SCoTT", "fallback DP-WA*"]
    assert captions(runs) == ["fallback DP-WA*: SCoTT-DP-WA*'s focus areas admitted no feasible path; this is "
                              "full DP-WA*'s path, not the method's"]
    assert drawn[2]["path"][0] == pytest.approx(list(S.start), abs=0.06)  # drawn from the stored cells
    report = build_report(gmap, [S], runs, ALL, ["edge"])
    labels = [s["label"] for s in bar_series(report)]
    assert labels == ["A*", "N-WA*", "DP-WA*", "SCoTT", "SCoTT-DP-WA*", "SCoTT-DP-WA* fallback: full DP-WA*'s path"]
    series = {s["label"]: s for s in bar_series(report)}
    assert series["SCoTT-DP-WA*"]["length"] == {}  # its only run fell back: no bar of its own


# -- wall clearance: a drive that touched a wall is a failed drive, and its path no valid one ------------------------

def drive(collisions=0, gain=0.7, rms=0.005, reached=True, reason=""):
    return {"reached": reached, "reason": reason, "collision_count": collisions, "experienced_gain": gain,
            "tracking_error_rms": rms}


def test_a_drive_that_touched_a_wall_is_a_failed_drive_and_no_valid_path(gmap, p):
    from common.evaluation.tables import RUNS_HEADER, TABLE1_HEADER, runs_rows
    runs = [{**record("scott", scott_result(p["DP"]), run=0), "drive": drive(gain=0.71, rms=0.004)},
            {**record("scott", scott_result(p["DP"]), run=1), "drive": drive(collisions=2, gain=0.5, rms=0.03)},
            {**record("scott", scott_result(p["NW"]), run=2), "drive": drive(reached=False, reason="time_limit",
                                                                             gain=0.6, rms=0.01)}]
    report = report_of(gmap, runs)
    t = entry(report, "scott")
    assert (t["meets"], t["drives"], t["drives_failed"], t["collided"]) == (2, 3, 2, 1)
    assert t["experienced_gain"] == (0.71, None) and t["tracking_rms"] == (0.004, None)  # the drive that succeeded
    assert t["all_length"][0] == pytest.approx((p["DP"]["length"] + p["NW"]["length"]) / 2, abs=1e-6)
    t2 = entry(report, "scott", "table2")
    assert (t2["success"]["g_rounds"], t2["valid"]) == (2, 2)
    collided = report["runs"][len(classical()) + 1]
    assert (collided["valid"], collided["meets"], collided["legal"], collided["success"]["g_rounds"],
            collided["model_route"]) == (False, False, True, False, True)
    row = printed(table1_rows(report), "SCoTT")
    assert [row[TABLE1_HEADER.index(h)] for h in ("meets G", "drives failed", "robot gain", "tracking RMS (m)")] == \
        ["2/3", "2/3 (1 collision)", "0.710", "0.004"]
    assert [r[RUNS_HEADER.index("drive")] for r in runs_rows(report)][-3:] == \
        ["ok", "failed: collision (2 contacts)", "failed: not reached (time_limit)"]
    assert printed(table1_rows(report), "A*")[TABLE1_HEADER.index("drives failed")] == "—"  # not driven


def test_dpwastar_paths_that_touch_a_wall_are_no_optimum(gmap, p):
    runs = [r if r["method"] != "dpwastar" else {**r, "drive": drive(collisions=1)} for r in classical()]
    report = build_report(gmap, [S], runs + [record("scott", scott_result(p["DP"]))], ["dpwastar", "scott"], ["edge"])
    assert entry(report, "dpwastar")["meets"] == 0 and entry(report, "scott")["gain_gap"] == (None, None)
