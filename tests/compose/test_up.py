"""What a user does through `docker compose up --wait`, on the real engine (tests/compose/conftest.py).

Run alone: `python -m pytest -q tests/compose -x`.  The tests share one stack and run in file order.
"""

import json
import os
import signal
import time

import pytest

from deploy import engine
from deploy.services import SERVICES
from deploy.secure import write_secure
from deploy.secure.__main__ import compose_env
from deploy.secure.configs import write_config
from tests.compose.conftest import HOLDER, TCP, TLS, leftovers, wait_for

SMALL = ("--n-areas", "1", "--max-rounds", "0")  # SCoTT in a few model calls (10-20 s each on 2 busy cores)
EXPECTED = {"router", *(n for s in SERVICES for n in (s.instances() if s.replicas > 1 else [s.name]))}


def timed(step: str):
    t0 = time.monotonic()
    return lambda: engine.log(step, t0)


def test_every_service_is_healthy(stack):
    health = stack.health()
    assert len(EXPECTED) == 11 and set(health) == EXPECTED | {HOLDER, "keys"}, health  # no cloud site yet
    assert health.pop("keys")[0] == "exited" and health.pop(HOLDER) == ("running", "")
    assert all(h == ("running", "healthy") for h in health.values()), health


def test_status_and_plans_through_the_planner_key_from_a_client_container(stack):
    done = timed("check: status, DP-WA* plan, SCoTT plan")
    rows = json.loads(stack.client("scott-dt", "status", "--json").stdout)
    instances = {r["service"] if r["service"] != "solver" else r["instance"] for r in rows}
    assert EXPECTED <= instances | {"router"}, rows
    plan = json.loads(stack.client("scott-dt", "plan", "--from", "-2.5,-1", "--to", "2.5,4.5", "--gain", "0.7",
                                   "--method", "dpwastar", "--json").stdout)
    assert plan["state"] == "done" and len(plan["result"]["path"]) > 1
    scott = json.loads(stack.client("scott-dt", "plan", "--from", "-2.5,-1", "--to", "2.5,4.5", "--gain", "0.7",
                                    "--method", "scott", *SMALL, "--json").stdout)
    assert scott["state"] == "done", scott.get("error")
    assert scott["result"]["scott"]["sites"] == ["edge"], scott["result"]["scott"]["sites"]  # the bundled model
    done()


def test_rest_plan_query_with_curl(stack):
    """README's curl line, through the router's REST plugin (zenohd's: only with the real eclipse/zenoh)."""
    if stack.images["router"] != engine.ZENOH:
        pytest.skip("the REST plugin is zenohd's: eclipse/zenoh cannot be had here (the project's router stands in)")
    out = stack.client("curl", "-sf", "http://127.0.0.1:8000/dt/lab/plan?start=-2.5,-1;goal=2.5,4.5;gain=0.7;"
                       "method=astar;wait=true;encoding=json")
    replies = json.loads(out.stdout)  # the REST plugin: a list of {key, value, encoding, ...}
    result = replies[0]["value"]
    result = json.loads(result) if isinstance(result, str) else result
    assert result["kind"] == "result" and result["result"]["length"] > 0, out.stdout[-2000:]


@pytest.mark.parametrize("service", ["planner", "solver-1", "modelserver"])
def test_a_killed_service_comes_back_and_no_accepted_job_is_lost(stack, service):
    """The service's process killed (SIGKILL from the host, as a crash or the OOM killer does) while jobs
    are in flight.  Not `docker kill`: the engine counts that as an operator's stop, and no restart
    policy restarts a container stopped by hand (Docker's documented rule; measured here, exit 137, no
    restart)."""
    done = timed(f"check: docker kill {service} mid-load")
    before = stack.inspect(service)
    method, fast = ("scott", "2") if service == "modelserver" else ("astar", "4")  # the model busy with SCoTT's calls
    handles = stack.client("python", "jobs.py", "submit", fast, "4", method).stdout
    os.kill(before["State"]["Pid"], signal.SIGKILL)  # a crash: `docker kill` is a manual stop, never restarted
    killed = timed(f"  {service} killed -> restarted")
    wait_for(lambda: (s := stack.inspect(service))["RestartCount"] > before["RestartCount"]
             and s["State"]["Running"], 120, f"{service} restarted by its policy")
    killed()
    killed = timed(f"  {service} restarted -> healthy")
    wait_for(lambda: stack.inspect(service)["State"]["Health"]["Status"] == "healthy", 180, f"{service} healthy")
    killed()
    ends = json.loads(stack.client("python", "jobs.py", "follow", stdin=handles).stdout)
    assert len(ends) == int(fast) + 4 and all(e["state"] == "done" for e in ends), ends
    done()


