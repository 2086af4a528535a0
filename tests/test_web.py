"""The web view's pure parts and its HTTP side, without Zenoh: state keeping, event encoding, the actions
mapped to client calls, read-only refusal (the real system in a real browser: tests/e2e/test_web.py)."""

import http.client
import json
import math
import subprocess
import sys
import threading

import types

import numpy as np
import pytest
import zenoh

from common import schemas, signing
from common.dtmap import default_gainmap
from common.errors import InputError, Unavailable
from common.render_style import LEVEL_RGB
from common.twin.calibrate import calibrate, uncertainty_msg
from services.web.httpd import WebServer
from services.web.server import Actions, handler_class, method_catalogue
from services.web.hub import Hub, sse
from services.web.state import MAX_DRAWN, MAX_LISTED, MAX_MEASURED, MAX_PATHS, MAX_ROBOTS, MAX_TRAIL, TwinState
from services.web.views import map_view


def events(q) -> list[tuple[str, dict]]:
    """Decode what a browser's queue holds, as the EventSource would."""
    out = []
    while not q.empty():
        chunk = q.get()
        if chunk is None:
            out.append((None, None))
            continue
        name, data = chunk.decode().rstrip("\n").split("\n")
        out.append((name.removeprefix("event: "), json.loads(data.removeprefix("data: "))))
    return out


def pose(t, x, y=0.0, gain=0.5):
    return {"v": 1, "kind": "pose", "robot": "r1", "t": t, "x": x, "y": y, "yaw": 0.0, "gain": gain, "speed": 0.3}


# -- state ------------------------------------------------------------------------------------------
def test_job_parts_are_kept_slimmed_and_only_the_recent_jobs():
    st = TwinState("lab", keep_jobs=3)
    st.on_job("a", "progress", {"state": "running", "fraction": 0.2})
    st.on_job("a", "result", {"state": "done", "result": {"path": [[0, 0], [1, 0]], "cells": [[0, 0], [1, 0]],
                                                            "scott": {"calls": [{"raw": "..."}], "focus": {"areas": []}}}})
    assert st.jobs["a"]["result"]["result"] == {"path": [[0, 0], [1, 0]], "scott": {"focus": {"areas": []}}}
    for job in "bcd":
        st.on_job(job, "progress", {"state": "queued"})
    assert [job for job, _ in st.snapshot()["jobs"]] == ["b", "c", "d"]  # oldest dropped, order kept
    st.on_job("123", "progress", {"state": "queued"})  # an id that looks like a number stays in order
    assert [job for job, _ in st.snapshot()["jobs"]][-1] == "123"


def test_a_pose_whose_clock_goes_back_starts_a_new_trajectory():
    st = TwinState("lab", robots=["r1"])
    news = [st.on_pose("r1", pose(t, x))[0][1]["new"] for t, x in ((0.0, 0.0), (0.1, 0.03), (0.2, 0.06))]
    assert news == [True, False, False] and len(st.robots["r1"]["trail"]) == 3
    (name, ev), = st.on_pose("r1", pose(0.0, 2.0))  # the next drive's first pose
    assert name == "pose" and ev["new"] and st.robots["r1"]["trail"] == [[2.0, 0.0, 0.5]]
    for k in range(MAX_TRAIL + 10):
        st.on_pose("r1", pose(0.1 * (k + 1), 0.0))
    assert len(st.robots["r1"]["trail"]) == MAX_TRAIL


def test_a_drive_result_replaces_the_trail_with_the_executed_trajectory_and_its_experienced_gain():
    st = TwinState("lab", robots=["r1"])
    st.on_drive_started("d1", "r1", "plan1")
    st.on_pose("r1", pose(0.0, 0.0))
    result = {"robot_id": "r1", "reached": True, "experienced_gain": 0.71, "planned_gain": 0.7, "threshold": 0.7,
              "trajectory": [[0.0, 0.0, 0.0, 0.0], [0.6, 0.03, 0.0, 0.0], [1.2, 0.06, 0.0, 0.0]],
              "gain_samples": [[0.0, 0.6], [1.0, 0.8]], "estimated": [[0.0, 0, 0, 0]], "message": ""}
    out = st.on_drive("d1", "result", {"state": "done", "result": result})
    names = [n for n, _ in out]
    assert names == ["drive", "robot"]
    assert st.robots["r1"]["trail"] == [[0.0, 0.0, 0.6], [0.03, 0.0, 0.6], [0.06, 0.0, 0.8]]
    assert st.robots["r1"]["drive"]["experienced_gain"] == 0.71
    kept = st.drives["d1"]
    assert kept["robot"] == "r1" and kept["plan_job"] == "plan1"
    assert "trajectory" not in kept["result"]["result"] and "estimated" not in kept["result"]["result"]
    assert st.on_pose("r1", pose(1.2, 0.06)) == []  # a pose of this drive that came after its result
    assert st.robots["r1"]["pose"]["x"] == 0.06 and len(st.robots["r1"]["trail"]) == 3
    (_, ev), = st.on_pose("r1", pose(0.0, 1.0))  # the next drive
    assert ev["new"] and st.robots["r1"]["drive"] is None


