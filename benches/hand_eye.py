"""Hand-eye calibration beside OpenCV's calibrateHandEye, in one process, the same data for
every method, on five protocols:

- OpenCV's own synthetic protocol (CV_CalibrateHandEyeTest: 10 poses a trial; cam2gripper 10-50
  deg, 0.05-0.5; target2base 5-85 deg, 0.5-3.5; gripper2base 5-45 deg, 0.5-1.5; noise on
  target2cam rvec N(0, 0.002) rad, tvec N(0, 0.005) and on gripper2base N(0, 0.001) both, in the
  camera's and the tracker's frames);
- an eye-in-hand rig in millimetres (a camera 20-60 mm from its marker, a target 500 mm away
  seen from 12 stations 10-40 deg apart) with the noise where it really is: on the camera's
  estimate of the target (0.1 deg and 0.3 mm per axis, in the target's frame), on the
  tracker's pose of the marker (0.05 deg, 0.25 mm, in the marker's frame) or on both;
- the same rig with the camera's target poses from solvePnP on a 9 x 6 chessboard of 25 mm
  squares whose corners are seen with 0.3 px of noise (f = 1000 px), and the tracker's noise.

Each row: median rotation and translation errors, the median time per solve; for the refined
default also its predicted error (RMS over the trials of the covariance's square-rooted traces)
against the observed RMS error.

    python benches/hand_eye.py [--trials 100]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from scipy.spatial.transform import Rotation

DEFAULT = "echovox default: park_martin + maximum likelihood"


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


#: the chessboard of the corners protocol: inner corners per row, per column, square (mm), and
#: the camera's focal length and principal point (px)
BOARD, FOCAL, CENTRE = (9, 6, 25.0), 1000.0, (640.0, 480.0)


def board_points() -> np.ndarray:
    cols, rows, square = BOARD
    u, v = np.meshgrid((np.arange(cols) - (cols - 1) / 2) * square, (np.arange(rows) - (rows - 1) / 2) * square)
    return np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], axis=1)


def camera():
    from echovox.tracking import Camera

    return Camera(np.array([[FOCAL, 0, CENTRE[0]], [0, FOCAL, CENTRE[1]], [0, 0, 1.0]]), np.zeros(5), (1280, 960))


def pnp_pose(rng, target_to_camera, pixel_noise) -> tuple[np.ndarray, np.ndarray]:
    """The target's pose as solvePnP finds it from the board's corners seen with noise, and
    those corners (M, 2)."""
    import cv2

    pts = board_points()
    cam = pts @ target_to_camera[:3, :3].T + target_to_camera[:3, 3]
    px = cam[:, :2] / cam[:, 2:] * FOCAL + np.array(CENTRE) + rng.normal(0, pixel_noise, (len(pts), 2))
    ok, rvec, tvec = cv2.solvePnP(pts, px, camera().matrix, None, flags=cv2.SOLVEPNP_ITERATIVE)
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
    return out, px


def simulate_rig(rng, camera=(0.1, 0.3), tracker=(0.0, 0.0), pixel_noise=None, n=12):
    """(true cam2gripper, gripper2base, target2cam) of the millimetre eye-in-hand rig: the noise
    of the camera's estimate (deg, mm per axis, in the target's frame) or, with
    ``pixel_noise``, solvePnP's from the corners (which come fourth, (n, M, 2) pixels); the
    tracker's in the marker's frame."""
    from echovox import transforms as tf

    x = random_pose(rng, (10, 50), (20, 60))
    world = random_pose(rng, (0, 180), (0, 300))  # target2base
    g, c = [], []
    for _ in range(n):
        look = random_pose(rng, (10, 40), (0, 0))
        cam_to_target = look.copy()
        cam_to_target[:3, 3] = look[:3, :3] @ np.array([0.0, 0.0, -500.0]) + rng.uniform(-50, 50, 3)
        c.append(tf.invert(cam_to_target))
        g.append(world @ cam_to_target @ tf.invert(x))
    g, c = np.stack(g), np.stack(c)

    def noise(deg, mm):
        return tf.from_rotvec(rng.normal(0, np.radians(deg), 3), rng.normal(0, mm, 3))

    g = np.stack([gi @ noise(*tracker) for gi in g])
    if pixel_noise is None:
        return x, g, np.stack([ci @ noise(*camera) for ci in c])
    seen = [pnp_pose(rng, ci, pixel_noise) for ci in c]
    return x, g, np.stack([s[0] for s in seen]), np.stack([s[1] for s in seen])


PROTOCOLS = {
    "OpenCV's synthetic protocol (noise at both, in the camera's and tracker's frames)": (
        lambda rng: simulate(rng),
        None,
    ),
    "rig, noise at the camera (0.1 deg, 0.3 mm)": (lambda rng: simulate_rig(rng, (0.1, 0.3)), ((0.1, 0.3), None)),
    "rig, noise at the tracker (0.05 deg, 0.25 mm)": (
        lambda rng: simulate_rig(rng, (0.0, 0.0), (0.05, 0.25)),
        (None, (0.05, 0.25)),
    ),
    "rig, noise at both": (lambda rng: simulate_rig(rng, (0.1, 0.3), (0.05, 0.25)), ((0.1, 0.3), (0.05, 0.25))),
    "rig, camera from corners (0.3 px, solvePnP) and the tracker": (
        lambda rng: simulate_rig(rng, tracker=(0.05, 0.25), pixel_noise=0.3),
        None,
    ),
}


def errors(x, transform):
    """(rotation error in rad, translation error) of an estimated cam2gripper."""
    return (
        float(np.linalg.norm(Rotation.from_matrix(transform[:3, :3] @ x[:3, :3].T).as_rotvec())),
        float(np.linalg.norm(transform[:3, 3] - x[:3, 3])),
    )


def solvers(known=None):
    """name -> f(gripper2base, target2cam) -> 4x4 cam2gripper (or the result, for the default),
    echovox's and OpenCV's; ``known`` the protocol's (camera, tracker) noise to give."""
    import cv2

    from echovox import transforms as tf
    from echovox.calibration import hand_eye, hand_eye_from_corners, hand_eye_from_poses

    def opencv(method):
        def solve(g, c):
            r, t = cv2.calibrateHandEye(g[:, :3, :3], g[:, :3, 3], c[:, :3, :3], c[:, :3, 3], method=method)
            out = np.eye(4)
            out[:3, :3], out[:3, 3] = r, t.ravel()
            return out

        return solve

    def motion_pairs(g, c):  # the engine's refinement of AX = XB over the pairs (the former default)
        i, j = np.triu_indices(len(g), 1)
        return hand_eye(tf.invert(g[j]) @ g[i], c[j] @ tf.invert(c[i])).transform

    out = {
        DEFAULT: lambda g, c: hand_eye_from_poses(g, c),
        "echovox daniilidis + maximum likelihood": lambda g, c: (
            hand_eye_from_poses(g, c, method="daniilidis").transform
        ),
    }
    if known is not None:
        out["echovox maximum likelihood, the noise given"] = lambda g, c: hand_eye_from_poses(
            g, c, camera_noise=known[0], tracker_noise=known[1]
        )
    out["echovox from the corners (maximum likelihood)"] = lambda g, c, corners: hand_eye_from_corners(
        g, corners, board_points(), camera()
    )
    out["echovox motion-pair refinement (hand_eye)"] = motion_pairs
    for method in ("park_martin", "tsai", "horaud", "andreff", "daniilidis"):
        out[f"echovox {method}, closed form"] = (
            lambda m: lambda g, c: hand_eye_from_poses(g, c, method=m, refine=False).transform
        )(method)
    for name in ("TSAI", "PARK", "HORAUD", "ANDREFF", "DANIILIDIS"):
        out[f"OpenCV {name}"] = opencv(getattr(cv2, f"CALIB_HAND_EYE_{name}"))
    return out


