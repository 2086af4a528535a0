"""docker compose up, for real: the engine, the images, the stack in one loopback-only network namespace.

The real docker-compose.yml plus an override written here (`layout`): every service joins the network
namespace of one holder container (`network_mode: none`: only loopback), nothing is published on the
host, the services find each other on 127.0.0.1 through the file's env variables, and a second model
server stands in for the cloud site.  Each step prints its time (`[compose] ...`).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from deploy import engine
from deploy.compose import COMPOSE_FILE, ROOT, compose

# Part of `make test` (it passed twice in a row on the shared 2-core machine, then from a cold engine cache).
# SCOTT_DT_COMPOSE_TEST=0 leaves it out (say so when you do); a host that can neither reach an engine nor
# install and start one (not root) skips it, naming why.
if os.environ.get("SCOTT_DT_COMPOSE_TEST") == "0":
    collect_ignore_glob = ["test_*.py"]

PROJECT = "scott-dt-test"  # never a user's `scott-dt` project
HOLDER = "netns"
TCP, TLS = "tcp/127.0.0.1:7447", "tls/127.0.0.1:7447"  # the router, in the namespace (the secure profile: TLS)
CLOUD_MODEL_PORT = 8081
UP_TIMEOUT_S = 420


class _Reset(list):
    """Compose's `!reset []`: drop what the file sets (the published ports)."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Reset, lambda dumper, value: dumper.represent_sequence("!reset", []))


def layout(router: str) -> str:
    """The override: one shared loopback namespace, no published port, a stand-in cloud model server."""
    joined = {"network_mode": f"service:{HOLDER}"}
    services = {HOLDER: {"image": engine.IMAGE, "network_mode": "none", "command": ["sleep", "infinity"],
                         "init": True}}
    services |= {name: {**joined, "ports": _Reset()} for name in compose()["services"] if name != "keys"}
    for name in ("planner", "vlm", "vlm-cloud"):  # a model call on 2 cores shared by other tests: measured
        services[name]["environment"] = {"SCOTT_VLM_TIMEOUT": "300"}  # over 120 s (the first, at load 20)
    services["vlm-cloud"]["environment"]["SCOTT_VLM_VISION"] = "false"  # the stand-in reads text only
    services["modelserver-cloud"] = {"extends": {"file": str(COMPOSE_FILE), "service": "modelserver"}, **joined,
                                     "profiles": ["cloud"], "environment": {
                                         "SCOTT_MODEL_PORT": str(CLOUD_MODEL_PORT),
                                         "SCOTT_DT_INSTANCE": "modelserver-cloud"}}
    if router == engine.ZENOH_STANDIN:  # the project's router: no REST plugin, and no IPv6 in the namespace
        services["router"]["environment"] = {"SCOTT_DT_LISTEN": "${SCOTT_DT_TEST_LISTEN:-tcp/127.0.0.1:7447}"}
    return yaml.dump({"services": services}, Dumper=_Dumper, sort_keys=False)


