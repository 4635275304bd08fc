"""The echovox command line."""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _info(args) -> int:
    from . import io, resample
    from .repository import TransformRepository

    if args.path is None:
        from .sample import sample_sequence

        folder = Path(args.output_dir or tempfile.mkdtemp(prefix="echovox-"))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "sample.igs.mha"
        io.write_sequence(path, sample_sequence())
        print(f"wrote the built-in sample sequence to {path}")
    else:
        path = Path(args.path)
    start = time.perf_counter()
    try:
        seq = io.read_sequence(path)
    except (io.FormatError, FileNotFoundError, ValueError) as exc:
        print(f"echovox: {exc}", file=sys.stderr)
        return 2
    elapsed = time.perf_counter() - start
    print(f"{path} (read in {elapsed * 1000:.1f} ms)")
    print(seq.summary())
    ts = seq.timestamps
    finite = np.isfinite(ts)
    for name, traj in seq.transforms.items():
        keep = seq.transform_valid[name] & finite
        if keep.sum() >= 2:
            t = ts[keep]
            steps = np.linalg.norm(np.diff(traj[keep, :3, 3], axis=0), axis=1)
            print(f"  {name}: path length {steps.sum():.1f} mm, mean speed {steps.sum() / (t[-1] - t[0]):.1f} mm/s")
    if args.resample and seq.transforms:
        name = args.resample if args.resample is not True else next(iter(seq.transforms))
        keep = np.isfinite(ts)
        query = np.linspace(ts[keep][0], ts[keep][-1], 5 * keep.sum())
        poses, valid = resample.resample_sequence_transform(seq, name, query)
        print(f"  {name} resampled at 5x the frame rate: {valid.sum()}/{len(valid)} valid")
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    if "ImageToProbeTransform" in seq.fields:
        repo.set("ImageToProbe", np.array(seq.fields["ImageToProbeTransform"].split(), float).reshape(4, 4))
    if repo.has("ImageToReference"):
        _, valid = repo.get("ImageToReference")
        print(f"  ImageToReference resolvable for {int(np.sum(valid))}/{len(seq)} frames")
    return 0


def _reconstruct(args) -> int:
    from tqdm import tqdm

    from . import io
    from .reconstruct import reconstruct

    try:
        cfg = io.read_plus_config(args.config_file)
        t0 = time.perf_counter()
        seq = io.read_sequence(args.source_seq_file)
        t_read = time.perf_counter() - t0
    except (io.FormatError, FileNotFoundError, ValueError) as exc:
        print(f"echovox: {exc}", file=sys.stderr)
        return 2
    plus = None if args.arithmetic == "config" else args.arithmetic == "plus"
    bar = tqdm(total=len(seq), desc="inserting frames", unit="frame", disable=args.quiet)
    try:
        vol = reconstruct(seq, cfg, image_to_reference=args.image_to_reference_transform, plus_compatible=plus,
                          threads=args.threads, progress=lambda done, total: (setattr(bar, "total", total), bar.update(done - bar.n)),
                          sequence_path=args.source_seq_file, max_bytes=args.max_bytes)
    except (ValueError, FileNotFoundError) as exc:
        bar.close()
        print(f"echovox: {exc}", file=sys.stderr)
        return 2
    bar.close()
    try:
        io.write_volume(args.output_volume_file, vol, accumulation_path=args.output_volume_accumulation_file)
    except (ValueError, OSError) as exc:
        print(f"echovox: cannot write the volume: {exc}", file=sys.stderr)
        return 2
    i = vol.info
    nx, ny, nz = vol.dimensions
    print(f"frames: {i['frames_used']} used, {i['frames_skipped']} skipped of {i['frames_total']} "
          f"({i['frames_invalid_transform']} with an invalid {i['image_to_reference']}, {i['frames_invalid_image']} invalid images)")
    print(f"volume: {nx} x {ny} x {nz} voxels at {' x '.join(f'{s:g}' for s in vol.spacing)} mm, origin "
          f"({', '.join(f'{o:.4f}' for o in vol.origin)}) mm; {i['voxels_filled']} voxels filled "
          f"({100 * i['voxels_filled'] / i['voxels']:.1f}%)" + (f", {i['holes_left']} holes left after hole filling" if i.get('holes_left') is not None else ""))
    print(f"arithmetic: {'PLUS-compatible fixed point' if i['plus_compatible'] else 'double precision'}; "
          f"time: read {t_read:.2f} s, insert {i['seconds_insert']:.2f} s, total {i['seconds_total']:.2f} s")
    print(f"wrote {args.output_volume_file}" + (f" and {args.output_volume_accumulation_file}" if args.output_volume_accumulation_file else ""))
    return 0


