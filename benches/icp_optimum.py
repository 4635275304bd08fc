"""Why some 25-point registrations from 5 mm / 5 degrees do not reach the optimum
(tests/test_icp.py's brace-like problem on the VHF tibia, more trials): for each miss, the
stop reason, the RMS distance to the surface at the pose reached and at the optimum (ICP from the
true pose), how far apart the two are, and whether ICP restarted from the pose reached (tolerance
1e-9, 200 iterations) moves on.

With --correspondence walk, the registrations from the perturbed starts walk their closest
points on the mesh between steps (issue 34's first design; the optimum stays exact ICP's).

    python benches/icp_optimum.py [--trials 2000] [--bone tibia|fibula] [--correspondence mesh|walk]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from echovox import transforms as tf  # noqa: E402
from test_icp import long_axis, perturb, point_error, rotation_angle  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--bone", choices=("tibia", "fibula"), default="tibia", help="the VHF bone (default tibia)")
    ap.add_argument("--correspondence", choices=("mesh", "walk"), default="mesh", help="for the perturbed starts")
    args = ap.parse_args()
    tibia = ev.SurfaceModel.from_file(MESHES / f"VHF_Left_Bone_{args.bone.title()}_smooth.stl")
    rng = np.random.default_rng(11)
    axis, mid = long_axis(tibia), tibia.vertices.mean(axis=0)
    centres = tibia.vertices[tibia.faces].mean(axis=1)
    s = (centres - mid) @ axis
    distal = s > s.max() - 0.4 * (s.max() - s.min())
    radial = centres - mid - np.outer(s, axis)
    posterior = radial @ [0.0, 1.0, 0.0] > np.cos(np.radians(45)) * np.linalg.norm(radial, axis=1)
    where = np.flatnonzero(distal & ~posterior)

    def rms(m, pts):
        return float(np.sqrt(np.mean(tibia.closest_points(pts @ m[:3, :3].T + m[:3, 3]).distance ** 2)))

    print(
        "| trial | start mm / deg | stop | iterations | RMS reached / optimum (mm) | apart (mm / deg) | "
        "ICP restarted there |"
    )
    print("|---|---|---|---|---|---|---|")
    missed, kinds = 0, {"as deep": 0, "shallower": 0, "wrong basin": 0, "restart reaches the optimum": 0}
    for k in range(args.trials):
        on_bone = centres[rng.choice(where, 25, replace=False)]
        noisy = on_bone + rng.normal(scale=0.3, size=(25, 1)) * tibia.closest_points(on_bone).normal
        truth = tf.from_rotvec(rng.normal(size=3) * 0.5, rng.normal(size=3) * 30)
        local = tf.invert(truth)
        pts = noisy @ local[:3, :3].T + local[:3, 3]
        ref = ev.icp(tibia, pts, truth)
        mm, deg = rng.uniform(0, 5), rng.uniform(0, 5)
        res = ev.icp(tibia, pts, perturb(truth, rng, mm, deg, noisy.mean(axis=0)), correspondence=args.correspondence)
        c = pts.mean(axis=0)[None]
        d, r = point_error(res.transform, ref.transform, c), rotation_angle(res.transform, ref.transform)
        if d < 0.1 and r < 0.1:
            continue
        missed += 1
        again = ev.icp(tibia, pts, res.transform, max_iterations=200, tolerance=1e-9)
        moved = point_error(again.transform, res.transform, c), rotation_angle(again.transform, res.transform)
        reached, best = rms(res.transform, pts), rms(ref.transform, pts)
        again_d = point_error(again.transform, ref.transform, c), rotation_angle(again.transform, ref.transform)
        kinds["as deep" if reached <= best + 0.005 else "wrong basin" if reached > 1.5 * best else "shallower"] += 1
        kinds["restart reaches the optimum"] += again_d[0] < 0.1 and again_d[1] < 0.1
        print(
            f"| {k} | {mm:.2f} / {deg:.2f} | {res.stop} | {res.iterations} | {reached:.3f} / {best:.3f} | "
            f"{d:.3f} / {r:.2f} | moved {moved[0]:.3f} mm / {moved[1]:.2f} deg |"
        )
    print()
    print(
        f"reached the optimum in {args.trials - missed} of {args.trials} ({1 - missed / args.trials:.2%}); misses: "
        + ", ".join(f"{v} {k}" for k, v in kinds.items())
    )


if __name__ == "__main__":
    main()
