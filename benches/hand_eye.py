"""Hand-eye calibration beside OpenCV's calibrateHandEye on OpenCV's own synthetic protocol
(CV_CalibrateHandEyeTest: 10 poses a trial; cam2gripper 10-50 deg, 0.05-0.5; target2base 5-85
deg, 0.5-3.5; gripper2base 5-45 deg, 0.5-1.5; noise on target2cam rvec N(0, 0.002) rad, tvec
N(0, 0.005) and on gripper2base N(0, 0.001) both), in one process, the same data for every
method: median rotation and translation errors and the median time per solve.

    python benches/hand_eye.py [--trials 100]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation


def random_pose(rng, degrees, lengths):
    from echovox import transforms as tf

    axis = rng.normal(size=3)
    angle = np.radians(rng.uniform(*degrees)) * rng.choice([-1, 1])
    return tf.from_rotvec(axis / np.linalg.norm(axis) * angle, rng.uniform(*lengths, 3) * rng.choice([-1, 1], 3))


def simulate(rng, n=10, noisy=True):
    """(true cam2gripper, gripper2base (n, 4, 4), target2cam (n, 4, 4)) as OpenCV's test makes them."""
    from echovox import transforms as tf

    x = random_pose(rng, (10, 50), (0.05, 0.5))
    world = random_pose(rng, (5, 85), (0.5, 3.5))  # target2base
    g = np.stack([random_pose(rng, (5, 45), (0.5, 1.5)) for _ in range(n)])
    c = np.stack([tf.invert(x) @ tf.invert(gi) @ world for gi in g])
    if noisy:
        g = np.stack([tf.from_rotvec(rng.normal(0, 0.001, 3), rng.normal(0, 0.001, 3)) @ gi for gi in g])
        c = np.stack([tf.from_rotvec(rng.normal(0, 0.002, 3), rng.normal(0, 0.005, 3)) @ ci for ci in c])
    return x, g, c


def errors(x, transform):
    """(rotation error in rad, translation error) of an estimated cam2gripper."""
    return (float(np.linalg.norm(Rotation.from_matrix(transform[:3, :3] @ x[:3, :3].T).as_rotvec())),
            float(np.linalg.norm(transform[:3, 3] - x[:3, 3])))


def solvers():
    """name -> f(gripper2base, target2cam) -> 4x4 cam2gripper, echovox's and OpenCV's."""
    import cv2

    from echovox.calibration import hand_eye_from_poses

    def opencv(method):
        def solve(g, c):
            r, t = cv2.calibrateHandEye(g[:, :3, :3], g[:, :3, 3], c[:, :3, :3], c[:, :3, 3], method=method)
            out = np.eye(4)
            out[:3, :3], out[:3, 3] = r, t.ravel()
            return out
        return solve

    out = {"echovox park_martin + refinement": lambda g, c: hand_eye_from_poses(g, c).transform,
           "echovox park_martin, closed form": lambda g, c: hand_eye_from_poses(g, c, refine=False).transform}
    for method in ("tsai", "horaud", "andreff", "daniilidis"):
        out[f"echovox {method}, closed form"] = (lambda m: lambda g, c: hand_eye_from_poses(g, c, method=m, refine=False).transform)(method)
    for name in ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"):
        out[f"OpenCV {name}"] = opencv(getattr(cv2, f"CALIB_HAND_EYE_{name}"))
    return out


def compare(trials: int, seed: int = 0) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(seed)
    runs = solvers()
    rows = {name: {"rot": [], "trans": [], "time": []} for name in runs}
    for _ in range(trials):
        x, g, c = simulate(rng)
        for name, solve in runs.items():  # in turns, the same data
            start = time.perf_counter()
            est = solve(g, c)
            rows[name]["time"].append(time.perf_counter() - start)
            r, t = errors(x, est)
            rows[name]["rot"].append(r)
            rows[name]["trans"].append(t)
    return {name: {k: statistics.median(v) for k, v in row.items()} for name, row in rows.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    args = ap.parse_args()
    result = compare(args.trials)
    print("| method | median rotation error | median translation error | median time per solve |")
    print("|---|---|---|---|")
    for name, r in result.items():
        print(f"| {name} | {r['rot'] * 1e3:.2f} mrad | {r['trans'] * 1e3:.2f} (x 1e-3) | {r['time'] * 1e6:.0f} us |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
