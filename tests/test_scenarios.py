"""The scenarios file: the paper's three scenarios as published, path2's choice on the lab map,
the loader's checks, and the one-figure rendering."""

import dataclasses
import doctest
import json
from pathlib import Path

import cv2
import pytest

from common import scenarios
from common.dtmap import default_gainmap
from common.errors import InputError
from common.planners import PlanRequest, plan
from common.scenarios import PAPER_SCENARIOS, load_scenarios, render_scenarios_figure
from common.scenes import load_scene

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

# the paper: name, title, start, goal, G, (A* length, gain), (DP-WA* length, gain); path2's points are ours
PAPER = [("path1", "across the room", (-2.5, -1.0), (2.5, 4.5), 0.7, (7.43, 0.34), (9.15, 0.75)),
         ("path2", "wall to wall", (0.4, -1.7), (3.2, 4.2), 0.4, (7.07, 0.06), (10.21, 0.43)),
         ("path3", "extreme case", (1.5, -1.0), (-1.5, -1.0), 0.6, (2.90, 0.10), (9.63, 0.69))]


def test_the_shipped_file_holds_the_papers_scenarios():
    got = [(s.name, s.title, s.start, s.goal, s.threshold,
            (s.paper["astar"].length_m, s.paper["astar"].avg_gain),
            (s.paper["dpwastar"].length_m, s.paper["dpwastar"].avg_gain)) for s in PAPER_SCENARIOS]
    assert got == PAPER
    assert dict(PAPER_SCENARIOS.paper_times_s) == {"astar": 2.2, "nwastar": 4.3, "dpwastar": 76, "scott": 56,
                                                   "scott-dpwastar": 30}
    assert PAPER_SCENARIOS.scene == "lab" and "path2" in PAPER_SCENARIOS.notes
    assert PAPER_SCENARIOS[1] is PAPER_SCENARIOS["path2"] and len(PAPER_SCENARIOS) == 3


def test_records_are_frozen_like_the_old_cases():
    s = PAPER_SCENARIOS[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.threshold = 0.1
    with pytest.raises(TypeError):
        s.paper["astar"] = None
    assert {s, s} == {s} and PlanRequest(s.start, s.goal, s.threshold).start == (-2.5, -1.0)


def test_every_point_is_free_on_the_lab_map():
    assert PAPER_SCENARIOS.check_on(default_gainmap("lab")) is PAPER_SCENARIOS


def test_path2_is_wall_to_adjacent_wall_through_low_gain_around_a_table():
    s, gmap = PAPER_SCENARIOS["path2"], default_gainmap("lab")
    assert s.start[1] - (-2.0) == pytest.approx(0.3) and 3.5 - s.goal[0] == pytest.approx(0.3)  # south, east wall
    shortest = plan(gmap, "astar", PlanRequest(s.start, s.goal, s.threshold))
    assert (round(shortest.length, 3), round(shortest.avg_gain, 3), shortest.feasible) == (7.015, 0.191, False)
    table = next(b for b in load_scene("lab").obstacles if b.name == "table-2")
    xs = [x for x, y in shortest.path if table.min[1] <= y <= table.max[1]]
    assert min(xs) > table.max[0]                    # it passes the table on its east side
    best = plan(gmap, "dpwastar", PlanRequest(s.start, s.goal, s.threshold, params={"time_limit": 20}))
    assert (round(best.length, 3), round(best.avg_gain, 3), best.optimal) == (9.806, 0.4, True)


def test_a_users_own_file(tmp_path):
    own = load_scenarios(EXAMPLES / "scenarios.json")
    assert own.path == EXAMPLES / "scenarios.json" and len(own) >= 1
    assert own.check_on(default_gainmap(own.scene))
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"scenarios": [{"name": "a", "start": [0, 0], "goal": [1, 1], "threshold": 0.5}]}))
    (s,) = load_scenarios(path)
    assert (s.name, s.title, s.start, s.goal, s.threshold, dict(s.paper), s.note) == \
        ("a", "", (0.0, 0.0), (1.0, 1.0), 0.5, {}, "")