def test_the_vlm_swaps_from_edge_to_cloud(stack):
    stack.up(profiles=("cloud",))  # what an operator does: add the cloud site, then switch to it
    assert stack.health()["modelserver-cloud"] == stack.health()["vlm-cloud"] == ("running", "healthy")
    done = timed("check: VLM swap edge -> cloud")
    stack.client("scott-dt", "vlm", "use", "cloud")
    status = stack.client("scott-dt", "vlm", "status", "--json").stdout
    assert json.loads(status)["config"]["active"] == "cloud", status
    scott = json.loads(stack.client("scott-dt", "plan", "--from", "-2.5,-1", "--to", "2.5,4.5", "--gain", "0.7",
                                    "--method", "scott", *SMALL, "--json").stdout)
    assert scott["state"] == "done", scott.get("error")
    assert scott["result"]["scott"]["sites"] == ["cloud"], scott["result"]["scott"]["sites"]
    stack.client("scott-dt", "vlm", "use", "edge")
    done()


def test_the_secure_profile_refuses_a_client_without_a_certificate(stack, tmp_path):
    """`python -m deploy.secure`, then `docker compose --env-file pki/secure.env --profile secure up` (the router
    alone: what lets a client in), after the plain stack is down: TLS only, and a client certificate required."""
    stack.compose("down", "-v", timeout=300)
    done = timed("check: secure profile")
    pki = write_secure(tmp_path / "pki")
    no_cert = write_config(pki.root / "no-cert.json5", {"mode": "client", "transport": {"link": {"tls": {
        "root_ca_certificate": str(pki.root / "ca.pem"), "enable_mtls": True}}}}, "the CA, no certificate")
    env = {**dict(line.split("=", 1) for line in compose_env(pki.root).splitlines() if "=" in line),
           "SCOTT_DT_COMPOSE_CONNECT": TLS, "SCOTT_DT_TEST_LISTEN": TLS}
    if stack.images["router"] == engine.ZENOH_STANDIN:  # its own check would need a client certificate
        env["SCOTT_DT_COMPOSE_ROUTER_HEALTH"] = "python -c \"import socket; socket.create_connection(('127.0.0.1', 7447), 5)\""
    stack.up("router", profiles=("secure",), env=env)
    sees_pki = ("--user", "0", "-v", f"{pki.root}:{pki.root}:ro")  # its keys are this host's root's (0600)

    def status(*flags):
        return stack.client("scott-dt", "status", "--json", *flags, options=sees_pki, check=False)

    certified = status("--connect", TLS, "--config", str(pki.config("client")))
    assert certified.returncode == 0, certified.stderr[-3000:]
    assert "router" in {r["service"] for r in json.loads(certified.stdout)}, certified.stdout
    for refused in (status("--connect", TCP), status("--connect", TLS, "--config", str(no_cert))):
        assert refused.returncode == 3 and "cannot reach a Zenoh router" in refused.stderr, refused.stderr[-3000:]
    done()


def test_down_leaves_nothing_behind(stack):
    done = timed("check: down -v")
    stack.compose("down", "-v", "--remove-orphans", timeout=300)
    assert leftovers() == {"containers": [], "networks": [], "volumes": []}
    done()
