"""`eval --resume DIR` finishes the request stored in DIR: an interrupted evaluation (a planner client that
is interrupted part-way) resumed plans only the missing runs of that request, whatever the defaults say.
While a run's job runs, its progress is shown (on stderr), and Ctrl-C then cancels the job."""

import argparse
import io
import json

import pytest
from rich.console import Console

from client import cli_eval
from common import keys
from common.errors import Cancelled, InputError


class Interrupting:
    """The planner as the evaluation sees it: every plan answers 'no path'; the `stop_at`-th submit is a Ctrl-C.
    With `progress`, a plan is a job whose progress messages (a KeyboardInterrupt: a Ctrl-C) come as it is followed."""
    submitted: list = []
    stop_at: int | None = None
    progress: list = []
    cancelled: list = []

    def __init__(self, connect, config=None):
        self.active = "edge"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def get_one(self, key):
        assert key in (keys.VLM_CONFIG, keys.gainmap("lab"))
        return {"active": self.active, "order": ["edge"], "live": ["edge", "cloud"]}

    def use_vlm(self, site, order=None):
        self.active = site

    def status(self):
        return []

    def submit(self, scene, start, goal, threshold, method, params=None, wait=True):
        if len(self.submitted) + 1 == self.stop_at:
            raise KeyboardInterrupt
        self.submitted.append((method, dict(params)))
        done = {"kind": "result", "state": "done", "job": "j", "result": {"method": method, "path": None}}
        if self.progress:
            return {"kind": "job", "job": "j", "keys": {k: f"dt/{scene}/jobs/j/{k}" for k in ("progress", "result")}}
        return done

    def follow(self, handle, on_progress=None):
        for p in self.progress:
            if isinstance(p, BaseException):
                raise p
            on_progress(p)
        return {"kind": "result", "state": "done", "job": "j", "result": {"method": "scott", "path": None}}

    def cancel(self, key):
        self.cancelled.append(key)


@pytest.fixture
def evaluate(monkeypatch):
    """Run `scott-dt ARGS` against the fake planner; what was submitted, the report's records, the console."""
    import client.zenoh_client
    import common.evaluation.write
    import common.schemas

    reported = {}
    monkeypatch.setattr(client.zenoh_client, "Client", Interrupting)
    monkeypatch.setattr(common.schemas, "gainmap_from_msg", lambda msg: None)
    monkeypatch.setattr(common.evaluation.write, "write_report",
                        lambda out, gmap, scenarios, chosen, methods, sites, records, vlm: reported.update(
                            chosen=[s.name for s in chosen], methods=methods, sites=sites,
                            keys=sorted(r["key"] for r in records)) or {"figures": []})
    monkeypatch.setattr(common.evaluation.write, "print_report", lambda report, console: None)

    def run(argv, stop_at=None, progress=()):
        Interrupting.submitted, Interrupting.stop_at, Interrupting.progress = [], stop_at, list(progress)
        Interrupting.cancelled = []
        out = io.StringIO()
        monkeypatch.setattr(cli_eval, "console_for_tables", lambda: Console(file=out, width=200))
        sub = argparse.ArgumentParser().add_subparsers()
        cli_eval.register(sub)
        args = sub.choices[argv[0]].parse_args([*argv[1:], "--connect", "tcp/127.0.0.1:1", "--no-reference"])
        args.config = None
        cli_eval.cmd_eval(args)
        return Interrupting.submitted, reported, out.getvalue()
    return run


ASKED = ["eval", "--scenario", "path2", "--method", "astar", "--method", "scott", "--runs", "2",
         "--scott-param", "n_areas=2", "--temperature", "0.5", "--seed", "7"]


