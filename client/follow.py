"""Following a job from the command line: its id at submit, its progress, and Ctrl-C (or SIGTERM) cancels it (it
must not run on for nobody).

On a terminal the progress is a bar on stderr; elsewhere (a log, a pipe) a line on stderr when the step
changes, at most every few seconds, so that a long SCoTT plan is never silent.

>>> job_key({"keys": {"result": "dt/lab/jobs/ab12/result"}})
'dt/lab/jobs/ab12'
"""

from __future__ import annotations

import sys
import time

from common.errors import Cancelled

LINE_EVERY_S = 5.0  # the least time between two progress lines off a terminal


def job_key(handle: dict) -> str:
    """The job's own key, from its handle."""
    return handle["keys"]["result"].rsplit("/", 1)[0]


def step(p: dict) -> str:
    """What a progress message says is running: its message, else its stage.

    >>> step({"stage": "refine", "fraction": 0.5, "message": "SCoTT: subtask 3 of 3 (refine): area 2 of 4"})
    'SCoTT: subtask 3 of 3 (refine): area 2 of 4'
    >>> step({"stage": "queued", "fraction": 0.0, "message": ""})
    'queued'
    """
    return p.get("message") or p.get("stage") or ""


def follow(client, handle: dict, *, bar: bool = True, label: str = "job") -> dict:
    """The job's result message; with `bar`, its id on stderr at once and its progress (a bar on a terminal,
    lines elsewhere). Ctrl-C (SIGTERM too: client/cli.py) cancels the job and raises Cancelled."""
    try:
        if not bar:
            return client.follow(handle)
        print(f"{label} {handle['job']} submitted (Ctrl-C cancels it)", file=sys.stderr, flush=True)
        if sys.stderr.isatty():
            return _with_bar(client, handle, label)
        lines = ProgressLines(f"{label} {handle['job']}")
        if handle.get("progress"):
            lines(handle["progress"])
        return client.follow(handle, lines)
    except KeyboardInterrupt:
        client.cancel(job_key(handle))
        raise Cancelled("cancelled", f"cancelled {label} {handle['job']}") from None


class ProgressLines:
    """`on_progress` for a stream that is no terminal: one line per new step, at most every `every_s`, none
    before `after_s` (a quick job stays quiet); a message without a fraction shows none.

    >>> import io; out, now = io.StringIO(), iter([0.0, 0.0, 1.0, 6.0, 7.0]).__next__
    >>> lines = ProgressLines("plan ab12", stream=out, clock=now)
    >>> for f, m in [(0.05, "coarse"), (0.2, "focus"), (0.35, "refine"), (0.35, "refine")]:
    ...     lines({"stage": m, "fraction": f, "message": ""})
    >>> print(out.getvalue(), end="")
    plan ab12:   5% coarse (0 s)
    plan ab12:  35% refine (6 s)
    """

    def __init__(self, label: str, *, every_s: float = LINE_EVERY_S, after_s: float = 0.0, stream=None,
                 clock=time.monotonic):
        self.label, self.every_s, self.stream, self.clock = label, every_s, stream, clock
        self.t0 = clock()
        self.at = self.t0 + after_s - every_s  # the first line is due at after_s
        self.last = ""

    def __call__(self, p: dict) -> None:
        now = self.clock()
        if step(p) == self.last or now - self.at < self.every_s:
            return
        self.at, self.last = now, step(p)
        share = f"{100 * p['fraction']:3.0f}% " if "fraction" in p else ""
        print(f"{self.label}: {share}{step(p)} ({now - self.t0:.0f} s)", file=self.stream or sys.stderr, flush=True)


def _with_bar(client, handle: dict, label: str) -> dict:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from client.cli import console_for_tables

    with Progress(TextColumn(f"{label} {handle['job']}"), BarColumn(), TextColumn("{task.description}"),
                  TimeElapsedColumn(), transient=True, console=console_for_tables(stderr=True)) as progress:
        task = progress.add_task("", total=1.0)

        def show(p):
            progress.update(task, completed=p["fraction"], description=step(p))

        if handle.get("progress"):
            show(handle["progress"])
        return client.follow(handle, show)
