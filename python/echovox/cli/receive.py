"""``echovox receive``: record what an OpenIGTLink server (PLUS Server) sends into a PLUS
sequence."""

from __future__ import annotations

import argparse
import time

import numpy as np

from ._common import CliError, add_command, finite_float, output_file, positive_int

SUFFIXES = (".mha", ".mhd", ".nrrd")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``receive`` to the subcommands."""
    p = add_command(
        sub,
        "receive",
        "record what an OpenIGTLink server (PLUS Server) sends into a PLUS sequence",
        "Connect to an OpenIGTLink server and record each IMAGE, with the latest TRANSFORM of every device "
        "received before it and the image's own matrix as ImageToReference, into a PLUS sequence (written by "
        "the crash-safe recorder as frames come). Stops after --frames or --duration, when the server goes "
        "away, or when nothing arrives for --idle seconds.",
        "echovox receive --port 18944 --record session.igs.mha --duration 60",
    )
    p.add_argument("--record", required=True, help="the PLUS sequence to write (.mha, .mhd, .nrrd)")
    p.add_argument("--port", type=int, default=18944, help="the server's port (default 18944)")
    p.add_argument("--host", default="127.0.0.1", help="the server's address (default loopback)")
    p.add_argument("--image-name", help="record only the images of this device (default: any)")
    p.add_argument(
        "--image-to",
        default="ImageToReference",
        metavar="NAME",
        help="the transform name the images' matrices are recorded under (default ImageToReference)",
    )
    p.add_argument("--frames", type=positive_int, help="stop after this many images")
    p.add_argument("--duration", type=finite_float, help="stop after this many seconds")
    p.add_argument(
        "--idle", type=finite_float, default=5.0, help="stop when nothing arrives for this many seconds (default 5)"
    )
    p.add_argument(
        "--connect-timeout", type=finite_float, default=10.0, help="seconds to keep trying to connect (default 10)"
    )


def _connect(args):
    from ..stream import IgtlClient

    deadline = time.monotonic() + args.connect_timeout
    while True:
        try:
            return IgtlClient(host=args.host, port=args.port, connect_timeout=min(1.0, max(args.connect_timeout, 0.05)))
        except ConnectionError as exc:
            if time.monotonic() >= deadline:
                raise CliError(str(exc), status=1) from None
            time.sleep(0.1)


def run(args: "argparse.Namespace") -> int:
    """Records until a stop condition; returns the exit status."""
    from ..stream import Recorder

    out = output_file(args.record, "the recording", SUFFIXES)
    for name, value in (
        ("--duration", args.duration),
        ("--idle", args.idle),
        ("--connect-timeout", args.connect_timeout),
    ):
        if value is not None and not value > 0:
            raise CliError(f"{name} must be > 0 seconds, got {value:g}")
    client = _connect(args)
    latest: dict[str, np.ndarray] = {}
    recorder = None
    frames = 0
    ignored: set[str] = set()
    start = last = time.monotonic()
    why = "the server closed the connection"
    try:
        while True:
            now = time.monotonic()
            if args.frames is not None and frames >= args.frames:
                why = f"{frames} frames recorded"
                break
            if args.duration is not None and now - start >= args.duration:
                why = f"{args.duration:g} s passed"
                break
            if now - last >= args.idle:
                why = f"nothing arrived for {args.idle:g} s"
                break
            m = client.receive(timeout=0.1)
            if m is None:
                if not client.connected:
                    why = f"the server closed the connection ({client.reason})"
                    break
                continue
            last = time.monotonic()
            if m.type == "TRANSFORM":
                if recorder is not None and m.name not in recorder.names and m.name not in ignored:
                    ignored.add(m.name)
                    print(f"receive: {m.name} first arrived after the recording began; not recorded", flush=True)
                latest[m.name] = m.matrix
            elif m.type == "IMAGE" and (args.image_name is None or m.name == args.image_name):
                if m.image.ndim != 2 or m.image.dtype not in (np.uint8, np.uint16):
                    raise CliError(
                        f"{m.name}: a {m.image.dtype} image of shape {m.image.shape} cannot be recorded "
                        "(PLUS sequences here hold 2-D uint8 or uint16 frames)",
                        status=1,
                    )
                if recorder is None:
                    names = sorted(set(latest) - {args.image_to}) + [args.image_to]
                    recorder = Recorder(out, names)
                poses = {n: latest.get(n) for n in recorder.names if n != args.image_to}
                poses[args.image_to] = m.matrix
                recorder.write(m.timestamp, poses, m.image)
                frames += 1
    finally:
        client.close()
        if recorder is not None:
            recorder.close()
    elapsed = time.monotonic() - start
    if recorder is None:
        raise CliError(f"no image arrived ({why}); nothing recorded", status=1)
    print(
        f"receive: recorded {frames} frames with {', '.join(recorder.names)} to {out} in {elapsed:.2f} s; stopped: "
        f"{why}"
    )
    return 0
