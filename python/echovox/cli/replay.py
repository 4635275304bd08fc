"""``echovox replay``: stream a recorded PLUS sequence over OpenIGTLink as PLUS Server does."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ._common import CliError, add_command, finite_float, input_file, serving_host


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``replay`` to the subcommands."""
    p = add_command(
        sub,
        "replay",
        "stream a recorded PLUS sequence over OpenIGTLink (as PLUS Server does)",
        "Serve a tracked sequence over OpenIGTLink so that 3D Slicer (or any client) sees it as from PLUS "
        "Server: for each frame every valid transform as a TRANSFORM named as in the file (ProbeToTracker, ...) "
        "and the image as an IMAGE whose matrix is ImageToReference (or the chain asked for), stamped with the "
        "frame's timestamp, paced as recorded (or at a fixed rate). Waits for the first client before starting.",
        "echovox replay SpinePhantomFreehand.igs.mha --config-file "
        "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml --realtime --port 18944",
    )
    p.add_argument("sequence", help="PLUS sequence (.mha / .mhd / .nrrd)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", action="store_true", help="pace frames by their timestamps (the default)")
    pace.add_argument("--rate", type=finite_float, help="frames per second instead of the recorded pace")
    p.add_argument("--port", type=int, default=18944, help="port to listen on (default 18944, Slicer's)")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default loopback)")
    p.add_argument("--allow-remote", action="store_true", help="allow a --host that is not a loopback address")
    p.add_argument(
        "--config-file",
        metavar="CONFIG",
        help="a PLUS device-set configuration whose CoordinateDefinitions (ImageToProbe, ...) join the file's "
        "transforms, as PLUS Server's replay uses them",
    )
    p.add_argument("--image-name", default="Image", help="device name of the images (default Image)")
    p.add_argument(
        "--image-to",
        default="Reference",
        metavar="FRAME",
        help="the images' matrix is ImageTo<FRAME> resolved through the file's transforms (default Reference); "
        "'none' sends the image's own axes",
    )
    p.add_argument("--wait", type=finite_float, default=60.0, help="seconds to wait for the first client (default 60)")
    p.add_argument("--clients", type=int, default=1, help="clients to wait for before starting (default 1)")


def _image_poses(seq, path, frame: str, fixed: dict):
    from ..repository import TransformRepository

    if frame.lower() == "none":
        return np.broadcast_to(np.eye(4), (len(seq), 4, 4)), np.ones(len(seq), bool)
    repo = TransformRepository()
    repo.set_from_sequence(seq)
    for name, m in fixed.items():  # the configuration's CoordinateDefinitions
        if name not in seq.transforms:
            repo.set(name, m)
    if "ImageToProbeTransform" in seq.fields and "ImageToProbe" not in seq.transforms and "ImageToProbe" not in fixed:
        try:
            repo.set("ImageToProbe", np.array(seq.fields["ImageToProbeTransform"].split(), float).reshape(4, 4))
        except ValueError:
            raise CliError(f"{path}: the ImageToProbeTransform field is not 16 numbers") from None
    name = f"ImageTo{frame}"
    if not repo.has(name):
        known = list(seq.transforms) + [n for n in fixed if n not in seq.transforms]
        hint = "" if fixed else "; give the PLUS configuration with --config-file (its ImageToProbe),"
        raise CliError(
            f"{path}: cannot resolve {name} from its transforms ({', '.join(known) or 'none'}){hint} "
            "or --image-to FRAME or --image-to none"
        )
    poses, valid = repo.get(name)
    if np.ndim(valid) == 0:
        poses, valid = np.broadcast_to(poses, (len(seq), 4, 4)), np.full(len(seq), bool(valid))
    return poses, valid


def run(args: "argparse.Namespace") -> int:
    """Streams the sequence to the connected clients; returns the exit status."""
    from .. import io
    from ..stream import IgtlServer

    path = input_file(args.sequence, "the sequence")
    if args.rate is not None and not args.rate > 0:
        raise CliError(f"--rate must be > 0 frames per second, got {args.rate:g}")
    if args.clients < 1 or args.wait < 0:
        raise CliError(f"--clients must be >= 1 and --wait >= 0, got {args.clients} and {args.wait:g}")
    fixed = (
        io.read_plus_config(input_file(args.config_file, "the configuration")).transforms if args.config_file else {}
    )
    seq = io.read_sequence(path)
    if len(seq) == 0:
        raise CliError(f"{path} holds no frames")
    images = not seq.tracking_only
    if images and seq.images.dtype not in (
        np.uint8,
        np.int8,
        np.uint16,
        np.int16,
        np.uint32,
        np.int32,
        np.float32,
        np.float64,
    ):
        raise CliError(f"{path}: {seq.images.dtype} pixels cannot go in an OpenIGTLink IMAGE")
    long = [n for n in list(seq.transforms) + [args.image_name] if len(n.encode()) > 20 or not n.isascii()]
    if long:
        raise CliError(f"OpenIGTLink device names are at most 20 ASCII characters; {', '.join(long)} are not")
    poses, pose_valid = _image_poses(seq, path, args.image_to, fixed) if images else (None, None)
    ts = seq.timestamps
    stamps = np.where(np.isfinite(ts) & (ts >= 0) & (ts < 2.0**32), ts, 0.0)
    if args.rate is None:
        finite = np.isfinite(ts)
        if finite.sum() >= 2:
            due = np.where(finite, ts - ts[finite][0], np.nan)
            due = np.fmax.accumulate(np.nan_to_num(due, nan=-np.inf))
        else:
            due = np.arange(len(seq)) / 30.0
    else:
        due = np.arange(len(seq)) / args.rate
    server = IgtlServer(host=serving_host(args.host, args.allow_remote), port=args.port, allow_remote=args.allow_remote)
    try:
        print(
            f"replay: serving {path.name} ({len(seq)} frames) on {args.host}:{server.port}; waiting for "
            f"{args.clients} client(s)",
            flush=True,
        )
        if not server.wait_for_clients(args.clients, args.wait):
            raise CliError(f"no client connected to port {server.port} within {args.wait:g} s", status=1)
        start = time.monotonic()
        sent = skipped = 0
        for i in range(len(seq)):
            wait = start + due[i] - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if not server.clients:
                raise CliError(f"every client left after {sent} frames", status=1)
            for name, traj in seq.transforms.items():
                if seq.transform_valid[name][i]:
                    server.send_transform(name, traj[i], timestamp=stamps[i])
            if images:
                if pose_valid[i] and seq.image_valid[i]:
                    server.send_image(args.image_name, seq.images[i], image_to_reference=poses[i], timestamp=stamps[i])
                    sent += 1
                else:
                    skipped += 1
            else:
                sent += 1
        server.flush(30.0)
        elapsed = time.monotonic() - start
        stats = server.stats()["peers"]
        dropped = sum(p["dropped"] for p in stats.values())
        what = "frames" if images else "tracking frames"
        print(
            f"replay: sent {sent} {what} to {len(stats)} client(s) in {elapsed:.2f} s ({sent / max(elapsed, 1e-9):.1f} "
            f"frames/s)"
            + (f"; {skipped} frames without a valid image or ImageTo{args.image_to} not sent" if skipped else "")
            + (f"; {dropped} messages dropped for slow clients" if dropped else "")
        )
    finally:
        server.close()
    return 0
