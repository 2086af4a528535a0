"""Typed errors with stable machine-readable codes, one class per kind of failure.

| class          | kind          | CLI exit | meaning                                              |
|----------------|---------------|----------|------------------------------------------------------|
| `InputError`   | `input`       | 2        | bad input from a user or client: fix the request     |
| `Unavailable`  | `unavailable` | 3        | no router, no solver, no VLM site, service gone       |
| `Busy`         | `unavailable` | 3        | over capacity (code `busy`): retry after `retry_after_s` |
| `Timeout`      | `timeout`     | 4        | something did not answer in time                      |
| `InternalError`| `internal`    | 1        | a bug or an unexpected failure on the far side        |
| `Cancelled`    | `cancelled`   | 130      | the work was cancelled on request                     |

Services reply `{"error": code, "class": kind, "message": text}`; clients rebuild the
same class with `from_reply_error` (see docs/KEYS.md), so a remote timeout is a
`Timeout` here too.

>>> e = from_reply_error({"error": "no_solver", "class": "unavailable", "message": "no solver"})
>>> type(e).__name__, e.code, e.exit_code
('Unavailable', 'no_solver', 3)
"""

from __future__ import annotations


class ScottError(Exception):
    """Base of every error scott-dt raises on purpose: a code and a message naming the problem."""

    kind = "internal"
    exit_code = 1

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code
        self.message = message

    def to_dict(self) -> dict:
        return {"error": self.code, "class": self.kind, "message": self.message}


class InputError(ScottError, ValueError):
    """Bad input from a user or client: the message names the problem."""

    kind, exit_code = "input", 2


class Unavailable(ScottError):
    """A part the request needs is not there: no router, solver, VLM site or service."""

    kind, exit_code = "unavailable", 3


class Busy(Unavailable):
    """The service is at capacity (code `busy`): nothing was queued; retry after `retry_after_s`.

    >>> e = from_reply_error(Busy("256 jobs queued or running", 2.5).to_dict())
    >>> type(e).__name__, e.code, e.kind, e.retry_after_s
    ('Busy', 'busy', 'unavailable', 2.5)
    """

    def __init__(self, message: str, retry_after_s: float = 1.0, code: str = "busy"):
        super().__init__(code, message)
        self.retry_after_s = float(retry_after_s)

    def to_dict(self) -> dict:
        return {**super().to_dict(), "retry_after_s": self.retry_after_s}


class Timeout(ScottError):
    """Something did not answer within its time."""

    kind, exit_code = "timeout", 4


class InternalError(ScottError):
    """A failure that is nobody's input: a bug, or a part that broke unexpectedly."""

    kind, exit_code = "internal", 1


class Cancelled(ScottError):
    """The work was cancelled on request."""

    kind, exit_code = "cancelled", 130


CLASSES: dict[str, type[ScottError]] = {c.kind: c for c in (InputError, Unavailable, Timeout, InternalError,
                                                            Cancelled)}
# codes older peers send without a class
_LEGACY = {"no_solver": Unavailable, "unavailable": Unavailable, "unreachable": Unavailable, "timeout": Timeout,
           "internal": InternalError, "cancelled": Cancelled}


def from_reply_error(msg: dict) -> ScottError:
    """The error a service replied with, as the class it was raised as."""
    code = str(msg.get("error", "remote"))
    if code == "busy":
        try:
            retry = float(msg.get("retry_after_s", 1.0))
        except (TypeError, ValueError):
            retry = 1.0
        return Busy(str(msg.get("message", "")), retry if 0 <= retry < 3600 else 1.0)
    cls = CLASSES.get(str(msg.get("class")), _LEGACY.get(code, InputError))
    return cls(code, str(msg.get("message", "")))
