"""`echovox track --record` at 1280x720 colour: does tracking plus recording keep up with a
30 frames/s camera? Renders a dodecahedron probe moving through a distorting webcam (colour,
blur, sensor noise) into an MJPG video (what a 1280x720 USB webcam sends; decoding it costs
3 ms a frame where a lossless FFV1 video costs 50), replays it through the command as a user
would and reports the tracking rate, the background writer's rate and the overall rate.

    python benches/record_rate.py [--frames 150] [--out benches/record_rate.txt]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> int:
    import cv2

    import echovox as ev
    from echovox.demo.tracking import freehand

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=150)
    args = p.parse_args()
    d = Path(tempfile.mkdtemp(prefix="echovox-record-"))
    camera = ev.tracking.Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], [-0.1, 0.02, 0.0, 0.0, 0.0], (1280, 720))
    camera.write(d / "camera.yml")
    rig = ev.tracking.MarkerRig.dodecahedron(40.0, 25.0)
    rig.to_json(d / "rig.json")
    writer = cv2.VideoWriter(str(d / "probe.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, camera.size, isColor=True)
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:720, 0:1280]
    backdrop = (90 + 40 * np.sin(x / 70.0) * np.cos(y / 55.0)).astype(np.float32)  # a textured scene behind the probe
    for i, m in enumerate(freehand(args.frames)):
        grey = ev.tracking.render_rig(camera, rig, m, blur=1.0, noise=0.0, seed=i).astype(np.float32)
        scene = np.where(grey > 5, grey, backdrop)
        colour = np.stack([scene * 0.9, scene, scene * 1.1], axis=-1) + rng.normal(0, 3.0, (720, 1280, 3))
        writer.write(np.clip(colour, 0, 255).astype(np.uint8))
    writer.release()
    start = time.perf_counter()
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "echovox",
            "track",
            "--camera",
            str(d / "camera.yml"),
            "--rig",
            str(d / "rig.json"),
            "--video",
            str(d / "probe.avi"),
            "--record",
            str(d / "probe.igs.mha"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    wall = time.perf_counter() - start
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return 1
    seq = ev.io.read_sequence(d / "probe.igs.mha")
    assert seq.images.shape == (args.frames, 720, 1280, 3)
    video = cv2.VideoCapture(str(d / "probe.avi"))
    for i in range(args.frames):  # the recording holds the decoded frames exactly, BGR stored as RGB
        ok, frame = video.read()
        assert ok and np.array_equal(seq.images[i], frame[..., ::-1]), f"frame {i} differs"
    video.release()
    size = (d / "probe.igs.mha").stat().st_size
    overall = float(re.search(r"\(([\d.]+) frames/s overall\)", r.stdout).group(1))
    tracking = float(re.search(r"tracking ([\d.]+) frames/s", r.stdout).group(1))
    writing = float(re.search(r"written at ([\d.]+) frames/s", r.stdout).group(1))
    print(
        f"{args.frames} colour frames of 1280 x 720: overall {overall:.0f} frames/s in the command "
        f"({args.frames / wall:.0f} with start-up and finishing), tracking {tracking:.0f} frames/s, background writer "
        f"{writing:.0f} frames/s; recording {size / 2**20:.0f} MiB ({100 * size / seq.images.nbytes:.0f}% of the raw "
        f"pixels), "
        f"read back bit for bit as {seq.images.shape}"
    )
    print(r.stdout.strip().splitlines()[-2])
    print(r.stdout.strip().splitlines()[-1])
    return 0


if __name__ == "__main__":
    sys.exit(main())