def test_measurements_reach_the_page_the_newest_kept_per_robot_and_a_reset_map_drops_them():
    st = TwinState("lab", robots=["r1"])
    batch = schemas.measurements_msg("r1", "d1", [0.0, 0.1], [1.0, 1.04], [2.0, 2.0], [-60.04, -61.0])
    assert st.on_gain("r1", batch) == [("gain", {"robot": "r1", "samples": [[1.0, 2.0, -60.0], [1.04, 2.0, -61.0]]})]
    n = 1000
    for k in range(3):  # 3,002 samples in all: the newest MAX_MEASURED stay
        st.on_gain("r1", schemas.measurements_msg("r1", "d1", np.arange(n) * 0.1, np.full(n, float(k)), np.zeros(n),
                                                  np.full(n, -70.0)))
    kept = st.robots["r1"]["measured"]
    assert len(kept) == MAX_MEASURED and kept[-1] == [2.0, 0.0, -70.0] and kept[0][0] == 1.0  # batches 1 and 2
    with pytest.raises(InputError, match="gain_db must be finite"):
        st.on_gain("r1", {**batch, "gain_db": [float("nan"), 1.0]})
    gmap = default_gainmap("lab")
    calibrated = calibrate(gmap, [-2.5], [-1.0], [-50.0]).gmap
    st.on_map(map_view(calibrated, LEVEL_RGB))
    assert st.map["calibrated_from"] == 1 and len(st.robots["r1"]["measured"]) == MAX_MEASURED
    st.on_map(map_view(gmap, LEVEL_RGB))  # the prior again: a calibration reset or a scene update
    assert st.map["calibrated_from"] is None and st.robots["r1"]["measured"] == []
    for k in range(MAX_ROBOTS + 20):  # any client may put on any robot's key: the robots kept are bounded
        st.on_gain(f"fake{k}", batch)
    assert len(st.robots) == MAX_ROBOTS and st.counts["unlisted"] == 21 and st.on_pose("fake99", pose(0, 0)) == []


def test_each_path_a_robot_follows_is_kept_for_its_drive_thinned_and_bounded():
    st = TwinState("lab", robots=["r1"])
    first = schemas.robot_path_msg("r1", "d1", 0.0, "start", [[0, 0], [1, 0]], map_version="v1")
    (name, ev), = st.on_path("r1", first)
    assert name == "path" and ev["new"] and ev["path"]["why"] == "start" and ev["path"]["path"] == [[0.0, 0.0], [1.0, 0.0]]
    long = [[0.01 * k, 0.0] for k in range(3 * MAX_DRAWN)]
    for k in range(1, MAX_PATHS + 3):
        (_, ev), = st.on_path("r1", schemas.robot_path_msg("r1", "d1", 2.0 * k, "shortfall", long, surplus=-0.1 * k,
                                                          replan=k))
        assert not ev["new"]
    paths = st.robots["r1"]["paths"]
    assert [p["replan"] for p in paths] == list(range(3, MAX_PATHS + 3))  # the latest MAX_PATHS of the drive
    assert len(paths[-1]["path"]) == MAX_DRAWN and paths[-1]["path"][0] == long[0] and paths[-1]["path"][-1] == long[-1]
    assert paths[-1]["surplus"] == pytest.approx(-0.1 * (MAX_PATHS + 2))
    (_, ev), = st.on_path("r1", schemas.robot_path_msg("r1", "d2", 0.0, "start", [[5, 5], [6, 5]]))  # the next drive
    assert ev["new"] and [p["drive"] for p in st.robots["r1"]["paths"]] == ["d2"]
    with pytest.raises(InputError, match="why must be one of"):
        st.on_path("r1", {**first, "why": "whim"})
    assert st.snapshot()["robots"]["r1"]["paths"][0]["path"] == [[5.0, 5.0], [6.0, 5.0]]