def test_a_resumed_evaluation_plans_only_the_missing_runs_of_the_stored_request(evaluate, tmp_path):
    with pytest.raises(Cancelled, match="--resume"):  # A* and SCoTT's first run on edge are stored, then Ctrl-C
        evaluate([*ASKED, "--out", str(tmp_path)], stop_at=3)
    stored = json.loads((tmp_path / "request.json").read_text())
    assert (stored["scenarios"], stored["methods"], stored["runs"], stored["sites"]) == \
        (["path2"], ["astar", "scott"], 2, ["edge", "cloud"])
    assert sorted(p.name for p in (tmp_path / "runs").glob("*.json")) == ["path2.astar.-.0.json",
                                                                          "path2.scott.edge.0.json"]
    submitted, reported, printed = evaluate(["eval", "--resume", str(tmp_path)])  # the defaults: 10 runs, all
    # the rest of that request, with its parameters and sampling: SCoTT run 2 on edge, runs 1 and 2 on cloud
    assert submitted == [("scott", {"n_areas": "2", "temperature": 0.5, "seed": 7 + k}) for k in (1, 0, 1)]
    assert "5 runs (2 done before)" in printed
    assert reported == {"chosen": ["path2"], "methods": ["astar", "scott"], "sites": ["edge", "cloud"],
                        "keys": ["path2.astar.-.0", "path2.scott.cloud.0", "path2.scott.cloud.1",
                                 "path2.scott.edge.0", "path2.scott.edge.1"]}
    assert evaluate(["eval", "--resume", str(tmp_path), *ASKED[1:]])[0] == []  # the same flags agree: nothing left


def test_a_flag_that_contradicts_the_stored_request_is_an_error_naming_it(evaluate, tmp_path):
    evaluate([*ASKED, "--out", str(tmp_path / "one"), "--vlm-site", "cloud"])
    assert json.loads((tmp_path / "one" / "request.json").read_text())["sites"] == ["cloud"]  # as asked
    evaluate([*ASKED, "--out", str(tmp_path)])
    for more, named in ((["--runs", "10"], "--runs 10 (stored: 2)"),
                        (["--method", "astar"], "--method astar (stored: astar, scott)"),
                        (["--vlm-site", "edge"], "--vlm-site edge (stored: edge, cloud)"),
                        (["--seed", "0", "--scott-param", "n_areas=3"], "--scott-param n_areas=3 (stored: n_areas=2)")):
        with pytest.raises(InputError, match="say otherwise") as e:
            evaluate(["eval", "--resume", str(tmp_path), *more])
        assert e.value.code == "bad_resume" and named in e.value.message
    assert "--seed 0 (stored: 7)" in e.value.message  # every contradicting flag is named


def test_a_folder_without_a_stored_request_is_refused(evaluate, tmp_path):
    (tmp_path / "runs").mkdir()
    with pytest.raises(InputError, match="no stored request") as e:
        evaluate(["eval", "--resume", str(tmp_path)])
    assert e.value.code == "bad_resume"


STEPS = [{"stage": "focus", "fraction": 0.3, "message": "SCoTT: subtask 2 of 3 (focus): the focus areas"},
         {"stage": "refine", "fraction": 0.5, "message": "SCoTT: subtask 3 of 3 (refine): area 2 of 4"}]


def test_a_run_shows_its_jobs_progress_while_it_runs(evaluate, tmp_path, capsys):
    """Off a terminal: the job's id at submit and its steps as lines on stderr within the run, rate-limited (the
    second step comes within 5 s of the first: no line); the console's lines stay on stdout."""
    evaluate(["eval", "--scenario", "path2", "--method", "scott", "--runs", "1", "--vlm-site", "edge",
              "--out", str(tmp_path)], progress=STEPS)
    assert capsys.readouterr().err.splitlines() == [
        "    plan j submitted (Ctrl-C cancels it)",
        "    plan j:  30% SCoTT: subtask 2 of 3 (focus): the focus areas (0 s)"]


def test_ctrl_c_while_a_run_is_followed_cancels_its_job_and_says_how_to_resume(evaluate, tmp_path):
    with pytest.raises(Cancelled, match=f"--resume {tmp_path}"):
        evaluate(["eval", "--scenario", "path2", "--method", "scott", "--runs", "1", "--vlm-site", "edge",
                  "--out", str(tmp_path)], progress=[STEPS[0], KeyboardInterrupt()])
    assert Interrupting.cancelled == ["dt/lab/jobs/j"]       # the job does not run on for nobody
    assert not list((tmp_path / "runs").glob("*.json"))      # and the run is not stored: a resume plans it again
