"""Issue 11, bad input: every decoder and validator refuses hostile input with a clear code, before it
allocates or builds a key (no OverflowError, RecursionError, TypeError, IndexError, MemoryError)."""

import logging
import types

import numpy as np
import pytest
import zenoh

from common import keys, methods, render_frame, schemas, signing
from common.dtmap import default_gainmap
from common.errors import InputError
from common.focus import FocusArea
from common.gainmap import GainMap
from services import _logs
from services._runtime import MapFollower, Service, guard, live_name, map_from_sample, scene_cells
from services.heatmap.__main__ import HeatmapService
from services.planner.vlm import VlmSites
from services.solver.__main__ import SolverService

KEY = bytes(range(32))
LAB = default_gainmap("lab")


def code_of(fn, *args, **kw) -> str:
    with pytest.raises(InputError) as e:
        fn(*args, **kw)
    return e.value.code


class Payload:
    """A ZBytes stand-in that counts reads."""

    def __init__(self, data: bytes = b"", size: int | None = None):
        self.data, self.size, self.reads = data, len(data) if size is None else size, 0

    def __len__(self):
        return self.size

    def to_bytes(self):
        self.reads += 1
        return self.data


def sample(key: str, data: bytes, attachment: bytes | None = None, encoding: str = schemas.MSGPACK, size=None):
    return types.SimpleNamespace(key_expr=key, payload=Payload(data, size), encoding=encoding,
                                 attachment=None if attachment is None else zenoh.ZBytes(attachment))


def nested(depth: int):
    msg = {"v": 1, "kind": "vlm_config", "active": "edge"}
    for _ in range(depth):
        msg = {"v": 1, "x": msg}
    return msg


# -- decode: size, nesting, types -----------------------------------------
def test_nesting_is_bounded_in_both_encodings_at_any_depth():
    deep_json = ("[" * 100_000 + "]" * 100_000).encode()
    deep_msgpack = b"\x91" * 100_000 + b"\x90"
    assert code_of(schemas.decode, deep_json, schemas.JSON) == "too_deep"  # was a RecursionError
    assert code_of(schemas.decode, deep_msgpack) == "too_deep"  # msgpack's own stack limit, named
    assert code_of(schemas.decode, schemas.encode(nested(schemas.MAX_DEPTH))) == "too_deep"  # 33 levels
    assert schemas.decode(schemas.encode(nested(schemas.MAX_DEPTH - 2)))["v"] == 1


def test_a_payload_over_its_bound_is_too_large_before_it_is_read():
    assert code_of(schemas.decode, b"\x80" * 100, max_bytes=99) == "too_large"
    big = sample("dt/lab/solve/astar", b"", size=20_000_000)
    assert code_of(schemas.from_sample, big, max_bytes=schemas.MAX_QUERY_BYTES) == "too_large"
    assert big.payload.reads == 0


@pytest.mark.parametrize("payload", [
    b"\x81\x91\x01\x01",            # a list as a map key: was a TypeError
    b"\x81\xa1v\xd6\xff\x00\x00\x00\x01",  # a msgpack timestamp
    b"\x81\xa1v\xd4\x05\x01",      # an extension type
    b"\xc1",                        # never used
    b'{"v": 1, "n": ' + b"9" * 5000 + b"}",  # beyond Python's int digits (JSON)
])
def test_values_no_message_carries_are_bad_messages(payload):
    encoding = schemas.JSON if payload.startswith(b"{") else schemas.MSGPACK
    assert code_of(schemas.decode, payload, encoding) == "bad_message"


# -- arrays and gain maps ---------------------------------------------------
@pytest.mark.parametrize("dtype", ["<U25000000", "|O", "|V8", "<M8[s]", "<c16", "S5", "<f16", "<f8\n",
                                   [["a", "<f8"]], None])
def test_arrays_are_numeric_only(dtype):
    assert code_of(schemas.array_from_msg, {"dtype": dtype, "shape": [1], "data": b"\0" * 8}) == "bad_message"


