import json

import numpy as np
import pytest

from common import schemas
from common.errors import Cancelled, InputError, InternalError, Timeout, Unavailable, from_reply_error
from common.focus import FocusArea
from common.gainmap import GainMap
from common.planners import PlanRequest, plan


def small_map() -> GainMap:
    gain = np.array([[0.1, 0.5, 0.9, 1.0], [0.2, np.nan, np.nan, 0.8], [0.3, 0.4, 0.6, 0.7]])
    return GainMap(resolution=0.5, origin=(-1.0, 0.0), gain=gain, gain_db=-60 + 30 * np.nan_to_num(gain),
                   name="tiny", access_points=({"name": "ap0", "position": [0, 0, 2]},),
                   normalization={"db_min": -60.0, "db_max": -30.0, "step": 0.1})


@pytest.mark.parametrize("encoding", [schemas.MSGPACK, schemas.JSON])
def test_gainmap_round_trips_exactly_in_both_encodings(encoding):
    gmap = small_map()
    back = schemas.gainmap_from_msg(schemas.decode(schemas.encode(schemas.gainmap_msg(gmap), encoding), encoding))
    assert back.version == gmap.version
    np.testing.assert_array_equal(back.gain, gmap.gain)  # NaN obstacles included
    assert back.access_points == gmap.access_points and back.normalization == gmap.normalization


def test_arrays_travel_as_dtype_shape_data():
    a = np.arange(6, dtype="<f4").reshape(2, 3)
    m = schemas.array_to_msg(a)
    assert m == {"dtype": "<f4", "shape": [2, 3], "data": a.tobytes()}
    np.testing.assert_array_equal(schemas.array_from_msg(m), a)
    js = json.loads(schemas.encode({"v": 1, "a": np.array([1.0, np.nan])}, schemas.JSON))
    assert js["a"] == {"dtype": "<f8", "shape": [2], "data": [1.0, None]}


def test_a_tampered_map_is_refused_by_its_content_hash():
    msg = schemas.decode(schemas.encode(schemas.gainmap_msg(small_map())))
    msg["version"] = "0" * 16
    with pytest.raises(InputError, match="content hash"):
        schemas.gainmap_from_msg(msg)


def test_plan_request_and_result_round_trip_and_solve_the_same():
    gmap = small_map()
    req = PlanRequest(start=(-1.0, 0.0), goal=(0.5, 1.0), threshold=0.3, focus=(FocusArea(0, 0.5, 2.0),),
                      params={"lambda": 0.2})
    method, back, version = schemas.plan_request_from_msg(
        schemas.decode(schemas.encode(schemas.plan_request_msg("nwastar", req, gmap.version))))
    assert (method, back, version) == ("nwastar", req, gmap.version)
    result = plan(gmap, method, back)
    gmap = gmap.replace(source={"backend": "model"})
    msg = schemas.decode(schemas.encode(schemas.plan_result_msg(result, gmap, "s1")))
    assert msg["path"] == result.path and msg["length"] == result.length and msg["solver"] == "s1"
    assert msg["map_version"] == version and msg["map_source"] == {"backend": "model"}


def test_decode_refuses_foreign_payloads():
    for payload, code in ((b"\xc1", "bad_message"), (schemas.encode({"x": 1}), "bad_message"),
                          (schemas.encode({"v": 99}), "bad_version")):
        with pytest.raises(InputError) as e:
            schemas.decode(payload)
        assert e.value.code == code


def test_error_message_carries_code_class_and_message():
    assert schemas.error("off_map", "start is off the map") == {"v": 1, "kind": "error", "error": "off_map",
                                                                 "class": "input", "message": "start is off the map"}


@pytest.mark.parametrize("cls, exit_code", [(InputError, 2), (Unavailable, 3), (Timeout, 4), (InternalError, 1),
                                            (Cancelled, 130)])
def test_an_error_keeps_its_class_across_the_wire(cls, exit_code):
    raised = cls("some_code", "what went wrong")
    back = from_reply_error(schemas.decode(schemas.encode(schemas.error_from(raised))))
    assert type(back) is cls and (back.code, back.message, back.exit_code) == ("some_code", "what went wrong",
                                                                               exit_code)


