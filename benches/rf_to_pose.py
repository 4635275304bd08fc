"""RF to bone pose three ways on one recording (issue 30): `Pipeline.process` called from Python
frame by frame and `Pipeline.process_many` over the whole recording (each from a fresh model,
whose band is built in the background as the points ask for it, and with the band built
beforehand), and `echovox amode-track` on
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
    """A maker of the command's pipeline (its defaults: the Tukey kernel at 2 mm) on a given
    model, a model with its band built, and the recording's frames."""
    brace = amode.Brace.from_json(folder / "brace.json")
    built = ev.SurfaceModel.from_file(folder / "bone.stl")
    built.build_band()
    det = amode.EchoDetector(50e6, windows=brace.windows, offset=offset)
    init = tf.invert(np.loadtxt(folder / "init_BoneToBrace.txt"))
    frames, times = [], []
    for frame, t, _ in amode.iter_recording(folder / "rf"):
        frames.append(frame)
        times.append(t)
    frames, times = np.stack(frames), np.array(times)
    return (
        (lambda model: amode.Pipeline(brace, det, ev.BoneTracker(model, init, kernel="tukey", kernel_scale=2.0))),
        built,
        frames,
        times,
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        demo = run_amode_demo(tmp, frames=a.frames, quiet=True)
        folder = Path(tmp) / "amode"
        make, built, frames, times = pipeline(folder, demo["offset_mm"])
        words = shlex.split(demo["command"])
        command = [sys.executable, "-m", "echovox"] + words[1:] + ["--quiet"]
        rates = {
            f"{way}, {kind}": [] for kind in ("fresh model", "band built") for way in ("frame by frame", "batched")
        }
        rates |= {"command, pipeline": [], "command, with its files": [], "command, whole run": []}
        for _ in range(a.runs):
            for kind in ("fresh model", "band built"):
                # a fresh model's band is built in the background as the bone's points ask for it
                p = make(ev.SurfaceModel.from_file(folder / "bone.stl") if kind == "fresh model" else built)
                t0 = time.perf_counter()
                for f, t in zip(frames, times):
                    p.process(f, t)
                rates[f"frame by frame, {kind}"].append(len(frames) / (time.perf_counter() - t0))
                p = make(ev.SurfaceModel.from_file(folder / "bone.stl") if kind == "fresh model" else built)
                t0 = time.perf_counter()
                p.process_many(frames, times)
                rates[f"batched, {kind}"].append(len(frames) / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
            whole = time.perf_counter() - t0
            m = re.search(
                r"(\d+) frames \(.*?\): ([\d,]+) frames/s in the pipeline, ([\d,]+) with reading and writing the files",
                out,
            )
            assert m and int(m.group(1)) == len(frames), out
            rates["command, pipeline"].append(float(m.group(2).replace(",", "")))
            rates["command, with its files"].append(float(m.group(3).replace(",", "")))
            rates["command, whole run"].append(len(frames) / whole)
    print(
        f"RF to pose, {len(frames)} frames of {frames.shape[1]} x {frames.shape[2]} int16 (median of {a.runs}; range), "
        f"engine level {ev.simd_level()}:"
    )
    for name, r in rates.items():
        print(f"  {name}: {statistics.median(r):,.0f} frames/s ({min(r):,.0f}-{max(r):,.0f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
