"""Log lines that untrusted text cannot forge.

A service logs names, URLs and messages that came from the network.  `SafeFormatter` escapes
every control character in a log message (a newline in a VLM URL cannot start a fake line, an
escape sequence cannot repaint a terminal) and cuts it to MAX_MESSAGE characters; tracebacks,
which are the service's own, stay as they are.  Installed once, for every service, by
services/_runtime.py.
"""

from __future__ import annotations

import logging
import re

MAX_MESSAGE = 4000  # characters of one log message
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def printable(text: str, limit: int = MAX_MESSAGE) -> str:
    """`text` with control characters escaped, cut to `limit` characters.

    >>> printable("url http://x\\n2026-01-01 planner INFO forged")
    'url http://x\\\\n2026-01-01 planner INFO forged'
    >>> printable("a" * 10, 4)
    'aaaa… (10 characters)'
    """
    text = _CONTROL.sub(lambda m: m.group().encode("unicode_escape").decode("ascii"), text)
    return text if len(text) <= limit else f"{text[:limit]}… ({len(text):,} characters)"


class SafeFormatter(logging.Formatter):
    """A Formatter whose messages are `printable`.

    >>> record = logging.LogRecord("x", logging.WARNING, "", 0, "bad name %s", ("a\\rb",), None)
    >>> SafeFormatter("%(levelname)s %(message)s").format(record)
    'WARNING bad name a\\\\rb'
    """

    def formatMessage(self, record: logging.LogRecord) -> str:
        record.message = printable(record.message)
        return super().formatMessage(record)


def install(level: str, fmt: str) -> None:
    """Log to stderr with `fmt` through a SafeFormatter (once per process: the first caller's format).

    >>> root = logging.getLogger(); saved = root.handlers[:], root.level
    >>> root.handlers = []; install("warning", "%(message)s"); type(root.handlers[0].formatter).__name__
    'SafeFormatter'
    >>> root.handlers[:] = saved[0]; root.setLevel(saved[1])
    """
    root = logging.getLogger()
    if not root.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(SafeFormatter(fmt))
        root.addHandler(handler)
    root.setLevel(level.upper())
