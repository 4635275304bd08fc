"""Automatic bone windows (``echovox.amode.find_windows``) on the Twente lab's three recordings
(../shared/data/amode/twente), from each trial's first seconds, against the lab's own windows
and detections; and on simulate_rf's swinging sample bone at three noise levels, against the
true bone depth.

    python benches/auto_windows.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from echovox.amode import read_lab_detections, read_window_table  # noqa: E402
from echovox.demo.amode import swing  # noqa: E402
from test_model_gate import brace_with_beams_away, recording  # noqa: E402
from test_twente import TRIALS  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "amode" / "twente"


def held(w: np.ndarray, depths: np.ndarray) -> float:
    return float(np.mean((depths >= w[0]) & (depths <= w[1]))) if np.isfinite(w[0]) else 0.0


def real(seconds: float) -> None:
    print(
        "| recording | frames used | time | no window, of the 15 lines the lab left at its default | windows "
        "holding >= 95% of the lab's detections, of the 15 it set | width found (median) | the lab's (median) |"
    )
    print("|---|---|---|---|---|---|---|")
    per, validity = [], []
    for folder, windows, detections, speed in TRIALS:
        rec = ev.amode.read_recording(DATA / folder)
        n = int(np.searchsorted(rec.timestamps - rec.timestamps[0], seconds))
        lab, _ = read_lab_detections(DATA / folder / detections)
        w = read_window_table(DATA / folder / windows)
        t0 = time.perf_counter()
        bw = ev.amode.find_windows(rec.frames[:n], 50e6, speed)
        t = time.perf_counter() - t0
        h = [held(bw.windows[i], lab[:, i]) for i in range(15, 30)]
        width = bw.windows[15:, 1] - bw.windows[15:, 0]
        print(
            f"| {folder} ({len(rec)} frames) | {n} ({seconds:g} s) | {t:.2f} s | {int((~bw.found[:15]).sum())} | "
            f"{sum(x >= 0.95 for x in h)} | {np.nanmedian(width):.2f} mm | {np.median(w[15:, 1] - w[15:, 0]):.2f} mm |"
        )
        per.append((folder, h))
        validity.append((folder, rec, w, bw, speed))
    print()
    print(
        "| recording | windows | method | unused lines' frames valid | bone lines' frames valid | valid and within "
        "0.5 mm of the lab |"
    )
    print("|---|---|---|---|---|---|")
    for folder, rec, w, bw, speed in validity:
        lab, _ = read_lab_detections(DATA / folder / dict((t[0], t[2]) for t in TRIALS)[folder])
        ways = [(n, win, m, {}) for n, win in (("the lab's", w), ("found", bw.windows)) for m in ("onset", "twente")]
        ways.append(("found", bw.windows, "twente, noise floor x3", dict(noise_floor=bw.floor)))
        for name, windows, method, kw in ways:
            det = ev.amode.EchoDetector(50e6, speed, method.split(",")[0], windows=windows, **kw)
            e = det.detect_many(rec.frames)
            near = e.valid & (np.abs(e.depth - lab) < 0.5)
            print(
                f"| {folder} | {name} | {method} | {e.valid[:, :15].mean():.1%} | {e.valid[:, 15:].mean():.1%} | "
                f"{near[:, 15:].mean():.1%} |"
            )
    print()
    print("Share of the lab's detections (all frames) inside each found window, transducers 16-30:")
    print()
    print("| recording | " + " | ".join(str(i + 1) for i in range(15, 30)) + " |")
    print("|---|" + "---|" * 15)
    for folder, h in per:
        print(f"| {folder} | " + " | ".join(f"{x:.2f}" for x in h) + " |")


def simulated() -> None:
    model, brace, rest = brace_with_beams_away(26, 2)
    _, poses = swing(rest, 300)
    print()
    print(
        "| simulate_rf, 26 beams on the swinging bone + 2 turned away, 300 frames | bone lines given a window | "
        "windows holding the true depth in >= 95% of frames | lines turned away given a window |"
    )
    print("|---|---|---|---|")
    for snr in (20.0, 30.0, 40.0):
        sims = [ev.amode.simulate_rf(brace, model, p, seed=i, snr=snr) for i, p in enumerate(poses)]
        rf, truth = np.stack([s.frame for s in sims]), np.array([s.depth for s in sims])
        bw = ev.amode.find_windows(rf, 50e6, 1590.0)
        h = [held(bw.windows[i], truth[:, i]) for i in range(26)]
        print(
            f"| {snr:g} dB | {int(bw.found[:26].sum())} of 26 | {sum(x >= 0.95 for x in h)} of 26 | "
            f"{int(bw.found[26:].sum())} of 2 |"
        )


def lost_contact() -> None:
    """test_model_gate's recording: 26 beams on the swinging bone, 2 turned away, 3 lines losing
    their bone echo at frame 100 of 200 (their RF that of the bone moved 300 mm away: tissue only);
    windows and floors from the first 100 frames."""
    loss = 100
    print()
    print(
        "| simulate_rf, lost contact at frame 100 of 200 | detector | lost lines invalid (from frame 105) | "
        "never-bone lines invalid | bone echoes found within 1 mm that are valid |"
    )
    print("|---|---|---|---|---|")
    for snr in (40.0, 30.0):
        _, _, _, _, rf, truth, lost = recording(200, loss, snr=snr)
        bw = ev.amode.find_windows(rf[:loss], 50e6, 1590.0)
        for name, kw in (("twente", {}), ("twente, noise floor x3", dict(noise_floor=bw.floor))):
            e = ev.amode.EchoDetector(50e6, 1590.0, "twente", windows=bw.windows, **kw).detect_many(rf)
            near = np.isfinite(truth) & (np.abs(e.depth - truth) < 1.0)
            print(
                f"| {snr:g} dB ({int(bw.found.sum())} of 28 lines given a window) | {name} | "
                f"{1 - e.valid[loss + 5 :, lost].mean():.1%} | {1 - e.valid[:, 26:].mean():.1%} | "
                f"{e.valid[near].mean():.1%} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    if DATA.is_dir():
        real(args.seconds)
    else:
        print(f"({DATA} is not here: the lab's recordings skipped)")
    simulated()
    lost_contact()


if __name__ == "__main__":
    main()
