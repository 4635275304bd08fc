"""``echovox calibrate hand-eye``: the transform between a tracked marker (or a robot's gripper)
and a camera fixed to it, from poses of both (AX = XB)."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    CliError,
    fail_on_verdict,
    input_file,
    matrix_text,
    output_file,
    print_verdict,
    write_json,
    numbers,
    hyphenated,
)


def add(procedures) -> None:
    p = procedures.add_parser(
        "hand-eye",
        help="camera-to-marker transform from paired poses (AX = XB)",
        description="Hand-eye calibration with OpenCV's calibrateHandEye conventions: the marker's "
        "pose in the tracker (gripper2base) and a fixed target's pose in the camera "
        "(target2cam), frame by frame; the result is CameraToMarker (cam2gripper), or "
        "CameraToTracker with --setup eye-to-hand. Poses come from a PLUS sequence "
        "(--marker-transform, --target-transform; frames where either is invalid are left "
        "out) or from text files with one pose a line (16 numbers, or 12: the top rows).",
        epilog="example: echovox calibrate hand-eye --marker-poses gripper.txt --target-poses target.txt "
        "--report handeye.json",
    )
    p.add_argument("sequence", nargs="?", help="PLUS sequence holding both transforms")
    p.add_argument("--marker-transform", help="the marker's transform in the sequence, e.g. MarkerToTracker")
    p.add_argument("--target-transform", help="the target's transform in the sequence, e.g. TargetToCamera")
    p.add_argument("--marker-poses", help="text file of MarkerToTracker poses, one a line")
    p.add_argument("--target-poses", help="text file of TargetToCamera poses, one a line")
    p.add_argument(
        "--method",
        type=hyphenated(("park-martin", "tsai", "horaud", "andreff", "daniilidis")),
        metavar="{park-martin,tsai,horaud,andreff,daniilidis}",
        default="park_martin",
        help="the closed form to start from (default park-martin)",
    )
    p.add_argument(
        "--no-refine", action="store_true", help="the closed form only, without the maximum-likelihood refinement"
    )
    p.add_argument(
        "--camera-noise",
        nargs="+",
        metavar="DEG,LENGTH",
        help="the noise of the camera's target poses per axis (in the target's frame); with --tracker-noise the "
        "refinement's weights (default: both estimated from the residuals)",
    )
    p.add_argument(
        "--tracker-noise",
        nargs="+",
        metavar="DEG,LENGTH",
        help="the noise of the marker's poses per axis (in the marker's frame)",
    )
    p.add_argument(
        "--setup",
        type=hyphenated(("eye-in-hand", "eye-to-hand")),
        metavar="{eye-in-hand,eye-to-hand}",
        default="eye_in_hand",
        help="where the camera is: on the tracked marker (eye-in-hand, default) or fixed (eye-to-hand)",
    )
    p.add_argument("--report", help="write a JSON report (inputs, X, six parameters, per-pair residuals)")


def _poses(args) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, list]:
    from .. import io

    if args.sequence is not None:
        if args.marker_poses or args.target_poses:
            raise CliError(
                "give either a sequence with --marker-transform and --target-transform, or --marker-poses and "
                "--target-poses, not both"
            )
        path = input_file(args.sequence, "the sequence")
        seq = io.read_sequence(path)
        names = []
        for flag, name in (
            ("--marker-transform", args.marker_transform),
            ("--target-transform", args.target_transform),
        ):
            if name is None:
                raise CliError(
                    f"with a sequence, {flag} is needed (it has {', '.join(seq.transforms) or 'no transforms'})"
                )
            if name not in seq.transforms:
                raise CliError(f"no transform named {name!r} in {path} (it has {', '.join(seq.transforms) or 'none'})")
            names.append(name)
        ok = np.asarray(seq.transform_valid[names[0]], bool) & np.asarray(seq.transform_valid[names[1]], bool)
        frames = np.flatnonzero(ok)
        return (
            seq.transforms[names[0]][frames],
            seq.transforms[names[1]][frames],
            frames,
            str(path),
            np.flatnonzero(~ok).tolist(),
        )
    if not (args.marker_poses and args.target_poses):
        raise CliError(
            "give a PLUS sequence (with --marker-transform and --target-transform) or both --marker-poses and "
            "--target-poses"
        )
    g = io.read_poses(input_file(args.marker_poses, "--marker-poses"))
    c = io.read_poses(input_file(args.target_poses, "--target-poses"))
    if len(g) != len(c):
        raise CliError(f"--marker-poses has {len(g)} poses and --target-poses {len(c)}; they must pair up line by line")
    return g, c, np.arange(len(g)), f"{args.marker_poses}, {args.target_poses}", []


def run(args: "argparse.Namespace") -> int:
    from ..calibration import hand_eye_from_poses

    report = output_file(args.report, "--report", (".json",)) if args.report else None
    g, c, frames, source, invalid = _poses(args)
    for flag in ("camera_noise", "tracker_noise"):
        if getattr(args, flag) is not None:
            setattr(args, flag, numbers(getattr(args, flag), 2, f"--{flag.replace('_', '-')}", "degrees,length"))
    if args.no_refine and (args.camera_noise or args.tracker_noise):
        raise CliError("--camera-noise and --tracker-noise weight the refinement; leave them out with --no-refine")
    r = hand_eye_from_poses(
        g,
        c,
        method=args.method,
        refine=not args.no_refine,
        setup=args.setup,
        camera_noise=args.camera_noise,
        tracker_noise=args.tracker_noise,
    )
    what = "CameraToMarker (cam2gripper)" if args.setup == "eye_in_hand" else "CameraToTracker (cam2base)"
    if r.verdict.failed and report is not None:
        write_json(
            report,
            {
                "procedure": "hand-eye",
                "inputs": {"source": source, "poses": len(frames)},
                "verdict": r.verdict.as_dict(),
            },
        )
    fail_on_verdict(r.verdict, "the hand-eye calibration")
    print(
        f"{source}: {len(frames)} poses"
        + (f" ({len(invalid)} frames with an invalid pose left out)" if invalid else "")
        + f", {len(r.pairs)} motion pairs; {args.method}"
        + ("" if args.no_refine else " + maximum-likelihood refinement")
    )
    print(f"{what}:")
    print(matrix_text(r.transform))
    print(r.table())
    print_verdict(r.verdict)
    if report is not None:
        write_json(
            report,
            {
                "procedure": "hand-eye",
                "inputs": {
                    "source": source,
                    "poses": len(frames),
                    "frames": frames.tolist(),
                    "method": args.method,
                    "refine": not args.no_refine,
                    "setup": args.setup,
                },
                "result": {
                    "transform": r.transform.tolist(),
                    "meaning": what,
                    "parameters": r.parameters,
                    "covariance": None if r.covariance is None else r.covariance.tolist(),
                    "predicted_error": r.uncertainty,
                    "noise": r.noise,
                    "target": None if r.target is None else r.target.tolist(),
                },
                "left_out": {"invalid_pose": invalid},
                "residuals": {
                    "pairs": [[int(frames[i]), int(frames[j])] for i, j in r.pairs],
                    "rotation_deg": r.rotation_residuals.tolist(),
                    "translation": r.translation_residuals.tolist(),
                },
                "verdict": r.verdict.as_dict(),
            },
        )
    return 0
