"""The twin's loop on the command line (issue 22): `scott-dt drive --truth/--truth-off/--replan` sends the truth and
the replanning settings with the drive and prints each replan; `scott-dt map uncertainty` draws the calibrated
map's std; `scott-dt map reset` puts the calibration reset and waits for the prior.  No router: a fake client
stands where client.zenoh_client.Client is (the real system: tests/e2e/test_twin.py)."""

import json

import cv2
import numpy as np
import pytest

import client.cli_robot as cli_robot
import client.zenoh_client as zenoh_client
from client.cli import main
from common import schemas
from common.dtmap import default_gainmap
from common.twin.calibrate import calibrate, uncalibrated, uncertainty_msg

RESULT = {"robot_id": "r1", "reached": True, "message": "", "sim_time_s": 20.0, "wall_time_s": 1.0,
          "real_time_factor": 20.0, "collision_count": 0, "collisions": [], "driven_length": 5.0,
          "planned_length": 5.0, "tracking_error_rms": 0.01, "tracking_error_max": 0.02, "experienced_gain": 0.71,
          "planned_gain": 0.7, "threshold": 0.7,
          "measurements": {"count": 200, "mean_db": -61.2, "t": [], "x": [], "y": [], "gain_db": []},
          "replans": [{"replan": 1, "t": 6.5, "why": "map_changed", "surplus": -0.4, "map_version": "ab12"},
                      {"replan": 2, "t": 11.0, "why": "shortfall", "surplus": -1.25}]}


class FakeClient:
    """What the commands call, recorded: navigate's arguments, gets (answered from `answers`), puts."""

    answers: dict = {}
    calls: list = []

    def __init__(self, *args, **kw):
        self.session = self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def navigate(self, scene, robot, path=None, **kw):
        FakeClient.calls.append(("navigate", scene, robot, kw))
        return {"job": "d1"}

    def get_one(self, selector, **kw):
        FakeClient.calls.append(("get", selector))
        answer = FakeClient.answers[selector]
        return answer.pop(0) if isinstance(answer, list) else answer

    def put(self, key, payload, **kw):
        FakeClient.calls.append(("put", key, schemas.decode(payload)))


@pytest.fixture
def fake(monkeypatch):
    FakeClient.calls, FakeClient.answers = [], {}
    monkeypatch.setattr(zenoh_client, "Client", FakeClient)
    monkeypatch.setattr(cli_robot, "follow", lambda client, handle, **kw: {"state": "done", "result": RESULT})
    return FakeClient


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out + err


def test_drive_sends_the_truth_and_the_replan_settings_and_prints_each_replan(fake, capsys, tmp_path):
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"shadowing_db": 3.0, "events": [{"ap": 1, "kind": "power", "at_s": 2, "delta_db": -6}]}))
    code, text = run(capsys, "drive", "--job", "p1", "--truth", str(truth), "--truth-off", "0@0.3",
                     "--replan", "window_m=2", "on_map_change=true")
    assert code == 0
    (_, scene, robot, kw), = [c for c in fake.calls if c[0] == "navigate"]
    assert (scene, robot, kw["job"]) == ("lab", "r1", "p1")
    assert kw["truth"] == {"shadowing_db": 3.0, "events": [{"ap": 1, "kind": "power", "at_s": 2, "delta_db": -6},
                                                            {"ap": 0, "kind": "off", "at_fraction": 0.3}]}
    assert kw["replan"] == {"window_m": 2, "on_map_change": True}
    assert "measured the path gain 200 times (mean -61.2 dB)" in text and "2 replan(s):" in text
    assert "replan 1 at t = 6.5 s: map_changed, surplus -0.40, map ab12" in text
    assert "replan 2 at t = 11.0 s: shortfall, surplus -1.25" in text


def test_a_plain_drive_sends_neither_and_replan_alone_asks_for_the_defaults(fake, capsys):
    assert run(capsys, "navigate", "--job", "p1")[0] == 0
    assert run(capsys, "navigate", "--job", "p1", "--replan", "--truth", '{"noise_db": 1}')[0] == 0
    plain, loop = [c[3] for c in fake.calls if c[0] == "navigate"]
    assert "truth" not in plain and "replan" not in plain  # the navigate helper's call of before
    assert loop["replan"] == {} and loop["truth"] == {"noise_db": 1, "events": []}


@pytest.mark.parametrize("argv, words", [
    (["--truth-off", "one"], "--truth-off must be AP[@FRACTION]"),
    (["--truth-off", "0@1.5"], "'at_fraction' must be a number in [0, 1]"),
    (["--truth", '{"noise": 1}'], "unknown truth parameter(s) noise"),
    (["--truth", "{not json"], "--truth is not a JSON object"),
    (["--replan", "every_s"], "--replan takes K=V pairs"),
    (["--replan", "every_s=2"], "unknown parameter(s) every_s"),
    (["--replan", "method=scott"], "replan parameter 'method' must be one of"),
])
def test_a_bad_truth_or_replan_is_one_line_and_exit_2_before_any_drive(fake, capsys, argv, words):
    code, text = run(capsys, "drive", "--job", "p1", *argv)
    assert code == 2 and words in text and len(text.strip().splitlines()) == 1
    assert not [c for c in fake.calls if c[0] == "navigate"]


def test_map_uncertainty_draws_the_std_of_the_running_twins_map(fake, capsys, tmp_path):
    gmap = default_gainmap("lab")
    cal = calibrate(gmap, np.linspace(-2.5, 2.5, 40), np.full(40, -1.0), np.full(40, -55.0))
    fake.answers = {"dt/lab/gainmap?uncertainty": schemas.decode(schemas.encode(uncertainty_msg(cal))),
                    "dt/lab/gainmap": schemas.decode(schemas.encode(schemas.gainmap_msg(cal.gmap)))}
    out = tmp_path / "std.png"
    code, text = run(capsys, "map", "uncertainty", "--out", str(out), "--width", "640")
    assert code == 0 and f"map {cal.gmap.version}, calibrated from 40 measurements in {cal.cells} cells" in text
    finite = cal.std_db[np.isfinite(cal.std_db)]
    assert f"std {finite.min():.2f}..{finite.max():.2f} dB" in text
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 640  # the map and its colour bar in dB


def test_map_reset_puts_the_calibration_reset_and_waits_for_the_prior(fake, capsys):
    gmap = default_gainmap("lab")
    calibrated = calibrate(gmap, [-2.5], [-1.0], [-50.0]).gmap
    fake.answers = {"dt/lab/gainmap": [schemas.decode(schemas.encode(schemas.gainmap_msg(m)))
                                       for m in (calibrated, uncalibrated(gmap).gmap)]}
    code, text = run(capsys, "map", "reset")
    assert code == 0 and f"the map is the prior again (version {gmap.version})" in text
    assert fake.calls[0] == ("put", "dt/lab/config", {"v": 1, "kind": "calibration_reset"})
    assert [c for c in fake.calls if c[0] == "get"] == [("get", "dt/lab/gainmap")] * 2


def test_map_reset_that_the_twin_does_not_follow_times_out_with_exit_4(fake, capsys):
    calibrated = calibrate(default_gainmap("lab"), [-2.5], [-1.0], [-50.0]).gmap
    fake.answers = {"dt/lab/gainmap": schemas.decode(schemas.encode(schemas.gainmap_msg(calibrated)))}
    code, text = run(capsys, "map", "reset", "--wait", "0.3")
    assert code == 4 and "still calibrated 0.3 s after the reset" in text