def test_a_drive_result_reaches_the_page_without_its_measurement_columns_and_replan_paths():
    st = TwinState("lab", robots=["r1"])
    n = 3000
    record = {"count": n, "mean_db": -61.5, "hz": 10, "stride": 1, "t": [0.1] * n, "x": [0.0] * n, "y": [0.0] * n,
              "gain_db": [-61.5] * n, "truth": {"events": [{"ap": 0, "kind": "off", "at_s": 3.0}]}}
    replans = [{"t": 0.5 * k, "why": "shortfall", "replan": k, "surplus": -0.2, "path": [[0, 0]] * 100}
               for k in range(100)]
    result = {"robot_id": "r1", "reached": True, "trajectory": [[0.0, 0.0, 0.0, 0.0]], "gain_samples": [[0.0, 0.5]],
              "measurements": record, "replans": replans}
    (_, ev), _ = st.on_drive("d1", "result", {"state": "done", "result": result})
    sent = ev["msg"]["result"]
    assert sent["measurements"] == {"count": n, "mean_db": -61.5, "hz": 10, "stride": 1, "truth": record["truth"]}
    assert len(sent["replans"]) == 64 and sent["replans"][-1] == {"t": 49.5, "why": "shortfall", "replan": 99,
                                                                  "surplus": -0.2}
    assert len(sse("drive", ev)) < 10_000  # not the 12,000 measurement values nor the paths


def test_health_and_vlm_sites_follow_liveliness():
    st = TwinState("lab")
    st.on_health("solver", "solver-1", True, 1.0)
    (_, ev), = st.on_health("solver", "solver-1", False, 2.0)
    assert ev == {"service": "solver", "instance": "solver-1", "alive": False, "since": 2.0}
    st.on_vlm_config({"active": "edge", "order": ["edge", "cloud"], "live": ["edge"]})
    st.on_vlm_site("cloud", True)
    (_, vlm), = st.on_vlm_site("edge", False)
    assert vlm == {"active": "edge", "order": ["edge", "cloud"], "live": ["cloud"]}


def test_a_token_flood_does_not_grow_the_pages_lists_and_the_configured_sites_stay():
    st = TwinState("lab")
    st.on_vlm_config({"active": "edge", "order": ["edge", "cloud"], "live": []})
    for k in range(5000):
        st.on_health("solver", f"fake-{k}", True, 1.0)
        st.on_vlm_site(f"fake-{k}", True)
    assert len(st.services) == MAX_LISTED and len(st.vlm["live"]) == MAX_LISTED
    assert st.counts["unlisted"] == 2 * (5000 - MAX_LISTED)
    assert "edge" in st.on_vlm_site("edge", True)[0][1]["live"]  # a configured site is always listed
    st.on_health("solver", "fake-0", False, 2.0)
    st.on_health("planner", "planner-1", True, 3.0)  # the gone one made room
    assert "planner-1" in st.services and "fake-0" not in st.services


def test_the_map_view_is_the_gain_maps_levels_geometry_and_access_points():
    gmap = default_gainmap("lab")
    view = map_view(gmap, LEVEL_RGB)
    ny, nx = gmap.shape
    levels = np.array(view["levels"]).reshape(ny, nx)
    assert (levels == -1).sum() == np.isnan(gmap.gain).sum() and levels.max() <= 10
    assert np.array_equal(levels, gmap.level)  # row j = 0 first: the page flips it to draw y up
    assert view["extent"] == pytest.approx(list(gmap.extent))
    assert view["normalization"]["db_min"] < view["normalization"]["db_max"]
    assert view["access_points"][0]["x"] == gmap.access_points[0]["position"][0]
    db = [v for v in view["gain_db"] if v is not None]
    assert len(db) == gmap.n_free and all(math.isfinite(v) for v in db)
    assert len(sse("map", view)) < 200_000  # one event, small enough for any browser


