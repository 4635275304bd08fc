"""One OpenIGTLink connection: a reader thread that frames messages (header, size limit, body,
CRC), decodes them into the inbox, and closes the connection on the first malformed one with
the reason logged; a writer thread sending queued messages in order, so that a slow peer
delays nobody but itself (at most ``depth`` messages wait for it, the oldest dropped first,
counted).

Nothing a peer declares decides the memory used: a body is read into a buffer that grows with
the bytes that arrive (doubling from 256 KiB, or from the largest body the peer has already sent
whole), each growth reserved from the endpoint's
:class:`Budget` first. A peer that stops in the middle of a message for ``message_timeout``
seconds, or sends nothing for ``idle_timeout`` seconds (off by default: Slicer only listens),
is closed. Whatever goes wrong in a connection's threads (MemoryError included) closes that
connection only, with the reason."""

from __future__ import annotations

import logging
import select
import socket
import threading
from collections import deque

import numpy as np

from .budget import Budget
from .codec import HEADER_SIZE, IgtlFormatError, parse_header, unpack_body
from .inbox import Inbox
from ... import _core

__all__ = ["Connection", "Limits", "DEFAULT_MAX_MESSAGE_BYTES", "log"]

log = logging.getLogger("echovox.stream.igtl")
#: the largest message body accepted by default (a 512 x 512 x 512 float32 volume fits)
DEFAULT_MAX_MESSAGE_BYTES = 1 << 30
_FIRST_BUFFER = 1 << 18
_SMALL = 1 << 12  # bodies up to this are read whole into bytes (a TRANSFORM, a STRING, a STATUS)


class _Closed(Exception):
    """The connection ends (the reason is the message)."""


class Limits:
    """What one connection may take: ``max_message_bytes`` a body, ``message_timeout`` seconds
    without a byte in the middle of a message, ``idle_timeout`` seconds without a message (None:
    no limit), ``max_devices`` device names of its own."""

    def __init__(self, max_message_bytes: int, message_timeout: float, idle_timeout: float | None, max_devices: int):
        self.max_message_bytes, self.message_timeout, self.idle_timeout, self.max_devices = (
            max_message_bytes,
            message_timeout,
            idle_timeout,
            max_devices,
        )


