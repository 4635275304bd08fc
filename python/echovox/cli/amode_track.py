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
    serving_host,
    writable_folder,
)


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``amode-track`` to the subcommands."""
    p = add_command(
        sub,
        "amode-track",
        "track a bone through an A-mode RF recording (TIFF folder, TDMS or CSV)",
        "Detect the bone's echo on every transducer of every RF frame, place the echoes through the brace "
        "geometry and track the bone model by ICP frame to frame; write poses.csv and a PLUS sequence of "
        "BoneToBrace (the bone's pose in the brace frame: p_brace = BoneToBrace @ p_bone).",
        "echovox amode-track rf/ --brace brace.json --mesh bone.stl --init-bone-to-brace init_BoneToBrace.txt",
    )
    p.add_argument("recording", help="a folder of <unix_time>_<index>.tiff frames, a .tdms file or a .csv export")
    p.add_argument(
        "--brace",
        required=True,
        help="brace geometry: .json, a ;-separated holder table, or a LabVIEW .ini (with --geometry)",
    )
    p.add_argument("--geometry", help="for an .ini brace: the JSON or holder table with the transducers' nominal poses")
    p.add_argument("--mesh", help="bone model (STL, PLY, OBJ), in mm")
    p.add_argument(
        "--bone",
        action="append",
        metavar="GROUP=MESH",
        default=[],
        help="instead of --mesh, several bones: the brace group GROUP's transducers track the bone MESH (repeat it, "
        "e.g. "
        "--bone tibia=tibia.stl --bone fibula=fibula.stl; the meshes in one frame, all from --init-bone-to-brace); "
        "writes poses_<GROUP>.csv and a <GROUP>ToBrace transform each",
    )
    p.add_argument(
        "--init-bone-to-brace",
        "--init",
        dest="init",
        required=True,
        metavar="FILE",
        help="initial BoneToBrace pose (p_brace = T @ p_bone): a text (or .npy) file of one 4x4 matrix",
    )
    p.add_argument(
        "--search", action="store_true", help="refine a rough initial pose on the first frame by multi-start ICP"
    )
    p.add_argument(
        "--output-dir",
        default="amode-track",
        help="where to write poses.csv and BoneToBrace.igs.mha (default ./amode-track)",
    )
    p.add_argument("--sampling-rate", type=finite_float, default=50e6, help="RF sampling rate, Hz (default 50e6)")
    p.add_argument("--speed-of-sound", type=finite_float, default=1590.0, help="m/s (default 1590)")
    p.add_argument(
        "--method",
        choices=("onset", "peak", "twente"),
        default="onset",
        help="echo position (default onset; twente: the Twente lab's own detection, as its MATLAB toolbox made its "
        "published depths; it uses no --threshold, --relative, --history or --dominance)",
    )
    p.add_argument(
        "--windows",
        metavar="FILE",
        help="the depth windows to use instead of the brace's: the lab's window table (*_windowUS.mat) or a text file "
        "of "
        "one 'lower upper' row (mm) per transducer",
    )
    p.add_argument(
        "--auto-windows",
        nargs="?",
        const=3.0,
        type=finite_float,
        metavar="SECONDS",
        help="find each transducer's bone window from the recording's first SECONDS (default 3) instead of the "
        "brace's or --windows (echovox.amode.find_windows); a line with no bone echo is left out; the windows are "
        "written to windows_found.txt; with --method twente an echo is then valid only at 3 times its line's noise "
        "floor or more (a lost contact)",
    )
    p.add_argument("--envelope", choices=("rectified", "hilbert"), default="rectified")
    p.add_argument("--threshold", type=finite_float, default=6.0, help="least echo confidence (default 6)")
    p.add_argument(
        "--relative",
        type=finite_float,
        default=0.5,
        help="an echo's least confidence as a fraction of the recording's own level over --history frames "
        "(the frame's, or the line's if lower; default 0.5, 0 turns it off)",
    )
    p.add_argument(
        "--history", type=positive_int, default=16, help="frames the recording's level is taken over (default 16)"
    )
    p.add_argument(
        "--dominance",
        type=finite_float,
        default=0.5,
        help="an echo in the window weaker than this fraction of the line's strongest envelope outside it is no echo "
        "(default 0.5, 0 turns it off); on noisy RF, --model-gate 0.5 --threshold 3 --relative 0 --dominance 0 "
        "lets the bone model decide (benches/RESULTS.md)",
    )
    p.add_argument(
        "--offset",
        type=finite_float,
        default=0.0,
        help="mm added to every depth: the method's calibrated offset (default 0)",
    )
    p.add_argument("--max-speed", type=finite_float, default=100.0, help="speed gate, mm/s (default 100)")
    p.add_argument(
        "--model-gate",
        type=finite_float,
        metavar="MM",
        help="an echo counts only within MM of where its beam meets the bone model at the last tracked pose (a beam "
        "that misses the model is dropped): lines that see no bone, or lose contact",
    )
    p.add_argument(
        "--kernel",
        choices=("l2", "huber", "tukey", "cauchy"),
        default="tukey",
        help="ICP's robust kernel (default tukey)",
    )
    p.add_argument("--kernel-scale", type=finite_float, default=2.0, help="mm (default 2)")
    p.add_argument(
        "--max-uncertainty",
        type=finite_float,
        metavar="MM",
        help="add each pose's uncertainty (mm, along its least constrained direction, from the registration's normal "
        "equations and residuals) to poses.csv and flag the poses above MM",
    )
    p.add_argument(
        "--self-calibrate",
        action="store_true",
        help="first refine each holder's pose on the brace (its transducer groups) from this recording and the mesh "
        "(written to brace_refined.json), then track with it; the bone must move in the brace during the recording",
    )
    p.add_argument("--samples-per-line", type=positive_int, help="for TDMS files without that property")
    p.add_argument("--frame-rate", type=finite_float, help="for TDMS files without a Time channel, frames/s")
    p.add_argument(
        "--igtl-port",
        type=int,
        help="stream BoneToBrace over OpenIGTLink from a server on this port as it tracks "
        "(tracked frames only, stamped with the frame's time)",
    )
    p.add_argument(
        "--igtl-host",
        default="127.0.0.1",
        help="the server's interface (default loopback; another needs --allow-remote)",
    )
    p.add_argument("--allow-remote", action="store_true", help="allow an --igtl-host that is not a loopback address")
    p.add_argument(
        "--igtl-wait", type=finite_float, default=0.0, help="seconds to wait for a client before tracking (default 0)"
    )
    p.add_argument(
        "--anatomy-to-bone",
        metavar="FILE",
        help="a 4x4 AnatomyToBone (text): also stream AnatomyToBrace, the bone's anatomical frame",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: "argparse.Namespace") -> int:
    """Tracks the recording and writes the outputs; returns the exit status."""
    from .. import amode
    from ..registration import SurfaceModel

    out = writable_folder(args.output_dir, "--output-dir", make=False)  # outputs first: a bad one fails at once
    recording = Path(args.recording)
    if not recording.exists():
        raise CliError(f"the recording {recording} does not exist")
    input_file(args.brace, "the brace file")
    if args.geometry:
        input_file(args.geometry, "the geometry file")
    if bool(args.mesh) == bool(args.bone):
        raise CliError("give the bone model: --mesh BONE.stl, or --bone GROUP=MESH for each bone")
    bones = {}
    for item in args.bone:
        group, _, mesh = item.partition("=")
        if not group or not mesh:
            raise CliError(f"--bone takes GROUP=MESH (a brace group and its bone's mesh), got {item!r}")
        if group in bones:
            raise CliError(f"--bone names group {group!r} twice")
        bones[group] = input_file(mesh, f"the mesh of {group!r}")
    if args.mesh:
        input_file(args.mesh, "the mesh")
    if bones and (args.search or args.self_calibrate or args.igtl_port is not None or args.model_gate is not None):
        raise CliError(
            "--bone tracks each bone from --init-bone-to-brace as given: it does not combine with --search, "
            "--self-calibrate, --igtl-port or --model-gate yet"
        )
    if args.model_gate is not None and not args.model_gate > 0:
        raise CliError(f"--model-gate must be > 0 mm, got {args.model_gate:g}")
    init = read_pose(args.init)
    brace = amode.read_brace(args.brace, geometry=args.geometry)
    missing = sorted(set(bones) - set(brace.groups))
    if missing:
        raise CliError(f"the brace has no group {missing[0]!r} (--bone); its groups: {sorted(set(brace.groups))}")
    if args.auto_windows is not None and args.windows:
        raise CliError("give --windows (the lab's) or --auto-windows (found from the recording), not both")
    if args.auto_windows is not None and not args.auto_windows > 0:
        raise CliError(
            f"--auto-windows takes the seconds of recording to find the windows from (> 0), got {args.auto_windows:g}"
        )
    if args.windows:
        brace = brace.with_windows(_read_windows(input_file(args.windows, "the windows file"), len(brace)))
    model = SurfaceModel.from_file(args.mesh) if args.mesh else {g: SurfaceModel.from_file(m) for g, m in bones.items()}
    if args.method == "twente":
        given = [
            name
            for name, v, default in (
                ("--threshold", args.threshold, 6.0),
                ("--relative", args.relative, 0.5),
                ("--history", args.history, 16),
                ("--dominance", args.dominance, 0.5),
                ("--envelope", args.envelope, "rectified"),
            )
            if v != default
        ]
        if given:
            raise CliError(f"--method twente uses the lab's own filters and peak rule: {', '.join(given)} do not apply")
    if args.max_uncertainty is not None and not args.max_uncertainty > 0:
        raise CliError(f"--max-uncertainty must be > 0 mm, got {args.max_uncertainty:g}")
    if not 0.0 <= args.relative < 1.0:
        raise CliError(f"--relative must be a fraction in [0, 1), got {args.relative}")
    if not 0.0 <= args.dominance <= 1.0:
        raise CliError(f"--dominance must be a fraction in [0, 1], got {args.dominance:g}")
    anatomy = read_pose(args.anatomy_to_bone) if args.anatomy_to_bone else None
    if anatomy is not None and args.igtl_port is None:
        raise CliError("--anatomy-to-bone is streamed with --igtl-port; give both")
    if args.igtl_wait < 0:
        raise CliError(f"--igtl-wait must be >= 0 seconds, got {args.igtl_wait:g}")
    host = serving_host(args.igtl_host, args.allow_remote, "--igtl-host") if args.igtl_port is not None else None
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)  # every argument checked
    try:
        return _track(args, out, recording, brace, model, init, anatomy, host)
    except BaseException:
        if made and out.is_dir() and not any(out.iterdir()):  # a folder made for outputs that never came
            out.rmdir()
        raise


def _read_windows(path: Path, n: int) -> np.ndarray:
    """(n, 2) windows (mm) from the lab's window table or a text file of rows."""
    from .. import amode

    if path.suffix.lower() == ".mat":
        w = amode.read_window_table(path)
    else:
        try:
            w = np.loadtxt(path, ndmin=2, comments="#", delimiter=None)
        except ValueError as exc:
            raise CliError(f"{path}: not rows of two numbers (lower upper, mm): {exc}") from None
    if w.shape != (n, 2):
        raise CliError(
            f"{path}: {w.shape[0]} windows of {w.shape[1]} values for a brace of {n} transducers; give one 'lower "
            f"upper' row each"
        )
    return w