# -- the hub: snapshot, then every event, in order ----------------------------------------------------
def test_a_browser_gets_hello_the_snapshot_then_live_events_in_order():
    hub = Hub(TwinState("lab", robots=["r1"]))
    hub.update("on_job", "a", "progress", {"state": "running"})
    q = hub.connect({"read_only": False})
    hub.update("on_pose", "r1", pose(0.0, 1.0))
    hub.update("on_job", "a", "result", {"state": "done", "result": None})
    got = events(q)
    assert [n for n, _ in got] == ["hello", "snapshot", "pose", "job"]
    assert got[1][1]["jobs"] == [["a", {"progress": {"state": "running"}}]]
    assert got[3][1] == {"job": "a", "part": "result", "msg": {"state": "done", "result": None}}


def test_a_browser_that_cannot_keep_up_is_dropped_and_told_to_reconnect():
    hub = Hub(TwinState("lab"), max_queue=5)
    slow = hub.connect({})
    for k in range(10):
        hub.update("on_health", "solver", f"solver-{k}", True, 1.0)
    assert slow not in hub.clients
    assert events(slow)[-1] == (None, None)  # its stream ends; EventSource reconnects from a snapshot
    fresh = hub.connect({})
    assert len(events(fresh)[1][1]["services"]) == 10


def test_events_are_one_json_line_each_and_nan_travels_as_null():
    data = sse("pose", {"robot": "r1", "pose": {"gain": float("nan"), "x": np.float32(1.5)}})
    name, line, blank, end = data.decode().split("\n")
    assert name == "event: pose" and blank == end == ""
    assert json.loads(line.removeprefix("data: ")) == {"robot": "r1", "pose": {"gain": None, "x": 1.5}}


# -- HTTP: actions as client calls, errors with their class, read-only ---------------------------------
class FakeClient:
    """Records the client calls the actions make; `fail` raises on the next call."""

    def __init__(self):
        self.calls, self.fail = [], None

    def _call(self, name, *args, **kw):
        self.calls.append((name, args, kw))
        if self.fail:
            raise self.fail
        return {"v": 1, "kind": "job", "job": "j1", "method": kw.get("method") or "dpwastar", "state": "queued"}

    def submit(self, scene, start, goal, threshold, method=None, *, params=None):
        return self._call("submit", scene, start, goal, threshold, method=method, params=params)

    def navigate(self, scene, robot, *, job=None, reset=False, params=None):
        return self._call("navigate", scene, robot, job=job, reset=reset, params=params)

    def cancel(self, key):
        return self._call("cancel", key)

    def get_one(self, key, **kw):
        self.calls.append(("get_one", (key,), kw))
        return {"active": "edge", "order": ["edge", "cloud"]}

    def use_vlm(self, active, order=None):
        self.calls.append(("use_vlm", (active, order), {}))

    def heatmap(self, scene, **params):
        self.calls.append(("heatmap", (scene,), params))
        return b"\x89PNG fake"

    timeout = 5.0
    replies: list = []  # what `session.get` answers (the uncertainty layer's get)

    @property
    def session(self):
        def get(selector, timeout):
            self.calls.append(("session.get", (selector,), {}))
            return list(self.replies)
        return types.SimpleNamespace(get=get)


SERVICE_KEY = bytes(range(32))


def reply(msg, key="dt/lab/gainmap", signed=True):
    """A Zenoh reply carrying `msg`, signed with SERVICE_KEY (as the gain-map service signs) or not."""
    payload = schemas.encode(msg)
    sig = signing.sign(SERVICE_KEY, key, payload) if signed else None
    return types.SimpleNamespace(err=None, ok=types.SimpleNamespace(
        key_expr=key, payload=zenoh.ZBytes(payload), encoding=schemas.MSGPACK,
        attachment=None if sig is None else zenoh.ZBytes(sig)))


@pytest.fixture(params=[False, True], ids=["full", "read-only"])
def web(request):
    hub, client = Hub(TwinState("lab", robots=["r1"])), FakeClient()
    hello = {"scene": "lab", "read_only": request.param, "methods": method_catalogue()}
    server = WebServer(("127.0.0.1", 0), handler_class(hub, Actions(client, "lab", hub, SERVICE_KEY), hello,
                                                       request.param))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server.server_address[1], client, hub, request.param
    hub.close()
    server.shutdown()
    server.server_close()


