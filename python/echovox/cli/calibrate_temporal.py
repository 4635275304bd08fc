"""``echovox calibrate temporal``: the tracker's lag behind the video (PLUS's TrackerLagSec)
from a recording of the probe moved up and down over a water tank's bottom."""

from __future__ import annotations

import argparse

import numpy as np

from ._common import (
    CliError,
    ProgressBar,
    fail_on_verdict,
    finite_float,
    input_file,
    numbers,
    output_file,
    print_verdict,
    write_json,
)


def add(procedures) -> None:
    p = procedures.add_parser(
        "temporal",
        help="the tracker's lag behind the video (water-tank bottom)",
        description="Temporal calibration as PLUS does it: the probe's position along its main motion "
        "against the depth of the tank bottom's line in the images; the lag (within "
        "+-max-lag) that aligns them best, with PLUS's sign (TrackerLagSec).",
        epilog="example: echovox calibrate temporal WaterTankBottomTranslationTrackerBuffer.igs.mha "
        "WaterTankBottomTranslationVideoBuffer.igs.mha --report lag.json",
    )
    p.add_argument("tracker_sequence", help="PLUS sequence with the probe's poses (ProbeToTracker, ReferenceToTracker)")
    p.add_argument("video_sequence", help="PLUS sequence with the images (may be the same file)")
    p.add_argument(
        "--transform",
        default="ProbeToReference",
        help="the probe's pose, chained from the tracker sequence's transforms (default ProbeToReference)",
    )
    p.add_argument("--max-lag", type=finite_float, default=0.5, metavar="S", help="search +-S seconds (default 0.5)")
    p.add_argument(
        "--resolution", type=finite_float, default=0.001, metavar="S", help="fine search step (default 0.001 s)"
    )
    p.add_argument(
        "--clip", nargs="+", metavar="X,Y,W,H", help="search the line in this rectangle x,y,width,height (pixels)"
    )
    p.add_argument("--report", help="write a JSON report (inputs, lag, errors, both signals)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: "argparse.Namespace") -> int:
    from .. import io
    from ..calibration import temporal

    tpath = input_file(args.tracker_sequence, "the tracker sequence")
    vpath = input_file(args.video_sequence, "the video sequence")
    report = output_file(args.report, "--report", (".json",)) if args.report else None
    for name in ("max_lag", "resolution"):
        if getattr(args, name) <= 0:
            raise CliError(f"--{name.replace('_', '-')} must be > 0 seconds, got {getattr(args, name)}")
    if args.clip is not None:
        args.clip = numbers(args.clip, 4, "--clip", "x,y,width,height in pixels", int)
        if args.clip[2] <= 0 or args.clip[3] <= 0 or min(args.clip[:2]) < 0:
            raise CliError(f"--clip needs x, y >= 0 and width, height > 0, got {','.join(map(str, args.clip))}")
    tracker = io.read_sequence(tpath)
    video = tracker if vpath.resolve() == tpath.resolve() else io.read_sequence(vpath)
    with ProgressBar("finding the line", quiet=args.quiet) as bar:
        r = temporal(
            tracker,
            video,
            probe_to_reference=args.transform,
            max_lag=args.max_lag,
            resolution=args.resolution,
            clip_rectangle=tuple(args.clip) if args.clip else None,
            progress=bar,
        )
    found = int(np.isfinite(r.lines[:, 0]).sum())
    print(
        f"line found in {found} of {len(video)} video frames; {len(r.tracker_times)} tracker samples"
        + (" (tracker signal mirrored)" if r.inverted else "")
    )
    if r.verdict.failed and report is not None:
        write_json(
            report,
            {
                "procedure": "temporal",
                "inputs": {"tracker_sequence": str(tpath), "video_sequence": str(vpath)},
                "verdict": r.verdict.as_dict(),
            },
        )
    fail_on_verdict(r.verdict, "the temporal calibration")
    print(
        f"TrackerLagSec = {r.lag:.4f} s (the tracker stamps the same moment {abs(r.lag) * 1e3:.1f} ms "
        f"{'earlier' if r.lag < 0 else 'later'} than the video)"
    )
    print(f"aligned signals differ by {r.error_mm:.3f} mm RMS, {r.max_error_mm:.3f} mm at most")
    print_verdict(r.verdict)
    if report is not None:
        write_json(
            report,
            {
                "procedure": "temporal",
                "inputs": {
                    "tracker_sequence": str(tpath),
                    "video_sequence": str(vpath),
                    "transform": args.transform,
                    "max_lag_s": args.max_lag,
                    "resolution_s": args.resolution,
                    "clip": args.clip,
                },
                "result": {
                    "tracker_lag_s": r.lag,
                    "error_mm": r.error_mm,
                    "max_error_mm": r.max_error_mm,
                    "inverted": r.inverted,
                },
                "verdict": r.verdict.as_dict(),
                "video_frames_without_line": np.flatnonzero(~np.isfinite(r.lines[:, 0])).tolist(),
                "signals": {
                    "tracker_times": r.tracker_times.tolist(),
                    "tracker_mm": r.tracker_signal.tolist(),
                    "video_times": r.video_times.tolist(),
                    "video_px": r.video_signal.tolist(),
                },
                "search": {"lags_s": r.lags.tolist(), "metric": r.metric.tolist()},
            },
        )
    return 0
