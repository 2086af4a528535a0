"""`scott-dt`: one command, one sub-command module per area.

Each module in SUBCOMMANDS exposes `register(subparsers)`.  Errors end here as one
line with the exit code of their class (common/errors.py): bad input 2, unavailable
(no router, solver or VLM) 3, timeout 4, internal 1, cancelled 130.

The parser is built on every call, `--help` included, so registration stays light: the
modules import only argparse-level things at the top (common.methods, common.keys,
common.errors, common.files), and numpy, scipy, numba, OpenCV, Zenoh and rich are imported
inside the command that needs them (tests/test_cold_start.py checks it; benchmarks/cold_start.py
times it).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from common.errors import InputError, ScottError
# the transport layer's flags (no Zenoh import), re-exported for the command modules
from transport.flags import DEFAULT_CONNECT, add_connect_flags  # noqa: F401

SUBCOMMANDS = ["client.cli_solve", "client.cli_map", "client.cli_plan", "client.cli_services", "client.cli_robot",
               "client.cli_eval", "client.cli_web", "client.cli_jobs"]


def parse_point(text: str) -> tuple[float, float]:
    """'X,Y' as users type it, negatives included ('-2.5,-1'): common.schemas.parse_point for argparse."""
    from common.schemas import parse_point as parse

    try:
        return parse(text, "point")
    except InputError as e:
        raise argparse.ArgumentTypeError(e.message) from None


def add_point_flags(p: argparse.ArgumentParser) -> None:
    """--start/--goal X,Y (aliases --from/--to), the same on every command that takes a task."""
    p.add_argument("--start", "--from", dest="start", type=parse_point, required=True, metavar="X,Y",
                   help="metres, e.g. -2.5,-1")
    p.add_argument("--goal", "--to", dest="goal", type=parse_point, required=True, metavar="X,Y")


def add_method_flags(p: argparse.ArgumentParser, runs_on: str | None = None) -> None:
    """One flag per method parameter, from the registry (common/methods.py); each method takes its own.
    `runs_on` ("solver"): only the parameters of the methods that run there (`solve` runs no SCoTT)."""
    from common.methods import METHODS, cli_params

    for prm in cli_params(tuple(m for m in METHODS if runs_on in (None, m.runs_on))).values():
        kind = str if prm.type in (bool, str) else prm.type
        p.add_argument(f"--{prm.name.replace('_', '-')}", dest=f"param_{prm.name}", type=kind, default=None,
                       metavar=prm.name.upper(), help=f"{prm.help} (default {prm.default})")


def method_params(args) -> dict:
    """The method parameters given on the command line, by wire name."""
    return {k[len("param_"):]: v for k, v in vars(args).items() if k.startswith("param_") and v is not None}


def no_path(infeasible: str | None, reason: str) -> str:
    """How a result without a path reads: proven infeasible (the reason is the proof) or just none found.

    >>> no_path("proven", "goal unreachable from start")
    'no path (proven: none exists) — goal unreachable from start'
    >>> no_path("not_found", "budget exhausted")
    'no path found (not proven that none exists) — budget exhausted'
    """
    head = "no path (proven: none exists)" if infeasible == "proven" else "no path found (not proven that none exists)"
    return f"{head} — {reason}" if reason else head


def load_map_arg(text: str):
    """`--map`'s map: a file, or a bundled scene's shipped map; neither is an InputError listing the scenes.

    >>> load_map_arg("nosuchscene")
    Traceback (most recent call last):
    common.errors.InputError: map file 'nosuchscene' does not exist, and no bundled scene has that name (bundled: floor, lab, lab-2ap)
    """
    from pathlib import Path

    from common.dtmap import load_map
    from common.scenes import bundled_scenes

    if not Path(text).exists() and text not in bundled_scenes():
        raise InputError("unknown_scene", f"map file '{text}' does not exist, and no bundled scene has that name "
                                          f"(bundled: {', '.join(bundled_scenes())})")
    return load_map(text)


def optimality(optimal: bool | None, lower_bound: float | None = None) -> str:
    """A result's `optimal` as words: proven, not proven (with the certified lower bound), or not a claim the
    method makes (A*, N-WA*, SCoTT prove nothing about the shortest feasible path).

    >>> optimality(True), optimality(False, 12.25), optimality(None)
    ('yes (proven)', 'not proven (lower bound 12.250 m)', 'n/a (this method proves none)')
    """
    if optimal is None:
        return "n/a (this method proves none)"
    if optimal:
        return "yes (proven)"
    return "not proven" + (f" (lower bound {lower_bound:.3f} m)" if lower_bound is not None else "")


def console_for_tables(stderr: bool = False):
    """A rich console at least 130 columns wide: folded tables read badly, also in logs and pipes."""
    from rich.console import Console

    console = Console(stderr=stderr, highlight=False)
    console.width = max(console.width, 130)
    return console


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2, as every other bad input
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="scott-dt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """The command; called without `argv` it is the process's entry point (see `_before_exit`)."""
    entry = argv is None
    if entry:
        _terminate_as_interrupt()
    argv = sys.argv[1:] if argv is None else argv
    # '--start -2.5,-1': argparse would read '-2.5,-1' as an option; glue value to flag first
    argv = _glue_negative_values(argv)
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ScottError as e:
        print(f"scott-dt: error: {e.message}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `scott-dt ... | head`: the reader left, nothing to report
        sys.stderr.close()
        return 0
    finally:
        if entry:
            _before_exit()


def _terminate_as_interrupt() -> None:
    """SIGTERM (`timeout`, a supervisor, `kill`) ends a command as Ctrl-C does: KeyboardInterrupt in the main
    thread, so the job a `plan`, `ask`, `drive` or `eval` follows is cancelled on its service, not left running
    for nobody; exit 130.  (`up` installs its own handlers: SIGTERM stops what it started.)"""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)


def _before_exit() -> None:
    """The process ends next: spare it the final garbage collection.  Interpreter shutdown walks
    every live object, and numba's registries hold millions: 0.25-0.45 s of a cold `solve` on two
    cores (benchmarks/cold_start.py).  gc.freeze() leaves what is alive now to plain reference
    counting; nothing the command did depends on it (sessions and files are closed by then)."""
    import gc

    gc.freeze()


def _glue_negative_values(argv: list[str]) -> list[str]:
    out, k = [], 0
    while k < len(argv):
        a = argv[k]
        if a.startswith("--") and "=" not in a and k + 1 < len(argv) and _looks_negative(argv[k + 1]):
            out.append(f"{a}={argv[k + 1]}")
            k += 2
            continue
        out.append(a)
        k += 1
    return out


def _looks_negative(text: str) -> bool:
    try:
        float(text.split(",")[0])
    except ValueError:
        return False
    return text.startswith("-")


if __name__ == "__main__":
    sys.exit(main())