class Stack:
    """The running project: compose and docker commands against it."""

    def __init__(self, tmp: Path, images: dict):
        self.images, self.override = images, tmp / "layout.yml"
        self.override.write_text(layout(images["router"]))
        binary = engine.compose_binary()
        if binary is None:
            pytest.fail("compose-go is not installed (the test extra)")
        self.binary = binary
        self.env = {**os.environ, "ZENOH_IMAGE": images["router"],
                    "SCOTT_DT_COMPOSE_CONNECT": TCP,
                    "SCOTT_DT_COMPOSE_MODEL_URL": "http://127.0.0.1:8080/v1",
                    "SCOTT_VLM_CLOUD_URL": f"http://127.0.0.1:{CLOUD_MODEL_PORT}/v1",
                    "SCOTT_VLM_CLOUD_MODEL": "smollm2-135m", "SCOTT_VLM_API_KEY": "none"}
        if images["router"] == engine.ZENOH_STANDIN:
            self.env["SCOTT_DT_COMPOSE_ROUTER_HEALTH"] = "python -m services.healthcheck router"

    def compose(self, *args: str, timeout: float = 300, check: bool = True,
                profiles: tuple[str, ...] = ("cloud",), env: dict | None = None) -> subprocess.CompletedProcess:
        """A compose command on the project; `profiles`: the ones it sees (ps and down: the cloud site too);
        `env`: variables set over the test's (the secure profile's)."""
        cmd = [str(self.binary), "-p", PROJECT, "-f", str(COMPOSE_FILE), "-f", str(self.override),
               *(f for p in profiles for f in ("--profile", p)), *args]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT, env={**self.env, **(env or {})})
        if check and done.returncode:
            raise AssertionError(f"docker compose {' '.join(args)}: {done.returncode}\n{done.stderr[-4000:]}")
        return done

    def container(self, service: str) -> str:
        return self.compose("ps", "-a", "-q", service).stdout.strip()  # -a: a killed one too, until it restarts

    def inspect(self, service: str) -> dict:
        return json.loads(engine.docker("inspect", self.container(service)).stdout)[0]

    def client(self, *args: str, stdin: str | None = None, timeout: float = 600, options: tuple[str, ...] = (),
               check: bool = True) -> subprocess.CompletedProcess:
        """A command in a fresh client container in the stack's namespace (the CLI, or tests/compose/jobs.py);
        `options`: more `docker run` options."""
        jobs = Path(__file__).with_name("jobs.py")
        done = engine.docker("run", "--rm", "-i", "--network", f"container:{self.container(HOLDER)}",
                             "-e", f"SCOTT_DT_CONNECT={TCP}", "-v", f"{jobs}:/app/jobs.py:ro", *options,
                             engine.IMAGE, *args, input=stdin, timeout=timeout, check=False)
        assert done.returncode == 0 or not check, \
            f"{' '.join(args)}: {done.returncode}\n{done.stdout[-2000:]}{done.stderr[-4000:]}"
        return done

    def up(self, *services: str, profiles: tuple[str, ...] = (), env: dict | None = None) -> None:
        """`up --wait` (of `services`, or all the profiles' ones), timed; a failure shows the unhealthy ones' logs."""
        t0 = time.monotonic()
        done = self.compose("up", "--wait", "--wait-timeout", str(UP_TIMEOUT_S), "--no-build", *services,
                            timeout=UP_TIMEOUT_S + 60, check=False, profiles=profiles, env=env)
        assert done.returncode == 0, f"up --wait {' '.join(services)}: {done.stderr[-3000:]}\n{self.logs()}"
        engine.log(f"up --wait {' '.join(profiles or services) or '(default profile)'}", t0)

    def health(self) -> dict:
        """{service: (state, health)} of every container of the project."""
        ps = [json.loads(line) for line in self.compose("ps", "-a", "--format", "json").stdout.splitlines() if line]
        return {p["Service"]: (p["State"], p["Health"]) for p in ps}

    def logs(self) -> str:
        """The states, and the logs of every service that is not running and healthy."""
        health = self.health()
        sick = [name for name, h in health.items() if h not in (("running", "healthy"), ("running", ""))
                and name != "keys"]
        logs = self.compose("logs", "--no-color", "--tail", "60", *sick, timeout=60, check=False)
        return f"{health}\n{(logs.stdout + logs.stderr)[-20000:]}"


def wait_for(condition, timeout: float, what: str, every: float = 1.0):
    """Poll until `condition()` is truthy; its value, or a failure naming `what`."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    pytest.fail(f"{what}: not within {timeout:.0f} s")


def leftovers() -> dict:
    """What the test project left in the engine: containers, networks, volumes."""
    label = f"label=com.docker.compose.project={PROJECT}"
    return {kind: engine.docker(*cmd, "--filter", label, "-q").stdout.split()
            for kind, cmd in (("containers", ("ps", "-a")), ("networks", ("network", "ls")),
                              ("volumes", ("volume", "ls")))}


def pytest_terminal_summary(terminalreporter):
    """Each step's time, also when pytest captured the output (`make test`)."""
    if engine.TIMINGS:
        terminalreporter.write_sep("-", "docker compose: each step's time")
        for line in engine.TIMINGS:
            terminalreporter.write_line(line)


@pytest.fixture(scope="session")
def stack(tmp_path_factory):
    if not engine.engine_up() and os.geteuid() != 0:
        pytest.skip("no Docker engine answers, and installing and starting one needs root")
    tmp = tmp_path_factory.mktemp("compose")
    with engine.engine(tmp / "dockerd.log"):
        images = engine.images()
        s = Stack(tmp, images)
        s.compose("down", "-v", "--remove-orphans", timeout=180)  # a run killed half-way leaves nothing behind
        try:
            s.up()  # the cloud site comes later, as an operator adds it (tests/compose/test_up.py)
            yield s
        finally:
            t0 = time.monotonic()
            s.compose("down", "-v", "--remove-orphans", timeout=300, check=False)
            engine.log("down -v", t0)
