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
from test_icp import brace_problems, point_error, rotation_angle  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--bone", choices=("tibia", "fibula"), default="tibia", help="the VHF bone (default tibia)")
    ap.add_argument("--correspondence", choices=("mesh", "walk"), default="mesh", help="for the perturbed starts")
    args = ap.parse_args()
    tibia = ev.SurfaceModel.from_file(MESHES / f"VHF_Left_Bone_{args.bone.title()}_smooth.stl")

    def rms(m, pts):
        return float(np.sqrt(np.mean(tibia.closest_points(pts @ m[:3, :3].T + m[:3, 3]).distance ** 2)))

    print(
        "| trial | start mm / deg | stop | iterations | RMS reached / optimum (mm) | apart (mm / deg) | "
        "ICP restarted there |"
    )
    print("|---|---|---|---|---|---|---|")
    missed, kinds = 0, {"as deep": 0, "shallower": 0, "wrong basin": 0, "restart reaches the optimum": 0}
    for k, (pts, _, truth, init) in enumerate(brace_problems(tibia, args.trials)):
        ref = ev.icp(tibia, pts, truth)
        res = ev.icp(tibia, pts, init, correspondence=args.correspondence)
        # the start's offset: its shift moves the points' centre, its turn is about it
        mm, deg = point_error(init, truth, pts.mean(axis=0)[None]), rotation_angle(init, truth)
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
