"""The evaluation's tables come from the stored paths, recomputed on the map, never from what a service claimed."""

import json

import pytest

from common.dtmap import default_gainmap
from common.evaluation.report import build_report, mean_spread, run_row
from common.evaluation.runs import RunStore, run_key
from common.evaluation.write import write_report
from common.planners import PlanRequest, plan
from common.planners.base import path_metrics
from common.scenarios import PAPER_SCENARIOS
from tests.evaluation_runs import dp_result, record, scott_result

S = PAPER_SCENARIOS["path1"]


@pytest.fixture(scope="module")
def gmap():
    return default_gainmap("lab")


@pytest.fixture(scope="module")
def records(gmap):
    out = []
    for method in ("astar", "dpwastar"):
        r = plan(gmap, method, PlanRequest(S.start, S.goal, S.threshold)).to_dict()
        out.append({"key": run_key(S.name, method, None, 0), "scenario": S.name, "method": method, "site": None,
                    "run": 0, "state": "done", "result": r, "timing": {"total_s": r["time_s"]}})
    dp = out[1]["result"]
    for k, (gain, length) in enumerate([(1.0, 1.0), (0.0, 99.0)]):  # SCoTT runs whose claims are wrong
        claimed = {**scott_result(dp), "avg_gain": gain, "length": length}
        if k == 1:  # its stored repairs: a point moved out of an obstacle (whatever the flag claims)
            claimed["scott"]["repairs"]["moved"]["points"] = 1
        out.append(record("scott", claimed, run=k))
    return out


def test_every_number_is_recomputed_from_the_stored_path(gmap, records):
    report = build_report(gmap, [S], records, ["astar", "dpwastar", "scott"], ["edge"], PAPER_SCENARIOS.paper_times_s)
    rows = {t["method"]: t for t in report["table1"]}
    for r in records[:2]:
        m = path_metrics(gmap, [tuple(c) for c in r["result"]["cells"]])
        assert rows[r["method"]]["all_gain"][0] == pytest.approx(m["avg_gain"], abs=1e-6)
        assert rows[r["method"]]["all_length"][0] == pytest.approx(m["length"], abs=1e-6)
    assert rows["astar"]["meets"] == 0 and rows["astar"]["avg_gain"] == (None, None)  # A* misses G: no mean
    dp = rows["dpwastar"]
    assert dp["proven_optimal"] and dp["paper_length"] == 9.15 and dp["paper_time_s"] == 76
    # the scott runs claimed gain 1.0 and 0.0: the report shows what their paths really have
    assert rows["scott"]["avg_gain"] == (pytest.approx(dp["avg_gain"][0], abs=1e-6), pytest.approx(0, abs=1e-9))
    assert rows["scott"]["length_gap"][0] == pytest.approx(0, abs=1e-9)
    assert rows["scott"]["gain_gap"][0] == pytest.approx(0, abs=1e-9)
    # success counts only the model's own route: run 0 succeeds, run 1 (a point moved: repaired) does not
    assert rows["scott"]["success_rate"] == 0.5 and report["table2"][0]["meets"] == 2


def test_a_scott_dpwastar_run_that_fell_back_is_no_success(gmap, records):
    dp = records[1]
    for fallback, success in ((True, False), (False, True)):
        run = record("scott-dpwastar", dp_result(dp["result"], fallback=fallback))
        assert run_row(gmap, run, S)["success"]["g_rounds"] is success


def test_a_run_without_a_path_is_counted_not_averaged(gmap, records):
    failed = {**records[0], "method": "scott", "site": "edge", "run": 2, "state": "failed", "result": None}
    row = run_row(gmap, failed, S)
    assert (row["length"], row["valid"], row["success"]["g_rounds"]) == (None, False, False)
    report = build_report(gmap, [S], records + [failed], ["scott"], ["edge"])
    t = report["table1"][0]
    assert t["runs"] == 3 and t["errors"] == 1 and t["no_path"] == 1 and t["success_rate"] == pytest.approx(1 / 3)


def test_mean_spread_is_the_sample_standard_deviation():
    assert mean_spread([2.0, 4.0]) == (3.0, pytest.approx(2 ** 0.5))
    assert mean_spread([2.0]) == (2.0, None)  # one run has no spread (not a spread of 0)


def a_drive(gmap, cells) -> dict:
    """A stored drive that followed these cells exactly, touching one wall on the way."""
    from common.robot.result import DriveResult
    xy = [[float(v) for v in gmap.position(i, j)] for i, j in cells]
    return DriveResult("r1", True, "", "", len(xy) / 10, 1.0, 1.0, 0.0, [{"t": 0.5, "x": xy[5][0], "y": xy[5][1],
                       "with": "wall"}], 0.01, 0.02, 0.1, 9.0, 9.0, [[k / 10, x, y, 0.0] for k, (x, y) in enumerate(xy)],
                       [], [[k / 10, 0.7] for k in range(len(xy))], 0.7, 0.7, 0.7, 0.7, {}).to_dict()


