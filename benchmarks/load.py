"""Load on the planner: classical queries from many clients, a long run for memory, SCoTT jobs with
the bundled model, and a burst above capacity that must be refused cleanly with `busy`.

    .venv/bin/python -m benchmarks.load [--clients 50] [--queries 20] [--jobs 10000] [--scott 3]
                                        [--burst 256] [--max-queued 64] [--solvers 2] [--settle 5000]
                                        [--settle-s 210]

1. classical: `--clients` threads x `--queries` each of A*, N-WA*, DP-WA* on the paper scenarios
   (the fast cases), through the planner key with `wait=true` (a handle is followed to its end);
   throughput over the wall time, p50/p99 of submit -> done, errors by code.
2. memory: `--jobs` more classical jobs (16 clients; 0 skips it); RSS of the planner and each solver
   (/proc/<pid>/status VmRSS) before phase 1 and after this one, with the ratio, and the planner's
   RSS every 10 s of this run as jobs done:MB, and its RSS after the first --settle (5000) jobs and
   --settle-s seconds vs at the end: the ratio, and whether it is within 5 % (flat).  The seconds: Zenoh
   keeps each get's timer until the get's timeout however soon it was answered (benchmarks/results/
   load.md), so the planner's memory fills for its first solve timeout (180 s) of jobs; the default
   waits that and half a minute before it calls what follows the steady state.
3. SCoTT: `--scott` SCoTT-DP-WA* jobs at once on the real edge model (services/modelserver), few
   model calls each; latency p50 and errors.
4. above capacity: `--burst` submits without waiting, from 32 threads, of a DP-WA* query that runs
   its whole 1 s budget; the planner runs with --max-queued (SCOTT_DT_MAX_QUEUED); replies are
   counted as accepted, `busy` (with the retry hint's median) or other errors, and every accepted
   job is followed to its end (lost: never answered).
Figures are printed, never asserted: the machine is shared; the load average is printed with them.
"""

from __future__ import annotations

import argparse
import collections
import os
import threading
import time
from pathlib import Path
from unittest import mock

from benchmarks.faultkit import follow_through
from client.zenoh_client import Client
from common.errors import ScottError
from common.scenarios import PAPER_SCENARIOS
from deploy.launcher import Launcher, free_port
from deploy.services import SERVICES
from services.planner.__main__ import SOLVE_TIMEOUT_S

METHODS = ("astar", "nwastar", "dpwastar")
NEEDED = ("gainmap", "planner", "solver", "heatmap", "modelserver", "vlm")  # the rest only competes for CPU
SMALL = {"n_areas": 2, "max_rounds": 1, "max_coarse": 4, "compare": "false"}
HARD = dict(start=(1.5, -1.0), goal=(-1.5, -1.0), threshold=0.75)  # DP-WA* cannot prove it: runs its budget
RSS_EVERY_S = 10.0  # seconds between the memory run's RSS samples


def rss_mb(pid: int | None) -> float | None:
    """A process's resident set size in MB (None when it is gone).

    >>> rss_mb(os.getpid()) > 1
    True
    """
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (OSError, TypeError):
        pass
    return None


def sample_rss(pid: int, done: threading.Event, series: list, jobs=lambda: None, every_s: float = RSS_EVERY_S) -> None:
    """(jobs(), the process's RSS in MB) into `series` every `every_s` until `done`, and once at the end."""
    while not done.wait(every_s):
        series.append((jobs(), rss_mb(pid)))
    series.append((jobs(), rss_mb(pid)))


def flatness(series: list[tuple[int, float | None]], settle: int, skip: int = 0) -> tuple[int, float, int, float] | None:
    """(jobs, RSS) at the first sample after `settle` jobs and the first `skip` samples, and at the last one:
    the long run is flat when the last RSS is within 5 % of the first (None: no such sample).

    >>> flatness([(900, 150.0), (5100, 180.0), (9000, 183.0), (10000, 184.0)], 5000)
    (5100, 180.0, 10000, 184.0)
    >>> flatness([(900, 150.0), (5100, 180.0), (9000, 183.0), (10000, 184.0)], 5000, skip=2)
    (9000, 183.0, 10000, 184.0)
    """
    after = [(n, v) for n, v in series[skip:] if n >= settle and v]
    return (*after[0], *after[-1]) if after else None


