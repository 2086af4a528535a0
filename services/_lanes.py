"""Lanes: the worker threads that run a job store's jobs, fair across clients.

A lane has a fixed number of workers (its capacity: the solver pool's share, or the VLM's
concurrency) and one queue per client; a free worker takes the next job of the next client
in turn (round-robin), so one client's burst cannot starve another client's single job.
Within one client, jobs run in the order they came.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import Callable

log = logging.getLogger("scott-dt")


class FairQueue:
    """Items queued per client, taken round-robin across clients, FIFO within one.

    >>> q = FairQueue()
    >>> for client, item in [("a", 1), ("a", 2), ("a", 3), ("b", 10), ("c", 20)]:
    ...     q.put(client, item)
    >>> [q.get() for _ in range(5)]
    [1, 10, 20, 2, 3]
    >>> len(q)
    0
    """

    def __init__(self):
        self.queues: collections.OrderedDict[str, collections.deque] = collections.OrderedDict()
        self.cond = threading.Condition()
        self.count = 0
        self.closed = False

    def put(self, client: str, item) -> None:
        with self.cond:
            self.queues.setdefault(client, collections.deque()).append(item)
            self.count += 1
            self.cond.notify()

    def get(self, timeout: float | None = None):
        """The next item: the first client's oldest, that client then goes to the back of the turn.
        None once closed (or after `timeout` with nothing queued)."""
        with self.cond:
            if not self.cond.wait_for(lambda: self.count or self.closed, timeout) or self.closed:
                return None
            client, queue = next(iter(self.queues.items()))
            item = queue.popleft()
            del self.queues[client]
            if queue:
                self.queues[client] = queue  # to the back of the turn
            self.count -= 1
            return item

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def __len__(self) -> int:
        return self.count


class Lane:
    """`workers` threads running `run(item)` for each item of a FairQueue.

    >>> import threading
    >>> done, finished = [], threading.Event()
    >>> lane = Lane("demo", 1, lambda item: (done.append(item), len(done) == 3 and finished.set()))
    >>> for client, item in [("a", "a1"), ("a", "a2"), ("b", "b1")]:
    ...     lane.put(client, item)
    >>> finished.wait(5), len(done)
    (True, 3)
    >>> lane.close()
    """

    def __init__(self, name: str, workers: int, run: Callable[[object], None]):
        self.name, self.workers, self.run = name, max(1, int(workers)), run
        self.queue = FairQueue()
        self.threads = [threading.Thread(target=self._work, name=f"{name}-{k}", daemon=True)
                        for k in range(self.workers)]
        for t in self.threads:
            t.start()

    def put(self, client: str, item) -> None:
        self.queue.put(client, item)

    def _work(self) -> None:
        while True:
            item = self.queue.get()
            if item is None:
                return
            try:
                self.run(item)
            except Exception:  # run() handles its own errors; this is a last guard for the thread
                log.exception("lane %s: a job's run failed", self.name)

    def close(self) -> None:
        self.queue.close()
