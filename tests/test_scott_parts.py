"""SCoTT's parts without the pipeline: parameters, schemas and answer checks, the text grid,
prompt templates, grounding, and every doctest of common/scott."""

import importlib
import json
import math
import pkgutil

import numpy as np
import pytest

import common.scott
from common.dtmap import default_gainmap
from common.errors import InputError, InternalError
from common.planners import PlanRequest, plan
from common.planners.base import check_path
from common.scott import prompts
from common.scott.answers import (Answer, arrays, check, coarse_schema, content_of, focus_schema, refine_schema,
                                  request_schema)
from common.gainmap import GainMap
from common.scott.grounding import connect, grid_distance, grid_line, ground, path_length, remove_loops, route
from common.scott.params import ScottParams
from common.scott.textgrid import BLOCKED, text_grid


@pytest.fixture(scope="module")
def lab():
    return default_gainmap("lab")


def test_every_public_function_has_an_example():
    for m in pkgutil.iter_modules(common.scott.__path__):
        module = importlib.import_module(f"common.scott.{m.name}")
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__ or not callable(obj):
                continue
            members = [(k, f) for k, f in vars(obj).items() if not k.startswith("_") and callable(f)] \
                if isinstance(obj, type) else [("", obj)]
            for k, f in members:
                assert ">>>" in (f.__doc__ or ""), f"{module.__name__}.{name}{'.' + k if k else ''} has no example"


# -- parameters ---------------------------------------------------------------------------------------
def test_params_defaults_and_ranges():
    p = ScottParams()
    assert (p.n_areas, p.max_distance, p.max_rounds, p.text_mode, p.template) == (6, 0.6, 2, "auto", "v1")
    for bad in ({"n_areas": 0}, {"n_areas": 13}, {"n_areas": 2.5}, {"max_rounds": 6}, {"max_distance": 0},
                {"text_mode": "braille"}, {"temperature": float("nan")}, {"max_tokens_refine": True},
                {"template": "../v1"}, {"nonsense": 1}, {"n_areas": "six"}):
        with pytest.raises(InputError) as e:
            ScottParams.from_dict(bad)
        assert e.value.code == "bad_param"
    assert ScottParams.from_dict({"n_areas": "7", "max_distance": "0.8"}).n_areas == 7


# -- schemas and answers ------------------------------------------------------------------------------
def _strings_and_numbers(schema):
    if schema.get("type") in ("string", "number", "integer"):
        yield schema
    for sub in list(schema.get("properties", {}).values()) + ([schema["items"]] if "items" in schema else []):
        yield from _strings_and_numbers(sub)


@pytest.mark.parametrize("schema", [coarse_schema((-3.52, 3.52, -2.05, 5.55), 10), focus_schema((0, 1, 0, 1), 6),
                                    refine_schema([f"p{k}" for k in range(1, 40)], 16),
                                    request_schema(["door", "window"], ["scott", "astar"])])
def test_schemas_are_bounded(schema):
    for a in arrays(schema):
        assert 1 <= a["minItems"] <= a["maxItems"]
    for leaf in _strings_and_numbers(schema):
        if leaf["type"] == "string":
            assert "enum" in leaf or leaf["maxLength"] <= 600
        else:
            assert "minimum" in leaf and "maximum" in leaf


def test_schemas_compile_to_llama_grammars(lab):
    """llama.cpp's grammar parser nests one level per character of a bounded string (at most 256)."""
    grammar = pytest.importorskip("llama_cpp.llama_grammar")
    for schema in (coarse_schema(lab.extent, 30), focus_schema(lab.extent, 12),
                   refine_schema([f"p{k}" for k in range(1, 201)], 40),
                   request_schema(["door", "access point"], ["scott"])):
        assert all(leaf.get("maxLength", 0) < 256 for leaf in _strings_and_numbers(schema))
        grammar.LlamaGrammar.from_string(grammar.json_schema_to_gbnf(json.dumps(schema)), verbose=False)


def test_schema_bounds_follow_the_map(lab):
    s = coarse_schema(lab.extent, 10)["properties"]["waypoints"]
    x, y = s["items"]["properties"]["x"], s["items"]["properties"]["y"]
    assert (x["minimum"], x["maximum"], y["minimum"], y["maximum"]) == (-3.52, 3.52, -2.045, 5.545)
    assert refine_schema(["p1", "p2"], 16)["properties"]["waypoints"]["maxItems"] == 2


def test_check_names_each_problem():
    s = coarse_schema((-1, 1, -1, 1), 2)
    bad = {"strategy": 3, "waypoints": [{"x": float("nan"), "y": 0, "explanation": ""}, {"x": 0, "y": 0}, 7]}
    assert check(bad, s) == ["reasoning is missing", "strategy must be a string", "waypoints has 3 items, more than 2",
                             "waypoints[0].x = nan is not a finite number", "waypoints[1].explanation is missing",
                             "waypoints[2] must be an object"]


