"""Service-to-service message signatures: a map or a solver answer is used only when it is signed.

Any client that reaches the router can publish on `dt/<scene>/gainmap` or declare a solver's
liveliness token; without the secure profile (docs/SECURITY.md) the router cannot stop it.  So the
services share one secret, the *service key*, and sign what only a service may say: the gainmap
service its maps, a solver its answers.  A receiver checks the HMAC-SHA256 carried in the Zenoh
attachment and drops what does not verify.  Clients never need the key.

Where the key comes from (the Erlang-cookie model): SCOTT_DT_SERVICE_KEY (hex) or
SCOTT_DT_SERVICE_KEY_FILE, else `<state root>/service.key`, created once with mode 0600 —
so every service of one host (the launcher's bring-up, the tests) shares it with no set-up, and
services on other hosts are given the same file (compose mounts it as a secret).

The MAC covers the key expression, a context (for a solver's answer: the digest of the request it
answers, so an old answer cannot be replayed for another request) and the payload:

>>> key = bytes(32)
>>> tag = sign(key, "dt/lab/gainmap", b"map")
>>> verify(key, "dt/lab/gainmap", b"map", tag), verify(key, "dt/lab/gainmap", b"forged", tag)
(True, False)
>>> verify(key, "dt/lab/gainmap", b"map", None), verify(key, "dt/lab/gainmap", b"map", b"short")
(False, False)
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

VERSION = b"s1"  # the attachment's first bytes: the signature scheme
KEY_BYTES = 32


def sign(key: bytes, key_expr: str, payload: bytes, context: bytes = b"") -> bytes:
    """The attachment that proves `payload` on `key_expr` (with `context`) came from a key holder."""
    return VERSION + _mac(key, key_expr, payload, context)


def verify(key: bytes, key_expr: str, payload: bytes, attachment: bytes | None, context: bytes = b"") -> bool:
    """True only for an attachment `sign` made with the same key over the same key, context and payload."""
    if not attachment or not attachment.startswith(VERSION):
        return False
    return hmac.compare_digest(attachment[len(VERSION):], _mac(key, key_expr, payload, context))


def request_context(request_payload: bytes | None) -> bytes:
    """What a solver's answer is bound to: the digest of the request payload it answers."""
    return hashlib.sha256(request_payload or b"").digest()


def _mac(key: bytes, key_expr: str, payload: bytes, context: bytes) -> bytes:
    k = key_expr.encode()
    mac = hmac.new(key, len(k).to_bytes(4, "big") + k + len(context).to_bytes(4, "big") + context, hashlib.sha256)
    mac.update(payload)
    return mac.digest()


def service_key(env=os.environ) -> bytes:
    """The service key: from SCOTT_DT_SERVICE_KEY (hex), SCOTT_DT_SERVICE_KEY_FILE, or the default file
    (made once, mode 0600).  A key that is there but unusable is an error, never silently replaced.

    >>> service_key({"SCOTT_DT_SERVICE_KEY": "00" * 32}) == bytes(32)
    True
    """
    if env.get("SCOTT_DT_SERVICE_KEY"):
        return _parse(env["SCOTT_DT_SERVICE_KEY"], "SCOTT_DT_SERVICE_KEY")
    path = Path(env.get("SCOTT_DT_SERVICE_KEY_FILE") or default_key_file())
    if not path.exists():
        _create(path, secrets.token_hex(KEY_BYTES) + "\n")
    return _parse(path.read_text(), str(path))


def _create(path: Path, text: str) -> None:
    """Write `text` to a new file at `path` (mode 0600) unless one is there: written whole to a private
    temporary file, then linked into place — of services starting at once, one key wins and no
    reader ever sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.link(tmp, path)
    except FileExistsError:
        pass
    finally:
        tmp.unlink(missing_ok=True)


def default_key_file() -> Path:
    from common.dtmap import cache_root
    return cache_root() / "state" / "service.key"


def _parse(text: str, where: str) -> bytes:
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        key = b""
    if len(key) < 16:
        raise ValueError(f"the service key in {where} must be at least 16 bytes of hex")
    return key
