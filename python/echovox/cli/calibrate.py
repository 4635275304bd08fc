"""``echovox calibrate``: calibrations from recordings: ``pivot`` here, ``probe``, ``hand-eye``,
``extrinsics`` and ``temporal`` in their own modules."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from . import calibrate_extrinsics, calibrate_hand_eye, calibrate_probe, calibrate_temporal
from ._common import (
    CliError,
    Parser,
    add_command,
    fail_on_verdict,
    finite_float,
    input_file,
    output_file,
    print_verdict,
    write_json,
)


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``calibrate`` and its procedures to the subcommands."""
    p = add_command(
        sub,
        "calibrate",
        "calibrations from recordings (pivot, probe, hand-eye, extrinsics, temporal)",
        "Calibrate from a recording. pivot: a tracked pointer's tip and the pivot point. probe: a tracked "
        "ultrasound probe's ImageToProbe (N-wire phantom, cross-wire, single point). hand-eye: a camera fixed "
        "to a tracked marker (AX = XB). extrinsics: a stereo camera's pose in the tracker from a tracked "
        "chessboard. temporal: the tracker's lag behind the video.",
        "echovox calibrate pivot PivotCalibration.igs.mha --transform StylusToTracker --report pivot.json",
    )
    procedures = p.add_subparsers(dest="procedure", required=True, metavar="PROCEDURE", parser_class=Parser)
    pv = procedures.add_parser(
        "pivot",
        help="a pointer's tip by pivoting it in a divot",
        description="A pointer's tip and the pivot from its tracked poses while it pivots (PLUS sequence). "
        "Frames whose transform is invalid are left out; with --ransac, so are the frames "
        "farther than that from the best pivot (the pointer slipped).",
        epilog="example: echovox calibrate pivot stylus.igs.mha --transform StylusToTracker --ransac 2",
    )
    pv.add_argument("sequence", help="PLUS sequence (.igs.mha / .igs.nrrd) holding the pointer's transform")
    pv.add_argument(
        "--transform",
        help="the pointer's transform, e.g. StylusToTracker (default: the one named Stylus or Pointer, "
        "or the only one)",
    )
    pv.add_argument(
        "--method",
        choices=("algebraic", "sphere"),
        default="algebraic",
        help="algebraic least squares (default, as PLUS and scikit-surgery) or a sphere fit to the marker's positions",
    )
    pv.add_argument(
        "--ransac",
        type=finite_float,
        metavar="MM",
        help="leave out frames whose tip lies farther than MM from the pivot",
    )
    pv.add_argument("--report", help="write a JSON report (inputs, result, residuals, what was left out and why)")
    for module in (calibrate_probe, calibrate_hand_eye, calibrate_extrinsics, calibrate_temporal):
        module.add(procedures)


def _pick_transform(seq, name: str | None, path: Path) -> str:
    names = list(seq.transforms)
    if name is not None:
        if name not in seq.transforms:
            raise CliError(f"no transform named {name!r} in {path} (it has {', '.join(names) or 'none'})")
        return name
    pointers = [n for n in names if "stylus" in n.lower() or "pointer" in n.lower()]
    if len(pointers) == 1:
        return pointers[0]
    if len(names) == 1:
        return names[0]
    raise CliError(f"{path} holds {len(names)} transforms ({', '.join(names) or 'none'}): say which with --transform")


def _pivot(args: "argparse.Namespace") -> int:
    from .. import io
    from ..calibration import pivot

    path = input_file(args.sequence, "the sequence")
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    if args.ransac is not None and args.ransac <= 0:
        raise CliError(f"--ransac must be a distance > 0 (mm), got {args.ransac}")
    seq = io.read_sequence(path)
    name = _pick_transform(seq, args.transform, path)
    valid = np.asarray(seq.transform_valid[name], dtype=bool)
    frames = np.flatnonzero(valid)
    if len(frames) < 2:
        raise CliError(f"{path}: {name} is valid in {len(frames)} of {len(seq)} frames; a pivot needs many poses")
    result = pivot(seq.transforms[name][frames], method=args.method, ransac_threshold=args.ransac)
    outliers = frames[~result.inliers]
    res = result.residuals[result.inliers]
    print(
        f"{path}: {name} in {len(frames)} of {len(seq)} frames ({len(seq) - len(frames)} invalid left out"
        + (f", {len(outliers)} beyond {args.ransac:g} mm left out" if args.ransac is not None else "")
        + ")"
    )
    if result.verdict.failed:
        if report is not None:
            write_json(
                report,
                {
                    "procedure": "pivot",
                    "inputs": {"sequence": str(path), "transform": name, "frames": len(seq)},
                    "verdict": result.verdict.as_dict(),
                },
            )
        fail_on_verdict(result.verdict, f"the pivot calibration from {name}")
    print(f"tip in the marker frame: ({', '.join(f'{v:.3f}' for v in result.tip)}) mm")
    print(f"pivot in the tracker frame: ({', '.join(f'{v:.3f}' for v in result.pivot)}) mm")
    print(
        f"tip positions about the pivot: RMS {result.rms:.3f} mm, median {np.median(res):.3f}, max {res.max():.3f} "
        f"(condition number {result.condition:.3g})"
    )
    print_verdict(result.verdict)
    if report is not None:
        doc = {
            "procedure": "pivot",
            "inputs": {
                "sequence": str(path),
                "transform": name,
                "frames": len(seq),
                "method": args.method,
                "ransac_mm": args.ransac,
            },
            "result": {
                "tip_in_marker_mm": result.tip.tolist(),
                "pivot_in_tracker_mm": result.pivot.tolist(),
                "rms_mm": result.rms,
                "condition": result.condition,
            },
            "residuals_mm": {
                "mean": float(res.mean()),
                "median": float(np.median(res)),
                "max": float(res.max()),
                "per_frame": {str(int(f)): float(r) for f, r in zip(frames, result.residuals)},
            },
            "left_out": {
                "invalid_transform": np.flatnonzero(~valid).tolist(),
                "beyond_ransac_threshold": outliers.tolist(),
            },
            "verdict": result.verdict.as_dict(),
        }
        write_json(report, doc)
    return 0


def run(args: "argparse.Namespace") -> int:
    """Runs the calibration asked for; returns the exit status."""
    return {
        "pivot": _pivot,
        "probe": calibrate_probe.run,
        "hand-eye": calibrate_hand_eye.run,
        "extrinsics": calibrate_extrinsics.run,
        "temporal": calibrate_temporal.run,
    }[args.procedure](args)