@pytest.mark.parametrize("answer, problem", [
    (Answer(None, raw=""), "the answer was empty"),
    (Answer(None, raw="I think we should go north."), "not a JSON object"),
    (Answer(None, raw='{"strategy": "north", "waypoints": [{"x": 1'), "not complete JSON"),
    (Answer(["x"], raw='["x"]'), "must be a JSON object, not list"),
])
def test_content_of_names_garbage(answer, problem):
    obj, why = content_of(answer)
    assert obj is None and problem in why


def test_content_of_reads_raw_json_and_nan():
    obj, why = content_of(Answer(None, raw='```json\n{"x": NaN}\n```'))
    assert why == "" and math.isnan(obj["x"])


# -- text grid ----------------------------------------------------------------------------------------
def test_text_grid_of_the_lab(lab):
    t = text_grid(lab, 0.5)
    assert (t.columns, t.rows, t.cell, t.x0, t.y0) == (14, 15, 0.5, -3.5, -2.0)
    assert "one character per 0.5 m x 0.5 m cell" in t.text
    lines = t.text.splitlines()
    assert lines[1].split()[2:4] == ["-3.25", "-2.75"] and lines[2].startswith("y=5.25: ")
    assert [line.split(": ")[1].replace(" ", "") for line in lines[2:]] == list(t.chars)
    # every character recomputed from the waypoints it covers
    r = lab.resolution
    ny, nx = lab.shape
    xs, ys = lab.origin[0] + np.arange(nx) * r, lab.origin[1] + np.arange(ny) * r
    for row in range(t.rows):
        for col in range(t.columns):
            x0, y0 = t.x0 + col * 0.5, t.y0 + (t.rows - 1 - row) * 0.5
            rows = (ys >= y0 - 1e-9) & (ys < y0 + 0.5 - 1e-9)
            cols = (xs >= x0 - 1e-9) & (xs < x0 + 0.5 - 1e-9)
            block = lab.level[np.ix_(rows, cols)]
            want = "#" if (block < 0).mean() >= BLOCKED else str(min(9, int(block[block >= 0].mean() + 1e-9)))
            assert t.chars[row][col] == want
    assert t.char_at(-0.3, 0.0) == "#"        # the table south of the cupboards
    assert t.char_at(-3.2, 5.2) == "9"        # next to the access point
    assert sum(line.count("#") for line in t.chars) >= 20
    with pytest.raises(InputError):
        text_grid(lab, 0.05)


def test_coarser_text_grid(lab):
    t = text_grid(lab, 1.0)
    assert (t.columns, t.rows, t.x0, t.y0) == (8, 8, -4.0, -2.0) and "one character per 1 m x 1 m cell" in t.text


# -- templates ----------------------------------------------------------------------------------------
def test_templates_are_files_with_the_papers_blocks():
    t = prompts.load_templates("v1")
    assert t.version == "v1" and len(t.digest) == 12
    for name in ("coarse", "focus", "refine", "ask"):
        text = (prompts.ROOT / "v1" / f"{name}.md").read_text()
        assert t.texts[name] == text
        for block in ("## Task", "## Workflow", "## Reasoning strategy", "## Constraints", "## Output format"):
            assert block in text, (name, block)


def test_a_template_with_an_unknown_placeholder_is_named(tmp_path, monkeypatch):
    for p in (prompts.ROOT / "v1").iterdir():
        (tmp_path / "v9").mkdir(exist_ok=True)
        (tmp_path / "v9" / p.name).write_text(p.read_text())
    (tmp_path / "v9" / "system.md").write_text("Hello $nobody")
    monkeypatch.setattr(prompts, "ROOT", tmp_path)
    with pytest.raises(InternalError, match=r"v9/system.md uses \$nobody"):
        prompts.load_templates("v9").render("system")
    with pytest.raises(InputError, match="unknown prompt template version 'v3'"):
        prompts.load_templates("v3")


# -- grounding ----------------------------------------------------------------------------------------
def test_ground_snaps_moves_and_drops(lab):
    ok = ground(lab, -2.5, -1.0)
    px, py = lab.position(*ok.cell)
    assert ok.status == "ok" and ok.moved_m == pytest.approx(math.hypot(px + 2.5, py + 1.0))
    assert ok.moved_m <= lab.resolution / math.sqrt(2)
    inside = ground(lab, -0.3, 0.0)
    jj, ii = np.nonzero(lab.free)
    d = np.hypot(*(lab.position(ii, jj) - [-0.3, 0.0]).T)
    assert inside.status == "moved" and inside.moved_m == pytest.approx(d.min())
    assert lab.free[inside.cell[1], inside.cell[0]] and "lies in an obstacle" in inside.problem
    assert ground(lab, 4.0, 0.0).status == "off_map" and ground(lab, None, 0.0).status == "not_finite"


