"""`scott-dt status | up | vlm`: the system over Zenoh (docs/KEYS.md): which services are alive, starting
them all locally, and the planner's VLM sites.  Jobs on the planner (`plan`, `cancel`, `ask`) are
`client/cli_plan.py`'s.

>>> [(r["instance"], r["state"]) for r in with_launcher_states([{"service": "web", "instance": "web-1"}], [])]
[('web-1', 'not answering')]
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from client.cli import add_connect_flags, console_for_tables
from common import keys
from common.errors import InputError, ScottError, Timeout
from transport.flags import DEFAULT_LISTEN


def register(sub) -> None:
    p = sub.add_parser("status", help="which services are alive, with versions and uptime")
    add_connect_flags(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("up", help="start the router and every service locally, supervised (Ctrl-C stops)")
    p.add_argument("--scene", default=os.environ.get("SCOTT_DT_SCENE", "lab"))
    p.add_argument("--listen", default=os.environ.get("SCOTT_DT_LISTEN", DEFAULT_LISTEN),
                   help="the router's endpoint (default %(default)s; tcp/0.0.0.0:7447 for other hosts)")
    p.add_argument("--solvers", type=int, default=None, help="solver instances (default: deploy/services.py)")
    p.add_argument("--log-dir", type=Path, default=Path("out/logs"), help="each process's log (default %(default)s)")
    p.add_argument("--state-dir", type=Path, default=None, help="what survives a restart: the job database, the "
                   "VLM choice, the secure profile's certificates (default: beside --log-dir, out/state)")
    p.add_argument("--vlm-cloud-url", default=os.environ.get("SCOTT_VLM_CLOUD_URL"),
                   help="add a cloud VLM site: an OpenAI-compatible base URL (env SCOTT_VLM_CLOUD_URL); its API key "
                        "from SCOTT_VLM_API_KEY or the file in SCOTT_VLM_API_KEY_FILE")
    p.add_argument("--vlm-cloud-model", default=os.environ.get("SCOTT_VLM_CLOUD_MODEL"),
                   help="the cloud site's model name (env SCOTT_VLM_CLOUD_MODEL)")
    p.add_argument("--vlm-site", type=vlm_site, default=None, metavar="NAME=URL,MODEL[,vision|text]",
                   help="add a VLM site of that name in front of an OpenAI-compatible endpoint (it reads images "
                        "unless `text`); --vlm-cloud-url/--vlm-cloud-model are the site `cloud`")
    p.add_argument("--secure", action="store_true",
                   help="the secure profile (docs/SECURITY.md): the router on TLS with client certificates and "
                        "access control; certificates in <state dir>/pki, clients pass --config <pki>/client/zenoh.json5")
    p.set_defaults(func=cmd_up)

    p = sub.add_parser("vlm", help="the VLM sites: `vlm use edge|cloud` switches the planner's, `vlm status` shows them")
    vlm = p.add_subparsers(dest="vlm_command", required=True)
    use = vlm.add_parser("use", help="make a site the active one (a put on dt/vlm/config); the others stay failover")
    use.add_argument("site", help="e.g. edge or cloud")
    use.add_argument("--order", default=None, metavar="SITE,SITE", help="the failover order after it")
    add_connect_flags(use)
    use.set_defaults(func=cmd_vlm_use)
    st = vlm.add_parser("status", help="the sites, the active one, each one's model and recent latency")
    add_connect_flags(st)
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=cmd_vlm_status)


# -- status ---------------------------------------------------------------
def cmd_status(args) -> int:
    from client.zenoh_client import Client

    with Client(args.connect, config=args.config) as client:
        rows = with_launcher_states(client.status(), launcher_children(client))
        config = client.get_one(keys.VLM_CONFIG) if any(r["service"] == "planner" for r in rows) else None
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    from rich.table import Column, Table

    table = Table("service", "instance", "state", "version", "uptime", "host:pid", "scene",
                  Column("details", overflow="fold"), box=None)
    for r in rows:
        d = dict(r.get("details", {}))
        where = f"{d.pop('host', '?')}:{d.pop('pid', r.get('pid') or '?')}"
        state = r.get("state", "up")
        shown = f"[red]{state}[/]" if state in ("frozen", "not answering", "restarting", "degraded") else state
        if r.get("last_fault"):
            f = r["last_fault"]
            shown += f" (last: {f['fault']}" + (f" {f['silent_s']:g} s" if "silent_s" in f else "") + ")"
        table.add_row(r["service"], r["instance"], shown, r.get("version", "?"),
                      f"{r['uptime_s']:.0f} s" if "uptime_s" in r else "?", where, str(d.pop("scene", "")),
                      " ".join(f"{k}={detail(v)}" for k, v in d.items() if v is not None))
    console = console_for_tables()
    console.print(table if rows else f"no service is alive behind {args.connect}")
    if config:
        print_vlm(config, [r for r in rows if r["service"] == "vlm"])
    return 0


def launcher_children(client, timeout: float = 2.0) -> list[dict]:
    """The launcher's view of its children (`get dt/launcher/status`); [] where no launcher answers
    (compose, or a service started by hand)."""
    from common.keys import LAUNCHER_STATUS

    try:
        return client.get_one(LAUNCHER_STATUS, timeout=timeout).get("children", [])
    except ScottError:
        return []


def with_launcher_states(rows: list[dict], children: list[dict]) -> list[dict]:
    """Status rows with a `state`: the launcher's where it knows the instance (up, starting, frozen,
    restarting, with restarts and the last fault), else its health's `status` (up, or degraded while
    a part such as the job store fails) for an instance that answered its health get and `not answering` for a live token without an answer; the launcher's children that hold no
    live token (frozen, restarting) are added.

    >>> rows = [{"service": "solver", "instance": "solver-1", "version": "1"}, {"service": "solver",
    ...         "instance": "solver-2"}, {"service": "planner", "instance": "planner-1", "version": "1",
    ...         "status": "degraded"}]
    >>> kids = [{"service": "solver", "instance": "solver-3", "state": "frozen", "restarts": 1, "frozen": 1,
    ...          "last_fault": {"fault": "frozen", "silent_s": 6.1}}]
    >>> [(r["instance"], r["state"]) for r in with_launcher_states(rows, kids)]
    [('solver-1', 'up'), ('solver-2', 'not answering'), ('planner-1', 'degraded'), ('solver-3', 'frozen')]
    """
    known = {(c["service"], c["instance"]): c for c in children}
    out = []
    for r in rows:
        c = known.pop((r["service"], r["instance"]), None)
        state = r.get("status", "up") if "version" in r else "not answering"  # up, or degraded (a part failing)
        if c is not None:
            state = c["state"] if c["state"] != "up" or state == "up" else state
            r = {**r, "restarts": c["restarts"], "frozen": c["frozen"], "last_fault": c["last_fault"]}
        out.append({**r, "state": state})
    return out + [dict(c) for c in known.values() if c["state"] != "up"]


def detail(v) -> str:
    """A health detail's value in full (the table wraps it): the VLM config by its active site (printed in
    full below the table), another dict as compact JSON, a list comma-separated.

    >>> detail({"backend": "sionna", "url": "http://10.0.0.7:8000"}), detail(["edge", "cloud"]), detail(3)
    ('{"backend":"sionna","url":"http://10.0.0.7:8000"}', 'edge,cloud', '3')
    """
    if isinstance(v, dict):
        return str(v["active"]) if "active" in v else json.dumps(v, separators=(",", ":"))
    return ",".join(map(str, v)) if isinstance(v, list) else str(v)


# -- up / demo ------------------------------------------------------------
def vlm_site(text: str) -> dict:
    """`--vlm-site NAME=URL,MODEL[,vision|text]` as the launcher's `cloud` entry.

    >>> vlm_site("eu=https://vlm.example/v1,qwen2.5-vl,text")
    {'site': 'eu', 'url': 'https://vlm.example/v1', 'model': 'qwen2.5-vl', 'vision': False}
    """
    import argparse

    name, _, rest = text.partition("=")
    parts = rest.split(",")
    if len(parts) not in (2, 3) or not all(parts[:2]) or parts[2:] not in ([], ["vision"], ["text"]):
        raise argparse.ArgumentTypeError(f"--vlm-site takes NAME=URL,MODEL[,vision|text], not {text!r}")
    try:
        keys.vlm_site_name(name)
    except InputError as e:
        raise argparse.ArgumentTypeError(e.message) from None
    return {"site": name, "url": parts[0], "model": parts[1], "vision": parts[2:] != ["text"]}


def cmd_up(args) -> int:
    from deploy.launcher import Launcher, run_forever

    replicas = {"solver": args.solvers} if args.solvers else None
    if bool(args.vlm_cloud_url) != bool(args.vlm_cloud_model):
        raise InputError("bad_param", "a cloud VLM site needs both --vlm-cloud-url and --vlm-cloud-model")
    cloud = {"url": args.vlm_cloud_url, "model": args.vlm_cloud_model} if args.vlm_cloud_url else None
    if args.vlm_site and cloud:
        raise InputError("bad_param", "one VLM site beside the edge one: --vlm-site or --vlm-cloud-url, not both")
    cloud = args.vlm_site or cloud
    launcher = Launcher(args.scene, args.listen, args.log_dir, replicas, cloud=cloud, secure=args.secure,
                        state_dir=args.state_dir)
    if launcher.pki is not None:
        print(f"secure profile: router on {launcher.listen} (mutual TLS, access control); certificates in "
              f"{launcher.pki.root}/\n  operators: --connect {launcher.connect} --config {launcher.pki.config('operator')}"
              f"\n  clients:   --connect {launcher.connect} --config {launcher.pki.config('client')}")
    return run_forever(launcher)


# -- vlm ------------------------------------------------------------------
def cmd_vlm_use(args) -> int:
    from client.zenoh_client import Client

    with Client(args.connect, config=args.config) as client:
        current = client.get_one(keys.VLM_CONFIG)
        order = [s.strip() for s in args.order.split(",")] if args.order else current["order"]
        check_sites(args.site, order, current)
        client.use_vlm(args.site, order)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # the put is fire-and-forget: confirm the planner took it
            now = client.get_one(keys.VLM_CONFIG)
            if now["active"] == args.site:
                rest = [s for s in now["order"] if s != args.site]
                live = "" if args.site in now["live"] else f" (not live now: jobs fail over to {', '.join(rest) or 'none'})"
                print(f"planner VLM site: {now['active']}, then {' > '.join(rest) or 'none'}{live}")
                return 0
            time.sleep(0.2)
    raise Timeout("unconfirmed", "the planner did not confirm the new VLM site within 10 s; in the secure profile "
                  "the access rules may not allow this certificate to change the site (operators' may: --config "
                  "<state dir>/pki/operator/zenoh.json5, docs/SECURITY.md)")


def check_sites(site: str, order: list[str], config: dict) -> None:
    """`vlm use SITE --order ...` refused (InputError, exit 2) unless SITE and each failover site is live or
    already configured (a configured site that is restarting or not up yet may be chosen: the planner waits
    for it); the message names the live ones.

    >>> check_sites("cloud", [], {"order": ["edge", "cloud"], "live": ["edge"]})  # configured, not live: fine
    >>> check_sites("mars", ["edge"], {"order": ["edge", "cloud"], "live": ["edge"]})
    Traceback (most recent call last):
    common.errors.InputError: no VLM site 'mars' is live or configured; live: edge (`scott-dt vlm status` lists them)
    """
    live = config["live"]
    more = config.get("live_count", len(live)) - len(live)
    names = (", ".join(live) or "none") + (f" and {more:,} more" if more > 0 else "")
    unknown = [s for s in [site, *order] if s not in live and s not in config["order"]]
    if unknown:
        raise InputError("unknown_site", f"no VLM site {', '.join(map(repr, dict.fromkeys(unknown)))} is live or "
                                         f"configured; live: {names} (`scott-dt vlm status` lists them)")


def vlm_rows(client) -> tuple[dict, list[dict]]:
    """The planner's VLM config and one row per VLM service (site, model, vision, latency, tokens/s)."""
    config = client.get_one(keys.VLM_CONFIG)
    rows = [r for r in client.status() if r["service"] == "vlm"]
    return config, rows