def call(port, method, path, body=None, ctype="application/json"):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    data = None if body is None else (body if isinstance(body, bytes) else json.dumps(body).encode())
    conn.request(method, path, data, {"Content-Type": ctype} if data is not None else {})
    r = conn.getresponse()
    out = r.status, dict(r.getheaders()), r.read()
    conn.close()
    return out


def test_the_page_and_its_scripts_are_served_with_a_same_origin_policy(web):
    port, *_ = web
    status, headers, body = call(port, "GET", "/")
    assert status == 200 and headers["Content-Type"].startswith("text/html") and b'src="app.js"' in body
    assert "default-src 'self'" in headers["Content-Security-Policy"]  # nothing from a CDN could load
    for name in ("app.js", "draw.js", "style.css"):
        assert call(port, "GET", f"/{name}")[0] == 200
    assert call(port, "GET", "/../server.py")[0] == 404
    assert b"http" not in call(port, "GET", "/app.js")[2].replace(b"http_", b"")  # no remote URL in the script


def test_the_event_stream_starts_with_hello_and_the_snapshot(web):
    port, _, hub, read_only = web
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    conn.request("GET", "/events")
    r = conn.getresponse()
    assert r.status == 200 and r.getheader("Content-Type") == "text/event-stream"
    lines = [r.fp.readline() for _ in range(8)]
    assert lines[0] == b"retry: 1000\n" and lines[2] == b"event: hello\n"
    assert json.loads(lines[3].removeprefix(b"data: "))["read_only"] is read_only
    assert lines[5] == b"event: snapshot\n"
    hub.update("on_health", "heatmap", "heatmap-1", False, 3.0)
    assert r.fp.readline() == b"event: health\n"
    assert json.loads(r.fp.readline().removeprefix(b"data: "))["alive"] is False
    conn.close()


def test_actions_are_the_clients_calls_and_read_only_refuses_every_post(web):
    port, client, _, read_only = web
    requests = [("/api/plan", {"start": [-2.5, -1], "goal": "2.5,4.5", "threshold": 0.7, "method": "scott",
                               "params": {"n_areas": 2}}),
                ("/api/navigate", {"robot": "r1", "job": "j0", "reset": True, "params": {"realtime": True}}),
                ("/api/cancel", {"kind": "drive", "job": "d7"}),
                ("/api/cancel", {"kind": "plan", "job": "p3"}),
                ("/api/vlm", {"site": "cloud"})]
    replies = [call(port, "POST", path, body) for path, body in requests]
    if read_only:
        assert {s for s, _, _ in replies} == {403} and client.calls == []
        assert json.loads(replies[0][2])["error"] == "read_only"
        return
    assert [s for s, _, _ in replies] == [200] * 5
    assert client.calls == [
        ("submit", ("lab", (-2.5, -1.0), (2.5, 4.5), 0.7), {"method": "scott", "params": {"n_areas": 2}}),
        ("navigate", ("lab", "r1"), {"job": "j0", "reset": True, "params": {"realtime": True}}),
        ("cancel", ("dt/lab/drives/d7",), {}),  # Client.cancel gets <job key>/cancel
        ("cancel", ("dt/lab/jobs/p3",), {}),
        ("get_one", ("dt/vlm/config",), {}), ("use_vlm", ("cloud", ["edge", "cloud"]), {})]
    assert call(port, "GET", "/api/heatmap.png?width=640&job=j1&evil=1")[2] == b"\x89PNG fake"
    assert client.calls[-1] == ("heatmap", ("lab",), {"width": "640", "job": "j1"})


def test_errors_come_back_with_their_message_and_the_status_of_their_class(web):
    port, client, _, read_only = web
    if read_only:  # refused before anything is read or run, whatever the body
        assert call(port, "POST", "/api/plan", b"{not json")[0] == 403 and client.calls == []
        return
    client.fail = Unavailable("no_solver", "no solver instance is alive for scene 'lab'")
    status, _, body = call(port, "POST", "/api/plan", {"start": [0, 0], "goal": [1, 1], "threshold": 0.5})
    assert status == 503 and json.loads(body)["message"] == "no solver instance is alive for scene 'lab'"
    client.fail = InputError("off_map", "start (-9, -1) is off the map")
    assert call(port, "POST", "/api/plan", {"start": [-9, -1], "goal": [1, 1], "threshold": 0.5})[0] == 400
    client.fail = None
    bad = [("/api/plan", {"start": [0], "goal": [1, 1], "threshold": 0.5}, "application/json", 400, "bad_param"),
           ("/api/cancel", {"kind": "other", "job": "x"}, "application/json", 400, "bad_param"),
           ("/api/cancel", {"kind": "plan", "job": "a/b"}, "application/json", 400, "bad_name"),
           ("/api/plan", b"{not json", "application/json", 400, "bad_message"),
           ("/api/plan", {"start": [0, 0]}, "text/plain", 400, "bad_content_type"),  # a cross-site form's type
           ("/api/shutdown", {}, "application/json", 404, "not_found")]
    for path, body, ctype, want, code in bad:
        status, _, reply = call(port, "POST", path, body, ctype)
        assert (status, json.loads(reply)["error"]) == (want, code), path


