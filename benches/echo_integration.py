"""Bone echoes summed over frames along the depths the bone model predicts, against contact lost:
how far several frames together get on noisy RF where one frame cannot (benches/RESULTS.md, "Echo
validity from the registered bone model"). An experiment, not a feature of the package.

tests/test_model_gate.py's recording (simulate_rf's swinging sample bone, 26 beams on it, 2 turned
away, 3 losing contact at frame 40) is tracked with the model-led rule. Then for each line and frame
the detector's envelope of the last K frames is read along each frame's model depth (the tracked
pose's; the current frame's from the last pose), averaged, and its peak within the gate taken over
the line's own noise floor (the envelope's median 3 mm and more beyond the predicted bone, where the
bone's shadow leaves only noise). An echo is valid at `threshold` times that floor; its depth is the
peak's. Each row is a threshold on the frontier: the lowest that leaves at least 95% of the lost
lines' frames invalid, and the highest that keeps at least 99% of the bone echoes.

    python benches/echo_integration.py [--snr 20] [--frames 120] [--loss 40]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from echovox import transforms as tf  # noqa: E402
from test_model_gate import MODEL_LED, recording_with_snr  # noqa: E402


def tracked(frames: int, loss: int, snr: float):
    """The recording, its envelopes, and each frame's model depths before and after it is tracked."""
    model, brace, rest, poses, rf, truth, lost, echo = recording_with_snr(frames, loss, snr)
    settings, gate = MODEL_LED
    det = ev.amode.EchoDetector(50e6, windows=np.minimum(brace.windows, 23.0), **settings)
    det.calibrate_offset(rf[:10], truth[:10])
    det.reset_statistics()
    tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
    pipe = ev.amode.Pipeline(brace, det, tracker, gate=gate)
    before, after = [], []
    for k in range(len(rf)):
        before.append(pipe.predicted_depths())
        pipe.process(rf[k], k / 100.0)
        after.append(pipe.predicted_depths())
    env = np.array([det.filtered(f)[1] for f in rf])
    return env, np.array(before), np.array(after), truth, lost, echo, det.depth_step, gate


def read(e: np.ndarray, z: np.ndarray, step: float) -> np.ndarray:
    """Envelope line `e` at depths `z` (mm), linearly interpolated."""
    return np.interp(z, np.arange(len(e)) * step, e)


def summed(env, before, after, step, frames_summed, u):
    """(F, n, len(u)) mean envelope of the last `frames_summed` frames at each frame's model depth + u."""
    f_count, n, _ = env.shape
    out = np.full((f_count, n, len(u)), np.nan)
    for k in range(f_count):
        for line in range(n):
            rows = [
                read(env[j, line], (after[j, line] if j < k else before[k, line]) + u, step)
                for j in range(max(0, k - frames_summed + 1), k + 1)
                if np.isfinite(after[j, line] if j < k else before[k, line])
            ]
            if rows:
                out[k, line] = np.mean(rows, axis=0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--snr", type=float, default=20.0)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--loss", type=int, default=40)
    args = ap.parse_args()
    env, before, after, truth, lost, echo, step, gate = tracked(args.frames, args.loss, args.snr)
    has = np.isfinite(truth)
    counted = np.arange(len(env))[:, None] >= 20
    u = np.arange(-1.5, 1.5 + 1e-9, step)
    # the envelope peak's offset from the bone surface (the first 10 frames, true depths)
    first = [
        u[np.argmax(read(env[k, i], truth[k, i] + u, step))]
        for k in range(10)
        for i in range(env.shape[1])
        if has[k, i]
    ]
    offset = float(np.median(first))
    shadow = np.nan_to_num(before, nan=20.0) + 3.0
    floor = np.array(
        [
            [np.median(env[k, i, int(min(shadow[k, i] / step, env.shape[2] - 100)) :]) for i in range(env.shape[1])]
            for k in range(len(env))
        ]
    )
    inner = np.abs(u - offset) <= gate
    print(f"simulate_rf {args.snr:g} dB, {len(env)} frames, contact lost at {args.loss}; envelope peak {offset:.3f} mm")
    print()
    print(
        "| frames summed | threshold (x floor) | lost lines invalid (5 frames after the loss on) | lost lines invalid "
        "(every frame after the loss) | never-bone lines invalid | bone echoes valid within 1 mm | those under 4x the "
        "noise |"
    )
    print("|---|---|---|---|---|---|---|")
    for frames_summed in (1, 4, 8, 16):
        s = summed(env, before, after, step, frames_summed, u)
        masked = np.where(inner, np.nan_to_num(s, nan=-np.inf), -np.inf)
        peak = np.where(np.isfinite(s).all(axis=2), masked.max(axis=2), np.nan)
        depth = before + u[masked.argmax(axis=2)] - offset
        near = has & (np.abs(depth - truth) < 1.0)
        rows = {}
        for threshold in np.arange(1.05, 3.0, 0.05):
            v = peak / floor >= threshold
            rows[round(threshold, 2)] = (
                1 - v[args.loss + 5 :, lost].mean(),
                1 - v[args.loss :, lost].mean(),
                1 - v[counted[:, 0], 26:].mean(),
                (v & near)[has & counted].mean(),
                (v & near)[has & counted & (echo < 4.0)].mean(),
            )
        low = min((t for t, r in rows.items() if r[0] >= 0.95), default=None)
        high = max((t for t, r in rows.items() if r[3] >= 0.99), default=None)
        for t in sorted({x for x in (low, high) if x is not None}):
            r = rows[t]
            print(f"| {frames_summed} | {t:.2f} | {r[0]:.1%} | {r[1]:.1%} | {r[2]:.1%} | {r[3]:.1%} | {r[4]:.1%} |")


if __name__ == "__main__":
    main()
