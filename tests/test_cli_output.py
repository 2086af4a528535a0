"""The CLI as a newcomer meets it (issue 23): progress while a job or a search runs, the job id at submit,
`jobs`, SIGTERM as Ctrl-C, `vlm use` of a site that is not live, `up --state-dir`, and output that reads
like a tool's (plan, ask, status, cases, messages).  The system is faked at the client: no router here."""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import client.zenoh_client
from client import cli_plan, cli_services, cli_solve
from client.cli import main
from client.follow import follow
from common import keys
from common.errors import Cancelled, Unavailable

ROOT = Path(__file__).resolve().parents[1]
HANDLE = {"job": "ab12", "keys": {p: f"dt/lab/jobs/ab12/{p}" for p in ("progress", "result", "cancel")},
          "progress": {"stage": "queued", "fraction": 0.0, "message": ""}}
DONE = {"job": "ab12", "state": "done"}
VLM = {"active": "edge", "order": ["edge", "cloud"], "live": ["edge"]}


class FakeClient:
    """What the commands ask of transport.client.Client, answered from a script."""

    def __init__(self, *a, progress=(), config=None, page=None, rows=(), result=None, **kw):
        self.progress, self.config, self.page, self.rows, self.result = progress, config or dict(VLM), page, rows, result
        self.cancelled, self.puts, self.session = [], [], self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def follow(self, handle, on_progress=None):
        for p in self.progress:
            if isinstance(p, BaseException):
                raise p
            if on_progress:
                on_progress(p)
        return self.result or DONE

    def cancel(self, key):
        self.cancelled.append(key)
        return {"job": key.rsplit("/", 1)[-1], "state": "cancelled"}

    def jobs(self, prefix, *, limit=None, after=None):
        self.asked = (prefix, limit, after)
        return self.page

    def get_one(self, key, **kw):
        if key == keys.VLM_CONFIG:
            return self.config
        raise Unavailable("no_launcher", "no launcher")

    def use_vlm(self, site, order):
        self.puts.append((site, order))

    def status(self):
        return list(self.rows)


@pytest.fixture
def fake(monkeypatch):
    made = {}

    def install(**script):
        def make(*a, **kw):
            made["client"] = FakeClient(**script)
            return made["client"]
        monkeypatch.setattr(client.zenoh_client, "Client", make)
        return made
    return install


# -- progress and the job id -------------------------------------------------------------------
def test_off_a_terminal_the_job_id_comes_at_submit_and_each_new_step_as_a_line(capsys):
    steps = [{"stage": "coarse", "fraction": 0.05, "message": "SCoTT: subtask 1 of 3 (coarse): the coarse path"},
             {"stage": "coarse", "fraction": 0.05, "message": "SCoTT: subtask 1 of 3 (coarse): the coarse path"}]
    assert follow(FakeClient(progress=steps), HANDLE, label="plan") == DONE
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "plan ab12 submitted (Ctrl-C cancels it)"
    assert err[1:] == ["plan ab12:   0% queued (0 s)"]  # the same step twice, and within 5 s: no more lines
    assert follow(FakeClient(), HANDLE, bar=False) == DONE and capsys.readouterr().err == ""  # --json: quiet


def test_an_interrupted_follow_cancels_the_job():
    fake = FakeClient(progress=[KeyboardInterrupt()])
    with pytest.raises(Cancelled, match="cancelled plan ab12"):
        follow(fake, HANDLE, label="plan")
    assert fake.cancelled == ["dt/lab/jobs/ab12"]


def test_a_solve_that_searches_past_a_second_says_what_it_is_doing(capsys):
    emit = cli_solve.progress_lines("dpwastar", {})
    emit("progress", {"stage": "incumbent", "message": "incumbent 9.923 m from the quick candidates"})
    emit("path", {"path": []})
    assert capsys.readouterr().err == ""  # a quick search stays quiet
    time.sleep(1.05)
    emit("progress", {"stage": "bounds", "message": "surplus table below 9.9 m; bounds [9.7, 9.9] m"})
    assert capsys.readouterr().err == ("dpwastar (time limit 30 s): surplus table below 9.9 m; bounds [9.7, 9.9] m"
                                       " (1 s)\n")