def _self_calibrate(args, out, recording, brace, model, init, det, read):
    """The brace refined from the recording (a first pass: every frame's valid echoes), written
    to out/brace_refined.json; the first frame's refined pose as the new initial one."""
    from .. import amode
    from .. import transforms as tf
    from ..io.atomic import atomic_path

    if len(set(brace.groups)) < 2:
        raise CliError(
            "--self-calibrate places the brace's holders relative to each other: the brace needs at least two groups "
            f"(its transducers are all in {brace.groups[0]!r})"
        )
    from tqdm import tqdm

    from .._stages import mark
    from ..amode.track_recording import batches

    depths = []
    with tqdm(desc="self-calibration: echoes", unit="frame", disable=args.quiet) as bar:
        for chunk in batches(amode.iter_recording(recording, **read), 256):
            e = det.detect_many(np.stack([c[0] for c in chunk]))
            depths.append(np.where(e.valid, e.depth, np.nan))
            bar.update(len(chunk))
            mark("progress amode-track self-calibration")
    det.reset_statistics()
    if not depths:
        raise CliError(f"{recording}: no frames")
    result = amode.self_calibrate(
        brace, model, np.concatenate(depths), tf.invert(init), kernel=args.kernel, kernel_scale=args.kernel_scale
    )
    with atomic_path(out / "brace_refined.json") as tmp:
        result.brace.to_json(tmp)
    print(
        f"self-calibration: {len(set(brace.groups)) - 1} holders refined against {result.reference!r} in "
        f"{result.iterations} steps; "
        f"residual rms {result.rms_before:.3f} -> {result.rms:.3f} mm; wrote {out / 'brace_refined.json'}",
        flush=True,
    )
    return result.brace, tf.invert(result.points_to_model[0])


