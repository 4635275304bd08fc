"""Issue 34's third design, measured before it is built into the tracker: does a constant-velocity
prediction of each frame's start pose save ICP steps?

compare.py's swinging tibia (25 points, 0.3 mm of noise along the normals, 5 degrees at 0.5 Hz and
10 mm of slide at 0.25 Hz) and the same motion on the held-out VHF fibula, each at 100 frames/s and
at 25 frames/s (every fourth frame: four times the movement between frames). Every frame is
registered with the tracker's ICP settings (20 steps, tolerance 0.01 mm, pairs within 10 mm) from
the last pose found ("last pose", what `BoneTracker` does), or from that pose moved on by the
velocity of the last frames: the last frame-to-frame motion ("velocity"), or that motion smoothed
over frames (an exponential average of its rotation vector and translation with weight `a`). A
frame's cost is its ICP steps (each step pairs every point once). Reported: the mean and median
steps, the share of frames at the iteration limit, and the mean point error against the true pose
(median and 95th percentile). A last row starts each frame from its true pose: the fewest
steps any prediction could give.

    python benches/tracker_prediction.py [--frames 2000]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare  # noqa: E402  (the swinging tibia)

import echovox as ev  # noqa: E402
from echovox import transforms as tf  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"
#: (name, smoothing weight of the newest frame-to-frame motion; 0: no prediction)
STARTS = [
    ("last pose", 0.0),
    ("velocity", 1.0),
    ("velocity, a = 0.3", 0.3),
    ("velocity, a = 0.1", 0.1),
    ("the true pose (no prediction can start closer)", None),
]


def track(model, frames, truth, weight: float | None) -> dict:
    """Each frame from the last pose (weight 0), from it moved on by the smoothed velocity, or
    (weight None) from the frame's true pose."""
    pose, before, vel = truth[0].copy(), None, np.zeros(6)
    steps, limit, errors = [], 0, []
    for k, pts in enumerate(frames):
        start = truth[k] if weight is None else pose
        if weight and before is not None:
            # the model-frame motion from the frame before last to the last one
            tw = np.concatenate(tf.to_rotvec(pose @ tf.invert(before)))
            vel = tw if k == 2 else weight * tw + (1 - weight) * vel
            start = tf.from_rotvec(vel[:3], vel[3:]) @ pose
        r = ev.icp(model, pts, start, max_iterations=20, tolerance=0.01, max_distance=10.0)
        before, pose = pose, r.transform
        steps.append(r.iterations)
        limit += r.iterations >= 20
        on, true = pts @ pose[:3, :3].T + pose[:3, 3], pts @ truth[k][:3, :3].T + truth[k][:3, 3]
        errors.append(np.linalg.norm(on - true, axis=1).mean())
    return dict(
        mean=float(np.mean(steps)),
        median=float(np.median(steps)),
        limit=limit / len(frames),
        err=float(np.median(errors)),
        err95=float(np.percentile(errors, 95)),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=2000, help="frames at 100 frames/s (default 2000)")
    args = ap.parse_args()
    print("| bone | frames/s | start | ICP steps mean / median | at the limit | mean point error median / 95th (mm) |")
    print("|---|---|---|---|---|---|")
    for bone in ("Tibia", "Fibula"):
        model = ev.SurfaceModel.from_file(MESHES / f"VHF_Left_Bone_{bone}_smooth.stl")
        frames, _, poses = compare.swinging_tibia(model, args.frames)
        for rate, every in ((100, 1), (25, 4)):
            for name, weight in STARTS:
                r = track(model, frames[::every], poses[::every], weight)
                print(
                    f"| {bone.lower()} | {rate} | {name} | {r['mean']:.2f} / {r['median']:.0f} | "
                    f"{100 * r['limit']:.1f}% | {r['err']:.3f} / {r['err95']:.3f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