@pytest.mark.parametrize("dtype", ["<f8", "<f4", "|b1", "<i8", "<u2", "|u1"])
def test_numeric_arrays_round_trip(dtype):
    a = np.arange(6).reshape(2, 3).astype(dtype)
    np.testing.assert_array_equal(schemas.array_from_msg(schemas.array_to_msg(a)), a)


def test_array_sizes_are_checked_against_the_bound_and_the_data_before_allocating():
    assert code_of(schemas.array_from_msg, {"dtype": "<f8", "shape": [10 ** 9, 10 ** 9], "data": b""},
                   max_elements=4416) == "bad_message"  # a size beyond the bound itself
    assert code_of(schemas.array_from_msg, {"dtype": "<f8", "shape": [70, 64], "data": b""},
                   max_elements=4416) == "too_large"
    for shape, data in (([2], b"\0" * 8), ([-1], b""), ([True], b"\0" * 8), ("2", b"")):
        assert code_of(schemas.array_from_msg, {"dtype": "<f8", "shape": shape, "data": data}) == "bad_message"
    assert code_of(schemas.array_from_msg, {"dtype": "<f8", "shape": [2], "data": ["1.0", 2.0]}) == "bad_message"
    assert code_of(schemas.array_from_msg, {"dtype": "<i1", "shape": [1], "data": [10 ** 30]}) == "bad_message"


def test_a_gain_map_is_bounded_by_the_scenes_grid():
    assert scene_cells("lab") == LAB.gain.size == 69 * 64
    msg = schemas.decode(schemas.encode(schemas.gainmap_msg(LAB)))
    assert schemas.gainmap_from_msg(msg, max_cells=scene_cells("lab")).version == LAB.version
    big = LAB.replace(gain=np.full((70, 64), 0.5), gain_db=None)
    msg = schemas.decode(schemas.encode(schemas.gainmap_msg(big)))
    assert code_of(schemas.gainmap_from_msg, msg, max_cells=scene_cells("lab")) == "too_large"


def signed_map_sample(gmap: GainMap, key=KEY, mangle=lambda m: m):
    k = keys.gainmap("lab")
    payload = schemas.encode(mangle(schemas.gainmap_msg(gmap)))
    return sample(k, payload, signing.sign(key, k, payload) if key else None)


def test_a_map_is_adopted_only_signed_by_the_service_key():
    cells = scene_cells("lab")
    assert map_from_sample(signed_map_sample(LAB), KEY, cells).version == LAB.version
    forged = LAB.replace(gain=np.where(LAB.free, 1.0, np.nan))  # all gains 1.0: a valid, consistent message
    assert code_of(map_from_sample, signed_map_sample(forged, key=None), KEY, cells) == "bad_signature"
    assert code_of(map_from_sample, signed_map_sample(forged, key=bytes(32)), KEY, cells) == "bad_signature"
    s = signed_map_sample(LAB)
    s.key_expr = "dt/other/gainmap"  # a signature is bound to its key
    assert code_of(map_from_sample, s, KEY, cells) == "bad_signature"


def test_the_146_byte_unicode_dtype_map_is_refused_unread_or_undecoded():
    def unicode_dtype(m):
        return {**m, "gain": {"dtype": "<U25000000", "shape": [1, 1], "data": b"x"}}
    unsigned = signed_map_sample(LAB, key=None, mangle=unicode_dtype)
    assert code_of(map_from_sample, unsigned, KEY, 4416) == "bad_signature"
    assert code_of(map_from_sample, signed_map_sample(LAB, mangle=unicode_dtype), KEY, 4416) == "bad_message"
    huge = sample(keys.gainmap("lab"), b"", size=20_000_000)
    assert code_of(map_from_sample, huge, KEY, 4416) == "too_large" and huge.payload.reads == 0


class FakeSession:
    def declare_subscriber(self, key, callback):
        return None

    def get(self, key, timeout=None):
        return []


