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
    return os.path.basename(argv0) == "echovox" or argv0 == "-m" and "echovox" in " ".join(getattr(sys, "orig_argv", []))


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
