"""``echovox recover``: a recording that a crash or ``kill -9`` left unfinished, written from its
working files up to its last complete frame."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import CliError, add_command, claim_output

SUFFIXES = (".mha", ".mhd", ".nrrd")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``recover`` to the subcommands."""
    p = add_command(
        sub,
        "recover",
        "finish a recording that a crash or kill left unfinished",
        "Write the PLUS sequence of a recording (echovox track --record, receive --record, live --record or "
        "--record-camera) that ended without closing, from the working files it keeps beside it "
        "(<file>.frames.z and <file>.journal.csv): every frame whose pixels are wholly on disk. The working "
        "files are removed once the sequence is written.",
        "echovox recover probe.igs.mha",
    )
    p.add_argument("recording", help="the recording's file name as it was given to --record (.mha, .mhd, .nrrd)")


def run(args: "argparse.Namespace") -> int:
    """Recovers the recording; returns the exit status."""
    from .. import io
    from ..stream import Recorder

    path = Path(args.recording)
    if not path.name.lower().endswith(SUFFIXES):
        raise CliError(f"{path}: a recording is a PLUS sequence ({', '.join(SUFFIXES)})")
    journal = Path(str(path) + ".journal.csv")
    if not journal.is_file():
        if path.is_file():
            raise CliError(f"{path} is complete: there is nothing to recover (no {journal.name} beside it)")
        raise CliError(f"no unfinished recording at {path}: {journal.name} does not exist")
    claim_output(path, "the recording")
    images = Path(str(path) + ".frames.z").is_file()
    Recorder.recover(path, images=images)
    seq = io.read_sequence(path)
    print(
        f"recovered {path}: {len(seq)} frames"
        + ("" if images else " (poses only)")
        + (f", {seq.timestamps[0]:.3f} to {seq.timestamps[-1]:.3f} s" if len(seq) else "")
    )
    return 0