def test_the_follower_keeps_the_real_map_when_a_forged_or_hostile_one_arrives(caplog):
    svc = types.SimpleNamespace(session=FakeSession(), scene="lab", key=KEY)
    follower = MapFollower(svc)
    follower._guarded(signed_map_sample(LAB))
    assert follower.version == LAB.version
    forged = LAB.replace(gain=np.where(LAB.free, 1.0, np.nan))
    for s in (signed_map_sample(forged, key=None), signed_map_sample(forged, key=bytes(32)),
              sample(keys.gainmap("lab"), schemas.encode(nested(200))),
              sample(keys.gainmap("lab"), b"", size=20_000_000)):
        follower._guarded(s)
    assert follower.version == LAB.version and follower.refused == 4
    assert "ignored a gain map" in caplog.text


# -- keys: names are bounded before a key is built -------------------------
@pytest.mark.parametrize("build", [
    lambda n: keys.solve_instance("lab", n), lambda n: keys.job("lab", n, "result"),
    lambda n: keys.robot("lab", n, "pose"),
    lambda n: keys.health("solver", n), lambda n: keys.vlm_chat(n), lambda n: keys.solvers("lab", n)])
def test_no_key_is_built_from_an_over_long_name(build):
    assert code_of(build, "x" * 65_518) == "bad_name"
    assert code_of(build, "x" * (keys.MAX_NAME + 1)) == "bad_name"
    assert len(build("x" * keys.MAX_NAME)) < 200


def test_liveliness_tokens_with_invalid_names_are_ignored_with_a_sanitised_warning(caplog):
    token = types.SimpleNamespace(key_expr="dt/lab/solvers/" + "x" * 65_518)
    assert live_name(token, lambda k: keys.parse_solver("lab", k)) is None
    assert live_name(types.SimpleNamespace(key_expr="dt/vlm/sites/a\nb"), keys.parse_vlm_site) is None
    valid = types.SimpleNamespace(key_expr="dt/lab/solvers/s-1")
    assert live_name(valid, lambda k: keys.parse_solver("lab", k)) == "s-1"
    assert max(len(r.getMessage()) for r in caplog.records) < 300
    for key in ("dt/health/solver/" + "x" * 70_000, "dt/health/**"):
        assert code_of(keys.parse_health, key) == "bad_key"
    assert code_of(keys.parse_job_key, "dt/lab/jobs", "dt/lab/jobs/" + "j" * 65_520) == "bad_key"


@pytest.mark.parametrize("key", ["dt/**", "dt/lab/solve/*", "dt/lab/solve/**", "dt/lab/solve", "dt/lab/solve/astar/x",
                                 "dt/lab/solve/astar/@*"])
def test_the_solve_key_is_parsed_strictly(key):
    assert code_of(keys.parse_solve, "lab", key) == "bad_key"  # was an IndexError on dt/**


# -- the solver's own key ---------------------------------------------------
class FakeQuery:
    def __init__(self, key: str, payload: bytes | None = None, encoding: str = schemas.MSGPACK):
        self.key_expr, self.encoding = key, encoding
        self.payload = None if payload is None else Payload(payload)


def solver() -> SolverService:
    s = SolverService.__new__(SolverService)
    s.svc = types.SimpleNamespace(scene="lab", instance="s1", key=KEY, session=None)
    s.maps = types.SimpleNamespace(get=lambda v: LAB, current=lambda: LAB, version=LAB.version)
    s.running, s.solved = {}, 0
    s.count_lock = __import__("threading").Lock()
    return s


def request(method="dpwastar", **over):
    req = {"v": 1, "kind": "plan_request", "method": method, "start": [-2.5, -1.0], "goal": [2.5, 4.5],
           "threshold": 0.5, "focus": None, "params": {}, "map_version": LAB.version, "job": None}
    return schemas.encode({**req, **over})


@pytest.mark.parametrize("params", [{"time_limit": 121}, {"time_limit": 1e308}, {"max_labels": 2 ** 64 - 1},
                                    {"max_labels": 0}, {"max_labels": 1.5}, {"max_lables": 1}])
def test_the_solvers_own_key_has_the_registrys_ranges(params):
    s = solver()
    assert code_of(s.solve, FakeQuery("dt/lab/solve/dpwastar", request(params=params)), {}) == "bad_param"
    selector = {"start": "-2.5,-1", "goal": "2.5,4.5", "gain": "0.5", **{k: str(v) for k, v in params.items()}}
    assert code_of(s.solve, FakeQuery("dt/lab/solve/dpwastar/@s1"), selector) == "bad_param"
    planner_side = {"start": "-2.5,-1", "goal": "2.5,4.5", "gain": "0.5", "method": "dpwastar",
                    **{k: str(v) for k, v in params.items()}}
    assert code_of(schemas.parse_plan_params, planner_side, "dpwastar") == "bad_param"  # the same cap


