"""`python -m deploy.secure.install`: compose's `keys` step, run once as root before any service starts.

1. The one service key every service signs with (common/signing.py): made once in the shared
   `service-key` volume (SCOTT_DT_SERVICE_KEY_FILE), owned by the services' user, mode 0600.
   Every profile shares it; `docker compose down -v` drops it (a new one is made next time).
2. The secure profile's identities: each folder of the PKI (mounted read-only at SRC, from
   `python -m deploy.secure`) is copied into that identity's own volume under DST, which only
   that identity's container mounts; keys 0600 and owned by the user that reads them.  Without a
   PKI (the default profile) this step does nothing.
"""

from __future__ import annotations

import os
import pwd
import shutil
import sys
from pathlib import Path

from common.signing import service_key

SRC, DST = Path("/run/pki-src"), Path("/run/pki")
USER = "scott"  # deploy/Dockerfile's user; zenohd (the router, the REST client) runs as root


def install_identities(src: Path, dst: Path, uid: int, gid: int) -> list[str]:
    """Copy src/<identity>/* into every dst/<identity>/ there is; returns the identities installed.

    >>> import tempfile
    >>> src, dst = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp())
    >>> (src / "planner").mkdir(); (src / "planner" / "key.pem").write_text("k"); (dst / "planner").mkdir()
    1
    >>> install_identities(src, dst, os.getuid(), os.getgid()), oct((dst / "planner" / "key.pem").stat().st_mode & 0o777)
    (['planner'], '0o600')
    """
    done = []
    for folder in sorted(p for p in dst.iterdir() if p.is_dir()):
        source = src / folder.name
        if not source.is_dir():
            continue
        for f in source.iterdir():
            target = folder / f.name
            shutil.copyfile(f, target)
            os.chown(target, uid, gid)
            os.chmod(target, 0o600 if f.name.endswith(".key") or f.name == "key.pem" else 0o644)
        os.chown(folder, uid, gid)
        done.append(folder.name)
    return done


def main() -> int:
    user = pwd.getpwnam(USER)
    key_file = Path(os.environ["SCOTT_DT_SERVICE_KEY_FILE"])
    service_key()  # made once (O_EXCL, 0600), kept afterwards
    os.chown(key_file.parent, user.pw_uid, user.pw_gid)
    os.chown(key_file, user.pw_uid, user.pw_gid)
    installed = install_identities(SRC, DST, user.pw_uid, user.pw_gid) if SRC.is_dir() and DST.is_dir() else []
    print(f"service key: {key_file}; identities: {', '.join(installed) or 'none (no PKI: the default profile)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