def compare(trials: int, seed: int = 0, protocol: str | None = None, names=None) -> dict[str, dict[str, float]]:
    """Medians over ``trials`` of each method's errors and time on one protocol (OpenCV's by
    default), of every method or of those whose name starts with one of ``names`` (the default
    always); every row of a refined result (the default, the noise given) also has
    ``predicted_rot`` / ``predicted_trans`` (RMS predicted error) and ``observed_rot`` /
    ``observed_trans`` (RMS error)."""
    protocol = protocol or next(iter(PROTOCOLS))
    make, known = PROTOCOLS[protocol]
    rng = np.random.default_rng(seed)
    runs = {k: v for k, v in solvers(known).items() if names is None or k == DEFAULT or k.startswith(tuple(names))}
    rows = {name: {"rot": [], "trans": [], "time": []} for name in runs}
    predicted = {}
    for _ in range(trials):
        x, g, c, *corners = make(rng)
        for name, solve in runs.items():  # in turns, the same data
            if "corners" in name and not corners:
                continue
            start = time.perf_counter()
            est = solve(g, c, *corners) if "corners" in name else solve(g, c)
            rows[name]["time"].append(time.perf_counter() - start)
            if not isinstance(est, np.ndarray):  # a result with its predicted covariance
                predicted.setdefault(name, []).append(
                    [np.trace(est.covariance[:3, :3]), np.trace(est.covariance[3:, 3:])]
                )
                est = est.transform
            r, t = errors(x, est)
            rows[name]["rot"].append(r)
            rows[name]["trans"].append(t)
    out = {name: {k: statistics.median(v) for k, v in row.items()} for name, row in rows.items() if row["rot"]}
    for name, values in predicted.items():
        p = np.mean(values, axis=0) ** 0.5
        d = rows[name]
        out[name].update(
            predicted_rot=float(p[0]),
            predicted_trans=float(p[1]),
            observed_rot=float(np.mean(np.square(d["rot"])) ** 0.5),
            observed_trans=float(np.mean(np.square(d["trans"])) ** 0.5),
        )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100)
    args = ap.parse_args()
    for k, protocol in enumerate(PROTOCOLS):
        result = compare(args.trials, seed=k, protocol=protocol)
        unit = "" if k == 0 else " mm"
        print(f"\n### {protocol}: {args.trials} trials\n")
        print("| method | median rotation error | median translation error | median time per solve |")
        print("|---|---|---|---|")
        for name, r in result.items():
            print(f"| {name} | {np.degrees(r['rot']):.4f} deg | {r['trans']:.4g}{unit} | {r['time'] * 1e3:.2f} ms |")
        d = result[DEFAULT]
        closed = [v for name, v in result.items() if "closed form" in name or name.startswith("OpenCV")]
        print(
            f"\ndefault against the best closed form: rotation {d['rot'] / min(v['rot'] for v in closed):.3f}x, "
            f"translation {d['trans'] / min(v['trans'] for v in closed):.3f}x"
        )
        for name, r in result.items():
            if "predicted_rot" in r:
                print(
                    f"{name}: predicted RMS error {np.degrees(r['predicted_rot']):.4f} deg / "
                    f"{r['predicted_trans']:.4g}{unit}, "
                    f"observed {np.degrees(r['observed_rot']):.4f} deg / {r['observed_trans']:.4g}{unit} "
                    f"({r['predicted_rot'] / r['observed_rot']:.2f}x, "
                    f"{r['predicted_trans'] / r['observed_trans']:.2f}x)"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