def test_max_labels_beyond_int64_is_refused_everywhere():
    for text in ("9223372036854775808", "1e19", "1e308", str(10 ** 30)):
        assert code_of(methods.method("dpwastar").parse, {"max_labels": text}) == "bad_param"
    assert methods.method("dpwastar").parse({"time_limit": "120"}).time_limit == 120.0


@pytest.mark.parametrize("key, payload, code", [
    ("dt/**", None, "bad_key"), ("dt/lab/solve/scott", None, "unknown_method"),
    ("dt/lab/solve/nope", None, "unknown_method"),
    ("dt/lab/solve/astar", request("dpwastar"), "bad_message"),
    ("dt/lab/solve/astar", request("astar", start="12"), "bad_message"),
    ("dt/lab/solve/astar", request("astar", job="j" * 65_520), "bad_message"),
    ("dt/lab/solve/astar", request("astar", job="a/b"), "bad_name"),
    ("dt/lab/solve/astar", request("astar", map_version=["x"]), "bad_message"),
    ("dt/lab/solve/astar", request("astar", params=[["time_limit", 1]]), "bad_message"),
    ("dt/lab/solve/astar", request("astar", focus=[{"center": [0, 1], "radius": 1e308}]), "bad_focus"),
    ("dt/lab/solve/astar", request("astar", focus=[{"center": [1e308, 1], "radius": 1}]), "bad_focus"),
    ("dt/lab/solve/astar", schemas.encode(nested(100)), "too_deep"),
])
def test_a_hostile_solve_request_is_a_clear_input_error(key, payload, code):
    assert code_of(solver().solve, FakeQuery(key, payload), {}) == code


def test_the_solver_signs_its_answer_bound_to_the_request():
    payload = request("astar")
    reply = solver().solve(FakeQuery("dt/lab/solve/astar/@s1", payload), {})
    assert reply.key == "dt/lab/solve/astar/@s1" and schemas.decode(reply.payload)["feasible"] is not None
    assert signing.verify(KEY, reply.key, reply.payload, reply.attachment, signing.request_context(payload))
    assert not signing.verify(KEY, reply.key, reply.payload, reply.attachment, signing.request_context(b"other"))


# -- the heatmap ------------------------------------------------------------
def test_the_heatmap_width_range_is_the_renderers():
    assert schemas.HEATMAP_WIDTH == (render_frame.MIN_WIDTH, render_frame.MAX_WIDTH) == (200, 4000)
    for width in ("64", "199", "4001", "4096"):
        assert code_of(schemas.parse_heatmap_params, {"width": width}) == "bad_param"
    for width in (200, 4000):
        assert schemas.parse_heatmap_params({"width": str(width)}).width == width
        assert render_frame.heatmap_frame(LAB, width).width == width


@pytest.mark.parametrize("params, code", [
    ({"start": "1e308,0"}, "off_map"), ({"goal": "0,-1e308"}, "off_map"),
    ({"focus": "0,1,1e308"}, "bad_focus"), ({"focus": "1e308,1,1"}, "bad_focus"),
    ({"focus": "|".join(["0,1,1"] * 33)}, "bad_focus"), ({"job": "j" * 65_520}, "bad_name"),
    ({"title": "t" * 10_000}, "bad_param"),
])
def test_hostile_heatmap_queries_are_clear_input_errors(params, code):
    h = HeatmapService.__new__(HeatmapService)
    h.maps = types.SimpleNamespace(current=lambda: LAB)
    assert code_of(h.render, None, params) == code  # was an OverflowError (1e308) or a Zenoh panic (the job)


def test_focus_and_points_on_the_map():
    schemas.on_map(LAB, (-2.5, -1.0), "start")
    schemas.focus_on_map(LAB, [FocusArea(0.0, 1.0, 2.0)])
    assert code_of(schemas.focus_on_map, LAB, [FocusArea(0.0, 1.0, 0.0)]) == "bad_focus"