GOOD = {"name": "a", "start": [0, 0], "goal": [1, 1], "threshold": 0.5}


@pytest.mark.parametrize("data, words", [
    ([GOOD], "non-empty list 'scenarios'"),
    ({"scenarios": []}, "non-empty list 'scenarios'"),
    ({"scenarios": [GOOD], "scene": ""}, "'scene' must be a name"),
    ({"scenarios": [GOOD], "senarios": []}, "unknown field(s) 'senarios'"),
    ({"scenarios": [GOOD], "paper_times_s": {"astar": "fast"}}, "'paper_times_s'"),
    ({"scenarios": [GOOD, GOOD]}, "unique (a repeats)"),
    ({"scenarios": ["a"]}, "scenario 1 must be an object"),
    ({"scenarios": [dict(GOOD, name="a b")]}, "'name' must be"),
    ({"scenarios": [dict(GOOD, treshold=0.4)]}, "scenario 1 ('a'): unknown field(s) 'treshold'"),
    ({"scenarios": [{"name": "a", "start": [0, 0], "goal": [1, 1]}]}, "missing 'threshold'"),
    ({"scenarios": [dict(GOOD, threshold=1.4)]}, "'threshold' (G) must be a number in [0, 1], got 1.4"),
    ({"scenarios": [dict(GOOD, threshold=True)]}, "'threshold' (G)"),
    ({"scenarios": [dict(GOOD, start=[0, "x"])]}, "'start' must be [x, y] in metres"),
    ({"scenarios": [dict(GOOD, goal=[0, 1, 2])]}, "'goal' must be [x, y]"),
    ({"scenarios": [dict(GOOD, title=3)]}, "'title' and 'note' must be text"),
    ({"scenarios": [dict(GOOD, paper={"astar": {"length": 7}})]}, "paper 'astar' must be"),
    ({"scenarios": [dict(GOOD, paper={"astar": {"avg_gain": 3}})]}, "avg_gain in [0, 1]"),
])
def test_a_bad_file_is_an_input_error_naming_the_problem(tmp_path, data, words):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError) as e:
        load_scenarios(path)
    assert e.value.code == "bad_scenarios" and words in e.value.message and str(path) in e.value.message


def test_missing_or_malformed_files(tmp_path):
    (tmp_path / "x.json").write_text("{nope")
    for path, words in ((tmp_path / "missing.json", "cannot read scenarios file"), (tmp_path / "x.json", "not valid JSON")):
        with pytest.raises(InputError) as e:
            load_scenarios(path)
        assert e.value.code == "bad_scenarios" and words in e.value.message


def test_unknown_names_and_points_off_the_map(tmp_path):
    with pytest.raises(InputError) as e:
        PAPER_SCENARIOS["path9"]
    assert e.value.code == "unknown_scenario" and "path1, path2, path3" in e.value.message
    path = tmp_path / "off.json"
    path.write_text(json.dumps({"scenarios": [dict(GOOD, name="far", goal=[9, 9])]}))
    with pytest.raises(InputError) as e:
        load_scenarios(path).check_on(default_gainmap("lab"))
    assert e.value.code == "off_map" and e.value.message.startswith("scenario 'far': goal (9, 9) is off the map")


def test_one_figure_with_every_scenario_in_a_grid(tmp_path):
    gmap = default_gainmap("lab")
    rows = [(s, [plan(gmap, "astar", PlanRequest(s.start, s.goal, s.threshold))]) for s in PAPER_SCENARIOS]
    out = tmp_path / "out" / "cases.png"
    assert render_scenarios_figure(gmap, rows, out, width=400) == out
    img = cv2.imread(str(out))
    assert img.shape[1] == 2 * 400 and img.shape[0] > 2 * 400  # 2 x 2: three maps and the legend
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == ["cases.png"]   # the file named, nothing else
    with pytest.raises(InputError):
        render_scenarios_figure(gmap, [], tmp_path / "empty.png")


def test_docstring_examples():
    assert doctest.testmod(scenarios).failed == 0
