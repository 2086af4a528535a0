"""`python -m deploy.secure [--dir pki] [--host NAME]... [--operator CN]...`: write the secure profile's PKI.

The CA, a certificate and Zenoh configs per identity, and `secure.env` for compose:

    python -m deploy.secure                     # ./pki (kept if there: re-running reuses the CA)
    docker compose --env-file pki/secure.env --profile secure up

`secure.env` points compose at the folder and switches every service to TLS with its identity.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from deploy.secure import OPERATOR, write_secure

COMPOSE_ENV = {  # read by docker-compose.yml (deploy/compose.py)
    "SCOTT_DT_COMPOSE_CONNECT": "tls/router:7447",
    "SCOTT_DT_COMPOSE_ZENOH_CONFIG": "/etc/scott-dt/pki/zenoh-compose.json5",
    "SCOTT_DT_COMPOSE_ROUTER_CONFIG": "/etc/scott-dt/pki/zenoh-compose.json5",
    "SCOTT_DT_COMPOSE_ADMIN_PORT": "8999",
}


def compose_env(pki: Path) -> str:
    """The env file for `docker compose --env-file`: the PKI folder and the secure settings.

    >>> print(compose_env(Path("pki")).splitlines()[1])
    SCOTT_DT_COMPOSE_PKI=pki
    """
    lines = ["# written by `python -m deploy.secure`: docker compose --env-file <this> --profile secure up",
             f"SCOTT_DT_COMPOSE_PKI={pki}", *(f"{k}={v}" for k, v in COMPOSE_ENV.items())]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.secure", description=__doc__.splitlines()[0])
    p.add_argument("--dir", type=Path, default=Path("pki"), help="the PKI folder (default ./pki)")
    p.add_argument("--host", action="append", default=[], help="another name or address clients dial the router by")
    p.add_argument("--operator", action="append", default=[], help="another operator CN (a certificate each)")
    p.add_argument("--scene", action="append", default=[], help="a scene served (default: lab; repeat for more)")
    args = p.parse_args(argv)
    pki = write_secure(args.dir, hosts=args.host, operators=(OPERATOR, *args.operator), scenes=args.scene or ["lab"])
    rel = args.dir
    (pki.root / "secure.env").write_text(compose_env(pki.root))  # absolute: any working directory
    print(f"wrote the CA and the certificates in {pki.root}/ (keys 0600)\n"
          f"  compose:   docker compose --env-file {rel}/secure.env --profile secure up\n"
          f"  operators: scott-dt ... --connect tls/HOST:7447 --config {pki.config(OPERATOR)}\n"
          f"  clients:   scott-dt ... --connect tls/HOST:7447 --config {pki.config('client')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
