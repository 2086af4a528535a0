"""The README's `scott-dt …` lines run as written.

Every line in a ```sh block of README.md that starts with `scott-dt ` is a command a user
copies.  The rule for which ones run here:

- a line whose command needs the running system — one that `client/cli_plan.py`, `client/cli_services.py`,
  `client/cli_robot.py`, `client/cli_eval.py` or `client/cli_web.py` registers (plan, status, up,
  ask, navigate, eval, demo, view, …: tests/e2e runs those) — or that carries the comment `# needs: scott-dt up`
  is skipped;
- every other line runs in bash, as written, in a fresh folder holding a link to the
  repository's `examples/` (the sample inputs README lines name as `examples/...`), with the
  venv's `scott-dt` first on PATH and an empty map cache.  It must exit 0 and write every file
  it names (`--out`, `--figure`, `> file`).  It may not show optional syntax (`[--json]`) or
  placeholders (`…`): a runnable line is one a user can paste.

Sionna lines need sionna-rt (skipped without it).  The shipped lab map is Sionna's at the
default 10^8 rays (its `source` says so, `tests/test_cli_map.py` checks the recipe), so the
cache starts with that one entry: a `map compute --scene lab --backend sionna` line takes a
second instead of a minute, and any other Sionna line really ray-traces.
"""

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from client import cli_eval, cli_plan, cli_robot, cli_services, cli_web

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
MARK = "# needs: scott-dt up"


def system_commands() -> set[str]:
    sub = argparse.ArgumentParser().add_subparsers()
    for module in (cli_plan, cli_services, cli_robot, cli_eval, cli_web):
        module.register(sub)
    return set(sub.choices)


def readme_commands(text: str) -> list[str]:
    """The `scott-dt …` lines of the ```sh blocks (a trailing backslash continues a line)."""
    lines, block = [], None
    for raw in text.splitlines():
        if raw.strip().startswith("```"):
            block = raw.strip()[3:] if block is None else None
            continue
        if block in ("sh", "bash", "shell", "console"):
            line = raw.strip()
            if lines and lines[-1].endswith("\\"):
                lines[-1] = lines[-1][:-1] + " " + line
            elif line.startswith("scott-dt "):
                lines.append(line)
    return lines


def needs_system(line: str, system: set[str]) -> bool:
    return MARK in line or shlex.split(line, comments=True)[1] in system


COMMANDS = readme_commands((ROOT / "README.md").read_text())
SYSTEM = system_commands()


def test_the_readme_has_runnable_lines_and_skips_only_system_ones():
    assert COMMANDS, "README.md has no scott-dt lines in ```sh blocks"
    runnable = [c for c in COMMANDS if not needs_system(c, SYSTEM)]
    assert {shlex.split(c, comments=True)[1] for c in runnable} >= {"solve", "cases", "map"}
    assert {"plan", "status", "up"} <= SYSTEM


def outputs(line: str) -> list[str]:
    words = shlex.split(line, comments=True)
    named = [words[k + 1] for k, w in enumerate(words[:-1]) if w in ("--out", "--figure", ">")]
    return named + [w[1:] for w in words if w.startswith(">") and len(w) > 1]


@pytest.mark.parametrize("line", [c for c in COMMANDS if not needs_system(c, SYSTEM)])
def test_a_readme_line_runs_as_written(line, tmp_path):
    command = line.split(" #", 1)[0]
    assert "[" not in command and "…" not in command and "..." not in command, \
        f"not runnable as written (optional syntax or a placeholder): {line}"
    if "--backend sionna" in command:
        pytest.importorskip("sionna.rt")
    cache = tmp_path / "cache"
    _seed_cache_with_the_shipped_map(cache)
    work = tmp_path / "work"
    work.mkdir()
    (work / "examples").symlink_to(ROOT / "examples")
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", "SCOTT_DT_CACHE": str(cache),
}
    done = subprocess.run(["bash", "-c", line], cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"{line}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    missing = [p for p in outputs(command) if not (work / p).is_file()]
    assert not missing, f"{line}: did not write {missing}; wrote {sorted(str(p.relative_to(work)) for p in work.rglob('*') if p.is_file())}"


def _seed_cache_with_the_shipped_map(cache: Path) -> None:
    from common import dtmap
    from common.propagation import sionna_rt
    from common.scenes import load_scene

    if sionna_rt.available():
        samples = dtmap.default_gainmap("lab").source["samples"]
        entry = dtmap.cache_path(load_scene("lab"), "sionna", samples, cache)
        entry.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(dtmap.DATA_DIR / "lab.npz", entry)