def cmd_vlm_status(args) -> int:
    from client.zenoh_client import Client

    with Client(args.connect, config=args.config) as client:
        config, rows = vlm_rows(client)
    if args.json:
        print(json.dumps({"config": config, "sites": rows}, indent=2))
        return 0
    print_vlm(config, rows)
    return 0


def print_vlm(config: dict, rows: list[dict]) -> None:
    from rich.table import Table

    console = console_for_tables()
    more = config.get("live_count", len(config["live"])) - len(config["live"])  # a bounded listing
    console.print(f"VLM: active [bold]{config['active']}[/], order {' > '.join(config['order'])}, "
                  f"live {', '.join(config['live']) or 'none'}" + (f" and {more:,} more" if more > 0 else ""))
    table = Table("site", "instance", "model", "vision", "requests", "errors", "latency p50 (s)", "tokens/s",
                  "format", box=None)
    for r in rows:
        d = r.get("details", {})
        table.add_row(str(d.get("site")), r["instance"], str(d.get("model")), "yes" if d.get("vision") else "no",
                      str(d.get("requests", "-")), str(sum((d.get("errors") or {}).values())),
                      str(d.get("latency_p50_s", "-")), str(d.get("tokens_per_s", "-")), str(d.get("response_format")))
    console.print(table)