def _demo(args) -> int:
    from .demo import run_demo

    run_demo(args.output_dir, frames=args.frames, spacing=args.spacing, threads=args.threads, quiet=args.quiet)
    if args.amode_frames > 0:
        from .demo_amode import run_amode_demo

        run_amode_demo(args.output_dir, frames=args.amode_frames, quiet=args.quiet)
    if args.tracking_frames > 0:
        from .demo_tracking import run_tracking_demo

        run_tracking_demo(args.output_dir, frames=args.tracking_frames, quiet=args.quiet)
    return 0


def _load_pose(path) -> np.ndarray:
    p = Path(path)
    try:
        m = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, delimiter="," if p.suffix == ".csv" else None)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"echovox: cannot read the pose {p}: {exc}")
    m = np.asarray(m, float).reshape(-1)
    if m.size != 16:
        raise SystemExit(f"echovox: {p} must hold one 4x4 matrix (16 numbers), got {m.size}")
    return m.reshape(4, 4)


def _amode_track(args) -> int:
    from . import amode, io
    from .surface import SurfaceModel
    from .track import STATUSES

    try:
        return _amode_track_checked(args, amode, SurfaceModel, STATUSES)
    except (io.FormatError, FileNotFoundError, ValueError) as exc:
        print(f"echovox amode-track: {exc}", file=sys.stderr)
        return 2


def _amode_track_checked(args, amode, SurfaceModel, STATUSES) -> int:
    brace = amode.read_brace(args.brace, geometry=args.geometry)
    model = SurfaceModel.from_file(args.mesh)
    det = amode.EchoDetector(args.sampling_rate, args.speed_of_sound, method=args.method, windows=brace.windows, envelope=args.envelope,
                             threshold=args.threshold, offset=args.offset)
    read = {k: v for k, v in (("samples_per_line", args.samples_per_line), ("frame_rate", args.frame_rate)) if v is not None}
    out = Path(args.output_dir)
    csv_path, seq_path = out / "poses.csv", out / "BoneToBrace.igs.mha"
    summary = amode.track_recording(args.recording, brace, model, _load_pose(args.init), det, out_csv=csv_path, out_sequence=seq_path,
                                    search=args.search, progress=not args.quiet,
                                    tracker_options=dict(max_speed=args.max_speed, kernel=args.kernel, kernel_scale=args.kernel_scale), **read)
    counts = ", ".join(f"{summary['statuses'].get(s, 0)} {s}" for s in STATUSES if summary["statuses"].get(s))
    print(f"{summary['frames']} frames ({summary['dropped']} dropped in the recording): {summary['rate']:,.0f} frames/s in the pipeline, "
          f"{summary['wall_rate']:,.0f} with reading and writing the files; "
          f"median {summary['valid_echoes']:.0f} valid echoes of {len(brace)} per frame, median rms {summary['rms_median']:.3f} mm; {counts}")
    print(f"wrote {csv_path} and {seq_path}")
    return 0