class Connection:
    """A connected socket with its reader and writer threads. ``on_close(connection, reason)``
    is called once when it closes (by either side, on a malformed message or any fault)."""

    def __init__(
        self,
        sock: socket.socket,
        peer: str,
        inbox: Inbox,
        limits: Limits,
        budget: Budget,
        send_depth: int,
        on_close=None,
        check_crc: bool = True,
    ):
        self.sock, self.peer, self.inbox = sock, peer, inbox
        self.limits, self.budget, self.check_crc = limits, budget, check_crc
        self.on_close = on_close
        self.closed = threading.Event()
        self.reason: str | None = None
        self.sent = self.dropped = 0
        self.refused_devices = 0  # messages of device names beyond the connection's cap
        self._names: set[str] = set()
        self._largest = 0  # the largest body this peer has sent whole
        self._outgoing: deque = deque()
        self._writing = False  # a message taken from the queue is being written
        self._send_depth = send_depth
        self._wake = threading.Condition()
        self._close_lock = threading.Lock()
        sock.setblocking(True)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._poll = select.poll()
        self._poll.register(sock, select.POLLIN | select.POLLPRI | select.POLLHUP | select.POLLERR)
        self._reader = threading.Thread(target=self._read_loop, name=f"igtl-read {peer}", daemon=True)
        self._writer = threading.Thread(target=self._write_loop, name=f"igtl-write {peer}", daemon=True)
        self._reader.start()
        self._writer.start()

    def send(self, packed: bytes) -> None:
        """Queues one packed message (drops the oldest waiting one, counted, when ``depth``
        are waiting already). Nothing happens on a closed connection."""
        if self.closed.is_set():
            return
        with self._wake:
            if len(self._outgoing) >= self._send_depth:
                self._outgoing.popleft()
                self.dropped += 1
            self._outgoing.append(packed)
            self._wake.notify()

    def flush(self, timeout: float | None = None) -> bool:
        """Waits until every queued message is written (True) or the connection closes or
        ``timeout`` passes (False)."""
        with self._wake:
            return (
                self._wake.wait_for(lambda: (not self._outgoing and not self._writing) or self.closed.is_set(), timeout)
                and not self.closed.is_set()
            )

    def join(self, timeout: float | None = None) -> None:
        """Waits for the connection's threads to end (after it closed)."""
        for t in (self._reader, self._writer):
            if t is not threading.current_thread():
                t.join(timeout)

    def _write_loop(self) -> None:
        try:
            while True:
                with self._wake:
                    self._wake.wait_for(lambda: self._outgoing or self.closed.is_set())
                    if self.closed.is_set():
                        return
                    packed = self._outgoing.popleft()
                    self._writing = True
                try:
                    self.sock.sendall(packed)
                    self.sent += 1
                finally:
                    with self._wake:
                        self._writing = False
                        self._wake.notify_all()
        except OSError as exc:
            self.close(f"send failed: {exc}")
        except BaseException as exc:  # any fault ends this connection only
            self.close(f"send failed: {type(exc).__name__}: {exc}")

    # -- reading ---------------------------------------------------------------------------------
    def _wait_readable(self, timeout: float | None, what: str) -> None:
        if self.closed.is_set():
            raise _Closed("closed by us")
        if not self._poll.poll(None if timeout is None else max(1, int(timeout * 1000))):
            raise _Closed(f"{what} for {timeout:g} s")

    def _read_into(self, view: memoryview, first_timeout: float | None, first_what: str) -> bool:
        """Fills ``view``; False when the peer closed before its first byte."""
        got, n = 0, len(view)
        while got < n:
            try:
                if (
                    got == 0 and first_timeout is None
                ):  # no limit: wait in the call (close() wakes it by shutting the socket)
                    k = self.sock.recv_into(view, n)
                else:  # what has arrived already, without a poll
                    k = self.sock.recv_into(view[got:], n - got, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                if got == 0:
                    self._wait_readable(first_timeout, first_what)
                else:
                    self._wait_readable(self.limits.message_timeout, "no byte in the middle of a message")
                continue
            if k == 0:
                if got == 0:
                    return False
                raise _Closed("closed by the peer in the middle of a message")
            got += k
        return True

    def _read_body(self, size: int, type_: str, name: str) -> tuple[np.ndarray | bytes, int]:
        """The body (bytes when small, else a uint8 array an IMAGE's pixels may share) and the
        budget it holds."""
        if size <= _SMALL:
            if not self.budget.take(size):
                raise _Closed(f"over the buffer budget of {self.budget.limit} bytes reading a {type_} message {name!r}")
            small = bytearray(size)
            try:
                if not self._read_into(
                    memoryview(small), self.limits.message_timeout, "no byte in the middle of a message"
                ):
                    raise _Closed(f"closed by the peer in the middle of a {type_} message")
            except BaseException:
                self.budget.give(size)
                raise
            return bytes(small), size
        cap = min(size, max(_FIRST_BUFFER, self._largest))  # a size this peer has sent whole before is taken at once
        held = cap
        if not self.budget.take(cap):
            raise _Closed(f"over the buffer budget of {self.budget.limit} bytes reading a {type_} message {name!r}")
        try:
            buf = np.empty(cap, np.uint8)
            got = 0
            while True:
                if not self._read_into(
                    memoryview(buf)[got:cap], self.limits.message_timeout, "no byte in the middle of a message"
                ):
                    raise _Closed(f"closed by the peer in the middle of a {type_} message")
                got = cap
                if got == size:
                    self._largest = max(self._largest, size)
                    return buf, held
                new = min(size, cap * 2)
                if not self.budget.take(new):
                    raise _Closed(
                        f"over the buffer budget of {self.budget.limit} bytes reading a {type_} message {name!r} of "
                        f"{size} bytes"
                    )
                held += new
                grown = np.empty(new, np.uint8)
                grown[:cap] = buf
                buf, cap = grown, new
                self.budget.give(held - new)
                held = new
        except BaseException:
            self.budget.give(held)
            raise

    def _read_loop(self) -> None:
        header = bytearray(HEADER_SIZE)
        try:
            while not self.closed.is_set():
                if not self._read_into(memoryview(header), self.limits.idle_timeout, "no message"):
                    raise _Closed("closed by the peer")
                version, type_, name, timestamp, size, crc = parse_header(bytes(header))
                if size > self.limits.max_message_bytes:
                    raise IgtlFormatError(
                        f"{type_} message {name!r} of {size} bytes is over the limit of {self.limits.max_message_bytes}"
                    )
                body, held = self._read_body(size, type_, name) if size else (np.empty(0, np.uint8), 0)
                try:
                    if self.check_crc and _core.crc64(body) != crc:
                        raise IgtlFormatError(
                            f"{type_} message {name!r}: CRC mismatch (header {crc:#018x}, body "
                            f"{_core.crc64(body):#018x})"
                        )
                    message = unpack_body(
                        version, type_, name, timestamp, body, max_image_bytes=self.limits.max_message_bytes
                    )
                except BaseException:
                    self.budget.give(held)
                    raise
                if (
                    message.image is not None and message.image.nbytes > held
                ):  # a sub-volume filled out to its whole image
                    if not self.budget.take(message.image.nbytes - held):
                        self.budget.give(held)
                        raise _Closed(
                            f"over the buffer budget of {self.budget.limit} bytes with the {message.image.nbytes}-byte "
                            f"image {name!r}"
                        )
                    held = message.image.nbytes
                if name not in self._names and len(self._names) >= self.limits.max_devices:
                    self.refused_devices += 1
                    self.budget.give(held)
                    continue
                if self.inbox.put(message, held):
                    self._names.add(name)
                else:
                    self.refused_devices += 1
        except _Closed as exc:
            self.close(str(exc))
        except IgtlFormatError as exc:
            log.warning("OpenIGTLink connection %s closed: malformed message: %s", self.peer, exc)
            self.close(f"malformed message: {exc}")
        except OSError as exc:
            self.close(f"receive failed: {exc}")
        except BaseException as exc:  # MemoryError or anything else: this connection ends, the others go on
            log.warning("OpenIGTLink connection %s closed: %s: %s", self.peer, type(exc).__name__, exc)
            self.close(f"receive failed: {type(exc).__name__}: {exc}")
        finally:
            self._poll.unregister(self.sock)
            self.sock.close()  # here, by the thread that polls it, so that its descriptor is never reused under a poll

    def close(self, reason: str = "closed by us") -> None:
        with self._close_lock:
            if self.closed.is_set():
                return
            self.reason = reason
            self.closed.set()
        with self._wake:
            self._wake.notify_all()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes the reader, which closes the socket
        except OSError:
            pass
        log.info("OpenIGTLink connection %s closed: %s", self.peer, reason)
        if self.on_close is not None:
            self.on_close(self, reason)
