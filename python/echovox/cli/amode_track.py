"""``echovox amode-track``: a bone tracked through an A-mode RF recording."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ._common import (
    CliError,
    add_command,
    finite_float,
    input_file,
    positive_int,
    read_pose,
    writable_folder,
)


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``amode-track`` to the subcommands."""
    p = add_command(sub, "amode-track", "track a bone through an A-mode RF recording (TIFF folder, TDMS or CSV)",
                    "Detect the bone's echo on every transducer of every RF frame, place the echoes through the brace "
                    "geometry and track the bone model by ICP frame to frame; write poses.csv and a PLUS sequence of "
                    "BoneToBrace (the bone's pose in the brace frame: p_brace = BoneToBrace @ p_bone).",
                    "echovox amode-track rf/ --brace brace.json --mesh bone.stl --init-bone-to-brace init_BoneToBrace.txt")
    p.add_argument("recording", help="a folder of <unix_time>_<index>.tiff frames, a .tdms file or a .csv export")
    p.add_argument("--brace", required=True, help="brace geometry: .json, a ;-separated holder table, or a LabVIEW .ini (with --geometry)")
    p.add_argument("--geometry", help="for an .ini brace: the JSON or holder table with the transducers' nominal poses")
    p.add_argument("--mesh", required=True, help="bone model (STL, PLY, OBJ), in mm")
    p.add_argument("--init-bone-to-brace", "--init", dest="init", required=True, metavar="FILE",
                   help="initial BoneToBrace pose (p_brace = T @ p_bone): a text (or .npy) file of one 4x4 matrix")
    p.add_argument("--search", action="store_true", help="refine a rough initial pose on the first frame by multi-start ICP")
    p.add_argument("--output-dir", default="amode-track", help="where to write poses.csv and BoneToBrace.igs.mha (default ./amode-track)")
    p.add_argument("--sampling-rate", type=finite_float, default=50e6, help="RF sampling rate, Hz (default 50e6)")
    p.add_argument("--speed-of-sound", type=finite_float, default=1590.0, help="m/s (default 1590)")
    p.add_argument("--method", choices=("onset", "peak"), default="onset", help="echo position (default onset)")
    p.add_argument("--envelope", choices=("rectified", "hilbert"), default="rectified")
    p.add_argument("--threshold", type=finite_float, default=6.0, help="least echo confidence (default 6)")
    p.add_argument("--relative", type=finite_float, default=0.5,
                   help="an echo's least confidence as a fraction of the recording's own level over --history frames "
                        "(the frame's, or the line's if lower; default 0.5, 0 turns it off)")
    p.add_argument("--history", type=positive_int, default=16, help="frames the recording's level is taken over (default 16)")
    p.add_argument("--offset", type=finite_float, default=0.0, help="mm added to every depth: the method's calibrated offset (default 0)")
    p.add_argument("--max-speed", type=finite_float, default=100.0, help="speed gate, mm/s (default 100)")
    p.add_argument("--kernel", choices=("l2", "huber", "tukey", "cauchy"), default="tukey", help="ICP's robust kernel (default tukey)")
    p.add_argument("--kernel-scale", type=finite_float, default=2.0, help="mm (default 2)")
    p.add_argument("--samples-per-line", type=positive_int, help="for TDMS files without that property")
    p.add_argument("--frame-rate", type=finite_float, help="for TDMS files without a Time channel, frames/s")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: "argparse.Namespace") -> int:
    """Tracks the recording and writes the outputs; returns the exit status."""
    from .. import amode
    from ..registration import STATUSES, SurfaceModel

    recording = Path(args.recording)
    if not recording.exists():
        raise CliError(f"the recording {recording} does not exist")
    input_file(args.brace, "the brace file")
    if args.geometry:
        input_file(args.geometry, "the geometry file")
    input_file(args.mesh, "the mesh")
    init = read_pose(args.init)
    out = writable_folder(args.output_dir, "--output-dir")
    if out.exists() and not out.is_dir():
        raise CliError(f"--output-dir {out} is a file")
    brace = amode.read_brace(args.brace, geometry=args.geometry)
    model = SurfaceModel.from_file(args.mesh)
    if not 0.0 <= args.relative < 1.0:
        raise CliError(f"--relative must be a fraction in [0, 1), got {args.relative}")
    det = amode.EchoDetector(args.sampling_rate, args.speed_of_sound, method=args.method, windows=brace.windows, envelope=args.envelope,
                             threshold=args.threshold, offset=args.offset, relative=args.relative, history=args.history)
    read = {k: v for k, v in (("samples_per_line", args.samples_per_line), ("frame_rate", args.frame_rate)) if v is not None}
    csv_path, seq_path = out / "poses.csv", out / "BoneToBrace.igs.mha"
    summary = amode.track_recording(recording, brace, model, init, det, out_csv=csv_path, out_sequence=seq_path,
                                    search=args.search, progress=not args.quiet,
                                    tracker_options=dict(max_speed=args.max_speed, kernel=args.kernel, kernel_scale=args.kernel_scale), **read)
    counts = ", ".join(f"{summary['statuses'].get(s, 0)} {s}" for s in STATUSES if summary["statuses"].get(s))
    print(f"{summary['frames']} frames ({summary['dropped']} dropped in the recording): {summary['rate']:,.0f} frames/s in the pipeline, "
          f"{summary['wall_rate']:,.0f} with reading and writing the files; "
          f"median {summary['valid_echoes']:.0f} valid echoes of {len(brace)} per frame, median rms {summary['rms_median']:.3f} mm; {counts}")
    print(f"wrote {csv_path} and {seq_path}")
    return 0
