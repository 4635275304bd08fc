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


if __name__ == "__main__":
    main()
