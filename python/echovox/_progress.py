"""Progress of multi-step work. A progress callback is any ``callable(done, total)``; one that
also has ``step(name)`` (the command line's bar) is told when the work moves to another step.
:func:`engine_step` reports a long engine call's own counters while it runs."""

from __future__ import annotations

import contextlib
import threading
from typing import Callable

from . import _core
from ._stages import mark
from .interrupt import raise_pending

__all__ = ["step", "engine_step", "ProgressBar"]

Progress = Callable[[int, int], object]


def step(progress: Progress | None, name: str, unit: str | None = None) -> None:
    """Tells ``progress`` that the work moved to step ``name``, counted in ``unit`` (if it
    listens for steps)."""
    if progress is not None and hasattr(progress, "step"):
        progress.step(name, unit)


@contextlib.contextmanager
def engine_step(progress: Progress | None, name: str, unit: str | None = None, every: float = 0.2):
    """Runs the block as step ``name``: while it runs, the engine's counters for the call under
    way are passed to ``progress`` every ``every`` seconds from a helper thread (the engine
    releases the GIL), and once more at the end."""
    if progress is None:
        yield
        return
    step(progress, name, unit)
    stop = threading.Event()

    def tick():
        while not stop.wait(every):
            done, total = _core.call_progress()
            if total:
                progress(int(done), int(total))

    ticker = threading.Thread(target=tick, name="echovox-progress", daemon=True)
    ticker.start()
    try:
        yield
    finally:
        stop.set()
        ticker.join()
    done, total = _core.call_progress()
    if total:
        progress(int(total), int(total))


class ProgressBar:
    """A progress callback ``(done, total)`` whose bar appears with the first progress (so an
    error found before the work starts stays one line); a context manager that closes it.
    :meth:`step` starts the bar of the next step (its name shown as the bar's label)."""

    def __init__(self, desc: str, unit: str = "frame", quiet: bool = False):
        self.desc, self.unit, self.quiet, self.bar = desc, unit, quiet, None

    def step(self, name: str, unit: str | None = None) -> None:
        """Ends the current step's bar; the next progress shows a bar labelled ``name``."""
        raise_pending()
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.desc = name
        if unit:
            self.unit = unit

    def __call__(self, done: int, total: int) -> None:
        raise_pending()
        mark(f"progress {self.desc}")
        if self.quiet:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit)
        self.bar.total = total
        self.bar.update(done - self.bar.n)

    def __enter__(self) -> "ProgressBar":
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if self.bar is not None:
            if kind is not None:  # the error's one line follows: the bar clears itself
                self.bar.leave = False
            self.bar.close()
