"""``echovox live``: the live freehand loop (camera tracking, ultrasound frames, reconstruction,
streaming to Slicer, recording)."""

from __future__ import annotations

import argparse
import signal

import numpy as np

from ._common import CliError, add_command, finite_float, input_file, output_file, read_pose, serving_host, numbers

RECORD_SUFFIXES = (".mha", ".mhd", ".nrrd")


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``live`` to the subcommands."""
    p = add_command(
        sub,
        "live",
        "the live freehand loop: track the probe, reconstruct, stream to Slicer, record",
        "Track the probe's ArUco rig in camera frames, smooth its pose, resample it at each ultrasound frame's "
        "time, map the frame through the calibration and insert it into the volume; stream ProbeToReference, "
        "the live image and volume snapshots over OpenIGTLink (to 3D Slicer) and record every inserted frame. "
        "Ultrasound frames come from an OpenIGTLink server (a PLUS Server) or a video capture device. Each stage "
        "runs in its own thread with a bounded queue; the per-stage latency report is printed at the end and on "
        "SIGUSR1.",
        "echovox live --camera cam.yml --rig probe.json --image-to-probe ImageToProbe.txt --device 0 "
        "--us-port 18944 --spacing 0.5 --volume-origin -60 -60 200 --volume-size 120 120 120 --port 18945",
    )
    p.add_argument("--camera", required=True, help="camera calibration (OpenCV FileStorage YAML/JSON)")
    p.add_argument(
        "--rig", required=True, action="append", help="marker rig JSON; the first is the probe's unless --probe"
    )
    p.add_argument("--probe", help="the probe's rig name (default the first rig)")
    p.add_argument("--reference", help="a rig whose frame is the reference (default the camera)")
    p.add_argument(
        "--image-to-probe", required=True, help="the probe calibration, a 4x4 ImageToProbe (pixels to mm) in text"
    )
    cam = p.add_mutually_exclusive_group(required=True)
    cam.add_argument("--device", type=int, help="camera device index")
    cam.add_argument("--video", help="a camera video file, replayed at its frame rate as if live")
    us = p.add_mutually_exclusive_group(required=True)
    us.add_argument("--us-port", type=int, help="port of the OpenIGTLink server sending the ultrasound IMAGEs")
    us.add_argument("--us-device", type=int, help="a video capture device giving the ultrasound frames")
    p.add_argument("--us-host", default="127.0.0.1", help="the ultrasound server's address (default loopback)")
    p.add_argument("--us-image-name", default="Image", help="the ultrasound images' device name (default Image)")
    p.add_argument(
        "--us-time-offset",
        type=finite_float,
        default=0.0,
        help="seconds added to the ultrasound frames' times (clock alignment)",
    )
    p.add_argument("--spacing", type=finite_float, required=True, help="voxel size, mm")
    p.add_argument(
        "--volume-origin",
        nargs="+",
        required=True,
        metavar="X,Y,Z",
        help="the volume's corner x,y,z, mm, reference frame",
    )
    p.add_argument(
        "--volume-size",
        nargs="+",
        required=True,
        metavar="X,Y,Z",
        help="the volume's extent x,y,z, mm",
    )
    p.add_argument("--port", type=int, default=18944, help="port Slicer connects to (default 18944); -1: no streaming")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on for Slicer (default loopback)")
    p.add_argument("--allow-remote", action="store_true", help="allow a --host that is not a loopback address")
    p.add_argument(
        "--snapshot-every", type=finite_float, default=2.0, help="seconds between volume snapshots sent (default 2)"
    )
    p.add_argument("--record", help="record the inserted frames and poses to this PLUS sequence")
    p.add_argument(
        "--record-camera", help="record every camera frame with the rigs' poses (<Rig>ToCamera) to this PLUS sequence"
    )
    p.add_argument("--volume-out", help="write the volume here at the end (.nrrd, .mha)")
    p.add_argument("--duration", type=finite_float, help="stop after this many seconds")
    p.add_argument(
        "--queue-depth",
        type=int,
        default=8,
        help="frames a stage may fall behind before the oldest is dropped (default 8)",
    )


def _shifted(frames, offset: float):
    for image, t in frames:
        yield image, t + offset


def run(args: "argparse.Namespace") -> int:
    """Runs the live loop until the sources end, ``--duration`` or Ctrl-C; returns the exit status."""
    from .. import io
    from ..stream import CameraSource, IgtlClient, IgtlServer, Recorder
    from ..stream.live import LivePipeline, igtl_frames, paced, rig_pose_name
    from ..tracking import ArucoTracker, Camera, MarkerRig
    from ..volume import VolumeReconstructor

    args.volume_origin = numbers(args.volume_origin, 3, "--volume-origin", "x,y,z in mm")
    args.volume_size = numbers(args.volume_size, 3, "--volume-size", "x,y,z in mm")
    host = serving_host(args.host, args.allow_remote) if args.port != -1 else None
    record = output_file(args.record, "--record", RECORD_SUFFIXES) if args.record else None
    record_camera = output_file(args.record_camera, "--record-camera", RECORD_SUFFIXES) if args.record_camera else None
    volume_out = output_file(args.volume_out, "--volume-out", (".nrrd", ".mha", ".mhd")) if args.volume_out else None
    cam = Camera.read(input_file(args.camera, "the camera file"))
    rigs = [MarkerRig.from_json(input_file(r, "the rig file")) for r in args.rig]
    probe = args.probe or rigs[0].name
    image_to_probe = read_pose(args.image_to_probe)
    if not args.spacing > 0 or any(s <= 0 for s in args.volume_size) or args.snapshot_every <= 0:
        raise CliError("--spacing, --volume-size and --snapshot-every must be positive")
    dims = np.ceil(np.asarray(args.volume_size) / args.spacing).astype(int) + 1
    if np.prod(dims) > 2e9:
        raise CliError(f"a volume of {dims[0]} x {dims[1]} x {dims[2]} voxels is too large; use larger --spacing")
    if args.video is not None:
        input_file(args.video, "the video")
    rec = VolumeReconstructor(
        args.spacing, origin=args.volume_origin, dimensions=dims, interpolation="nearest", compounding="mean"
    )
    server = IgtlServer(host=host, port=args.port, allow_remote=args.allow_remote) if args.port != -1 else None
    client = camera = ultrasound = None
    recorder = camera_recorder = None
    try:
        if args.us_port is not None:
            client = IgtlClient(host=args.us_host, port=args.us_port)
            ultrasound = igtl_frames(client, args.us_image_name)
        else:
            ultrasound = CameraSource(args.us_device)
        if record is not None:
            recorder = Recorder(record, ["ProbeToReference", "ImageToReference"])
        if record_camera is not None:
            camera_recorder = Recorder(record_camera, [rig_pose_name(r.name) for r in rigs])
        pipe = LivePipeline(
            ArucoTracker(cam, rigs),
            probe,
            image_to_probe,
            rec,
            reference=args.reference,
            server=server,
            recorder=recorder,
            camera_recorder=camera_recorder,
            snapshot_every=args.snapshot_every,
            queue_depth=args.queue_depth,
        )
        camera = CameraSource(args.device if args.video is None else args.video)
        frames = paced(camera) if args.video is not None else camera
        if server is not None:
            print(f"live: streaming to Slicer on {args.host}:{server.port}", flush=True)
        if hasattr(signal, "SIGUSR1"):
            signal.signal(signal.SIGUSR1, lambda *_: print(pipe.status().text(), flush=True))
        report = pipe.run(frames, _shifted(ultrasound, args.us_time_offset), duration=args.duration)
    finally:
        for source in (camera, ultrasound):
            if hasattr(source, "close") and not hasattr(source, "send"):  # a CameraSource, not a generator
                source.close()
        for r in (recorder, camera_recorder):
            if r is not None:
                r.close()
        if client is not None:
            client.close()
        if server is not None:
            server.close()
    print(report.text())
    if volume_out is not None and rec.frames_inserted:
        io.write_volume(volume_out, rec.volume(accumulation=False))
        print(f"wrote {volume_out}")
    if report.interrupted is not None:
        raise report.interrupted
    if report.errors:
        raise CliError("; ".join(f"{k}: {v}" for k, v in report.errors.items()), status=1)
    return 0