def test_the_uncertainty_layer_gets_the_signed_std_of_the_current_map_read_only_too(web):
    port, client, _, _ = web
    gmap = default_gainmap("lab")
    cal = calibrate(gmap, [-2.5, -2.4], [-1.0, -1.0], [-50.0, -51.0])
    forged = uncertainty_msg(calibrate(gmap, [0.0], [0.0], [-40.0]))
    client.replies = [reply(forged, signed=False), reply(uncertainty_msg(cal))]
    status, _, body = call(port, "GET", "/api/uncertainty")
    view = json.loads(body)
    assert status == 200 and client.calls[-1] == ("session.get", ("dt/lab/gainmap?uncertainty",), {})
    std = np.array([np.nan if v is None else v for v in view["std"]]).reshape(gmap.shape)  # rows from j = 0
    assert view["version"] == cal.gmap.version and view["samples"] == 2 and view["sigma"] == pytest.approx(4.0, abs=0.01)
    assert np.allclose(std, np.round(cal.std_db, 2), equal_nan=True)
    i, j = np.round((np.array([-2.5, 0.0]) - gmap.origin[0]) / gmap.resolution).astype(int), \
        np.round((np.array([-1.0, 0.0]) - gmap.origin[1]) / gmap.resolution).astype(int)
    assert std[j[0], i[0]] < 1.0 and std[j[1], i[1]] > 3.5  # known where measured, not where forged
    client.replies = [reply(forged, signed=False)]
    status, _, body = call(port, "GET", "/api/uncertainty")
    assert status == 503 and "no signed answer" in json.loads(body)["message"]


def test_scott_dt_view_without_a_system_says_so_with_the_unavailable_exit_code():
    done = subprocess.run([sys.executable, "-m", "client.cli", "view", "--connect", "tcp/127.0.0.1:9", "--no-browser"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 3 and "cannot reach a Zenoh router" in done.stderr


def test_static_mode_has_the_hello_and_the_state_without_the_event_stream(web):
    """`/?static`: the page, drawn from one /api/hello and one /api/state (a headless screenshot)."""
    port, _, hub, read_only = web
    status, headers, body = call(port, "GET", "/?static")
    assert status == 200 and headers["Content-Type"].startswith("text/html") and b"?static" in body
    status, _, body = call(port, "GET", "/api/hello")
    assert status == 200 and json.loads(body)["read_only"] is read_only and json.loads(body)["scene"] == "lab"
    hub.update("on_job", "a", "progress", {"state": "running", "method": "scott-dpwastar"})
    state = json.loads(call(port, "GET", "/api/state")[2])
    assert state["jobs"] == [["a", {"progress": {"state": "running", "method": "scott-dpwastar"}}]]
    app = call(port, "GET", "/app.js")[2]
    assert b'has("static")) loadStatic(); else connect();' in app   # no EventSource in static mode
    assert call(port, "GET", "/api/hello", ctype=None)[0] == 200
    assert call(port, "GET", "/api/nothing")[0] == 404


def test_a_running_jobs_progress_names_its_method():
    """The page lists a running SCoTT job by its method: the job store puts it in every progress."""
    from services._jobs import JobStore
    got = []
    store = types.SimpleNamespace(set_part=lambda job, part, msg: got.append((part, msg)))
    JobStore.progress(store, types.SimpleNamespace(id="j1", state="running", kind="scott-dpwastar"), "scott", 0.05,
                      "SCoTT on VLM site edge")
    assert got[0][0] == "progress" and got[0][1]["method"] == "scott-dpwastar" and got[0][1]["fraction"] == 0.05
