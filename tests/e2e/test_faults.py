"""End to end under faults: killed services, a killed planner, a router restart (the whole fault table:
test_fault_suite.py)."""

import os
import signal
import time

import pytest

from common import keys
from common.scenarios import PAPER_SCENARIOS
from common.errors import ScottError, Unavailable
from services._runtime import alive as live
from tests.e2e.conftest import wait_for

CASE = PAPER_SCENARIOS[0]


def alive(client) -> set[str]:
    return {instance for _, instance in live(client.session)}


def plan_ok(client, method="astar") -> dict:
    msg = client.submit("lab", CASE.start, CASE.goal, CASE.threshold, method, wait=True)
    assert msg["kind"] == "result" and msg["state"] == "done"
    return msg


def kill(system, instance: str) -> None:
    os.kill(system.pid(instance), signal.SIGKILL)


def test_a_killed_solver_leaves_status_at_once_others_carry_on_and_it_is_restarted(system, client):
    kill(system, "solver-1")
    gone = wait_for(lambda: "solver-1" not in alive(client), 5, "solver-1 leaves the liveliness")
    print(f"solver-1 left status {gone * 1e3:.0f} ms after SIGKILL")
    assert {plan_ok(client)["result"]["solver"] for _ in range(4)} == {"solver-2"}
    back = wait_for(lambda: "solver-1" in alive(client), 30, "the launcher restarts solver-1")
    print(f"solver-1 back {back:.1f} s later")
    wait_for(lambda: {plan_ok(client)["result"]["solver"] for _ in range(4)} == {"solver-1", "solver-2"}, 10,
             "the planner uses solver-1 again")


def test_queries_to_a_killed_planner_fail_fast_and_work_again_after_its_restart(system, client):
    kill(system, "planner-1")
    wait_for(lambda: "planner-1" not in alive(client), 5, "planner-1 leaves the liveliness")
    t0 = time.monotonic()
    with pytest.raises(Unavailable) as e:
        client.submit("lab", CASE.start, CASE.goal, CASE.threshold, "astar", wait=True)
    print(f"query to the dead planner failed in {(time.monotonic() - t0) * 1e3:.0f} ms: {e.value.message}")
    assert e.value.code == "unavailable" and "dt/lab/plan" in e.value.message
    assert time.monotonic() - t0 < 5  # not the 10 s query timeout
    wait_for(lambda: "planner-1" in alive(client), 30, "the launcher restarts planner-1")
    plan_ok(client)


def test_with_no_live_solver_an_accepted_plan_waits_for_one_and_completes(system, client):
    """Issue 11: an accepted job waits (bounded, the planner's --solver-wait) for a solver to come back
    instead of failing `no_solver` at once."""
    pids = [system.pid(i) for i in ("solver-1", "solver-2")]
    with system.lock:  # hold the supervisor so that neither solver comes back during the check
        for pid in pids:
            os.kill(pid, signal.SIGKILL)
        wait_for(lambda: not {"solver-1", "solver-2"} & alive(client), 5, "both solvers leave")
        time.sleep(0.2)  # the planner's liveliness subscriber sees them go
        handle = client.submit("lab", CASE.start, CASE.goal, CASE.threshold, "astar")
        time.sleep(1.0)
        assert client.get_one(keys.job("lab", handle["job"]))["state"] in ("queued", "running")
    msg = client.follow(handle)  # the supervisor restarts the solvers now
    assert msg["state"] == "done" and msg["result"]["solver"] in ("solver-1", "solver-2")
    system.wait_healthy(30)


def _ok(client) -> bool:
    try:
        return plan_ok(client)["state"] == "done"
    except ScottError:
        return False


def test_after_a_router_restart_every_service_reconnects_by_itself(system, client):
    kill(system, "router")
    wait_for(lambda: "router" not in alive(client), 5, "the router is gone")
    took = system.wait_healthy(30)
    print(f"all {len(system.expected)} processes healthy again {took:.1f} s after the router came back")
    wait_for(lambda: _ok(client), 10, "the client's own session reconnects and plans work again")
    assert plan_ok(client, "dpwastar")["result"]["feasible"]


def test_a_solver_killed_in_mid_solve_hands_the_job_to_another(system, client):
    system.wait_healthy(30)
    # a query DP-WA* cannot prove within its budget: it runs the full 3 s, so it is surely mid-solve
    hard = dict(start=(1.5, -1.0), goal=(-1.5, -1.0), gain=0.75)
    handle = client.submit("lab", hard["start"], hard["goal"], hard["gain"], "dpwastar", params={"time_limit": 3.0})
    wait_for(lambda: client.get_one(keys.job("lab", handle["job"]))["state"] == "running", 5, "the job runs")
    busy = client.get_one(keys.job("lab", handle["job"]))["progress"]["message"].rsplit(" ", 1)[1]
    kill(system, busy)
    result = client.follow(handle)
    assert result["state"] == "done" and result["result"]["solver"] != busy
    # within 3 s the other solver returns its best answer so far: not proven, maybe without a path
    assert result["result"]["method"] == "dpwastar" and result["result"]["optimal"] is False
