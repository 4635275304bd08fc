"""Received messages waiting for a reader: one bounded queue per device name, where a reader
that falls behind loses the oldest messages of that device (counted), not the newest, and a
reader asking for any device gets them in arrival order."""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque

from .codec import IgtlMessage

__all__ = ["Inbox"]


class Inbox:
    """Per-device queues of at most ``depth`` messages each, safe across threads."""

    def __init__(self, depth: int):
        if not isinstance(depth, int) or depth < 1:
            raise ValueError(f"queue_depth must be an int >= 1, got {depth!r}")
        self.depth = depth
        self._queues: dict[str, deque] = {}
        self._dropped: dict[str, int] = {}
        self._received = 0
        self._order = itertools.count()
        self._ready = threading.Condition()

    def put(self, message: IgtlMessage) -> None:
        with self._ready:
            q = self._queues.setdefault(message.name, deque())
            if len(q) >= self.depth:
                q.popleft()
                self._dropped[message.name] = self._dropped.get(message.name, 0) + 1
            q.append((next(self._order), message))
            self._received += 1
            self._ready.notify_all()

    def _take(self, name: str | None) -> IgtlMessage | None:
        if name is not None:
            q = self._queues.get(name)
            return q.popleft()[1] if q else None
        heads = [(q[0][0], n) for n, q in self._queues.items() if q]
        if not heads:
            return None
        return self._queues[min(heads)[1]].popleft()[1]

    def get(self, name: str | None = None, timeout: float | None = None) -> IgtlMessage | None:
        """The next message of device ``name`` (of any device when None), waiting up to
        ``timeout`` seconds (forever when None); None on time-out."""
        if timeout is not None and not timeout >= 0:
            raise ValueError(f"timeout must be None or >= 0 seconds, got {timeout!r}")
        end = None if timeout is None else time.monotonic() + timeout
        with self._ready:
            while True:
                m = self._take(name)
                if m is not None:
                    return m
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._ready.wait(left)

    def stats(self) -> dict:
        """{"received": count, "dropped": {device: count}, "waiting": {device: count}}"""
        with self._ready:
            return {"received": self._received, "dropped": dict(self._dropped), "waiting": {n: len(q) for n, q in self._queues.items() if q}}