def test_an_error_from_an_older_peer_without_a_class_is_classified_by_its_code():
    assert type(from_reply_error({"error": "no_solver", "message": "x"})) is Unavailable
    assert type(from_reply_error({"error": "off_map", "message": "x"})) is InputError


def test_plan_params_parse_every_field():
    q = schemas.parse_plan_params({"start": "-2.5,-1", "goal": "2.5,4.5", "gain": "0.7", "method": "nwastar",
                                   "focus": "0,1,0.5|1,2,0.8", "wait": "true", "encoding": "json",
                                   "lambda": "0.2", "_raw": "true"}, "dpwastar")
    assert q.method == "nwastar" and q.encoding == schemas.JSON and q.wait_s == schemas.WAIT_DEFAULT_S
    assert q.request == PlanRequest((-2.5, -1.0), (2.5, 4.5), 0.7,
                                    (FocusArea(0, 1, 0.5), FocusArea(1, 2, 0.8)), {"lambda": 0.2})
    assert schemas.parse_plan_params({"start": "0,0", "goal": "1,1", "gain": "0"}, "astar").method == "astar"
    replan = schemas.parse_plan_params({"start": "0,0", "goal": "1,1", "gain": "0.5", "surplus": "-1.5",
                                        "map": "ab12"}, "dpwastar")
    assert replan.request.surplus == -1.5 and replan.map_version == "ab12" and q.map_version is None


@pytest.mark.parametrize("params, code, text", [
    ({"goal": "1,1", "gain": "0.5"}, "missing_param", "'start'"),
    ({"start": "0,0&goal=1,1", "gain": "0.5"}, "missing_param", "';', not '&'"),
    ({"start": "a,b", "goal": "1,1", "gain": "0.5"}, "bad_param", "X,Y"),
    ({"start": "0,0", "goal": "1,inf", "gain": "0.5"}, "bad_param", "finite"),
    ({"start": "0,0", "goal": "1,1", "gain": "high"}, "bad_param", "number"),
    ({"start": "0,0", "goal": "1,1", "gain": "1.5"}, "bad_threshold", "[0, 1]"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "focus": "1,2"}, "bad_focus", "x,y,r"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "focus": "1,2,-1"}, "bad_focus", "positive"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "wait": "60"}, "bad_param", "job keys"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "encoding": "xml"}, "bad_param", "msgpack, json"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "lambda": "x"}, "bad_param", "lambda"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "method": "dpwastar", "lamda": "0.2"}, "bad_param", "lamda"),
    ({"start": "0,0", "goal": "1,1", "gain": "0.5", "lambda": "0.2"}, "bad_param", "for astar"),
])
def test_malformed_plan_params_name_the_problem(params, code, text):
    with pytest.raises(InputError) as e:
        schemas.parse_plan_params(params, "astar")
    assert e.value.code == code and text in e.value.message


def test_heatmap_params():
    q = schemas.parse_heatmap_params({"width": "640", "job": "a|b", "start": "0,0", "title": "x"})
    assert (q.width, q.jobs, q.start, q.goal, q.focus, q.title) == (640, ("a", "b"), (0.0, 0.0), None, (), "x")
    for bad in ({"width": "10"}, {"width": "800.5"}, {"colour": "red"}, {"job": "|".join("abcdefghi")}):
        with pytest.raises(InputError):
            schemas.parse_heatmap_params(bad)


def test_scene_update_moves():
    msg = schemas.decode(schemas.encode(schemas.scene_update([{"index": 0, "x": 1, "y": 2}])))
    assert schemas.scene_update_moves(msg) == [(0, 1.0, 2.0, None)]
    with pytest.raises(InputError):
        schemas.scene_update_moves(schemas.scene_update([{"index": 0}]))


@pytest.mark.parametrize("drop", ["resolution", "origin", "gain", "version"])
def test_a_malformed_map_message_is_an_input_error(drop):
    msg = schemas.gainmap_msg(GainMap(0.5, (0.0, 0.0), np.full((2, 3), 0.5)))
    del msg[drop]
    with pytest.raises(InputError) as e:
        schemas.gainmap_from_msg(msg)
    assert e.value.code == "bad_message"
