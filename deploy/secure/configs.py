"""Zenoh configs for the secure profile: the router's (TLS listener, mutual TLS, access control)
and one per client identity (its certificate and key, the CA, mutual TLS).

Each file names its certificates by `folder`, the place the identity's PKI folder is seen from
where the config is used: the folder itself for the local bring-up, a mount point in compose.
The mode and endpoints are set over the file by the flags (`--connect`, `--listen`), so one
file serves any endpoint.

>>> client_config("/pki/planner")["transport"]["link"]["tls"]["connect_certificate"]
'/pki/planner/cert.pem'
>>> router_config("/pki/router", listen=["tls/127.0.0.1:7447"])["access_control"]["default_permission"]
'deny'
"""

from __future__ import annotations

import json
from pathlib import Path

from deploy.secure.acl import access_control


def _tls(folder: str, side: str) -> dict:
    return {"root_ca_certificate": f"{folder}/ca.pem", "enable_mtls": True,
            f"{side}_certificate": f"{folder}/cert.pem", f"{side}_private_key": f"{folder}/key.pem"}


def client_config(folder: str, connect=()) -> dict:
    """A client's config: connects over TLS with its own certificate (mutual TLS)."""
    config = {"mode": "client", "scouting": {"multicast": {"enabled": False}},
              "transport": {"link": {"tls": _tls(folder, "connect")}}}
    if connect:
        config["connect"] = {"endpoints": list(connect)}
    return config


def router_config(folder: str, listen=(), acl: dict | None = None, rest_port: str | None = None) -> dict:
    """The router's config: a TLS listener that requires a client certificate, and the access control.
    `rest_port`: the REST plugin's address (zenohd only; compose keeps it on the container's loopback
    for its healthcheck, the published REST is a client behind the rules)."""
    tls = {**_tls(folder, "listen"), **_tls(folder, "connect")}  # connect: meshing with other routers
    config = {"mode": "router", "scouting": {"multicast": {"enabled": False}},
              "transport": {"link": {"tls": tls}}, "access_control": acl or access_control()}
    if listen:
        config["listen"] = {"endpoints": list(listen)}
    if rest_port:
        config["plugins"] = {"rest": {"http_port": rest_port}}
        config["adminspace"] = {"permissions": {"read": True, "write": False}}
    return config


def write_config(path: Path, config: dict, note: str) -> Path:
    """A config as JSON5 (JSON with a comment line), readable by zenoh.Config.from_file and zenohd.

    >>> import tempfile, zenoh
    >>> path = write_config(Path(tempfile.mkdtemp()) / "c.json5", client_config("/pki/client"), "a client")
    >>> zenoh.Config.from_file(str(path)).get_json("mode")
    '"client"'
    """
    path.write_text(f"// {note}\n{json.dumps(config, indent=2)}\n")
    return path
