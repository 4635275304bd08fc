"""``echovox track``: ArUco marker rigs tracked live or in a video, optionally recorded."""

from __future__ import annotations

import argparse
import time

from ._common import (
    FAILED,
    CliError,
    add_command,
    input_file,
    output_file,
    positive_int,
)

RECORD_SUFFIXES = (".mha", ".mhd", ".nrrd")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``track`` to the subcommands."""
    p = add_command(
        sub,
        "track",
        "track ArUco marker rigs in a camera or a video, printing poses and rates",
        "Track ArUco marker rigs in a live camera or a video file, print their poses (<Rig>ToCamera) and the "
        "rates, and optionally record frames and poses to a PLUS sequence (compressed by a background writer "
        "as they come; recoverable after a crash).",
        "echovox track --camera camera.yml --rig probe.json --video sweep.avi --record probe.igs.mha",
    )
    p.add_argument("--camera", required=True, help="camera calibration (OpenCV FileStorage YAML/JSON)")
    p.add_argument(
        "--rig", required=True, action="append", help="marker rig JSON (MarkerRig.to_json); repeat for several"
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--device", type=int, help="camera device index")
    src.add_argument("--video", help="video file to replay")
    p.add_argument(
        "--record", help="write frames and poses to this PLUS sequence (.mha, .mhd, .nrrd), in a folder that exists"
    )
    p.add_argument(
        "--refine",
        choices=("none", "subpix", "contour", "apriltag", "edges"),
        default="edges",
        help="corner refinement (default edges, echovox's own)",
    )
    p.add_argument("--frames", type=positive_int, help="stop after this many frames")
    p.add_argument("--quiet", action="store_true", help="print only the summary")


def run(args: "argparse.Namespace") -> int:
    """Tracks (and records) until the source ends or ``--frames``; returns the exit status."""
    from ..stream import CameraSource, Recorder
    from ..tracking import ArucoTracker, Camera, MarkerRig

    record = output_file(args.record, "--record", RECORD_SUFFIXES) if args.record else None
    cam = Camera.read(input_file(args.camera, "the camera file"))
    rigs = [MarkerRig.from_json(input_file(r, "the rig file")) for r in args.rig]
    if len({r.name for r in rigs}) != len(rigs):
        raise CliError(f"the rigs must have different names, got {[r.name for r in rigs]}")
    tracker = ArucoTracker(cam, rigs, refine=args.refine)
    if args.video is not None:
        input_file(args.video, "the video")
    source = CameraSource(args.device if args.video is None else args.video)
    names = {r.name: r.name[:1].upper() + r.name[1:] + "ToCamera" for r in rigs}
    seen = {r.name: 0 for r in rigs}
    frames, track_seconds = 0, 0.0
    start = last_print = time.perf_counter()
    recorder = None
    if record is not None:
        recorder = Recorder(record, list(names.values()))
    try:
        with source:
            for image, t in source:
                t0 = time.perf_counter()
                if image.shape[1::-1] != tuple(cam.size):
                    raise CliError(
                        f"frame {frames} is {image.shape[1]} x {image.shape[0]} px but the camera file is for "
                        f"{cam.size[0]} x {cam.size[1]}"
                    )
                poses = tracker.track(image, t)
                track_seconds += time.perf_counter() - t0
                frames += 1
                for name, p in poses.items():
                    seen[name] += p.tracked
                if recorder:
                    recorder.write(
                        t, {names[n]: (p.rig_to_camera if p.tracked else None) for n, p in poses.items()}, image
                    )
                now = time.perf_counter()
                if not args.quiet and (now - last_print >= 1.0 or args.video is not None):
                    parts = []
                    for n, p in poses.items():
                        xyz = p.rig_to_camera[:3, 3]
                        parts.append(
                            f"{n}: "
                            + (
                                f"({xyz[0]:.1f}, {xyz[1]:.1f}, {xyz[2]:.1f}) mm, {len(p.markers)} markers, {p.rms:.2f} "
                                f"px"
                                if p.tracked
                                else p.status
                            )
                        )
                    print(f"t={t:.3f} s  " + "; ".join(parts))
                    last_print = now
                if args.frames and frames >= args.frames:
                    break
    finally:
        if recorder:
            try:
                recorder.close()
            except OSError as exc:
                raise CliError(str(exc), FAILED) from None
    if frames == 0:
        raise CliError("the source gave no frames", FAILED)
    wall = max(time.perf_counter() - start, 1e-9)
    print(
        f"{frames} frames in {wall:.1f} s ({frames / wall:.0f} frames/s overall); tracking "
        f"{frames / max(track_seconds, 1e-9):.0f} "
        f"frames/s; tracked " + ", ".join(f"{n} in {seen[n]}" for n in seen)
    )
    if recorder:
        print(
            f"recording: {recorder.frames_written} frames written at {recorder.write_rate:.0f} frames/s by the "
            f"background writer "
            f"(waited {recorder.wait_seconds:.1f} s for it); wrote {record}"
        )
    return 0
