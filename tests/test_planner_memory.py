"""What bounds the planner's memory over a long run (benchmarks/results/load.md): few glibc malloc arenas
(deploy/services.py: MALLOC_ARENA_MAX) in both bring-ups, where its many threads would otherwise hold up to
8 arenas per core, each keeping freed memory of its own; and a solve's get timeout no longer than a solve."""

import platform
import subprocess
import sys

import pytest
import yaml

from deploy import compose
from deploy.launcher import Launcher

GLIBC = sys.platform == "linux" and platform.libc_ver()[0] == "glibc"

# 16 live threads that each allocate from malloc (above pymalloc's 512 B), then glibc's own count of its arenas
ARENAS = """
import ctypes, os, re, tempfile, threading
blocks, together = [], threading.Barrier(16)
def work():  # all 16 alive at once, so none takes over an arena that another one's exit freed
    blocks.extend(bytes(4000) for _ in range(200))
    together.wait()
threads = [threading.Thread(target=work) for _ in range(16)]
for t in threads:
    t.start()
for t in threads:
    t.join()
libc = ctypes.CDLL(None)
libc.fopen.restype = ctypes.c_void_p
libc.malloc_info.argtypes, libc.fclose.argtypes = [ctypes.c_int, ctypes.c_void_p], [ctypes.c_void_p]
path = tempfile.mktemp()
f = libc.fopen(path.encode(), b"w")
libc.malloc_info(0, f)
libc.fclose(f)
print(len(re.findall('<heap nr=', open(path).read())))
os.unlink(path)
"""


def arenas(env: dict) -> int:
    done = subprocess.run([sys.executable, "-c", ARENAS], capture_output=True, text=True, timeout=60,
                          env={"PATH": "", **env})
    assert done.returncode == 0, done.stderr
    return int(done.stdout)


def planner_env(environment: dict) -> dict:
    return {k: v for k, v in environment.items() if k.startswith("MALLOC_")}


def test_both_bring_ups_start_the_planner_with_two_arenas():
    launched = [c.env for c in Launcher("lab", "tcp/127.0.0.1:7447").children if c.spec.name == "planner"]
    composed = yaml.safe_load(compose.COMPOSE_FILE.read_text())["services"]["planner"]["environment"]
    assert [planner_env(e) for e in launched] == [{"MALLOC_ARENA_MAX": "2"}]
    assert planner_env(composed) == {"MALLOC_ARENA_MAX": "2"}


@pytest.mark.skipif(not GLIBC, reason="MALLOC_ARENA_MAX is glibc's")
def test_with_the_planners_environment_glibc_keeps_two_arenas_for_sixteen_threads():
    launched = next(c.env for c in Launcher("lab", "tcp/127.0.0.1:7447").children if c.spec.name == "planner")
    assert arenas(planner_env(launched)) == 2
    assert arenas({}) > 2  # the check means something: without it, an arena per thread (up to 8 per core)


def test_a_solves_get_waits_for_the_largest_budget_and_not_ten_minutes():
    # Zenoh holds each get's timer until its timeout, answered or not: the planner holds jobs/s x this many
    from common import methods
    from services.planner import __main__ as planner

    largest = methods.cli_params()["time_limit"].hi
    assert largest < planner.SOLVE_TIMEOUT_S <= largest + 60
