"""The Twente lab's detections (../shared/data/amode/twente) against echovox's: the lab's own
method (``EchoDetector(method="twente")``) and the default detector on the lab's windows, and
the time per frame beside the lab's steps written with scipy (one line at a time, as each
window has its own length), in turns.

    python benches/twente.py [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from echovox.amode import read_lab_detections, read_window_table  # noqa: E402
from test_twente import TRIALS, _lab_steps  # noqa: E402  (the lab's steps with scipy)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "amode" / "twente"


def agreement(depth: np.ndarray, lab: np.ndarray, step: float) -> dict:
    err = np.abs(depth - lab)
    ok = np.isfinite(err)
    return dict(
        found=float(np.mean(np.isfinite(depth))),
        within=float(np.mean(err[ok] <= step * (1 + 1e-9)) * ok.mean()),
        exact=float(np.mean(err[ok] < 1e-9) * ok.mean()),
        median=float(np.median(err[ok])),
        p90=float(np.percentile(err[ok], 90)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    print("| recording | frames | detector | found | within one sample | exact | median error | 90th percentile |")
    print("|---|---|---|---|---|---|---|---|")
    timing = []
    for folder, windows, detections, speed in TRIALS:
        rec = ev.amode.read_recording(DATA / folder)
        w = read_window_table(DATA / folder / windows)
        lab, _ = read_lab_detections(DATA / folder / detections)
        lab_method = ev.amode.EchoDetector(50e6, speed, "twente", windows=w)
        default = ev.amode.EchoDetector(50e6, speed, windows=w)
        step = lab_method.depth_step
        for name, det in (("twente", lab_method), ("onset (default)", default)):
            a = agreement(det.detect_many(rec.frames).depth, lab, step)
            print(
                f"| {folder} | {len(rec)} | {name} | {a['found']:.1%} | {a['within']:.2%} | {a['exact']:.2%} | "
                f"{a['median']:.4f} mm | {a['p90']:.3f} mm |"
            )
        timing.append((folder, rec.frames[:60], w, speed, step))
    print()
    print("| recording | echovox twente (ms/frame) | scipy, the lab's steps (ms/frame) | ratio |")
    print("|---|---|---|---|")
    for folder, frames, w, speed, step in timing:
        det = ev.amode.EchoDetector(50e6, speed, "twente", windows=w)
        det.detect_many(frames[:2])
        ours, peer = [], []
        for _ in range(args.rounds):
            t0 = time.perf_counter()
            det.detect_many(frames)
            ours.append((time.perf_counter() - t0) / len(frames))
            t0 = time.perf_counter()
            for f in frames[:10]:
                for i in range(len(w)):
                    _lab_steps(f[i], *w[i], step, 50e6)
            peer.append((time.perf_counter() - t0) / 10)
        o, p = statistics.median(ours) * 1e3, statistics.median(peer) * 1e3
        print(f"| {folder} | {o:.3f} | {p:.2f} | {p / o:.0f}x |")


if __name__ == "__main__":
    main()
