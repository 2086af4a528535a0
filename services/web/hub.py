"""The web view's state coupled to the connected browsers: server-sent events, one queue per browser.

A browser that connects gets its settings (`hello`), the snapshot of `TwinState` and then every later
event, in order, none missed or seen twice; `sse` encodes an event as the EventSource reads it.
"""

from __future__ import annotations

import json
import queue
import threading

from common.schemas import jsonable
from services.web.state import TwinState


def sse(event: str, data) -> bytes:
    """One server-sent event: its name and its data as one line of JSON (NaN as null).

    >>> sse("pose", {"x": float("nan"), "y": 1})
    b'event: pose\\ndata: {"x":null,"y":1}\\n\\n'
    """
    text = json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False)
    return f"event: {event}\ndata: {text}\n\n".encode()


class Hub:
    """The state and the browsers' event queues under one lock: a browser that connects gets the
    snapshot and then every later event, in order; one that cannot keep up is dropped (its
    EventSource reconnects and starts again from a snapshot).  Events are encoded once, under the
    lock (the state goes on changing), and the same bytes go to every queue.

    >>> hub = Hub(TwinState("lab"))
    >>> q = hub.connect({"read_only": True})
    >>> _ = hub.update("on_health", "solver", "solver-1", False, 1.0)
    >>> [q.get().split(b"\\n")[0] for _ in range(3)]
    [b'event: hello', b'event: snapshot', b'event: health']
    """

    def __init__(self, state: TwinState, max_queue: int = 10_000):
        self.state, self.max_queue = state, max_queue
        self.lock = threading.Lock()
        self.clients: set[queue.Queue] = set()

    def update(self, method: str, *args) -> list:
        """Apply `state.<method>(*args)` and send its events to every browser."""
        with self.lock:
            events = getattr(self.state, method)(*args)
            if self.clients:
                data = [sse(name, body) for name, body in events]
                for q in list(self.clients):
                    for d in data:
                        try:
                            q.put_nowait(d)
                        except queue.Full:
                            self.clients.discard(q)
                            _close(q)
                            break
        return events

    def connect(self, hello: dict) -> queue.Queue:
        """A new browser's queue: `hello` (the page's settings), the snapshot, then live events."""
        q: queue.Queue = queue.Queue(self.max_queue)
        with self.lock:
            q.put(sse("hello", hello))
            q.put(sse("snapshot", self.state.snapshot()))
            self.clients.add(q)
        return q

    def disconnect(self, q: queue.Queue) -> None:
        with self.lock:
            self.clients.discard(q)

    def close(self) -> None:
        with self.lock:
            for q in self.clients:
                _close(q)
            self.clients.clear()

    def snapshot(self) -> dict:
        """The state as JSON-able data (a copy: safe to encode outside the lock)."""
        with self.lock:
            return jsonable(self.state.snapshot())


def _close(q: queue.Queue) -> None:
    """Tell the queue's reader to end: a None, after dropping what does not fit."""
    while True:
        try:
            q.put_nowait(None)
            return
        except queue.Full:
            try:
                q.get_nowait()
            except queue.Empty:
                pass
