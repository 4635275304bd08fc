"""Interrupts: Ctrl-C (SIGINT) and SIGTERM stop echovox within a fraction of a second, also
inside long engine calls. On import, echovox puts a small signal hook in front of Python's
handlers: it sets the engine's stop flag, which long Rust loops check between pieces of work,
and then runs Python's handler, so the call ends and Python raises what its handler raises
(KeyboardInterrupt for Ctrl-C). A handler installed later with ``signal.signal`` replaces the
hook; call :func:`hook_engine` again after it.

The command line turns SIGTERM into :class:`Terminated` (a KeyboardInterrupt, so the same
clean-up runs) and exits 130 after SIGINT and 143 after SIGTERM."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

from . import _core

__all__ = ["Terminated", "hook_engine", "handle_termination", "stop_requested", "deferred"]


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM (under the command line)."""


def hook_engine() -> list[str]:
    """(Re)installs the hook that lets SIGINT and SIGTERM stop long engine calls; returns the
    signals hooked (only those Python handles itself)."""
    return list(_core.install_interrupt_hook())


#: the signal the command line's handler raised for (the command ends on it): Python drops an
#: exception raised while it runs a weakref callback or a finaliser ("Exception ignored in ..."),
#: so the command raises it again at its next step (:func:`raise_pending`)
_pending: list = []
_command_line = [False]


def _terminate(signum, frame):
    if _command_line[0]:
        _pending[:] = [signum]
    raise Terminated("terminated")


def _interrupt(signum, frame):
    if _command_line[0]:
        _pending[:] = [signum]
    raise KeyboardInterrupt


def handle_termination() -> None:
    """Makes SIGTERM raise :class:`Terminated` in the main thread (and reach the engine); for
    programs that want SIGTERM to clean up as Ctrl-C does. Only from the main thread."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # Python's own (or echovox's while starting)
            signal.signal(signal.SIGINT, _interrupt)
    hook_engine()


def _unraisable(unraisable) -> None:
    """sys.unraisablehook under the command line: an interrupt Python dropped is sent again (the
    signal to this process, so that the handler raises it at the next step of the main
    thread, outside the callback), without the "Exception ignored" report."""
    if isinstance(unraisable.exc_value, KeyboardInterrupt) and _command_line[0]:
        # from a helper thread, a moment later: a signal sent from here would be handled inside
        # this hook, and dropped again (should it land in a callback again, it comes back here)
        signum = signal.SIGTERM if isinstance(unraisable.exc_value, Terminated) else signal.SIGINT
        timer = threading.Timer(0.01, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    sys.__unraisablehook__(unraisable)


def raise_pending() -> None:
    """Under the command line, raises again (in the main thread) an interrupt whose exception
    Python dropped; the command's progress steps call it, so no Ctrl-C is lost. Elsewhere it
    does nothing."""
    if _pending and threading.current_thread() is threading.main_thread():
        if _pending[0] == signal.SIGTERM:
            raise Terminated("terminated")
        raise KeyboardInterrupt


def stop_requested() -> bool:
    """Whether an interrupt came since the last engine call began (for loops in Python that run
    on other threads and want to stop with the main thread)."""
    return bool(_core.stop_requested())


@contextlib.contextmanager
def deferred():
    """Holds SIGINT and SIGTERM back while the block runs (in the main thread) and raises them
    when it ends: for the few steps that must finish once begun, such as closing a recording
    around the frames already on disk. Elsewhere it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list = []

    def hold(signum, frame):
        got.append(signum)

    old = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        hook_engine()
        if got:  # what the handler that was in place would have done
            first, handler = got[0], old[got[0]]
            if callable(handler):
                handler(first, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), first)
