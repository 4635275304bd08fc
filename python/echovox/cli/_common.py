"""What every subcommand shares: one-line errors with fixed exit statuses, output checks made
before any work starts, human-readable sizes and a quiet OpenCV."""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from pathlib import Path

import numpy as np

from .._progress import ProgressBar  # noqa: F401  (the commands' bar)

#: Exit status for bad usage or bad input (a missing or malformed file, a bad number).
BAD_INPUT = 2
#: Exit status for a failure while running (a camera that stops, a disk that fills up).
FAILED = 1


class CliError(Exception):
    """A message for the user and the exit status to end with (``BAD_INPUT`` or ``FAILED``)."""

    def __init__(self, message: str, status: int = BAD_INPUT):
        super().__init__(message)
        self.status = status


#: a number, or numbers with commas, that starts with a minus: a value, not an option
_NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[-+]?[\d.eE+-]*)*$")


class Formatter(argparse.RawDescriptionHelpFormatter):
    """Help as written (descriptions and examples keep their lines); a group of numbers with commas
    (``--point X,Y,Z``) shown as the one word it is, not as a list of them."""

    def _format_args(self, action, default_metavar):
        metavar = action.metavar if isinstance(action.metavar, str) else ""
        if action.nargs == "+" and "," in metavar:
            return metavar
        return super()._format_args(action, default_metavar)


class Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line, ``echovox <command>: error: ...``, exit status 2;
    ``-10,0,5`` read as a value (the command line's groups of numbers are written with commas)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", Formatter)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE

    def error(self, message: str):  # noqa: D102 (argparse's own hook)
        self.exit(BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_command(sub, name: str, summary: str, description: str, example: str) -> argparse.ArgumentParser:
    """A subcommand's parser with a description line and an example in its ``--help``."""
    return sub.add_parser(
        name,
        help=summary,
        description=description,
        epilog=f"example:\n  {example}",
        formatter_class=Formatter,
    )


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


def numbers(text, count: int, flag: str, what: str, kind=float) -> list:
    """``count`` finite numbers written with commas: the command line's one style for points,
    rectangles, sizes and pairs (``--clip 10,20,300,200``, ``--point -1.5,2,30``). ``text`` is the
    option's value (a string, or the words of an ``nargs="+"`` option); the older spellings (the
    numbers as separate words, or joined by ``x`` as in ``9x6x25``) are refused with the form to use."""
    words = [text] if isinstance(text, str) else [str(w) for w in text]
    if len(words) > 1 or (len(words) == 1 and "x" in words[0].lower() and "," not in words[0]):
        parts = words if len(words) > 1 else re.split(r"[xX]", words[0])
        raise CliError(f"{flag} takes {what} as one word with commas: {flag} {','.join(p.strip() for p in parts)}")
    parts = [t.strip() for t in words[0].split(",")] if words else []
    try:
        values = [kind(t) for t in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise CliError(f"{flag} must be {what} ({count} numbers with commas, no spaces), got {' '.join(words)!r}")
    return values


def hyphenated(choices: tuple[str, ...]):
    """An argparse type for choice values spelled with hyphens (``park-martin``, ``eye-in-hand``): the
    same name with underscores is taken too (Python's spelling), and the value given back is the
    Python name (underscores)."""

    def parse(text: str) -> str:
        key = text.strip().lower().replace("_", "-")
        if key not in choices:
            raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(choices)})")
        return key.replace("-", "_")

    parse.__name__ = "choice"
    return parse


def finite_float(text: str) -> float:
    """A finite number, for argparse."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


#: The files this run of a command reads and writes, so that one output never names another
#: output or an input (cleared by :func:`main` before each command).
_CLAIMED: dict = {"inputs": {}, "outputs": {}}


def reset_claims() -> None:
    """Forgets the inputs and outputs named so far (a new command starts)."""
    _CLAIMED["inputs"].clear()
    _CLAIMED["outputs"].clear()


def _key(p: Path) -> str:
    return os.path.normcase(os.path.realpath(p))


def input_file(path, what: str) -> Path:
    """``path`` as an existing file, else a CliError naming ``what`` it should have been."""
    p = Path(path)
    if p.is_dir():
        raise CliError(f"{what} {p} is a folder, not a file")
    if not p.is_file():
        if Path(str(p) + ".journal.csv").is_file():
            raise CliError(
                f"{what} {p} does not exist, but an unfinished recording of it does: "
                f"`echovox recover {p}` writes it from its working files"
            )
        raise CliError(f"{what} {p} does not exist")
    if p.stat().st_size == 0:
        raise CliError(f"{what} {p} is an empty file")
    key = _key(p)
    if key in _CLAIMED["outputs"]:
        raise CliError(f"{what} {p} is also the output {_CLAIMED['outputs'][key]}: write the output to another file")
    _CLAIMED["inputs"].setdefault(key, what)
    return p


def _probe_writable(folder: Path, what: str) -> None:
    """Creates and removes a file in ``folder``: the one check that holds for /proc, read-only
    mounts and permissions alike."""
    import tempfile

    from ..interrupt import deferred

    # an interrupt between making the probe and removing it would leave it behind: held back
    with deferred():
        try:
            fd, name = tempfile.mkstemp(dir=folder, prefix=".echovox-probe-")
        except OSError as exc:
            raise CliError(f"{what}: cannot write in the folder {folder} ({exc.strerror or exc})") from None
        os.close(fd)
        os.remove(name)


def claim_output(p: Path, what: str) -> None:
    """Records ``p`` as ``what``'s output; refuses a file another output or an input names."""
    key = _key(p)
    other = _CLAIMED["outputs"].get(key)
    if other is not None and other != what:
        raise CliError(f"{other} and {what} both name {p}: give each output its own file")
    if key in _CLAIMED["inputs"]:
        raise CliError(f"{what} {p} is also the input {_CLAIMED['inputs'][key]}: write the output to another file")
    _CLAIMED["outputs"][key] = what


def output_file(path, what: str, suffixes: tuple[str, ...]) -> Path:
    """Checks, before any work, that ``path`` has one of ``suffixes``, is not a folder, names no
    other output or input of the command, and that its folder exists and can be written in.
    An output file's folder is never made: a missing one is refused (a mistyped path fails at
    once, before the work)."""
    p = Path(path)
    name = p.name.lower()
    if not any(name.endswith(s) for s in suffixes):
        raise CliError(f"{what} {p}: unsupported file type (use {', '.join(suffixes)})")
    if p.is_dir():
        raise CliError(f"{what} {p} is a folder; give a file name")
    folder = p.parent
    if not folder.exists():
        raise CliError(f"{what} {p}: the folder {folder} does not exist (make it first)")
    if not folder.is_dir():
        raise CliError(f"{what} {p}: {folder} is a file, not a folder")
    _probe_writable(folder, what)
    if Path(str(p) + ".journal.csv").is_file():
        raise CliError(
            f"{what} {p}: an unfinished recording of that name is there (its working files beside it); "
            f"`echovox recover {p}` writes it, or remove {p.name}.journal.csv and {p.name}.frames.z"
        )
    claim_output(p, what)
    if name.endswith(".mhd"):  # its pixels go to a file of their own beside it
        for data in (p.with_suffix(".raw"), p.with_suffix(".zraw")):
            claim_output(data, what)
    return p


def writable_folder(folder, what: str, make: bool = True) -> Path:
    """An output folder (``--output-dir``): made, with its parents, when missing (here, before
    any work, or by the caller when ``make`` is False); refused when it or an ancestor is a file
    or it cannot be written in."""
    folder = Path(folder)
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise CliError(f"{what}: cannot make the folder {folder}: {probe} is a file")
    _probe_writable(probe, what)
    if make:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CliError(f"{what}: cannot make the folder {folder} ({exc.strerror or exc})") from None
    claim_output(folder, what)
    return folder


def write_json(path: Path, doc: dict) -> None:
    """Writes a JSON report, making its folder, and says so."""
    import json

    from ..io.atomic import write_text

    write_text(path, json.dumps(doc, indent=1))
    print(f"wrote {path}")


def print_verdict(verdict) -> None:
    """Prints a calibration's verdict line (ok, or weak with its reasons) to stdout."""
    if verdict is not None and not verdict.failed:
        print(verdict.line())


def fail_on_verdict(verdict, what: str) -> None:
    """Ends the command with exit status 1, the reasons and the advice, when ``verdict`` failed."""
    if verdict is not None and verdict.failed:
        raise CliError(
            f"{what} failed: " + "; ".join(verdict.reasons) + (f"; {verdict.advice}" if verdict.advice else ""), FAILED
        )


def matrix_text(m) -> str:
    """A 4x4 matrix as four aligned lines."""
    return "\n".join("  " + " ".join(f"{v:12.6f}" for v in row) for row in m)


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


def serving_host(host: str, allow_remote: bool, flag: str = "--host") -> str:
    """The interface a serving command listens on: a loopback address, or another with
    ``--allow-remote``."""
    from ..stream.igtl.server import _check_host

    try:
        return _check_host(host, allow_remote)
    except ValueError:
        raise CliError(
            f"{flag} {host} is not a loopback address; add --allow-remote to listen on another interface "
            "(anyone who can reach it may connect)"
        ) from None