def _auto_windows(args, out, recording, brace, read) -> np.ndarray:
    """The bone windows found from the recording's first args.auto_windows seconds, written to
    out/windows_found.txt (NaN rows: lines without bone)."""
    from .. import amode
    from .._stages import mark
    from ..io.atomic import atomic_path

    frames, t0 = [], None
    for frame, t, _ in amode.iter_recording(recording, **read):
        t0 = t if t0 is None else t0
        if frames and t - t0 > args.auto_windows:
            break
        frames.append(frame)
        mark("progress amode-track auto-windows")
    if not frames:
        raise CliError(f"{recording}: no frames")
    if frames[0].shape[0] != len(brace):
        raise CliError(f"{recording}: frames of {frames[0].shape[0]} lines for a brace of {len(brace)} transducers")
    try:
        found = amode.find_windows(np.stack(frames), args.sampling_rate, args.speed_of_sound)
    except ValueError as exc:
        raise CliError(f"--auto-windows: {exc}") from None
    ids = brace.ids
    if not found.found.any():
        raise CliError(
            f"--auto-windows: no transducer's line holds a bone echo in the first {len(frames)} frames: check the "
            "brace's contact (gel) and --sampling-rate, or give the windows with --windows"
        )
    with atomic_path(out / "windows_found.txt") as tmp:
        np.savetxt(
            tmp,
            np.column_stack([ids, found.windows, found.depth, found.level, found.floor]),
            fmt=["%d", "%.4f", "%.4f", "%.4f", "%.1f", "%.6g"],
            header="transducer lower_mm upper_mm echo_depth_mm level_over_noise noise_floor (nan: no bone echo on "
            "the line)",
        )
    none = ids[~found.found]
    print(
        f"automatic windows from {len(frames)} frames: bone on {int(found.found.sum())} of {len(brace)} transducers"
        + (f"; none on {', '.join(str(i) for i in none)} (left out)" if len(none) else "")
        + f"; wrote {out / 'windows_found.txt'}",
        flush=True,
    )
    return found


