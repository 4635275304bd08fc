"""Closest points walked on the mesh (`correspondence="walk"`, issue 34's first design) against
exact ones, on the VHF tibia and the held-out VHF fibula:

- the fixed point: tests/test_icp.py's brace-like problems (25 points, 0.3 mm of noise, starts up
  to 5 mm / 5 degrees off) run to 1e-10 mm both ways: where both converge, how many walked poses
  are within 1e-9 mm of exact ICP's and how many are its bits;
- the tracker: compare.py's swinging motion (25 points, 100 frames/s, `update_many`), both ways in
  turns: time a frame, ICP steps a frame, statuses, and the mean point error against the truth.

    python benches/walk.py [--trials 300] [--frames 3000]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

import echovox as ev  # noqa: E402
from compare import round_robin, swinging_tibia  # noqa: E402
from test_icp import brace_problems, point_error  # noqa: E402

MESHES = HERE.parent.parent / "shared" / "data" / "meshes"


def fixed_point(model, trials: int) -> str:
    apart, same = [], 0
    for pts, _, _, init in brace_problems(model, trials):
        mesh, walk = (
            ev.icp(model, pts, init, correspondence=c, tolerance=1e-10, max_iterations=200) for c in ("mesh", "walk")
        )
        if mesh.stop == walk.stop == "converged":
            apart.append(point_error(mesh.transform, walk.transform, pts))
            same += np.array_equal(mesh.transform, walk.transform)
    apart = np.array(apart)
    return (
        f"both converged in {len(apart)} of {trials}; walked within 1e-9 mm of exact in {(apart <= 1e-9).sum()} "
        f"({same} the same bits); farthest {apart.max():.3g} mm"
    )


def tracker(model, frames: int) -> str:
    f, t, poses = swinging_tibia(model, frames)
    out = {}

    def sampler(c):
        def run():
            tr = ev.BoneTracker(model, poses[0], correspondence=c)
            t0 = time.perf_counter()
            out[c] = tr.update_many(f, t)
            return (time.perf_counter() - t0) / len(t) * 1e6

        return run

    times = dict(zip(("mesh", "walk"), round_robin([sampler("mesh"), sampler("walk")], 5)))

    def errors(s):
        m = np.asarray(s.transform) - poses
        return np.linalg.norm(np.einsum("fij,fpj->fpi", m[:, :3, :3], f) + m[:, None, :3, 3], axis=2).mean(axis=1)

    parts = []
    for c in ("mesh", "walk"):
        e = errors(out[c])
        parts.append(
            f"{c} {statistics.median(times[c]):.1f} us a frame, {np.mean(out[c].iterations):.2f} steps, mean point "
            f"error median / 99th / most {np.median(e):.3f} / {np.percentile(e, 99):.3f} / {e.max():.3f} mm"
        )
    ratio = statistics.median(times["mesh"]) / statistics.median(times["walk"])
    same = out["mesh"].statuses == out["walk"].statuses
    return "; ".join(parts) + f"; walk {ratio:.2f}x; the same statuses: {same}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--frames", type=int, default=3000)
    args = ap.parse_args()
    for bone in ("Tibia", "Fibula"):
        model = ev.SurfaceModel.from_file(MESHES / f"VHF_Left_Bone_{bone}_smooth.stl")
        model.build_band()
        print(f"{bone.lower()}: fixed point: {fixed_point(model, args.trials)}")
        print(f"{bone.lower()}: tracker: {tracker(model, args.frames)}")


if __name__ == "__main__":
    main()
