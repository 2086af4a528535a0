"""`scott-dt up --secure`: the local bring-up switched to the secure profile (docs/SECURITY.md).

The router listens on TLS and requires a client certificate; every child gets its identity's
Zenoh config (SCOTT_DT_ZENOH_CONFIG, its own certificate) and the TLS endpoint; the launcher's
own session is the `launcher` identity.  The PKI lives in <state dir>/pki and is kept across
bring-ups (clients keep working with the certificates they were given).
"""

from __future__ import annotations

import socket
from pathlib import Path

from common.errors import InputError
from deploy.secure import Pki, write_secure


def tls_endpoint(endpoint: str) -> str:
    """The TLS form of a listen endpoint: tcp/ becomes tls/ (same address and port).

    >>> tls_endpoint("tcp/127.0.0.1:7447"), tls_endpoint("tls/0.0.0.0:7447")
    ('tls/127.0.0.1:7447', 'tls/0.0.0.0:7447')
    """
    proto, _, addr = endpoint.partition("/")
    if proto not in ("tcp", "tls"):
        raise InputError("bad_param", f"the secure profile listens on tls/ (from tcp/ or tls/), not '{endpoint}'")
    return f"tls/{addr}"


def router_hosts(listen: str) -> list[str]:
    """The names the router's certificate must carry beyond loopback's: the listen host, and this
    host's names when it listens on every address.

    >>> router_hosts("tls/127.0.0.1:7447")
    []
    """
    host = listen.partition("/")[2].rpartition(":")[0].strip("[]")
    if host in ("127.0.0.1", "::1", "localhost", ""):
        return []
    if host in ("0.0.0.0", "::"):
        return sorted({socket.gethostname(), socket.getfqdn()})
    return [host]


def make_secure(launcher) -> Pki:
    """Rewrite a Launcher's endpoints and children's environments for the secure profile
    (Launcher(secure=True) calls it; nothing starts until `start`).

    >>> import tempfile
    >>> from deploy.launcher import Launcher
    >>> up = Launcher("lab", "tcp/127.0.0.1:7447", Path(tempfile.mkdtemp()) / "logs", secure=True)
    >>> up.connect, Path(up.children[1].env["SCOTT_DT_ZENOH_CONFIG"]).parent.name
    ('tls/127.0.0.1:7447', 'gainmap')
    """
    from deploy.launcher import loopback

    state_dir = Path(launcher.children[0].env["SCOTT_DT_STATE_DIR"])
    launcher.listen = tls_endpoint(launcher.listen)
    launcher.connect = loopback(launcher.listen)
    solvers = [c.instance for c in launcher.children if c.spec.name == "solver"]
    pki = write_secure(state_dir / "pki", hosts=router_hosts(launcher.listen), solver_instances=solvers,
                       scenes=[launcher.scene])
    for child in launcher.children:
        child.env.update(SCOTT_DT_CONNECT=launcher.connect, SCOTT_DT_ZENOH_CONFIG=str(pki.config(child.spec.name)))
        if child.spec.name == "router":
            child.env["SCOTT_DT_LISTEN"] = launcher.listen
    launcher.zenoh_file = str(pki.config("launcher"))
    return pki


SECRET_VARS = ("SCOTT_VLM_API_KEY", "SCOTT_VLM_API_KEY_FILE")


def confine_secrets(children) -> None:
    """Only the VLM services get the VLM API key (or its file): every other child's environment
    loses it, so no other process can log, report or leak it.

    >>> from types import SimpleNamespace as N
    >>> kids = [N(spec=N(name="vlm"), env={"SCOTT_VLM_API_KEY": "k"}), N(spec=N(name="planner"),
    ...         env={"SCOTT_VLM_API_KEY": "k", "SCOTT_VLM_API_KEY_ENV": "MY_KEY", "MY_KEY": "k"})]
    >>> confine_secrets(kids); [sorted(k.env) for k in kids]
    [['SCOTT_VLM_API_KEY'], ['SCOTT_VLM_API_KEY_ENV']]
    """
    for child in children:
        if child.spec.name != "vlm":
            for name in (*SECRET_VARS, child.env.get("SCOTT_VLM_API_KEY_ENV")):
                child.env.pop(name, None)
