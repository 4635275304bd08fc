"""The live pipeline's per-stage latency on replayed data: a rendered 640 x 480 camera video of
the probe's ArUco dodecahedron at 30 frames/s and 820 x 616 uint8 ultrasound frames at 20
frames/s from an OpenIGTLink server (as PLUS Server would send them), both paced in real time;
the pipeline streams to a Slicer-like client and records. Latency from each frame's arrival to
its pose, to its insertion into the volume and to its sending.

    python benches/live.py [--seconds 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import echovox as ev  # noqa: E402
from compare import cpu_features  # noqa: E402
from echovox import transforms as tf  # noqa: E402
from echovox.stream.live import LivePipeline, igtl_frames, paced  # noqa: E402
from echovox.tracking import ArucoTracker, Camera, MarkerRig, render_rig  # noqa: E402

RATE, US_RATE = 30.0, 20.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    args = ap.parse_args()
    camera = Camera([[700.0, 0, 319.5], [0, 700, 239.5], [0, 0, 1]], [0, 0, 0, 0, 0], (640, 480))
    rig = MarkerRig.dodecahedron(40.0, 25.0)
    n = int(args.seconds * RATE)
    t = np.arange(n) / RATE
    truth = tf.from_rotvec(
        np.column_stack([0.3 * np.sin(0.8 * t), 0.2 * np.sin(1.1 * t), 0.1 * np.sin(0.6 * t)]),
        np.column_stack([30 * np.sin(0.9 * t), 15 * np.sin(1.3 * t), 320 + 10 * np.sin(0.7 * t)]),
    )
    video = [(render_rig(camera, rig, truth[i], seed=i), t[i]) for i in range(n)]
    rng = np.random.default_rng(1)
    us = [((rng.random((616, 820)) * 200).astype(np.uint8), float(s)) for s in np.arange(0.1, t[-3], 1 / US_RATE)]
    image_to_probe = tf.from_rotvec([0, 0, 0], [-41.0, 40.0, 0.0]) @ np.diag([0.1, 0.1, 0.1, 1.0])
    rec = ev.VolumeReconstructor(0.5, interpolation="nearest", compounding="mean")
    rec.fit_grid(truth @ image_to_probe, (820, 616))
    plus, out = ev.stream.IgtlServer(port=0), ev.stream.IgtlServer(port=0)
    source, slicer = ev.stream.IgtlClient(port=plus.port), ev.stream.IgtlClient(port=out.port, queue_depth=10_000)
    plus.wait_for_clients(1, 5)
    out.wait_for_clients(1, 5)
    with tempfile.TemporaryDirectory() as tmp:
        recorder = ev.stream.Recorder(Path(tmp) / "live.igs.mha", ["ProbeToReference", "ImageToReference"])
        pipe = LivePipeline(
            ArucoTracker(camera, [rig]),
            rig.name,
            image_to_probe,
            rec,
            server=out,
            recorder=recorder,
            snapshot_every=1.0,
        )
        start = time.monotonic() + 0.3

        def feed():
            for image, s in paced(us, start):
                plus.send_image("Image", image, timestamp=s)
            plus.flush(5)
            time.sleep(0.3)
            plus.close()

        feeder = threading.Thread(target=feed)
        feeder.start()
        report = pipe.run(paced(video, start), igtl_frames(source, "Image", idle=2.0))
        feeder.join()
        recorder.close()
    slicer.close()
    source.close()
    out.close()
    print(
        f"CPU: {cpu_features()}; {n} camera frames (640 x 480) at {RATE:g}/s, {len(us)} ultrasound frames (820 x 616) "
        f"at {US_RATE:g}/s; "
        f"volume {' x '.join(map(str, rec.dimensions))} at 0.5 mm"
    )
    print(report.text())


if __name__ == "__main__":
    main()
