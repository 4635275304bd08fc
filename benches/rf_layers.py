"""Echo validity on the third RF simulator (tests/layered_rf.py: layers with their own sound
speeds and impedances, frequency-dependent attenuation, the face's ring-down, skin-face
reverberation, the bone's ghost echo, band-shaped electronic noise; a lost contact as an air gap):
the default detector and the found windows with the lab's method, with and without the noise
floor rule.

    python benches/rf_layers.py [--frames 200] [--seeds 1,2,3]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
import layered_rf  # noqa: E402
from test_model_gate import brace_with_beams_away  # noqa: E402


def rows(frames: int, seed: int) -> list[tuple[str, dict]]:
    rf, truth, g = layered_rf.recording(frames=frames, loss_frame=frames // 2, seed=seed)
    loss = frames // 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # lines without bone: an all-NaN median
        first = np.nanmedian(truth[:loss], axis=0)
    truth_w = np.where(np.isfinite(first)[:, None], np.stack([first - 2.5, first + 2.5], 1), [4.0, 12.0])
    found = ev.amode.find_windows(rf[:loss], 50e6, layered_rf.SPEED)
    has = np.isfinite(truth)
    held = np.mean(
        [np.mean((truth[:, i] >= found.windows[i, 0]) & (truth[:, i] <= found.windows[i, 1])) for i in g["bone"]]
    )
    ways = [
        ("onset (default), windows at the truth", dict(windows=truth_w)),
        ("onset (default), found windows", dict(windows=found.windows)),
        ("twente, found windows", dict(method="twente", windows=found.windows)),
        (
            "twente, found windows, noise floor x3",
            dict(method="twente", windows=found.windows, noise_floor=found.floor),
        ),
    ]
    out = []
    for name, kw in ways:
        e = ev.amode.EchoDetector(50e6, layered_rf.SPEED, **kw).detect_many(rf)
        near = np.abs(e.depth - truth) < 1.0
        out.append(
            (
                name,
                dict(
                    never=1 - e.valid[:, g["never"]].mean(),
                    lost=1 - e.valid[loss + 5 :, g["lost"]].mean(),
                    bone=e.valid[has].mean(),
                    near=(e.valid & near)[has].mean(),
                    found=int(found.found[g["never"]].sum()),
                    held=held,
                ),
            )
        )
    return out


def gated(frames: int = 200, seed: int = 1) -> None:
    """The layers under a brace on the sample bone (tests/layered_rf.on_bone): 24 beams on the
    swinging bone (4 of them losing contact halfway) and 4 turned away from it (never bone),
    tracked through Pipeline with and without the model gate (2 mm)."""

    from echovox import transforms as tf
    from echovox.demo.amode import swing

    model, brace, rest = brace_with_beams_away(24, 4)
    _, poses = swing(rest, frames)
    lost, loss, never = [3, 9, 15, 21], frames // 2, list(range(24, 28))
    rf, truth = layered_rf.on_bone(model, brace, poses, lost=lost, loss_frame=loss, seed=seed)
    floor = ev.amode.find_windows(rf[:loss], 50e6, layered_rf.SPEED).floor
    windows = np.minimum(brace.windows, 22.5)  # the brace's windows (the nominal depth -+ 4 mm) within the record
    has = np.isfinite(truth)
    print()
    print(
        "| layers on the sample bone (seed 1) | gate | never-bone lines' frames invalid | lost contact, frames "
        "invalid after it | bone echoes valid | valid and within 1 mm | tracked | pose error median / max |"
    )
    print("|---|---|---|---|---|---|---|---|")
    ways = [
        ("onset (default), the brace's windows", dict()),
        ("twente, the brace's windows, noise floor x3", dict(method="twente", noise_floor=floor)),
    ]
    for name, kw in ways:
        for gate in (None, 2.0):
            det = ev.amode.EchoDetector(50e6, layered_rf.SPEED, windows=windows, **kw)
            tracker = ev.BoneTracker(model, tf.invert(rest), kernel="tukey", kernel_scale=2.0)
            r = ev.amode.Pipeline(brace, det, tracker, gate=gate).process_many(rf, np.arange(frames) / 100.0)
            v, near = r.echoes.valid, np.abs(r.echoes.depth - truth) < 1.0
            err = np.linalg.norm(tf.invert(r.states.transform)[:, :3, 3] - poses[:, :3, 3], axis=1)
            print(
                f"| {name} | {'none' if gate is None else f'{gate:g} mm'} | {1 - v[:, never].mean():.1%} | "
                f"{1 - v[loss + 5 :, lost].mean():.1%} | {v[has].mean():.1%} | {(v & near)[has].mean():.1%} | "
                f"{r.states.statuses.count('tracked')} of {frames} | {np.median(err):.2f} / {err.max():.2f} mm |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seeds", default="1,2,3")
    args = ap.parse_args()
    print(
        "| seed | detector | never-bone lines' frames invalid | lost contact, frames invalid after it | bone echoes "
        "valid | valid and within 1 mm | never-bone lines given a window | found windows holding the true depth |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for seed in (int(s) for s in args.seeds.split(",")):
        for name, r in rows(args.frames, seed):
            print(
                f"| {seed} | {name} | {r['never']:.1%} | {r['lost']:.1%} | {r['bone']:.1%} | {r['near']:.1%} | "
                f"{r['found']} of 4 | {r['held']:.1%} |"
            )
    gated(args.frames)


if __name__ == "__main__":
    main()
