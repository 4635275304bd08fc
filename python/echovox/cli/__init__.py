"""The echovox command line: one module per subcommand, each with ``add_parser(sub)`` and
``run(args) -> int``. Every failure ends in one line on stderr, ``echovox <command>: error: ...``,
with exit status 2 for bad usage or input and 1 for a failure while running; no traceback."""

from __future__ import annotations

import sys

from . import (
    amode_track,
    batch,
    calibrate,
    data,
    demo,
    evaluate,
    info,
    live,
    receive,
    reconstruct,
    recover,
    replay,
    track,
    view,
)
from ._common import BAD_INPUT, FAILED, CliError, Parser, quiet_opencv, reset_claims

__all__ = ["main", "build_parser", "COMMANDS"]

#: The subcommands, by name.
COMMANDS = {
    "info": info,
    "reconstruct": reconstruct,
    "demo": demo,
    "amode-track": amode_track,
    "track": track,
    "calibrate": calibrate,
    "evaluate": evaluate,
    "replay": replay,
    "receive": receive,
    "live": live,
    "batch": batch,
    "recover": recover,
    "view": view,
    "data": data,
}


def build_parser() -> Parser:
    """The argument parser of ``echovox`` and all its subcommands."""
    from .. import __version__

    parser = Parser(
        prog="echovox",
        description="echovox: tracked-ultrasound engine (volumes, A-mode bone tracking, optical tracking, PLUS files).",
    )
    parser.add_argument("--version", action="version", version=f"echovox {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


def _message(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.strerror}: {exc.filename}"
    elif isinstance(exc, KeyError):
        text = f"unknown name {exc.args[0]!r}" if exc.args else "unknown name"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def _status(exc: BaseException) -> int:
    from ..io import FormatError

    if isinstance(exc, CliError):
        return exc.status
    bad_input = (
        FormatError,
        FileNotFoundError,
        IsADirectoryError,
        NotADirectoryError,
        PermissionError,
        ValueError,
        TypeError,
        KeyError,
    )
    return BAD_INPUT if isinstance(exc, bad_input) else FAILED


def main(argv: "list[str] | None" = None) -> int:
    """Runs ``echovox`` with ``argv`` (default: the process's arguments); returns the exit status."""
    from .._startup import exit_at_once, quiet_interrupts_while_exiting

    status = None
    try:
        status = _main(argv)
        return status
    finally:
        # first of all: a signal from here on ends the process quietly (one that came while this
        # block imported what it needs raised KeyboardInterrupt with a traceback)
        quiet_interrupts_while_exiting()
        from .. import interrupt

        interrupt._command_line[0] = False  # in-process callers (tests, notebooks) are a library again
        interrupt._pending.clear()
        if sys.unraisablehook is interrupt._unraisable:
            sys.unraisablehook = sys.__unraisablehook__
        if status in (130, 143):  # interrupted: nothing is left to do but end
            exit_at_once(status)


def _main(argv: "list[str] | None") -> int:
    from .. import interrupt
    from ..interrupt import Terminated, handle_termination

    quiet_opencv()
    interrupt._command_line[0] = True
    interrupt._pending.clear()
    sys.unraisablehook = interrupt._unraisable
    handle_termination()
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = " ".join(["echovox", args.command] + ([args.procedure] if getattr(args, "procedure", None) else []))
    reset_claims()
    from .._stages import mark

    mark("start")
    try:
        return COMMANDS[args.command].run(args)
    except Terminated:
        print(f"{prog}: terminated (SIGTERM); outputs not finished were not written", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; outputs not finished were not written", file=sys.stderr)
        return 130
    except Exception as exc:  # the boundary: whatever went wrong, one line and a status
        print(f"{prog}: error: {_message(exc)}", file=sys.stderr)
        return _status(exc)
