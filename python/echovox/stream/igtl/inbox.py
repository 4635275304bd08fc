"""Received messages waiting for a reader: one bounded queue per device name, where a reader
that falls behind loses the oldest messages of that device (counted), not the newest, and a
reader asking for any device gets them in arrival order. The device names are capped, and the
bytes the messages hold count against the endpoint's :class:`Budget`: when a peer's next message
needs room, the oldest waiting messages make it (counted as dropped)."""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque

from .budget import Budget
from .codec import IgtlMessage

__all__ = ["Inbox"]


class Inbox:
    """Per-device queues of at most ``depth`` messages each, at most ``max_devices`` devices,
    safe across threads. ``budget`` (None: unbounded) holds the bytes of the waiting messages."""

    def __init__(self, depth: int, max_devices: int = 1024, budget: Budget | None = None):
        if not isinstance(depth, int) or depth < 1:
            raise ValueError(f"queue_depth must be an int >= 1, got {depth!r}")
        self.depth, self.max_devices = depth, max_devices
        self.budget = budget
        if budget is not None:
            budget.make_room = self._make_room
        self._queues: dict[str, deque] = {}
        self._dropped: dict[str, int] = {}
        self._received = 0
        self._dropped_forgotten = 0  # drops counted for devices forgotten since
        self._refused_devices = 0  # messages of a new device while max_devices were in use
        self._order = itertools.count()
        self._ready = threading.Condition()

    def _release(self, entry) -> None:
        if self.budget is not None and entry[2]:
            self.budget.give(entry[2])

    def _drop(self, name: str, q: deque) -> None:
        self._release(q.popleft())
        self._dropped[name] = self._dropped.get(name, 0) + 1

    def put(self, message: IgtlMessage, nbytes: int = 0) -> bool:
        """Queues ``message`` holding ``nbytes`` of the budget (reserved by the caller; given
        back when it is taken or dropped). False, the bytes given back, when it is of a new
        device and ``max_devices`` devices have messages waiting."""
        with self._ready:
            q = self._queues.get(message.name)
            if q is None:
                if len(self._queues) >= self.max_devices:
                    for name in [
                        n for n, waiting in self._queues.items() if not waiting
                    ]:  # forget devices with nothing waiting
                        del self._queues[name]
                        self._dropped_forgotten += self._dropped.pop(name, 0)
                if len(self._queues) >= self.max_devices:
                    self._refused_devices += 1
                    self._release((None, None, nbytes))
                    return False
                q = self._queues[message.name] = deque()
            if len(q) >= self.depth:
                self._drop(message.name, q)
            q.append((next(self._order), message, nbytes))
            self._received += 1
            self._ready.notify_all()
            return True

    def _make_room(self, n: int) -> int:
        """Drops the oldest waiting messages (any device) until ``n`` bytes are freed or none is left."""
        freed = 0
        with self._ready:
            while freed < n:
                heads = [(q[0][0], name) for name, q in self._queues.items() if q]
                if not heads:
                    break
                name = min(heads)[1]
                freed += self._queues[name][0][2]
                self._drop(name, self._queues[name])
        return freed

    def _take(self, name: str | None) -> IgtlMessage | None:
        if name is not None:
            q = self._queues.get(name)
        else:
            heads = [(q[0][0], n) for n, q in self._queues.items() if q]
            q = self._queues[min(heads)[1]] if heads else None
        if not q:
            return None
        entry = q.popleft()
        self._release(entry)
        return entry[1]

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
        """{"received": count, "dropped": {device: count} (devices forgotten to make room for
        new ones under "(forgotten devices)"), "waiting": {device: count}, "devices": devices
        with a queue, "refused_devices": messages of new devices while the cap was in use}"""
        with self._ready:
            dropped = dict(self._dropped)
            if self._dropped_forgotten:
                dropped["(forgotten devices)"] = self._dropped_forgotten
            return {
                "received": self._received,
                "dropped": dropped,
                "waiting": {n: len(q) for n, q in self._queues.items() if q},
                "devices": len(self._queues),
                "refused_devices": self._refused_devices,
            }
