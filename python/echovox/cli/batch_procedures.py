"""The batch tasks that run the command line's own calibrations, one recording (for extrinsics, one
session's folder) each: `echovox batch calibrate --procedure probe | hand-eye | temporal | extrinsics`.
Each runs `echovox calibrate PROCEDURE` on the recording with the arguments given (options["args"]),
writes that command's report and printout, and fails the recording with the command's reason (a verdict
that failed among them). In Python: ``ev.batch.run(CALIBRATIONS["probe"], inputs, output_dir,
{"args": [...]})``."""

from __future__ import annotations

import json
from pathlib import Path

from ..batch.tasks import Task, stem

__all__ = ["PROCEDURES", "CALIBRATIONS"]

#: the calibrations besides the pivot: their command's arguments come in options["args"] (as `echovox
#: calibrate PROCEDURE RECORDING ...` takes them). Extrinsics takes a folder a session: its left*.png /
#: right*.png (or .jpg) image pairs in name order and its board_poses.txt.
PROCEDURES = ("probe", "hand-eye", "temporal", "extrinsics")

_IMAGES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _session(folder) -> tuple[list[str], list[str], str]:
    """The image pairs and the board poses of an extrinsics session's folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: an extrinsics session is a folder (left*.png, right*.png, board_poses.txt)")

    def pick(side):
        return sorted(
            str(p) for p in folder.iterdir() if p.name.lower().startswith(side) and p.suffix.lower() in _IMAGES
        )

    left, right = pick("left"), pick("right")
    if not left or len(left) != len(right):
        raise ValueError(f"{folder}: {len(left)} left and {len(right)} right images; give one pair a viewpoint")
    poses = folder / "board_poses.txt"
    if not poses.is_file():
        raise ValueError(f"{folder}: no board_poses.txt (one BoardToTracker pose a line, a viewpoint each)")
    return left, right, str(poses)


def _procedure_argv(procedure: str, path, options: dict, report) -> list[str]:
    args = [*map(str, options.get("args") or [])]
    if procedure == "extrinsics":
        left, right, poses = _session(path) if Path(path).exists() else (["l"], ["r"], "poses")  # a stand-in to check
        return [
            "calibrate",
            "extrinsics",
            *args,
            "--left",
            *left,
            "--right",
            *right,
            "--board-poses",
            poses,
            "--report",
            str(report),
        ]
    inputs = [str(path), str(path)] if procedure == "temporal" else [str(path)]  # temporal: both streams in one
    quiet = ["--quiet"] if procedure in ("probe", "temporal") else []
    return ["calibrate", procedure, *inputs, *args, *quiet, "--report", str(report)]


def _procedure(procedure: str):
    def work(path: Path, scratch: Path, options: dict) -> dict:
        import contextlib
        import io as text_io

        from . import COMMANDS, build_parser
        from ._common import CliError, reset_claims

        report = scratch / f"{stem(path)}.{procedure}.json"
        args = build_parser().parse_args(_procedure_argv(procedure, path, options, report))
        printed = text_io.StringIO()
        reset_claims()
        try:
            with contextlib.redirect_stdout(printed):
                COMMANDS["calibrate"].run(args)
        except CliError as exc:  # a verdict that failed, or an input the procedure refuses: the row's reason
            raise ValueError(str(exc)) from None
        finally:
            reset_claims()
        (scratch / f"{stem(path)}.{procedure}.txt").write_text(printed.getvalue())
        doc = json.loads(report.read_text())
        verdict = doc.get("verdict") or {}
        frames = doc.get("frames", doc.get("pairs", doc.get("segmented")))
        return {"frames": frames if isinstance(frames, int) else None, "verdict": verdict.get("status")}

    return work


def _check_procedure(procedure: str):
    def check(options: dict) -> None:
        import contextlib
        import io as text_io

        from . import build_parser

        args = options.get("args") or []
        if not isinstance(args, (list, tuple)) or not all(isinstance(a, (str, Path)) for a in args):
            raise ValueError(f"args must be the calibrate {procedure} command's arguments, a list of strings")
        err = text_io.StringIO()
        try:  # the arguments as the command takes them, with a stand-in recording
            with contextlib.redirect_stderr(err):
                build_parser().parse_args(_procedure_argv(procedure, "recording", options, "report.json"))
        except SystemExit:
            line = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else "bad arguments"
            raise ValueError(line.replace("echovox calibrate", "batch calibrate")) from None

    return check


#: the tasks, by procedure
CALIBRATIONS = {
    p: Task(
        f"calibrate-{p}", (lambda p: lambda s: [f"{s}.{p}.json", f"{s}.{p}.txt"])(p), _procedure(p), _check_procedure(p)
    )
    for p in PROCEDURES
}
