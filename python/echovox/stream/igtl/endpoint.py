"""What a server and a client share: the send methods (packed once, queued on each connection)
and the receive side (the inbox), with the checks of their arguments."""

from __future__ import annotations

from abc import ABC, abstractmethod

from .codec import IgtlMessage, pack_image, pack_status, pack_string, pack_transform, STATUS_OK
from .budget import Budget
from .connection import DEFAULT_MAX_MESSAGE_BYTES, Limits
from .inbox import Inbox

__all__ = ["Endpoint"]


def _positive_int(value, what: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{what} must be an int >= 1, got {value!r}")
    return value


def _seconds(value, what: str, none_ok: bool) -> float | None:
    if value is None and none_ok:
        return None
    if (
        not isinstance(value, (int, float))
        or isinstance(value, bool)
        or not value > 0
        or value != value
        or value == float("inf")
    ):
        raise ValueError(f"{what} must be {'None or ' if none_ok else ''}a positive number of seconds, got {value!r}")
    return float(value)


class Endpoint(ABC):
    """The send and receive methods of :class:`IgtlServer` and :class:`IgtlClient`, and the
    limits on what their peers may make them hold (see :data:`DEFAULTS`)."""

    def __init__(
        self,
        queue_depth: int,
        send_depth: int,
        max_message_bytes: int,
        max_buffered_bytes: int,
        max_devices: int,
        message_timeout: float,
        idle_timeout: float | None,
    ):
        self.queue_depth = _positive_int(queue_depth, "queue_depth")
        self.send_depth = _positive_int(send_depth, "send_depth")
        self.max_message_bytes = _positive_int(max_message_bytes, "max_message_bytes")
        self.max_buffered_bytes = _positive_int(max_buffered_bytes, "max_buffered_bytes")
        self.max_devices = _positive_int(max_devices, "max_devices")
        self.message_timeout = _seconds(message_timeout, "message_timeout", False)
        self.idle_timeout = _seconds(idle_timeout, "idle_timeout", True)
        self._budget = Budget(self.max_buffered_bytes)
        self._inbox = Inbox(queue_depth, self.max_devices, self._budget)
        # a connection may hold a quarter of the device names (a peer cannot take them all)
        self._limits = Limits(
            self.max_message_bytes, self.message_timeout, self.idle_timeout, max(1, self.max_devices // 4)
        )

    @abstractmethod
    def _connections(self) -> list:
        """The open connections (the server's clients, or the client's one)."""

    def _broadcast(self, packed: bytes) -> int:
        peers = self._connections()
        for c in peers:
            c.send(packed)
        return len(peers)

    def send_transform(self, name: str, matrix, timestamp: float | None = None) -> int:
        """Sends a TRANSFORM (4x4, last row 0 0 0 1) named ``name`` stamped ``timestamp``
        (seconds since 1970; now when None); returns the number of peers it went to."""
        return self._broadcast(pack_transform(name, matrix, timestamp))

    def send_image(
        self, name: str, image, spacing=(1.0, 1.0, 1.0), image_to_reference=None, timestamp: float | None = None
    ) -> int:
        """Sends an IMAGE: ``image`` (H, W) frame or (z, y, x) volume (a last axis for
        components), its IJK-to-RAS matrix ``image_to_reference @ diag(spacing, 1)`` (see
        :mod:`echovox.stream.igtl.codec`); returns the number of peers it went to."""
        return self._broadcast(pack_image(name, image, spacing, image_to_reference, timestamp))

    def send_string(self, name: str, text: str, timestamp: float | None = None) -> int:
        """Sends a STRING; returns the number of peers it went to."""
        return self._broadcast(pack_string(name, text, timestamp))

    def send_status(
        self,
        name: str,
        code: int = STATUS_OK,
        text: str = "",
        subcode: int = 0,
        error_name: str = "",
        timestamp: float | None = None,
    ) -> int:
        """Sends a STATUS (``code`` 1 is OK); returns the number of peers it went to."""
        return self._broadcast(pack_status(name, code, text, subcode, error_name, timestamp))

    def receive(self, name: str | None = None, timeout: float | None = None) -> IgtlMessage | None:
        """The next message received from device ``name`` (from any device, in arrival order,
        when None), waiting up to ``timeout`` seconds (forever when None): an
        :class:`IgtlMessage`, or None on time-out. Each device keeps at most ``queue_depth``
        messages; older ones are dropped (see :meth:`stats`)."""
        return self._inbox.get(name, timeout)

    def flush(self, timeout: float | None = 5.0) -> bool:
        """Waits until everything sent so far is written to every peer (True) or ``timeout``."""
        return all(c.flush(timeout) for c in self._connections())

    def stats(self) -> dict:
        """Counts: messages received, dropped per device (a reader behind, or room made for a
        newer message within ``max_buffered_bytes``), waiting per device, the devices and the
        messages of new devices refused over ``max_devices``, per peer sent / dropped (a peer
        behind) / refused_devices (over its quarter of ``max_devices``), and the bytes
        buffered now and at most."""
        s = self._inbox.stats()
        s["peers"] = {
            c.peer: {"sent": c.sent, "dropped": c.dropped, "refused_devices": c.refused_devices}
            for c in self._connections()
        }
        s["buffered_bytes"], s["buffered_peak_bytes"] = self._budget.used, self._budget.peak
        return s

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @abstractmethod
    def close(self) -> None:
        """Closes every connection (a server also stops listening)."""


#: The limits by default: messages waiting per device (``queue_depth``) and per peer
#: (``send_depth``); the largest body (``max_message_bytes``, 1 GiB); the bytes an endpoint
#: holds for its peers, messages being read and waiting together (``max_buffered_bytes``, 2 GiB:
#: a largest message grows by doubling, so 1.5 of it at most); device names (``max_devices``,
#: each peer a quarter of them); seconds without a byte in the middle of a message
#: (``message_timeout``); a server's clients (``max_clients``). ``idle_timeout`` (seconds
#: without a message) is off: a client such as Slicer may only listen.
DEFAULTS = dict(
    queue_depth=64,
    send_depth=64,
    max_message_bytes=DEFAULT_MAX_MESSAGE_BYTES,
    max_buffered_bytes=2 << 30,
    max_devices=1024,
    message_timeout=10.0,
    max_clients=32,
)