# -- the VLM config ---------------------------------------------------------
def hostile_vlm_configs() -> list:
    names = [-0, -0.0, 0, 1.5, True, None, ["edge"], {"a": 1}, b"edge", "", "a/b", "*", "**", "@x", "$x", "a b",
             "edge\n", "-0", "0", "2edge", ".x", "x" * 65, "x" * 65_000, "config", "sites", "é", "a;b", "a?b", "e\x00"]
    out = []
    for name in names:
        out += [{"active": name}, {"active": "edge", "order": [name]}, {"active": name, "order": [name]},
                {"active": "edge", "order": ["edge", name]}]
    out += [{"active": "edge", "order": o} for o in ("edge", {"edge": 1}, [], ["edge", "edge"], 7,
                                                     [f"s{k}" for k in range(17)], [["edge"]])]
    out += [{"active": "edge", "endpoint": "-0"}, {"active": "edge", "url": "http://x"}, {"active": "edge", "live": 3},
            {"active": "edge", "live": [1]}, {}, {"active": "edge", "order": [f"s{k}" for k in range(16)]}]
    return [{"v": 1, "kind": "vlm_config", **c} for c in out]


def test_every_hostile_vlm_config_is_refused_and_valid_ones_kept():
    configs = hostile_vlm_configs()
    refused = 0
    for c in configs:
        with pytest.raises(InputError) as e:  # never a TypeError (a list), never accepted ("-0")
            schemas.vlm_config_from_msg(schemas.decode(schemas.encode(c)))
        refused += e.value.code in ("bad_message", "bad_name")
    assert refused == len(configs) >= 100
    ok = {"v": 1, "kind": "vlm_config", "active": "cloud", "order": ["edge", "cloud"], "live": ["edge"]}
    assert schemas.vlm_config_from_msg(ok)["order"] == ["cloud", "edge"]


def test_the_planner_keeps_its_vlm_config_through_hostile_puts(tmp_path):
    sites = VlmSites.__new__(VlmSites)
    sites.state_file, sites.lock, sites.live = tmp_path / "vlm.json", __import__("threading").Lock(), set()
    sites.config = schemas.vlm_config("edge", ["edge", "cloud"])
    on_put = guard(sites._on_put, "a VLM config")
    for c in hostile_vlm_configs() + [nested(40)]:
        on_put(sample(keys.VLM_CONFIG, schemas.encode(c)))
    on_put(sample(keys.VLM_CONFIG, ("[" * 100_000).encode(), encoding=schemas.JSON))
    on_put(sample(keys.VLM_CONFIG, b"", size=20_000_000))
    assert sites.config == schemas.vlm_config("edge", ["edge", "cloud"]) and not sites.state_file.exists()


# -- queries and logs --------------------------------------------------------
def test_a_20mb_query_payload_is_refused_too_large_unread():
    svc = Service.__new__(Service)
    svc.name, svc.instance, svc._query = "solver", "s1", __import__("threading").local()
    answered = []

    class Query:
        parameters, payload = {}, Payload(size=20 * 10 ** 6)
        selector = key_expr = "dt/lab/solve/astar"

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return None

        def reply_err(self, payload, encoding=None):
            answered.append(schemas.decode(payload))

    svc._answer(lambda q, p: pytest.fail("the handler ran"), Query(), 0.0)
    assert answered[0]["error"] == "too_large" and Query.payload.reads == 0


def test_log_lines_cannot_be_forged():
    fmt = _logs.SafeFormatter("%(levelname)s %(message)s")
    url = "http://x/v1\n2026-12-15 planner/p1 INFO VLM site -> evil\x1b[2J"
    line = fmt.format(logging.LogRecord("scott-dt", logging.INFO, "", 0, "VLM url %s", (url,), None))
    assert "\n" not in line and "\x1b" not in line and "\\n2026" in line
    assert len(fmt.format(logging.LogRecord("x", logging.INFO, "", 0, "%s", ("y" * 70_000,), None))) < 4100
