"""`scott-dt solve` and `scott-dt cases` as a user runs them: a real subprocess."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from common.gainmap import GainMap


def scott(*args):
    return subprocess.run([sys.executable, "-m", "client.cli", *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    gain = np.full((3, 7), 0.1)
    gain[2, :] = 1.0
    gain[1, 1:6] = np.nan
    path = tmp_path_factory.mktemp("maps") / "corridor.json"
    GainMap(1.0, (-3.0, -1.0), gain).save(path)
    return path


def test_solve_json_prints_one_object_with_every_documented_field(corridor):
    out = scott("solve", "--map", str(corridor), "--start", "-3,-1", "--goal", "3,-1", "--gain", "0.5",
                "--method", "dpwastar", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    for key in ("path", "length", "avg_gain", "min_gain", "feasible", "optimal", "lower_bound", "time_s",
                "expanded", "reason"):
        assert key in res
    assert res["feasible"] and res["optimal"] and res["avg_gain"] >= 0.5
    assert res["path"][0] == [-3.0, -1.0] and res["path"][-1] == [3.0, -1.0]
    assert res["length"] == pytest.approx(10.0)  # up 2, along the good row, down 2: no corner cutting


def test_no_feasible_path_is_an_answer_not_an_error(corridor):
    out = scott("solve", "--map", str(corridor), "--start", "-3,-1", "--goal", "3,-1", "--gain", "0.95", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert res["path"] is None and res["feasible"] is False and res["reason"]


def test_readable_summary(corridor):
    out = scott("solve", "--map", str(corridor), "--start", "-3,-1", "--goal", "3,-1", "--gain", "0.5")
    assert out.returncode == 0
    assert "optimal: yes (proven)" in out.stdout and "average gain" in out.stdout


@pytest.mark.parametrize("args, needle", [
    (["--start", "9,9", "--goal", "3,-1", "--gain", "0.5"], "off the map"),
    (["--start", "-2,0", "--goal", "3,-1", "--gain", "0.5"], "obstacle"),
    (["--start", "-3,-1", "--goal", "3,-1", "--gain", "1.5"], "[0, 1]"),
    (["--start", "-3,-1", "--goal", "3,-1", "--gain", "0.5", "--method", "rrt"], "invalid choice"),
    (["--start", "x,y", "--goal", "3,-1", "--gain", "0.5"], "must be X,Y in metres"),
    (["--start", "-3,-1", "--goal", "3,-1", "--gain-db", "-60"], "no dB normalization"),
])
def test_bad_input_exits_2_with_one_line(corridor, args, needle):
    out = scott("solve", "--map", str(corridor), *args)
    assert out.returncode == 2
    assert needle in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_missing_or_malformed_map_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2")
    for path in (tmp_path / "none.json", bad):
        out = scott("solve", "--map", str(path), "--start", "0,0", "--goal", "1,1", "--gain", "0.5")
        assert out.returncode == 2 and "Traceback" not in out.stderr and str(path) in out.stderr


def test_focus_file_restricts_the_search(corridor, tmp_path):
    focus = tmp_path / "focus.json"
    discs = [((-3, 0), 1), ((-1.5, 1), 1.6), ((1.5, 1), 1.6), ((3, 0), 1)]  # along the good row only
    focus.write_text(json.dumps({"areas": [{"center": c, "radius": r} for c, r in discs]}))
    out = scott("solve", "--map", str(corridor), "--start", "-3,-1", "--goal", "3,-1", "--gain", "0.5",
                "--focus", str(focus), "--json")
    res = json.loads(out.stdout)
    assert res["search_space"] == {"nodes": 11, "total": 16, "reduction": round(1 - 11 / 16, 4)}
    assert res["feasible"] and res["optimal"]


def test_cases_on_the_bundled_lab_map():
    out = scott("cases", "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert [r["scenario"] for r in rows] == ["path1", "path2", "path3"]
    for row in rows:
        by = {r["method"]: r for r in row["results"]}
        dp, astar = by["dpwastar"], by["astar"]
        assert dp["feasible"] and dp["optimal"]
        assert dp["length"] >= astar["length"] - 1e-9  # the constrained optimum is never shorter
        if by["nwastar"]["feasible"]:
            assert dp["length"] <= by["nwastar"]["length"] + 1e-9  # and never longer than a feasible path


def test_a_long_solve_prints_what_it_does_every_second_or_two():
    """Issue 23: `solve` on a query that runs its whole budget (the lab's path3 start and goal at G = 0.85: no
    path within 3 s) used to be silent until "no path"; DP-WA*'s heartbeat now prints its labels settled, its
    lower bound and its incumbent on stderr, a line every second or two after the first second."""
    out = scott("solve", "--start", "1.5,-1.0", "--goal", "-1.5,-1.0", "--gain", "0.85", "--time-limit", "3")
    assert out.returncode == 0, out.stderr
    assert "no path found (not proven that none exists)" in out.stdout
    beats = [line for line in out.stderr.splitlines() if "labels settled" in line or "states settled" in line]
    assert beats and all(line.startswith("dpwastar (time limit 3 s): ") for line in beats)
    assert all(re.search(r"; lower bound \d+\.\d{3} m, no incumbent yet \(\d s\)$", line) for line in beats)
