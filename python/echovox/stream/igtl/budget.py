"""The memory an endpoint may hold for what its peers send: bytes being read and messages waiting
in the inbox share one budget, so what peers declare never decides how much memory is used."""

from __future__ import annotations

import threading

__all__ = ["Budget"]


class Budget:
    """``limit`` bytes shared by an endpoint's connections (their reading buffers) and its inbox
    (the messages waiting). ``take`` reserves bytes, asking ``make_room(n)`` (the inbox drops
    its oldest messages) when the budget is short; ``give`` returns them."""

    def __init__(self, limit: int):
        self.limit = limit
        self.used = 0
        self.peak = 0
        self.make_room = None  # set by the inbox: frees at least n bytes if it can, returns what it freed
        self._lock = threading.Lock()

    def take(self, n: int) -> bool:
        """Reserves ``n`` bytes (True), or False when they do not fit even after the inbox made room."""
        for attempt in range(2):
            with self._lock:
                if self.used + n <= self.limit:
                    self.used += n
                    self.peak = max(self.peak, self.used)
                    return True
                short = self.used + n - self.limit
            if attempt == 0 and self.make_room is not None:
                self.make_room(short)  # outside the lock: the inbox gives bytes back through give()
        return False

    def give(self, n: int) -> None:
        with self._lock:
            self.used = max(0, self.used - n)