def test_connect_is_straight_when_free_and_astar_around_obstacles(lab):
    a, b = lab.snap(-1.5, -1.0), lab.snap(1.5, -1.0)
    cells, kind = connect(lab, a, b)
    assert kind == "line" and path_length(lab, cells) == pytest.approx(grid_distance(lab, a, b))
    for a, b in ((lab.snap(-1.0, -0.5), lab.snap(0.8, 0.3)), ((18, 17), (32, 17))):   # across a table
        cells, kind = connect(lab, a, b)
        assert not check_path(lab, cells, a, b)
        shortest = plan(lab, "astar", PlanRequest(tuple(lab.position(*a)), tuple(lab.position(*b)), 0.0))
        assert path_length(lab, cells) == pytest.approx(shortest.length)   # a shortest join ...
        assert (kind == "astar") == (path_length(lab, cells) > grid_distance(lab, a, b) + 1e-6)  # longer: a detour
    assert kind == "astar"
    # ... and of the equally short ones, the one with the most gain
    a, b = lab.snap(-2.5, -1.0), lab.snap(-1.5, 0.0)
    cells, _ = connect(lab, a, b)
    straight = grid_line(lab, a, b)
    assert path_length(lab, cells) == pytest.approx(path_length(lab, straight))
    assert sum(lab.level[j, i] for i, j in cells) >= sum(lab.level[j, i] for i, j in straight)


def test_route_accounts_filler_detour_and_loops(lab):
    a, b, c = lab.snap(-1.0, -0.5), lab.snap(0.8, 0.3), lab.snap(0.8, -1.2)
    rt = route(lab, [a, b, c])
    assert not check_path(lab, rt.cells, a, c)
    ab, _ = connect(lab, a, b)
    bc, _ = connect(lab, b, c)
    assert rt.filler_segments == 2
    assert rt.detour_m == pytest.approx(path_length(lab, ab) - grid_distance(lab, a, b))
    joined = ab + bc[1:]
    assert rt.filler_m == pytest.approx(path_length(lab, joined))
    assert rt.loop_m == pytest.approx(path_length(lab, joined) - path_length(lab, rt.cells))
    assert (rt.loops == 0) == (len(set(joined)) == len(joined))
    # out along a row and back: the way back passes beside the way out (a sidestep, assembly), no loop
    spur = route(lab, [(9, 9), (14, 9), (10, 9), (9, 12)])
    assert spur.loops == 0 and spur.sidestep_m > 0 and spur.detour_m == 0 and spur.skipped == 0
    assert len(set(spur.cells)) == len(spur.cells) and not check_path(lab, spur.cells, (9, 9), (9, 12))
    # into a dead end one waypoint wide and back: no simple join exists, the revisit is cut (a repair)
    lane = GainMap(1.0, (0.0, 0.0), np.array([[np.nan] * 6, [0.5] * 6, [np.nan] * 5 + [0.5]]))
    dead = route(lane, [(0, 1), (4, 1), (1, 1), (5, 2)])
    assert dead.loops >= 1 and dead.loop_m > 0 and dead.repairs()["loops_removed"] == dead.loops
    assert len(set(dead.cells)) == len(dead.cells) and not check_path(lane, dead.cells, (0, 1), (5, 2))


def test_remove_loops_keeps_a_legal_chain():
    cells, loops, cut = remove_loops([(0, 0), (1, 0), (2, 0), (2, 1), (1, 0), (0, 1), (0, 0), (1, 1)])
    assert cells == [(0, 0), (1, 1)] and loops == 2


def test_progress_names_each_subtask_and_area_in_order(lab):
    """Before each model call the run says which subtask and area it is on, and how far it is (issue 23)."""
    from common.scott import plan_scott, replay

    scot = {"strategy": "straight on", "reasoning": ["the direct route is short"]}
    ask = replay({**scot, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]},
                 {**scot, "areas": [{"x": -2.2, "y": -1.0, "explanation": "a"}, {"x": -1.7, "y": -1.0,
                                                                                 "explanation": "b"}]},
                 {**scot, "waypoints": [{"id": "p1", "explanation": "first"}]},
                 {**scot, "waypoints": [{"id": "p1", "explanation": "first"}]})
    seen = []
    plan_scott(lab, (-2.5, -1.0), (-1.5, -1.0), 0.1, ask, {"n_areas": 2, "max_rounds": 0},
               progress=lambda *p: seen.append(p))
    assert [(s, m) for s, _, m in seen[:4]] == [
        ("coarse", "subtask 1 of 3 (coarse): the coarse path, up to 24 waypoints"),
        ("focus", "subtask 2 of 3 (focus): 2 focus areas along the coarse path"),
        ("refine", "subtask 3 of 3 (refine): area 1 of 2"), ("refine", "subtask 3 of 3 (refine): area 2 of 2")]
    fractions = [f for _, f, _ in seen]
    assert fractions == sorted(fractions) and 0 <= fractions[0] and fractions[-1] < 1
    focus_only = []
    plan_scott(lab, (-2.5, -1.0), (-1.5, -1.0), 0.1,
               replay({**scot, "waypoints": [{"x": -2.0, "y": -1.0, "explanation": "on the way"}]}, {**scot, "areas": [{"x": -2.2, "y": -1.0, "explanation": "a"}]}),
               {"n_areas": 1, "max_rounds": 0}, until="focus", progress=lambda *p: focus_only.append(p))
    assert [m for _, _, m in focus_only] == ["subtask 1 of 2 (coarse): the coarse path, up to 24 waypoints",
                                             "subtask 2 of 2 (focus): 1 focus area along the coarse path"]
