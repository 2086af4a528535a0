"""Property-based fuzzing of every message decoder and selector parser in common/schemas (and the
robot's navigate checks): >= 1,000 generated cases each, derandomized, no example database.  The
property: a valid value or InputError, never another exception.

Cases start from a valid message or parameter set and mutate it (drop, replace, add fields with
hostile values: huge and non-finite numbers, wrong types, long or control-character strings,
crafted arrays), so they reach deep into each decoder instead of failing at the first check."""

import math
import os

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from common import schemas
from common.dtmap import default_gainmap
from common.errors import InputError

FUZZ = settings(max_examples=int(os.environ.get("SCOTT_DT_FUZZ_EXAMPLES", 1000)), deadline=None, derandomize=True,
                database=None, suppress_health_check=list(HealthCheck))

NUMBERS = st.one_of(st.integers(-3, 3), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([2**63, -2**63 - 1, 2**64, 10**30, 1e308, -1e308, 5e-324, 0.5, 1e6]))
TEXTS = st.one_of(st.text(max_size=12), st.sampled_from(["", "-0", "x" * 70_000, "a\nb\rc", "edge", "cloud", "lab",
                                                        "dpwastar", "nwastar", "astar", "scott", "1e308", "nan",
                                                        "a/b", "**", "$*", "@x", "gainmap", "<U25000000", "O"]))
LEAVES = st.one_of(st.none(), st.booleans(), NUMBERS, TEXTS, st.binary(max_size=16))
VALUES = st.recursive(LEAVES, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(TEXTS, inner, max_size=5),
                      max_leaves=20)
ARRAY_MSGS = st.fixed_dictionaries({"dtype": st.sampled_from(["<f8", "<f4", "<i8", "|u1", "|b1", "<U25000000", "|O",
                                                              "V8", "<c16", "S5", "<M8[s]", "f8", "bogus"]) | VALUES,
                                    "shape": st.lists(st.integers(-2, 10**7), max_size=4) | VALUES,
                                    "data": st.binary(max_size=64) | st.lists(NUMBERS | st.none(), max_size=8)
                                    | VALUES})


def _mutated(valid: dict, extra_values=st.nothing()):
    """A valid message with some fields dropped, replaced or added."""
    keys = sorted(valid)
    edit = st.tuples(st.sampled_from(["drop", "set", "add"]), st.sampled_from(keys), TEXTS,
                     VALUES | extra_values)
    return st.lists(edit, max_size=4).map(lambda edits: edited(valid, edits))


def edited(valid: dict, edits) -> dict:
    """`valid` with each (op, key, new key, value) edit applied: drop a field, set it, or add one."""
    out = dict(valid)
    for op, key, new_key, value in edits:
        if op == "drop":
            out.pop(key, None)
        else:
            out[key if op == "set" else new_key] = value
    return out


def _input_error_or_value(fn, *args):
    try:
        value = fn(*args)
    except InputError as e:
        assert e.code and isinstance(e.message, str)
        event(f"refused: {e.code}")
        return None
    event("accepted")
    return value


@pytest.fixture(scope="module")
def lab_msg():
    return msgpack.unpackb(schemas.encode(schemas.gainmap_msg(default_gainmap("lab"))), raw=False)


# -- bytes ----------------------------------------------------------------------------------------------
DEEP = [b"\x91" * 100_000 + b"\xc0", b"[" * 100_000, b"\x81\xa1a" * 50_000 + b"\xc0",
        msgpack.packb({"v": 1, "kind": "gainmap", "gain": {"dtype": "<U25000000", "shape": [4], "data": b"x"}})]


def _packed(value) -> bytes:
    try:
        return msgpack.packb(value, use_bin_type=True)
    except OverflowError:  # an integer msgpack cannot hold: nobody can send it
        return b"\xc1"


@FUZZ
@given(payload=st.one_of(st.binary(max_size=256), st.sampled_from(DEEP),
                         VALUES.map(lambda v: _packed({"v": 1, "kind": "x", "body": v})), VALUES.map(_packed)),
       encoding=st.sampled_from([schemas.MSGPACK, schemas.JSON, None, "text/plain", "application/json;charset=utf-8"]))
def test_fuzz_decode_bytes(payload, encoding):
    msg = _input_error_or_value(schemas.decode, payload, encoding)
    assert msg is None or isinstance(msg, dict)


# -- messages -----------------------------------------------------------------------------------------
@FUZZ
@given(data=st.data())
def test_fuzz_gainmap_from_msg(lab_msg, data):
    small = {**lab_msg, "gain": {**lab_msg["gain"]}}
    msg = data.draw(_mutated(small, ARRAY_MSGS))
    if data.draw(st.booleans()):
        msg[data.draw(st.sampled_from(["gain", "gain_db"]))] = data.draw(ARRAY_MSGS)
    gmap = _input_error_or_value(schemas.gainmap_from_msg, msg)
    assert gmap is None or gmap.version == msg["version"]


PLAN_REQUEST = {"v": 1, "kind": "plan_request", "method": "dpwastar", "start": [-2.5, -1.0], "goal": [2.5, 4.5],
                "threshold": 0.5, "focus": [{"center": [0.0, 1.0], "radius": 1.0}], "params": {},
                "map_version": "abc", "job": "j1"}


@FUZZ
@given(msg=_mutated(PLAN_REQUEST, st.lists(st.fixed_dictionaries({"center": st.lists(NUMBERS, max_size=3),
                                                                  "radius": NUMBERS}), max_size=3)))
def test_fuzz_plan_request_from_msg(msg):
    out = _input_error_or_value(schemas.plan_request_from_msg, msg)
    if out is not None:
        method, request, version = out
        assert all(math.isfinite(v) for v in (*request.start, *request.goal, request.threshold))


