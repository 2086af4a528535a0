"""`scott-dt jobs`: the planner's jobs (or the robot's drives), newest first, a page at a time.

    scott-dt jobs [--limit N] [--after ID] [--drives] [--scene lab] [--json]

The listing is `get dt/<scene>/jobs?limit=N;after=ID` (docs/KEYS.md); one job's parts are under
`dt/<scene>/jobs/<id>/...`, and `scott-dt cancel ID` cancels it.
"""

from __future__ import annotations

import datetime
import json
import os

from client.cli import add_connect_flags
from common import keys


def register(sub) -> None:
    p = sub.add_parser("jobs", help="list the planner's jobs, newest first (ids for `cancel` and `get`)")
    p.add_argument("--limit", type=int, default=None, metavar="N", help="at most N rows, 1-100 (default 20)")
    p.add_argument("--after", default=None, metavar="ID", help="the page after this job (the last line says which)")
    p.add_argument("--drives", action="store_true", help="the robot simulator's drives instead of the plans")
    p.add_argument("--scene", default=os.environ.get("SCOTT_DT_SCENE", "lab"), help="scene (env SCOTT_DT_SCENE)")
    add_connect_flags(p)
    p.add_argument("--json", action="store_true", help="print the job_list message as JSON")
    p.set_defaults(func=cmd_jobs)


def cmd_jobs(args) -> int:
    from client.zenoh_client import Client

    prefix = keys.drives(args.scene) if args.drives else keys.jobs(args.scene)
    with Client(args.connect, config=args.config) as client:
        page = client.jobs(prefix, limit=args.limit, after=args.after)
    if args.json:
        print(json.dumps(page, indent=2))
    else:
        print(jobs_text(page, prefix))
    return 0


def jobs_text(page: dict, prefix: str) -> str:
    """A job_list message as the command prints it: one aligned row per job, then where the next page is.

    >>> page = {"jobs": [{"id": "ab12", "kind": "scott", "state": "running", "created": 0.0, "client": "cli-1"}],
    ...         "next": "ab12", "total": 7}
    >>> print(jobs_text(page, "dt/lab/jobs"))  # doctest: +NORMALIZE_WHITESPACE
    id    method  state    submitted (UTC)      client
    ab12  scott   running  1970-01-01 00:00:00  cli-1
    1 of 7 jobs under dt/lab/jobs; the next page: --after ab12
    """
    if not page["jobs"]:
        return f"no jobs under {prefix}"
    head = ("id", "method", "state", "submitted (UTC)", "client")
    rows = [(j["id"], j["kind"], j["state"], _when(j["created"]), j["client"]) for j in page["jobs"]]
    widths = [max(len(str(r[k])) for r in [head, *rows]) for k in range(len(head))]
    lines = ["  ".join(str(v).ljust(w) for v, w in zip(r, widths)).rstrip() for r in [head, *rows]]
    more = f"; the next page: --after {page['next']}" if page.get("next") else ""
    return "\n".join(lines + [f"{len(rows)} of {page['total']} jobs under {prefix}{more}"])


def _when(t: float) -> str:
    return datetime.datetime.fromtimestamp(t, datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