def _track(args) -> int:
    from . import io
    from .stream import CameraSource, Recorder
    from .tracking import ArucoTracker, Camera, MarkerRig

    try:
        cam = Camera.read(args.camera)
        rigs = [MarkerRig.from_json(r) for r in args.rig]
        tracker = ArucoTracker(cam, rigs, refine=args.refine)
        source = CameraSource(args.device if args.video is None else args.video)
    except (io.FormatError, FileNotFoundError, OSError, ValueError, TypeError) as exc:
        print(f"echovox track: {exc}", file=sys.stderr)
        return 2
    names = {r.name: r.name[:1].upper() + r.name[1:] + "ToCamera" for r in rigs}
    recorder = Recorder(args.record, list(names.values())) if args.record else None
    seen = {r.name: 0 for r in rigs}
    frames, start, last_print = 0, time.perf_counter(), time.perf_counter()
    try:
        with source:
            for image, t in source:
                try:
                    poses = tracker.track(image, t)
                except ValueError as exc:  # a frame of the wrong size: say so once and stop
                    print(f"echovox track: {exc}", file=sys.stderr)
                    return 2
                frames += 1
                for name, p in poses.items():
                    seen[name] += p.tracked
                if recorder:
                    recorder.write(t, {names[n]: (p.rig_to_camera if p.tracked else None) for n, p in poses.items()}, image)
                now = time.perf_counter()
                if not args.quiet and (now - last_print >= 1.0 or args.video is not None):
                    parts = []
                    for n, p in poses.items():
                        xyz = p.rig_to_camera[:3, 3]
                        parts.append(f"{n}: " + (f"({xyz[0]:.1f}, {xyz[1]:.1f}, {xyz[2]:.1f}) mm, {len(p.markers)} markers, {p.rms:.2f} px" if p.tracked else p.status))
                    print(f"t={t:.3f} s  " + "; ".join(parts) + f"  [{frames / (now - start):.0f} frames/s]")
                    last_print = now
                if args.frames and frames >= args.frames:
                    break
    finally:
        if recorder:
            recorder.close()
    rate = frames / max(time.perf_counter() - start, 1e-9)
    print(f"{frames} frames at {rate:.0f} frames/s; tracked " + ", ".join(f"{n} in {seen[n]}" for n in seen))
    if recorder:
        print(f"wrote {args.record}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="echovox", description="Tracked-ultrasound engine: files, poses, volumes.")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="summarise a tracked sequence file (default: a built-in sample written by echovox)")
    info.add_argument("path", nargs="?", help=".mha / .mhd / .nrrd / .seq.nrrd sequence; omitted: the built-in sample")
    info.add_argument("--output-dir", help="where to write the built-in sample (default: a new temporary folder)")
    info.add_argument("--resample", nargs="?", const=True, metavar="TRANSFORM",
                      help="also resample a transform (default: the first) at 5x the frame rate")
    rec = sub.add_parser("reconstruct", help="reconstruct a volume from a tracked sequence and a PLUS configuration")
    rec.add_argument("--config-file", required=True, help="PLUS XML configuration with a VolumeReconstruction element")
    rec.add_argument("--source-seq-file", required=True, help="tracked sequence (.mha, .mhd, .nrrd, .seq.nrrd)")
    rec.add_argument("--output-volume-file", required=True, help="volume to write (.nrrd, .mha, .mhd)")
    rec.add_argument("--output-volume-accumulation-file", help="also write the accumulation buffer here")
    rec.add_argument("--image-to-reference-transform", help="transform name to use (default: from the config, ImageToReference)")
    rec.add_argument("--arithmetic", choices=("config", "plus", "double"), default="config",
                     help="config: as Optimization says (FULL = PLUS-compatible); plus or double to override")
    rec.add_argument("--threads", type=int, help="worker threads (default: the config's, else all cores)")
    rec.add_argument("--max-bytes", type=int, help="memory budget for the volume (default 4 GiB)")
    rec.add_argument("--quiet", action="store_true", help="no progress bar")
    demo = sub.add_parser("demo", help="simulate a tracked sweep over a built-in bone phantom, reconstruct it, check it; then track a simulated A-mode brace on a built-in bone, and an ArUco dodecahedron in rendered camera frames")
    demo.add_argument("--output-dir", default="echovox-demo", help="where to write the sweep, volume and slices (default ./echovox-demo)")
    demo.add_argument("--frames", type=int, default=120, help="frames in the sweep (default 120)")
    demo.add_argument("--spacing", type=float, default=0.4, help="voxel size in mm (default 0.4)")
    demo.add_argument("--threads", type=int, help="worker threads (default all cores)")
    demo.add_argument("--amode-frames", type=int, default=300, help="frames of the A-mode tracking part (default 300; 0 skips it)")
    demo.add_argument("--tracking-frames", type=int, default=90, help="camera frames of the optical (ArUco) tracking part (default 90; 0 skips it)")
    demo.add_argument("--quiet", action="store_true", help="print nothing")
    am = sub.add_parser("amode-track", help="track a bone through an A-mode RF recording (TIFF folder, TDMS or CSV)")
    am.add_argument("recording", help="a folder of <unix_time>_<index>.tiff frames, a .tdms file or a .csv export")
    am.add_argument("--brace", required=True, help="brace geometry: .json, a ;-separated holder table, or a LabVIEW .ini (with --geometry)")
    am.add_argument("--geometry", help="for an .ini brace: the JSON or holder table with the transducers' nominal poses")
    am.add_argument("--mesh", required=True, help="bone model (STL, PLY, OBJ), in mm")
    am.add_argument("--init", required=True, help="initial BoneToBrace pose: a text (or .npy) file of one 4x4 matrix")
    am.add_argument("--search", action="store_true", help="refine a rough --init on the first frame by multi-start ICP")
    am.add_argument("--output-dir", default="amode-track", help="where to write poses.csv and BoneToBrace.igs.mha (default ./amode-track)")
    am.add_argument("--sampling-rate", type=float, default=50e6, help="RF sampling rate, Hz (default 50e6)")
    am.add_argument("--speed-of-sound", type=float, default=1590.0, help="m/s (default 1590)")
    am.add_argument("--method", choices=("onset", "peak"), default="onset", help="echo position (default onset)")
    am.add_argument("--envelope", choices=("rectified", "hilbert"), default="rectified")
    am.add_argument("--threshold", type=float, default=6.0, help="least echo confidence (default 6)")
    am.add_argument("--offset", type=float, default=0.0, help="mm added to every depth: the method's calibrated offset (default 0)")
    am.add_argument("--max-speed", type=float, default=100.0, help="speed gate, mm/s (default 100)")
    am.add_argument("--kernel", choices=("l2", "huber", "tukey", "cauchy"), default="tukey", help="ICP's robust kernel (default tukey)")
    am.add_argument("--kernel-scale", type=float, default=2.0, help="mm (default 2)")
    am.add_argument("--samples-per-line", type=int, help="for TDMS files without that property")
    am.add_argument("--frame-rate", type=float, help="for TDMS files without a Time channel, frames/s")
    am.add_argument("--quiet", action="store_true", help="no progress bar")
    tr = sub.add_parser("track", help="track ArUco marker rigs in a camera or a video, printing poses and rates")
    tr.add_argument("--camera", required=True, help="camera calibration (OpenCV FileStorage YAML/JSON)")
    tr.add_argument("--rig", required=True, action="append", help="marker rig JSON (MarkerRig.to_json); repeat for several")
    src = tr.add_mutually_exclusive_group(required=True)
    src.add_argument("--device", type=int, help="camera device index")
    src.add_argument("--video", help="video file to replay")
    tr.add_argument("--record", help="write frames and poses to this PLUS sequence (.mha, .mhd, .nrrd)")
    tr.add_argument("--refine", choices=("none", "subpix", "contour", "apriltag", "edges"), default="edges", help="corner refinement (default edges, echovox's own)")
    tr.add_argument("--frames", type=int, help="stop after this many frames")
    tr.add_argument("--quiet", action="store_true", help="print only the summary")
    args = parser.parse_args(argv)
    handlers = {"info": _info, "reconstruct": _reconstruct, "demo": _demo, "amode-track": _amode_track, "track": _track}
    return handlers[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