def pct(values: list[float], q: float) -> float | None:
    """The q-quantile (nearest rank) of values; None for none.

    >>> pct([1, 2, 3, 4], 0.5), pct([1, 2, 3, 4], 0.99), pct([], 0.5)
    (3, 4, None)
    """
    if not values:
        return None
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def fmt_ms(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.0f}"


class Clients:
    """`n` client threads sharing one Zenoh session per 10 of them."""

    def __init__(self, connect: str, n: int):
        self.sessions = [Client(connect, timeout=30.0) for _ in range(max(1, (n + 9) // 10))]
        self.n = n

    def __getitem__(self, k: int) -> Client:
        return self.sessions[k % len(self.sessions)]

    def close(self) -> None:
        for c in self.sessions:
            c.close()


def run_clients(clients: Clients, per_client: int, job) -> dict:
    """Every client thread runs `job(client, k)` per_client times; latencies and error codes."""
    lat, errors, lock = [], collections.Counter(), threading.Lock()

    def worker(i: int) -> None:
        c = clients[i]
        for k in range(per_client):
            t0 = time.perf_counter()
            try:
                code = job(c, i + k)
            except ScottError as e:
                code = e.code
            except Exception as e:  # the client's own failure: count it under its type
                code = f"client:{type(e).__name__}"
            with lock:
                if code is None:
                    lat.append(time.perf_counter() - t0)
                else:
                    errors[code] += 1

    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(clients.n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    return {"jobs": len(lat) + sum(errors.values()), "ok": len(lat), "wall_s": wall, "per_s": len(lat) / wall,
            "p50": pct(lat, 0.5), "p99": pct(lat, 0.99), "errors": dict(errors)}


def classical(c: Client, k: int) -> str | None:
    """One classical plan, followed to its end: None when done, else the error code."""
    s, m = PAPER_SCENARIOS[k % 3], METHODS[(k // 3) % 3]
    msg = c.submit("lab", s.start, s.goal, s.threshold, m, wait=True)
    if msg["kind"] != "result":
        msg = c.follow(msg)
    return None if msg["state"] == "done" else msg["error"]["error"]


def scott(c: Client, k: int) -> str | None:
    p1 = PAPER_SCENARIOS["path1"]
    msg = c.plan("lab", p1.start, p1.goal, p1.threshold, "scott-dpwastar", params=SMALL)
    return None if msg["state"] == "done" else msg["error"]["error"]


def above_capacity(connect: str, burst: int, threads: int = 32) -> dict:
    """`burst` submits without waiting, from `threads` threads, then every accepted job followed."""
    clients = Clients(connect, threads)
    handles, busy, hints, errors, lock = [], 0, [], collections.Counter(), threading.Lock()
    todo = iter(range(burst))

    def worker(i: int) -> None:
        nonlocal busy
        c = clients[i]
        for _ in todo:
            try:
                h = c.submit("lab", HARD["start"], HARD["goal"], HARD["threshold"], "dpwastar",
                             params={"time_limit": 1.0})
                with lock:
                    handles.append((c, h))
            except ScottError as e:
                with lock:
                    if e.code == "busy":
                        busy += 1
                        if getattr(e, "retry_after_s", None) is not None:
                            hints.append(e.retry_after_s)
                    else:
                        errors[e.code] += 1

    t0 = time.perf_counter()
    ts = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(threads)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    submit_s = time.perf_counter() - t0
    ends = collections.Counter(follow_through(c, h, deadline_s=600).kind for c, h in handles)
    clients.close()
    return {"burst": burst, "accepted": len(handles), "busy": busy, "retry_hint_p50_s": pct(hints, 0.5),
            "other_errors": dict(errors), "submit_s": submit_s, "ends": dict(ends), "drain_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.load", description=__doc__.splitlines()[0])
    p.add_argument("--clients", type=int, default=50)
    p.add_argument("--queries", type=int, default=20, help="classical queries per client")
    p.add_argument("--jobs", type=int, default=0, help="classical jobs of the memory run (e.g. 10000; 0 skips)")
    p.add_argument("--settle", type=int, default=5000,
                   help="jobs of the memory run before its flatness is measured (RSS then vs at the end)")
    p.add_argument("--settle-s", type=float, default=SOLVE_TIMEOUT_S + 30.0,
                   help="and seconds of it: the planner's solve timeout and half a minute (its gets' timers)")
    p.add_argument("--scott", type=int, default=3, help="concurrent SCoTT jobs on the bundled model (0 skips)")
    p.add_argument("--burst", type=int, default=256, help="submits of the above-capacity run (0 skips)")
    p.add_argument("--max-queued", type=int, default=64, help="the planner's --max-queued for this run")
    p.add_argument("--solvers", type=int, default=2)
    p.add_argument("--log-dir", type=Path, default=Path("out/load"))
    args = p.parse_args(argv)
    replicas = {s.name: 0 for s in SERVICES if s.name not in NEEDED}
    replicas["solver"] = args.solvers
    with mock.patch.dict(os.environ, {"SCOTT_DT_MAX_QUEUED": str(args.max_queued)}):
        up = Launcher("lab", f"tcp/127.0.0.1:{free_port()}", args.log_dir, replicas=replicas, log=lambda m: None,
                      state_dir=args.log_dir / "state")  # its own: no VLM choice left by another run
    with up:
        procs = ["planner-1"] + [f"solver-{k}" for k in range(1, args.solvers + 1)]
        before = {i: rss_mb(up.pid(i)) for i in procs}
        clients = Clients(up.connect, args.clients)
        run_clients(Clients(up.connect, 4), 3, classical)  # warm-up
        out = {"classical": run_clients(clients, args.queries, classical)}
        if args.jobs:
            long, done, series, ended, lock = Clients(up.connect, 16), threading.Event(), [], [0], threading.Lock()

            def counted(c: Client, k: int) -> str | None:
                try:
                    return classical(c, k)
                finally:
                    with lock:
                        ended[0] += 1

            sampler = threading.Thread(target=sample_rss, daemon=True,
                                       args=(up.pid("planner-1"), done, series, lambda: ended[0]))
            sampler.start()
            out["memory"] = run_clients(long, (args.jobs + 15) // 16, counted)
            done.set()
            sampler.join()
            out["planner_rss_series"] = series
            long.close()
        after = {i: rss_mb(up.pid(i)) for i in procs}
        if args.scott:
            few = Clients(up.connect, args.scott)
            out["scott"] = run_clients(few, 1, scott)
            few.close()
        if args.burst:
            out["busy"] = above_capacity(up.connect, args.burst)
        clients.close()
    report(args, out, before, after)
    return 0


def report(args, out: dict, before: dict, after: dict) -> None:
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}, {os.cpu_count()} CPUs, "
          f"{args.solvers} solvers, --max-queued {args.max_queued}")
    print("| run | jobs | ok | jobs/s | p50 ms | p99 ms | errors |\n| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for name in ("classical", "memory", "scott"):
        if name in out:
            r = out[name]
            print(f"| {name} | {r['jobs']} | {r['ok']} | {r['per_s']:.3g} | {fmt_ms(r['p50'])} | {fmt_ms(r['p99'])} "
                  f"| {r['errors'] or 0} |")
    print("\n| process | RSS before (MB) | RSS after (MB) | after / before |\n| --- | ---: | ---: | ---: |")
    for i in before:
        b, a = before[i], after[i]
        ratio = f"{a / b:.2f}" if a and b else "-"
        print(f"| {i} | {b or 0:.0f} | {a or 0:.0f} | {ratio} |")
    if out.get("planner_rss_series"):
        series = out["planner_rss_series"]
        print(f"\nplanner RSS (MB) every 10 s of the memory run, as jobs done:MB: "
              f"{', '.join(f'{n}:{v:.0f}' for n, v in series if v)}")
        flat = flatness(series, min(args.settle, args.jobs // 2), skip=int(args.settle_s // RSS_EVERY_S))
        if flat:
            n0, v0, n1, v1 = flat
            print(f"planner RSS {v0:.1f} MB after the first {n0} jobs ({args.settle_s:g} s), {v1:.1f} MB at {n1}: "
                  f"x{v1 / v0:.3f}, "
                  f"{'within' if v1 <= 1.05 * v0 else 'NOT within'} 5 %")
    if "busy" in out:
        r = out["busy"]
        print(f"\nabove capacity: {r['burst']} submits in {r['submit_s']:.1f} s -> {r['accepted']} accepted, "
              f"{r['busy']} busy (retry hint p50 {r['retry_hint_p50_s']} s), other errors {r['other_errors'] or 0}; "
              f"accepted jobs ended {r['ends']} ({r['drain_s']:.1f} s to drain)")
    c = out["classical"]
    print(f"\nclassical: {c['per_s']:.1f} jobs/s, p99/p50 {c['p99'] / c['p50']:.1f}" if c["p50"] else "")


if __name__ == "__main__":
    raise SystemExit(main())