def test_the_report_files_hold_the_tables_and_figures(gmap, records, tmp_path):
    store = RunStore(tmp_path)
    for r in records:
        store.save({**r, "drive": a_drive(gmap, r["result"]["cells"])} if r["method"] == "dpwastar" else r)
    report = write_report(tmp_path, gmap, PAPER_SCENARIOS, [S], ["astar", "dpwastar", "scott"], ["edge"],
                          store.load_all(), [{"details": {"site": "edge", "model": "m", "vision": False}}])
    back = json.loads((tmp_path / "report.json").read_text())
    assert back["table1"][0]["method"] == "astar" and len(back["runs"]) == len(records)
    md = (tmp_path / "report.md").read_text()
    assert "## Table I" in md and "## Table II" in md and "| path1 | DP-WA* | 1 |" in md
    assert "## Model calls per subtask" in md and "| path1 | paper: DP-WA* |" in md
    for f in report["figures"]:
        assert (tmp_path / f).stat().st_size > 5_000
    # every figure, the drive's too, with its vector versions beside it, each named in report.json and report.md
    assert report["figures"] == back["figures"] == [f"{name}.{kind}" for name in ("paths_path1", "drive_path1_dpwastar",
                                                                                  "bars") for kind in ("png", "pdf", "svg")]
    assert sorted(p.name for p in tmp_path.glob("*.*") if p.suffix != ".json" and p.name != "report.md") == \
        sorted(report["figures"])
    assert "![drive_path1_dpwastar.png](drive_path1_dpwastar.png)\n\nVector: [drive_path1_dpwastar.pdf]" \
           "(drive_path1_dpwastar.pdf), [drive_path1_dpwastar.svg](drive_path1_dpwastar.svg)" in md


def test_a_real_pipeline_result_feeds_the_report(gmap):
    """The contract with the pipeline: a run_scott result (a scripted model) is read as it is stored."""
    from types import SimpleNamespace

    from common.scott import run_scott
    from common.scott.calls import replay

    scot = {"strategy": "straight on", "reasoning": ["the direct route is short"]}
    ask = replay({**scot, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]},
                 {**scot, "areas": [{"x": -2.2, "y": -1.0, "explanation": "the middle"}]},
                 {**scot, "waypoints": [{"id": "p1", "explanation": "first"}]})
    short = SimpleNamespace(name="short", start=(-2.5, -1.0), goal=(-1.5, -1.0), threshold=0.1)
    result = run_scott(gmap, short.start, short.goal, short.threshold, ask, {"n_areas": 1, "max_rounds": 0})
    row = run_row(gmap, {"scenario": "short", "method": "scott", "run": 0, "state": "done", "result": result,
                         "temperature": 0.7, "seed": 3}, short)
    assert (row["valid"], row["meets"], row["complete"]) == (True, True, True)
    assert row["model_route"] is result["scott"]["model_route"] is True
    assert row["success"] == {"first": True, "reasked": True, "g_rounds": True}
    assert [row["usage"][k]["calls"] for k in ("coarse", "focus", "refine", "g_rounds", "total")] == [1, 1, 1, 0, 3]
    assert (row["temperature"], row["seed"]) == (0.7, 3)


def test_the_console_tables_fit_the_terminal_without_cutting_a_header(gmap, records):
    """At 120 columns rich cut Table I's 18 headers to 'scena…', 'optim…': the console prints each table in
    parts that fit, the key columns repeated, every header whole (wrapped between its words)."""
    import io

    from rich.console import Console

    from common.evaluation.tables import SUBTASK_HEADER, TABLE1_HEADER, TABLE2_HEADER
    from common.evaluation.write import NOTE, print_report

    report = build_report(gmap, [S], records, ["astar", "dpwastar", "scott"], ["edge"], PAPER_SCENARIOS.paper_times_s)
    report["meta"] = {"note": NOTE, "paper": ""}
    console = Console(width=120, file=io.StringIO())
    print_report(report, console)
    text = console.file.getvalue()
    assert "…" not in text
    table = [line.rstrip() for line in text.splitlines() if line and line[0] in "┏┃┡│└"]
    assert table and all(len(line) <= 120 and line[-1] in "┓┃┩│┘" for line in table)  # every part closes
    words = {w for line in table for w in line.replace("┃", " ").replace("│", " ").split()}
    assert {w for h in TABLE1_HEADER + TABLE2_HEADER + SUBTASK_HEADER for w in h.split()} <= words
    assert "Table I: every method, the paper's rows beside ours (1 of" in text  # in parts, each named
    assert sum(line.startswith("┃ scenario ┃ method") for line in text.splitlines()) >= 3  # keys in every part
