"""``echovox calibrate probe``: ImageToProbe from a tracked recording of a phantom: a
multi-N-wire phantom (PLUS fCal's method, the wires found in the images) or a point target
(cross-wire or bead, its pixel in each frame from a points file)."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    CliError,
    ProgressBar,
    fail_on_verdict,
    finite_float,
    input_file,
    matrix_text,
    output_file,
    print_verdict,
    write_json,
)


def add(procedures) -> None:
    p = procedures.add_parser(
        "probe",
        help="ImageToProbe of a tracked ultrasound probe (N-wire, cross-wire, single point)",
        description="Probe spatial calibration from a tracked recording. nwire (default with --config-file): "
        "the PLUS fCal configuration gives the phantom, its registration (PhantomToReference) "
        "and the segmentation settings; the wires are found in every frame. crosswire / "
        "single-point: --points gives the target's pixel in each frame (u v per line, or "
        "frame u v). Frames with an invalid pose or image are left out.",
        epilog="example: echovox calibrate probe fCal_Test_Calibration_3NWires.igs.mha --config-file "
        "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml --report probe.json --snippet probe.xml",
    )
    p.add_argument("sequence", help="PLUS sequence (.igs.mha / .igs.nrrd) of the phantom")
    p.add_argument(
        "--method",
        choices=("nwire", "crosswire", "single-point"),
        help="the phantom (default: nwire with --config-file, crosswire with --points)",
    )
    p.add_argument("--config-file", help="PLUS fCal configuration with the PhantomDefinition (nwire)")
    p.add_argument("--validation", help="a second recording of the N-wire phantom to validate on (nwire)")
    p.add_argument("--points", help="text file of the target's pixel in each frame (crosswire, single-point)")
    p.add_argument(
        "--transform",
        default="ProbeToTracker",
        help="the probe's pose for point targets (default ProbeToTracker); "
        "nwire uses ProbeToReference through the sequence's transforms",
    )
    p.add_argument(
        "--outlier-threshold", type=finite_float, metavar="MM", help="point targets: leave out frames farther than MM"
    )
    p.add_argument("--report", help="write a JSON report (inputs, result, errors, frames left out and why)")
    p.add_argument(
        "--snippet", help='write the <Transform From="Image" To="Probe"/> element for a PLUS configuration (.xml)'
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _nwire(args, seq, path) -> tuple[object, dict]:
    from .. import io
    from ..calibration import nwire, nwire_validate

    if args.config_file is None:
        raise CliError("nwire calibration needs --config-file (the fCal configuration with the phantom definition)")
    config = io.read_plus_config(input_file(args.config_file, "--config-file"))
    if config.phantom is None:
        raise CliError(f"{config.path}: no PhantomDefinition with N-wire patterns")
    if seq.tracking_only:
        raise CliError(f"{path} holds no images; N-wire calibration segments the wires in them")
    with ProgressBar("finding wires", quiet=args.quiet) as bar:
        r = nwire(seq, config, progress=bar)
    n = len(seq)
    print(
        f"{path}: wires found in {int(r.segmented.sum())} of {n} frames; {int(r.inliers.sum())} of "
        f"{int(r.segmented.sum()) * config.phantom.patterns} middle-wire points kept by the least squares"
    )
    doc = {
        "method": "nwire",
        "config": str(config.path),
        "frames": n,
        "segmented": int(r.segmented.sum()),
        "not_segmented": np.flatnonzero(~r.segmented).tolist(),
        "outlier_points": [[int(f), int(k)] for f, k in zip(*np.nonzero(r.segmented[:, None] & ~r.inliers))],
        "calibration_3d_error_mm": {
            "mean_best_95pct": r.reprojection_3d_mean,
            "std_best_95pct": r.errors.reprojection_3d_std,
            "rms_inliers": r.rms,
        },
        "calibration_2d_error_px": {
            name: {"mean": m.tolist(), "std": s.tolist()}
            for name, m, s in zip(r.errors.wire_names, r.errors.wire_mean_px, r.errors.wire_std_px)
        },
    }
    if args.validation:
        vpath = input_file(args.validation, "--validation")
        vseq = io.read_sequence(vpath)
        with ProgressBar("validating", quiet=args.quiet) as bar:
            v = nwire_validate(vseq, config, r, progress=bar)
        print(
            f"validation on {vpath}: {int(v.segmented.sum())} of {len(vseq)} frames, 3D error "
            f"{v.reprojection_3d_mean:.3f} mm "
            f"(sd {v.reprojection_3d_std:.3f}, best 95%)"
        )
        doc["validation"] = {
            "sequence": str(vpath),
            "segmented": int(v.segmented.sum()),
            "frames": len(vseq),
            "3d_error_mm": {"mean_best_95pct": v.reprojection_3d_mean, "std_best_95pct": v.reprojection_3d_std},
            "2d_error_px": {
                name: {"mean": m.tolist(), "std": s.tolist()}
                for name, m, s in zip(v.wire_names, v.wire_mean_px, v.wire_std_px)
            },
        }
    print(f"calibration 3D reprojection error: {r.reprojection_3d_mean:.3f} mm (best 95%, as fCal reports it)")
    return r, doc


def _point(args, seq, path) -> tuple[object, dict]:
    from .. import io
    from ..calibration import crosswire, single_point

    if args.points is None:
        raise CliError(f"{args.method} calibration needs --points (the target's pixel in each frame)")
    if args.outlier_threshold is not None and args.outlier_threshold <= 0:
        raise CliError(f"--outlier-threshold must be a distance > 0 (mm), got {args.outlier_threshold}")
    if args.transform not in seq.transforms:
        raise CliError(
            f"no transform named {args.transform!r} in {path} (it has {', '.join(seq.transforms) or 'none'})"
        )
    table = io.read_table(input_file(args.points, "--points"), (2, 3))
    if table.shape[1] == 3:
        frames = table[:, 0]
        if (
            np.any(frames != np.round(frames))
            or frames.min() < 0
            or frames.max() >= len(seq)
            or len(np.unique(frames)) != len(frames)
        ):
            raise CliError(
                f"--points {args.points}: the first column must hold distinct frame numbers 0..{len(seq) - 1}"
            )
        frames, uv = frames.astype(int), table[:, 1:]
    else:
        if len(table) != len(seq):
            raise CliError(
                f"--points {args.points} has {len(table)} lines for {len(seq)} frames (give frame u v per line to "
                "use only some frames)"
            )
        frames, uv = np.arange(len(seq)), table
    ok = np.asarray(seq.transform_valid[args.transform], bool)[frames]
    solve = crosswire if args.method == "crosswire" else single_point
    r = solve(uv[ok], seq.transforms[args.transform][frames[ok]], outlier_threshold=args.outlier_threshold)
    used = frames[ok]
    print(
        f"{path}: {len(used)} frames with a point and a valid {args.transform} ({int((~ok).sum())} invalid left out"
        + (
            f", {int((~r.inliers).sum())} beyond {args.outlier_threshold:g} mm"
            if args.outlier_threshold is not None
            else ""
        )
        + ")"
    )
    print(f"target in the tracker frame: ({', '.join(f'{v:.3f}' for v in r.target)}) mm; FRE {r.fre:.3f} mm")
    doc = {
        "method": args.method,
        "points": str(args.points),
        "transform": args.transform,
        "frames_used": used[r.inliers].tolist(),
        "left_out": {"invalid_transform": frames[~ok].tolist(), "beyond_threshold": used[~r.inliers].tolist()},
        "target_in_tracker_mm": r.target.tolist(),
        "fre_mm": r.fre,
        "residuals_mm": {str(int(f)): float(e) for f, e in zip(used, r.residuals)},
    }
    return r, doc


def run(args: "argparse.Namespace") -> int:
    from .. import io

    path = input_file(args.sequence, "the sequence")
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    snippet = output_file(args.snippet, "--snippet", (".xml",)) if args.snippet else None
    method = args.method or ("crosswire" if args.points and not args.config_file else "nwire")
    args.method = method
    seq = io.read_sequence(path)
    r, doc = _nwire(args, seq, path) if method == "nwire" else _point(args, seq, path)
    if r.verdict.failed:
        if report is not None:
            write_json(report, {"procedure": "probe", "sequence": str(path), "verdict": r.verdict.as_dict()})
        fail_on_verdict(r.verdict, f"the {method} probe calibration")
    print("ImageToProbe (pixels to mm):")
    print(matrix_text(r.image_to_probe))
    print(f"pixel size: {r.scales[0]:.5f} x {r.scales[1]:.5f} mm")
    print(r.to_plus_config())
    print_verdict(r.verdict)
    if report is not None:
        write_json(
            report,
            {
                "procedure": "probe",
                "sequence": str(path),
                "image_to_probe": r.image_to_probe.tolist(),
                "scales_mm_per_px": r.scales.tolist(),
                **doc,
                "verdict": r.verdict.as_dict(),
            },
        )
    if snippet is not None:
        from ..io.atomic import write_text

        write_text(snippet, r.to_plus_config() + "\n")
        print(f"wrote {snippet}")
    return 0