def test_sigterm_ends_a_command_as_ctrl_c_does():
    """Under `timeout` a followed job must be cancelled: SIGTERM raises KeyboardInterrupt, exit 130."""
    code = ("import sys, time\nfrom client import cli, cli_solve\n"
            "def slow(args):\n    try:\n        print('ready', flush=True)\n        time.sleep(60)\n"
            "    except KeyboardInterrupt:\n        print('cancelling the job', flush=True)\n        raise\n"
            "cli_solve.cmd_solve = slow\nsys.argv = ['scott-dt', 'solve', '--start', '0,0', '--goal', '1,1', "
            "'--gain', '0.5']\nsys.exit(cli.main())\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "ready\n"
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130 and out == "cancelling the job\n"


# -- jobs ---------------------------------------------------------------------------------------
def test_jobs_lists_a_page_newest_first_with_where_the_next_is(fake, capsys):
    page = {"kind": "job_list", "jobs": [{"id": "ab12", "kind": "scott", "state": "running", "created": 86400.0,
                                          "client": "cli-1"}], "next": "ab12", "total": 3}
    made = fake(page=page)
    assert main(["jobs", "--limit", "1"]) == 0
    assert made["client"].asked == ("dt/lab/jobs", 1, None)
    assert capsys.readouterr().out.splitlines() == [
        "id    method  state    submitted (UTC)      client", "ab12  scott   running  1970-01-02 00:00:00  cli-1",
        "1 of 3 jobs under dt/lab/jobs; the next page: --after ab12"]


# -- vlm use ------------------------------------------------------------------------------------
def test_vlm_use_of_a_site_neither_live_nor_configured_is_refused_naming_the_live_ones(fake, capsys):
    made = fake()
    assert main(["vlm", "use", "mars"]) == 2
    assert capsys.readouterr().err == ("scott-dt: error: no VLM site 'mars' is live or configured; live: edge "
                                       "(`scott-dt vlm status` lists them)\n")
    assert main(["vlm", "use", "edge", "--order", "edge,mars"]) == 2
    assert "'mars'" in capsys.readouterr().err and made["client"].puts == []


def test_an_unconfirmed_switch_says_the_access_rules_may_forbid_it(fake, capsys, monkeypatch):
    fake(config={**VLM, "live": ["edge", "cloud"]})  # the planner never takes the put
    clock = iter(range(0, 100, 5))
    monkeypatch.setattr(cli_services, "time", type("T", (), {"monotonic": lambda: next(clock),
                                                             "sleep": lambda s: None}))
    assert main(["vlm", "use", "cloud"]) == 4
    assert "the access rules may not allow this certificate to change the site" in capsys.readouterr().err


# -- up --state-dir -----------------------------------------------------------------------------
def test_up_takes_a_state_dir_and_says_where_logs_and_state_go(monkeypatch, tmp_path):
    import deploy.launcher

    seen = {}
    monkeypatch.setattr(deploy.launcher, "run_forever", lambda launcher: seen.setdefault("l", launcher) and 0)
    assert main(["up", "--log-dir", str(tmp_path / "logs"), "--state-dir", str(tmp_path / "keep")]) == 0
    assert seen["l"].state_dir == tmp_path / "keep"
    assert all(c.env["SCOTT_DT_STATE_DIR"] == str(tmp_path / "keep") for c in seen["l"].children)
    assert deploy.launcher.Launcher(log_dir=tmp_path / "logs").state_dir == tmp_path / "state"


# -- output -------------------------------------------------------------------------------------
RESULT = {"method": "dpwastar", "feasible": True, "reason": "", "path": [[0, 0], [1, 1]], "length": 9.741,
          "avg_gain": 0.7, "threshold": 0.7, "min_gain": 0.1, "optimal": True, "lower_bound": 9.741, "time_s": 0.02,
          "solver": "solver-1", "map_version": "v1", "infeasible": None}


@pytest.mark.parametrize("optimal, words", [(True, "optimal: yes (proven)"),
                                            (None, "optimal: n/a (this method proves none)")])
def test_plan_prints_words_not_python_values(capsys, optimal, words):
    cli_plan._print_result({"state": "done", "job": "ab12", "result": {**RESULT, "optimal": optimal}}, 0.25, None)
    out = capsys.readouterr().out
    assert out.splitlines() == [
        "dpwastar: feasible, length 9.741 m over 2 waypoints, average gain 0.700 (G = 0.7), minimum 0.1",
        f"  {words}", "  solver solver-1 20.0 ms, round trip 250.0 ms; job ab12; map v1"]
    assert not re.search(r"True|None|,\s*$", out, re.M)


def test_ask_reports_the_round_trip_it_took(fake, capsys, monkeypatch):
    made = fake(result={"job": "ab12", "state": "done", "result": {**RESULT, "request": {"mapping": "door -> window"}}})
    monkeypatch.setattr(FakeClient, "ask", lambda self, scene, text: (time.sleep(0.02), HANDLE)[1], raising=False)
    monkeypatch.setattr(FakeClient, "declare_subscriber", lambda self, key, cb: type("S", (), {
        "undeclare": lambda s: None})(), raising=False)
    assert main(["ask", "from the door to the window with G 0.7"]) == 0 and made
    trip = re.search(r"round trip ([0-9.]+) ms", capsys.readouterr().out)
    assert trip and float(trip.group(1)) >= 20.0


def test_status_shows_each_value_in_full_and_no_none(fake, capsys):
    source = {"backend": "sionna", "url": "http://10.0.0.7:8000/very/long/path", "samples": 4096}
    fake(rows=[{"service": "gainmap", "instance": "gainmap-1", "version": "1", "uptime_s": 5.0, "details": {
        "host": "h", "pid": 7, "scene": "lab", "map_source": source, "update_samples": None}}])
    assert main(["status"]) == 0
    flat = "".join(capsys.readouterr().out.split())  # the table folds a long value across lines
    assert json.dumps(source, separators=(",", ":")).replace(" ", "") in flat and "None" not in flat


def test_cases_times_each_search_after_the_warm_up(capsys, monkeypatch):
    import common.planners

    calls, real = [], common.planners.plan
    monkeypatch.setattr(common.planners, "plan", lambda gmap, m, req: calls.append((m, req.start)) or
                        real(gmap, m, req))
    assert main(["cases"]) == 0
    first = calls[0][1]
    assert [m for m, _ in calls[:3]] == ["astar", "nwastar", "dpwastar"] and calls[3] == ("astar", first)
    assert len(calls) == 3 + 9 and "times without the one-off warm-up" in capsys.readouterr().out


def test_the_ng_limit_reads_as_what_to_do():
    from common.planners.dpwastar import NG_FULL

    assert "ng-" not in NG_FULL and "relaxation" not in NG_FULL
    assert "optimality not proven" in NG_FULL and "time_limit" in NG_FULL and "focus" in NG_FULL


def test_an_unknown_map_lists_the_bundled_scenes(capsys):
    assert main(["solve", "--map", "nosuchscene", "--start", "0,0", "--goal", "1,1", "--gain", "0.5"]) == 2
    assert capsys.readouterr().err == ("scott-dt: error: map file 'nosuchscene' does not exist, and no bundled "
                                       "scene has that name (bundled: floor, lab, lab-2ap)\n")


def test_solve_help_lists_only_the_solvers_parameters(capsys):
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    text = capsys.readouterr().out
    assert "--time-limit" in text and "--lambda" in text
    assert not {"--n-areas", "--text-mode", "--template", "--widen"} & set(re.findall(r"--[a-z-]+", text))


def test_the_examples_readme_quotes_what_result_json_holds():
    result = json.loads((ROOT / "examples" / "result.json").read_text())
    line = next(x for x in (ROOT / "examples" / "README.md").read_text().splitlines() if "`result.json`" in x)
    assert f"{result['length']:.3f} m, average gain {result['avg_gain']:.3f}" in line