def _track(args, out, recording, brace, model, init, anatomy, host) -> int:
    from .. import amode
    from ..registration import STATUSES

    read = {
        k: v for k, v in (("samples_per_line", args.samples_per_line), ("frame_rate", args.frame_rate)) if v is not None
    }
    found = _auto_windows(args, out, recording, brace, read) if args.auto_windows is not None else None
    windows = brace.windows if found is None else found.windows
    if args.method == "twente":
        det = amode.EchoDetector(
            args.sampling_rate,
            args.speed_of_sound,
            method="twente",
            windows=windows,
            offset=args.offset,
            noise_floor=None if found is None else found.floor,
        )
    else:
        det = amode.EchoDetector(
            args.sampling_rate,
            args.speed_of_sound,
            method=args.method,
            windows=windows,
            envelope=args.envelope,
            threshold=args.threshold,
            offset=args.offset,
            relative=args.relative,
            history=args.history,
            dominance=args.dominance,
        )
    if args.self_calibrate:
        brace, init = _self_calibrate(args, out, recording, brace, model, init, det, read)
    csv_path, seq_path = out / "poses.csv", out / "BoneToBrace.igs.mha"
    server, streamed = None, [0]
    if args.igtl_port is not None:
        from ..stream import IgtlServer

        # poses come a chunk (256 frames) at a time: room for several chunks per client before a
        # slow one loses the oldest (a TRANSFORM is 106 bytes)
        server = IgtlServer(host=host, port=args.igtl_port, allow_remote=args.allow_remote, send_depth=8192)
        print(
            f"streaming BoneToBrace{' and AnatomyToBrace' if anatomy is not None else ''} on "
            f"{args.igtl_host}:{server.port}",
            flush=True,
        )
        if args.igtl_wait > 0 and not server.wait_for_clients(1, args.igtl_wait):
            print(f"no OpenIGTLink client within {args.igtl_wait:g} s; tracking anyway", flush=True)

    def stream(times, poses, statuses):
        for t, m, s in zip(times, poses, statuses):
            if s in ("tracked", "speed_limited"):
                stamp = float(t) if np.isfinite(t) and 0 <= t < 2.0**32 else None
                server.send_transform("BoneToBrace", m, timestamp=stamp)
                if anatomy is not None:
                    server.send_transform("AnatomyToBrace", m @ anatomy, timestamp=stamp)
                streamed[0] += 1

    try:
        summary = amode.track_recording(
            recording,
            brace,
            model,
            init,
            det,
            out_csv=csv_path,
            out_sequence=seq_path,
            search=args.search,
            progress=not args.quiet,
            on_chunk=stream if server is not None else None,
            gate=args.model_gate,
            tracker_options=dict(
                max_speed=args.max_speed,
                kernel=args.kernel,
                kernel_scale=args.kernel_scale,
                max_uncertainty=args.max_uncertainty,
            ),
            **read,
        )
        if server is not None:
            server.flush(10.0)
            peers = server.stats()["peers"]
            dropped = sum(p["dropped"] for p in peers.values())
            print(
                f"streamed {streamed[0]} poses to {len(peers)} client(s)"
                + (f", {dropped} messages dropped for slow clients" if dropped else "")
            )
    finally:
        if server is not None:
            server.close()
    print(
        f"{summary['frames']} frames ({summary['dropped']} dropped in the recording): {summary['rate']:,.0f} frames/s "
        f"in the pipeline, "
        f"{summary['wall_rate']:,.0f} with reading and writing the files"
    )
    groups = np.array(brace.groups)
    for name, s in summary["bones"].items() if "bones" in summary else [(None, summary)]:
        counts = ", ".join(f"{s['statuses'].get(k, 0)} {k}" for k in STATUSES if s["statuses"].get(k))
        n = len(brace) if name is None else int((groups == name).sum())
        who = "" if name is None else name + ": "
        if not np.isfinite(s["rms_median"]):  # no frame tracked: no residual to report
            print(
                f"{who}no frame tracked ({counts}; median {s['valid_echoes']:.0f} valid echoes of {n} per frame): "
                "check the windows (--windows, --auto-windows), the brace's geometry and the initial pose "
                "(--init-bone-to-brace, or --search)"
            )
            continue
        print(
            f"{who}median {s['valid_echoes']:.0f} valid echoes of {n} per frame, median rms {s['rms_median']:.3f} mm; "
            f"{counts}"
        )
        if args.max_uncertainty is not None:
            print(
                f"{'' if name is None else name + ': '}pose uncertainty: median {s['uncertainty_median']:.3f} mm; "
                f"{s['uncertain']} poses above {args.max_uncertainty:g} mm"
            )
    written = ", ".join(summary["csv"].values()) if "csv" in summary else str(csv_path)
    print(f"wrote {written} and {seq_path}")
    return 0