MOVE = st.fixed_dictionaries({"index": NUMBERS | VALUES, "x": NUMBERS, "y": NUMBERS}, optional={"z": NUMBERS | VALUES})


@FUZZ
@given(msg=_mutated({"v": 1, "kind": "scene_update", "access_points": [{"index": 0, "x": 1.0, "y": 2.0}]},
                    st.lists(MOVE, max_size=4)))
def test_fuzz_scene_update_moves(msg):
    moves = _input_error_or_value(schemas.scene_update_moves, msg)
    for index, x, y, z in moves or ():
        assert isinstance(index, int) and math.isfinite(x) and math.isfinite(y) and (z is None or math.isfinite(z))


@FUZZ
@given(msg=_mutated({"v": 1, "kind": "vlm_config", "active": "edge", "order": ["edge", "cloud"]},
                    st.lists(TEXTS | VALUES, max_size=20)))
def test_fuzz_vlm_config_from_msg(msg):
    config = _input_error_or_value(schemas.vlm_config_from_msg, msg)
    if config is not None:
        assert all(isinstance(s, str) and s.isprintable() and "/" not in s and s not in ("-0", "")
                   for s in config["order"])


CHAT = schemas.chat_request([{"role": "user", "content": [{"type": "text", "text": "hi"},
                                                          {"type": "image_url", "image_url": {"url": "data:image/png;base64,AA=="}}]}],
                            {"type": "object"})


@FUZZ
@given(msg=_mutated(CHAT, st.lists(st.fixed_dictionaries({"role": TEXTS, "content": TEXTS | VALUES}), max_size=3)))
def test_fuzz_chat_request_from_msg(msg):
    _input_error_or_value(schemas.chat_request_from_msg, msg)


@FUZZ
@given(msg=_mutated(schemas.navigate([[-2.5, -1.0], [-2.3, -1.0], [-2.3, -0.8]], threshold=0.5,
                                     params={"max_speed": 0.3, "lookahead": 0.2}),
                    st.lists(st.lists(NUMBERS, max_size=3), max_size=5)),
       robot=_mutated({"max_speed": 0.3, "lookahead": 0.2, "odom_noise": 0.0}, NUMBERS))
def test_fuzz_navigate_checks(msg, robot):
    """What the robot service makes of a navigate message: its path checked on the map, its parameters typed."""
    from common.robot.params import RobotParams
    from common.robot.paths import check_path
    from common.scenes import load_scene

    scene = load_scene("lab")
    if msg.get("path") is not None:
        _input_error_or_value(check_path, default_gainmap("lab"), msg["path"], scene.bounds, 0.2)
    _input_error_or_value(RobotParams.from_dict, robot)


# -- selector parameters --------------------------------------------------------------------------------
PARAM_TEXT = st.one_of(TEXTS, st.lists(st.sampled_from(["-2.5", "1e308", "nan", ",", "|", ";", "&", " ", "0", "1",
                                                        "-1", "inf", "0.5", "e", "x", "4096", "64"]),
                                       max_size=8).map("".join))


def _params(valid: dict):
    edit = st.tuples(st.sampled_from(["drop", "set", "add"]), st.sampled_from(sorted(valid)),
                     st.sampled_from(["lambda", "eps", "max_labels", "time_limit", "wait", "encoding", "_raw",
                                      "focus", "job", "width", "title", "bogus"]) | TEXTS, PARAM_TEXT)
    return st.lists(edit, max_size=4).map(lambda edits: edited(valid, edits))


@FUZZ
@given(params=_params({"start": "-2.5,-1", "goal": "2.5,4.5", "threshold": "0.5", "method": "dpwastar",
                       "focus": "0,1,1", "wait": "true", "encoding": "json"}),
       method=st.sampled_from(["dpwastar", "nwastar", "astar", "scott"]))
def test_fuzz_parse_plan_params(params, method):
    _input_error_or_value(schemas.parse_plan_params, params, "dpwastar")
    _input_error_or_value(schemas.parse_plan_params, {**params, "method": method}, "dpwastar")


@FUZZ
@given(params=_params({"width": "800", "job": "a|b", "start": "-2.5,-1", "goal": "2.5,4.5", "focus": "0,1,1",
                       "title": "t"}))
def test_fuzz_parse_heatmap_params(params):
    query = _input_error_or_value(schemas.parse_heatmap_params, params)
    if query is not None:
        assert query.width == int(query.width) and len(query.jobs) <= schemas.MAX_HEATMAP_JOBS


@FUZZ
@given(text=PARAM_TEXT)
def test_fuzz_parse_point_focus_and_wait(text):
    point = _input_error_or_value(schemas.parse_point, text)
    assert point is None or all(math.isfinite(v) for v in point)
    areas = _input_error_or_value(schemas.parse_focus_param, text)
    assert areas is None or all(a.radius > 0 and math.isfinite(a.radius) for a in areas)
    wait = _input_error_or_value(schemas.parse_wait, text)
    assert wait is None or 0 <= wait <= schemas.WAIT_MAX_S


def test_a_string_dtype_array_is_refused_before_allocation():
    import tracemalloc

    tracemalloc.start()
    try:
        with pytest.raises(InputError):
            schemas.array_from_msg({"dtype": "<U25000000", "shape": [4], "data": b"x" * 16})
        assert tracemalloc.get_traced_memory()[1] < 20 * 2**20
    finally:
        tracemalloc.stop()


def test_the_lab_map_message_round_trips(lab_msg):
    assert schemas.gainmap_from_msg(lab_msg).version == lab_msg["version"]
    assert np.isfinite(schemas.gainmap_from_msg(lab_msg).gain).any()
