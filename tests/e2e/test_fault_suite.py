"""The fault-injection suite (issue 11, section 2) on the real processes, loopback only: kill -9 each
service in turn during a burst of plan queries, a SCoTT job and a robot run; a router restart mid-run;
the VLM site's server hangs, answers 500, answers garbage, dies mid-run; a SIGSTOPped solver is found
frozen, reported and replaced.  Each scenario runs once (benchmarks/faults.py runs them more often)
and must lose no job: every accepted job completes or fails with a specific code, and the faulted
instance is healthy again.  The table of every row is printed at the end (`-s` shows it)."""

import os
import signal

import pytest

from benchmarks import faults
from benchmarks.faultkit import UNCLEAR, Tally, table
from client.zenoh_client import Client
from tests.e2e.conftest import cli_json, wait_for

TALLIES: dict[str, Tally] = {}


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    with faults.bring_up(tmp_path_factory.mktemp("faults")) as rig:
        yield rig
    print("\n" + table(list(TALLIES.values())))


def run(rig, name: str) -> Tally:
    outcomes, recovery = faults.SCENARIOS[name](rig)
    tally = TALLIES.setdefault(name, Tally(name))
    tally.add(outcomes, recovery)
    print(f"\n{table([tally])}")
    return tally


def assert_nothing_lost(tally: Tally) -> None:
    assert tally.accepted >= 1, "the workload got no job accepted at all"
    lost = tally.codes("lost")
    assert not lost, f"{tally.fault}: {tally.count('lost')} accepted job(s) lost ({lost})"
    for kind in ("failed", "refused"):
        for what_code in tally.codes(kind):
            assert what_code.split(":", 1)[1] not in UNCLEAR, f"{tally.fault}: a {kind} job without a specific code"


@pytest.mark.parametrize("service", list(faults.KILLED))
def test_kill_9_of_each_service_mid_run_loses_no_job_and_it_comes_back(rig, service):
    tally = run(rig, f"kill -9 {service}")
    assert tally.recovery_s, f"{faults.KILLED[service]} did not answer its health get again"
    assert_nothing_lost(tally)
    if service == "solver":  # a vanished solver's job is retried on the other one
        assert tally.count("completed") == tally.accepted, tally.codes("failed")


def test_a_router_restart_mid_run_loses_no_job_and_everything_reconnects(rig):
    tally = run(rig, "router restart")
    assert tally.recovery_s, "not every process was healthy again after the router restart"
    assert_nothing_lost(tally)
    # an accepted job waits for the router (and its solvers) to come back: it gets its result
    assert tally.count("completed") == tally.accepted, tally.codes("failed")


@pytest.mark.parametrize("mode", faults.VLM_MODES)
def test_a_misbehaving_vlm_server_fails_scott_jobs_clearly_and_the_site_stays_up(rig, mode):
    tally = run(rig, f"vlm {mode}")
    assert_nothing_lost(tally)
    assert rig.up.expected <= rig.up.healthy()
    scott = [o for o in tally.outcomes if o.what == "scott"]
    assert len(scott) == 2
    for o in scott:  # done (fell back to full DP-WA*) with the site's failure recorded, or failed with a code
        codes = o.notes if o.kind == "completed" else (o.code,)
        assert codes and not set(codes) & set(UNCLEAR), o


def test_a_sigstopped_solver_is_reported_frozen_replaced_and_its_jobs_finish_elsewhere(rig):
    old = rig.up.pid("solver-1")
    tally = run(rig, "SIGSTOP solver")
    assert tally.recovery_s, "the frozen solver was not replaced"
    assert_nothing_lost(tally)
    assert tally.count("completed") == tally.accepted  # a frozen solver is no reason for a job to fail
    row = next(r for r in rig.up.report() if r["instance"] == "solver-1")
    assert row["frozen"] >= 1 and row["last_fault"]["fault"] == "frozen" and row["last_fault"]["pid"] == old
    assert row["last_fault"]["silent_s"] >= rig.up.frozen_s and rig.up.pid("solver-1") != old


def test_status_shows_the_launchers_states_and_a_frozen_instance(rig):
    """`scott-dt status` reads the launcher: a SIGSTOPped heatmap shows `frozen` there before it is back."""
    from client.cli_services import launcher_children, with_launcher_states

    pid = rig.up.pid("heatmap-1")
    os.kill(pid, signal.SIGSTOP)
    try:
        with Client(rig.up.connect) as c:
            def state():
                rows = with_launcher_states(c.status(), launcher_children(c))
                return next((r["state"] for r in rows if r["instance"] == "heatmap-1"), None)
            wait_for(lambda: state() == "frozen", 30, "status reports heatmap-1 frozen", poll_s=0.1)
            wait_for(lambda: state() == "up" and rig.up.pid("heatmap-1") != pid, 60, "heatmap-1 replaced", poll_s=0.2)
        row = next(r for r in cli_json(rig.up, "status") if r["instance"] == "heatmap-1")  # `scott-dt status --json`
        assert row["state"] == "up" and row["frozen"] >= 1 and row["last_fault"]["fault"] == "frozen"
        assert row["details"]["pid"] != pid
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
