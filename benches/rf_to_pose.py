"""RF to bone pose three ways on one recording (issue 30): `Pipeline.process` called from Python
frame by frame, `Pipeline.process_many` over the whole recording, and `echovox amode-track` on
its files in a process of its own (its own two rates: the pipeline's, and with reading the TIFF
frames and writing poses.csv and the sequence; and the command's whole run from its start, the
interpreter's and the imports' included). The recording is the A-mode demo's: 26 transducers on
the sample bone swinging at 100 frames/s, 1500 int16 samples a line, 20 dB SNR. Each way runs
in turns with the others, medians of the runs.

    python benches/rf_to_pose.py [--frames 2000] [--runs 3]
"""

from __future__ import annotations

import argparse
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import echovox as ev
from echovox import amode
from echovox import transforms as tf
from echovox.demo.amode import run_amode_demo


def pipeline(folder: Path, offset: float) -> tuple:
    """The command's pipeline (its defaults: the Tukey kernel at 2 mm) and the recording's frames."""
    brace = amode.Brace.from_json(folder / "brace.json")
    model = ev.SurfaceModel.from_file(folder / "bone.stl")
    det = amode.EchoDetector(50e6, windows=brace.windows, offset=offset)
    init = tf.invert(np.loadtxt(folder / "init_BoneToBrace.txt"))
    frames, times = [], []
    for frame, t, _ in amode.iter_recording(folder / "rf"):
        frames.append(frame)
        times.append(t)
    frames, times = np.stack(frames), np.array(times)
    return (lambda: amode.Pipeline(brace, det, ev.BoneTracker(model, init, kernel="tukey", kernel_scale=2.0))), frames, times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        demo = run_amode_demo(tmp, frames=a.frames, quiet=True)
        folder = Path(tmp) / "amode"
        make, frames, times = pipeline(folder, demo["offset_mm"])
        words = shlex.split(demo["command"])
        command = [sys.executable, "-m", "echovox"] + words[1:] + ["--quiet"]
        rates = {"frame by frame": [], "batched": [], "command, pipeline": [], "command, with its files": [], "command, whole run": []}
        for _ in range(a.runs):
            p = make()
            t0 = time.perf_counter()
            for f, t in zip(frames, times):
                p.process(f, t)
            rates["frame by frame"].append(len(frames) / (time.perf_counter() - t0))
            p = make()
            t0 = time.perf_counter()
            p.process_many(frames, times)
            rates["batched"].append(len(frames) / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
            whole = time.perf_counter() - t0
            m = re.search(r"(\d+) frames \(.*?\): ([\d,]+) frames/s in the pipeline, ([\d,]+) with reading and writing the files", out)
            assert m and int(m.group(1)) == len(frames), out
            rates["command, pipeline"].append(float(m.group(2).replace(",", "")))
            rates["command, with its files"].append(float(m.group(3).replace(",", "")))
            rates["command, whole run"].append(len(frames) / whole)
    print(f"RF to pose, {len(frames)} frames of {frames.shape[1]} x {frames.shape[2]} int16 (median of {a.runs}; range), "
          f"engine level {ev.simd_level()}:")
    for name, r in rates.items():
        print(f"  {name}: {statistics.median(r):,.0f} frames/s ({min(r):,.0f}-{max(r):,.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
