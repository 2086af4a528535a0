"""An evaluation's request, stored in its folder when it starts (DIR/request.json, written atomically):
`--resume DIR` finishes that request — its scenarios, methods, runs, VLM sites, SCoTT parameters and
sampling — and plans only its runs that are not stored yet.

A flag given with `--resume` that says otherwise than the stored request is an error naming the flag
and the stored value (not a warning that goes by): a resumed folder holds one request's runs, and a
report that mixed two requests (say 1 run and 10 runs) would be neither.  A flag that repeats the
stored value is fine.

>>> import tempfile
>>> out = tempfile.mkdtemp()
>>> req = {"scenarios": ["path2"], "methods": ["astar", "scott"], "runs": 1, "sites": ["edge"],
...        "scott_params": {}, "temperature": 0.7, "seed": 0, "scenarios_file": None, "reference": False,
...        "robot": "r1"}
>>> save_request(out, req)
>>> planned_runs(load_request(out))
[('path2', 'astar', None, 0), ('path2', 'scott', 'edge', 0)]
>>> resumed(load_request(out), {"runs": 10})
Traceback (most recent call last):
common.errors.InputError: --resume finishes the stored request; these flags say otherwise: --runs 10 (stored: 1)
"""

from __future__ import annotations

import json
from pathlib import Path

from common import methods
from common.errors import InputError
from common.files import read_json_file, write_atomic

NAME = "request.json"
FLAGS = {"scenarios_file": "--scenarios", "scenarios": "--scenario", "methods": "--method", "runs": "--runs",
         "sites": "--vlm-site", "scott_params": "--scott-param", "temperature": "--temperature", "seed": "--seed",
         "reference": "--reference", "robot": "--robot"}  # the request's fields and the flags that set them


def save_request(out: str | Path, request: dict) -> None:
    """Store `request` (every field of FLAGS) as DIR/request.json, atomically."""
    missing = [k for k in FLAGS if k not in request]
    if missing:
        raise ValueError(f"an evaluation request without {', '.join(missing)}")
    Path(out).mkdir(parents=True, exist_ok=True)
    write_atomic(Path(out) / NAME, json.dumps({k: request[k] for k in FLAGS}, indent=1, allow_nan=False).encode())


def load_request(out: str | Path) -> dict:
    """The request stored in DIR; a clear error where there is none or it is not one."""
    path = Path(out) / NAME
    if not path.is_file():
        raise InputError("bad_resume", f"'{out}' holds no stored request ({path}): it is no evaluation folder, or "
                         f"one started before requests were stored; run the same `scott-dt eval` flags with "
                         f"--out {out} (stored runs are skipped)")
    request = read_json_file(path, "bad_resume", "evaluation request")
    if not isinstance(request, dict) or set(FLAGS) - set(request):
        raise InputError("bad_resume", f"'{path}' is not an evaluation request (it needs {', '.join(FLAGS)})")
    return request


def _shown(value) -> str:
    if value is None or isinstance(value, bool):
        return {None: "none", True: "yes", False: "no"}[value]
    if isinstance(value, dict):
        return " ".join(f"{k}={v}" for k, v in value.items()) or "none"
    if isinstance(value, list):
        return ", ".join(map(str, value)) or "none"
    return f"{value:g}" if isinstance(value, float) else str(value)


def resumed(stored: dict, given: dict) -> dict:
    """The stored request, checked against the request fields the command line gave (`given`): one that
    differs is an error naming its flag, the value given and the stored one.

    >>> resumed({"runs": 1, "methods": ["astar"]}, {"methods": ["astar"]})  # a repeated flag agrees
    {'runs': 1, 'methods': ['astar']}
    """
    wrong = [f"{FLAGS[k]} {_shown(v)} (stored: {_shown(stored.get(k))})" for k, v in given.items()
             if v != stored.get(k)]
    if wrong:
        raise InputError("bad_resume", "--resume finishes the stored request; these flags say otherwise: "
                         + "; ".join(wrong))
    return stored


def planned_runs(request: dict) -> list[tuple[str, str, str | None, int]]:
    """(scenario, method, site, run) of every run the request asks for: SCoTT methods `runs` times on each
    site, classical methods once (they are deterministic), in the order they run."""
    return [(s, m, site, k) for s in request["scenarios"] for m in request["methods"]
            for site, n in ([(x, request["runs"]) for x in request["sites"]] if methods.method(m).needs_vlm
                            else [(None, 1)])
            for k in range(n)]
