"""What every subcommand shares: one-line errors with fixed exit statuses, output checks made
before any work starts, human-readable sizes and a quiet OpenCV."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

#: Exit status for bad usage or bad input (a missing or malformed file, a bad number).
BAD_INPUT = 2
#: Exit status for a failure while running (a camera that stops, a disk that fills up).
FAILED = 1


class CliError(Exception):
    """A message for the user and the exit status to end with (``BAD_INPUT`` or ``FAILED``)."""

    def __init__(self, message: str, status: int = BAD_INPUT):
        super().__init__(message)
        self.status = status


class Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line, ``echovox <command>: error: ...``, exit status 2."""

    def error(self, message: str):  # noqa: D102 (argparse's own hook)
        self.exit(BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_command(sub, name: str, summary: str, description: str, example: str) -> argparse.ArgumentParser:
    """A subcommand's parser with a description line and an example in its ``--help``."""
    return sub.add_parser(name, help=summary, description=description, epilog=f"example:\n  {example}",
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def quiet_opencv() -> None:
    """Silences OpenCV's own log lines (e.g. "can't open camera by index"): echovox says what
    went wrong itself."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
    os.environ.setdefault("OPENCV_VIDEOIO_DEBUG", "0")
    cv2 = sys.modules.get("cv2")
    if cv2 is not None:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)


def human_bytes(n: float) -> str:
    """``n`` bytes in the largest unit that keeps the number at or above 1 (B, KiB, MiB, GiB, TiB)."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if abs(n) < 1024:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def parse_bytes(text: str) -> int:
    """A size such as ``4G``, ``512M``, ``1.5GiB`` or a plain number of bytes, for argparse."""
    t = str(text).strip().upper().removesuffix("B").removesuffix("I")
    scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}.get(t[-1:], 1)
    number = t[:-1] if scale > 1 else t
    try:
        value = float(number)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (give bytes, or a number with K, M, G or T)") from None
    if not value > 0 or value * scale > 1 << 62:
        raise argparse.ArgumentTypeError(f"a size must be positive and finite, got {text!r}")
    return int(value * scale)


def positive_int(text: str) -> int:
    """An integer of at least 1, for argparse."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def finite_float(text: str) -> float:
    """A finite number, for argparse."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def input_file(path, what: str) -> Path:
    """``path`` as an existing file, else a CliError naming ``what`` it should have been."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{what} {p} is a folder, not a file")
    if not p.is_file():
        raise CliError(f"{what} {p} does not exist")
    return p


def output_file(path, what: str, suffixes: tuple[str, ...]) -> Path:
    """Checks, before any work, that ``path`` has one of ``suffixes`` and that its folder exists
    or can be made (the folder itself is made only when the output is written)."""
    p = Path(path)
    name = p.name.lower()
    if not any(name.endswith(s) for s in suffixes):
        raise CliError(f"{what} {p}: unsupported file type (use {', '.join(suffixes)})")
    if p.is_dir():
        raise CliError(f"{what} {p} is a folder; give a file name")
    writable_folder(p.parent, what)
    return p


def writable_folder(folder, what: str) -> Path:
    """Checks that ``folder`` exists as a writable folder or can be made: its nearest existing
    ancestor must be a writable folder."""
    folder = Path(folder)
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise CliError(f"{what}: cannot make the folder {folder}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise CliError(f"{what}: the folder {probe} is not writable")
    return folder


def write_json(path: Path, doc: dict) -> None:
    """Writes a JSON report, making its folder, and says so."""
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1))
    print(f"wrote {path}")


def matrix_text(m) -> str:
    """A 4x4 matrix as four aligned lines."""
    return "\n".join("  " + " ".join(f"{v:12.6f}" for v in row) for row in m)


class ProgressBar:
    """A progress callback ``(done, total)`` whose bar appears with the first progress (so an
    error found before the work starts stays one line); a context manager that closes it."""

    def __init__(self, desc: str, unit: str = "frame", quiet: bool = False):
        self.desc, self.unit, self.quiet, self.bar = desc, unit, quiet, None

    def __call__(self, done: int, total: int) -> None:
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


def read_pose(path) -> np.ndarray:
    """One 4x4 pose from a text (whitespace or comma separated) or .npy file."""
    p = input_file(path, "the pose file")
    try:
        m = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None)
        m = np.asarray(m, float).reshape(-1)
    except (OSError, ValueError, TypeError) as exc:
        raise CliError(f"cannot read the pose {p}: {' '.join(str(exc).split())}") from None
    if m.size != 16:
        raise CliError(f"{p} must hold one 4x4 matrix (16 numbers), got {m.size}")
    if not np.all(np.isfinite(m)):
        raise CliError(f"{p}: the pose holds non-finite numbers")
    return m.reshape(4, 4)
