"""Echo validity with and without the model gate (``Pipeline(gate=)``) on tests/test_model_gate.py's
recording: never-bone and contact-loss lines beside the bone echoes; then the detector's find rate
apart from the validity rule, by each bone echo's own height over the noise.

    python benches/model_gate.py [--frames 120] [--loss 40]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from echovox import transforms as tf  # noqa: E402
from test_model_gate import MODEL_LED, recording, recording_with_snr  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--loss", type=int, default=40)
    args = ap.parse_args()
    model, brace, rest, poses, rf, truth, lost = recording(args.frames, args.loss)
    has = np.isfinite(truth)
    t = np.arange(len(rf)) / 100.0
    after = np.arange(len(rf))[:, None] >= 20
    print(
        "| gate | no-bone frames invalid | never-bone lines valid | lost lines valid (5 frames after the loss on) | "
        "bone echoes valid | tracked |"
        " pose error median / max (mm) |"
    )
    print("|---|---|---|---|---|---|---|")
    for gate in (None, 1.0, 2.0):
        det = ev.amode.EchoDetector(50e6, windows=brace.windows)
        det.calibrate_offset(rf[:10], truth[:10])
        det.reset_statistics()
        res = ev.amode.Pipeline(
            brace, det, ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0), gate=gate
        ).process_many(rf, t)
        v = res.echoes.valid
        invalid = 1 - (v & ~has & after).sum() / (~has & after).sum()
        bone = (v & has & (np.abs(res.echoes.depth - truth) < 1.0)).sum() / has.sum()
        err = np.linalg.norm(tf.invert(res.states.transform)[:, :3, 3] - poses[:, :3, 3], axis=1)
        print(
            f"| {'none' if gate is None else f'{gate:g} mm'} | {invalid:.1%} | {v[20:, 26:].mean():.1%} | "
            f"{v[args.loss + 5 :, lost].mean():.1%} | {bone:.1%} | "
            f"{res.states.statuses.count('tracked')} / {len(rf)} | {np.median(err):.3f} / {err.max():.3f} |"
        )
    floor_and_gate(args.frames, args.loss)
    detection_limit(args.frames, args.loss)


def floor_and_gate(frames: int, loss: int) -> None:
    """The lab's method in the brace's windows with the floor rule (floors from find_windows over
    the frames before the loss) beside the onset detector, both gated (2 mm), at two noise levels."""
    print()
    print(
        "| simulate_rf | detector (gate 2 mm) | no-bone frames invalid | never-bone lines valid | lost lines valid "
        "(5 frames after the loss on) | bone echoes valid | tracked |"
    )
    print("|---|---|---|---|---|---|---|")
    for snr in (20.0, 40.0):
        model, brace, rest, poses, rf, truth, lost = recording(frames, loss, snr=snr)
        has, t = np.isfinite(truth), np.arange(len(rf)) / 100.0
        floor = ev.amode.find_windows(rf[:loss], 50e6, 1590.0).floor
        windows = np.minimum(brace.windows, 23.0)
        for name in ("onset (default)", "twente, noise floor x3"):
            if name.startswith("onset"):
                det = ev.amode.EchoDetector(50e6, windows=windows)
                det.calibrate_offset(rf[:10], truth[:10])
                det.reset_statistics()
            else:
                det = ev.amode.EchoDetector(50e6, 1590.0, "twente", windows=windows, noise_floor=floor)
            tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
            r = ev.amode.Pipeline(brace, det, tracker, gate=2.0).process_many(rf, t)
            v = r.echoes.valid
            bone = (v & has & (np.abs(r.echoes.depth - truth) < 1.0))[has].mean()
            print(
                f"| {snr:g} dB | {name} | {1 - v[~has].mean():.1%} | {v[:, 26:].mean():.1%} | "
                f"{v[loss + 5 :, lost].mean():.1%} | {bone:.1%} | {r.states.statuses.count('tracked')} of {len(rf)} |"
            )


def detection_limit(frames: int, loss: int) -> None:
    """The default rule beside the model-led one (the gate decides, a low threshold, no recording
    levels) over three noise seeds at 20, 30 and 40 dB; then, at 20 dB, both by each bone echo's
    peak over the noise RMS (simulate_rf's truth)."""
    print()
    print(
        "| simulate_rf | seed | rule | lost lines invalid (5 frames after the loss on) | never-bone lines invalid | "
        "bone echoes found within 1 mm | found ones valid | echoes >= 4x noise valid within 1 mm | "
        "all bone echoes valid within 1 mm | tracked |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    rules = {"default, gate 2 mm": ({}, 2.0), "model-led, gate 0.5 mm": MODEL_LED}
    kept = {}
    for snr in (20.0, 30.0, 40.0):
        for seed in (0, 1, 2):
            model, brace, rest, poses, rf, truth, lost, echo = recording_with_snr(frames, loss, snr, seed)
            has, t = np.isfinite(truth), np.arange(len(rf)) / 100.0
            for name, (settings, gate) in rules.items():
                det = ev.amode.EchoDetector(50e6, windows=np.minimum(brace.windows, 23.0), **settings)
                det.calibrate_offset(rf[:10], truth[:10])
                det.reset_statistics()
                tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
                r = ev.amode.Pipeline(brace, det, tracker, gate=gate).process_many(rf, t)
                v = r.echoes.valid
                near = has & (np.abs(r.echoes.depth - truth) < 1.0)
                strong = has & (echo >= 4.0)
                print(
                    f"| {snr:g} dB | {seed} | {name} | {1 - v[loss + 5 :, lost].mean():.1%} | "
                    f"{1 - v[20:, 26:].mean():.1%} | {near[has].mean():.1%} | {(v & near).sum() / near.sum():.1%} | "
                    f"{(v & near)[strong].mean():.2%} | {(v & near)[has].mean():.1%} | "
                    f"{r.states.statuses.count('tracked')} of {len(rf)} |"
                )
                if snr == 20.0:
                    kept.setdefault(name, []).append((echo[has], near[has], (v & near)[has]))
    print()
    print("20 dB, the three seeds: bone echoes by their peak over the noise RMS")
    print()
    print("| echo / noise | share of bone echoes | found within 1 mm (default) | valid, default | valid, model-led |")
    print("|---|---|---|---|---|")
    bins = [0.0, 2.0, 3.0, 4.0, 6.0, 8.0, np.inf]
    stack = {name: [np.concatenate(c) for c in zip(*runs)] for name, runs in kept.items()}
    e, found, plain = stack["default, gate 2 mm"]
    led = stack["model-led, gate 0.5 mm"][2]
    for a, b in zip(bins[:-1], bins[1:]):
        m = (e >= a) & (e < b)
        print(f"| {a:g}-{b:g} | {m.mean():.1%} | {found[m].mean():.1%} | {plain[m].mean():.1%} | {led[m].mean():.1%} |")


if __name__ == "__main__":
    main()
