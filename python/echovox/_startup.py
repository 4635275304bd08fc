"""The first thing ``import echovox`` runs. When the process is the ``echovox`` command (the
console script, or ``python -m echovox``), an interrupt that comes while the package is still
being imported (the first second or so, before the command has done anything) ends the process
with one line and exit status 130 (143 for SIGTERM) instead of Python's traceback; the command
line installs its own handlers once it runs. Imported as a library, nothing changes."""

from __future__ import annotations

import os
import signal
import sys


def _is_the_command() -> bool:
    argv0 = sys.argv[0] if sys.argv else ""
    if os.path.basename(argv0) == "echovox":  # the console script
        return True
    orig = list(getattr(sys, "orig_argv", []))  # python -m echovox (argv[0] is "-m", then __main__.py's path)
    return any(a == "-m" and b == "echovox" for a, b in zip(orig, orig[1:])) and (
        argv0 == "-m" or argv0.endswith("__main__.py")
    )


def quiet_interrupts_while_importing() -> None:
    """See the module's docstring."""
    if not _is_the_command():
        return
    words = [w for w in sys.argv[1:3] if not w.startswith("-")]
    name = " ".join(["echovox"] + words[:1])

    def stop(signum, frame):
        what = "interrupted" if signum == signal.SIGINT else "terminated (SIGTERM)"
        os.write(2, f"{name}: {what} while starting; nothing was done\n".encode())
        os._exit(130 if signum == signal.SIGINT else 143)

    for s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(s) in (signal.default_int_handler, signal.SIG_DFL):
            signal.signal(s, stop)


def quiet_interrupts_while_exiting() -> None:
    """Once the command has finished (its outputs written, its last line printed), an interrupt
    while Python shuts down (logging, thread and module clean-up) ends the process at once with
    130 (143 for SIGTERM) instead of a traceback from whatever clean-up it landed in. Only when
    the process is the ``echovox`` command."""
    if not _is_the_command():
        return

    def stop(signum, frame):
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # a closed or broken stream: nothing more to say on it
                pass
        os._exit(130 if signum == signal.SIGINT else 143)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)


def exit_at_once(status: int) -> None:
    """Ends the interrupted ``echovox`` command now: its outputs are closed or removed and its
    line printed; the process runs its exit functions (``atexit``: logging, temporary folders)
    and skips the rest of Python's shutdown (tearing down every module, a quarter of a second
    with SciPy and OpenCV loaded), so an interrupt ends it as soon as its work has stopped.
    Imported as a library, nothing happens."""
    if not _is_the_command():
        return
    import atexit

    try:
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # a closed or broken stream: nothing more to say on it
                pass
        os._exit(status)
