"""Self-calibration (``self_calibrate``) on simulated echoes of the VHF tibia: each holder of
the CAD off by 1-2 mm and 2-5 degrees, the bone moving in the brace; the tracking error of the
bone's motion with the true geometry, the CAD and the self-calibrated brace
(tests/test_self_calibration.py's trial).

    python benches/self_calibration.py [--seeds 6] [--frames 200]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import echovox as ev  # noqa: E402
from test_self_calibration import trial  # noqa: E402

MESH = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=6)
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    model = ev.SurfaceModel.from_file(MESH)
    print(
        "| seed | true geometry (mm) | CAD (mm) | self-calibrated (mm) | calibrated - true (mm) | residual rms before "
        "/ after (mm) | steps | time (s) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    diffs = []
    for seed in range(args.seeds):
        t0 = time.perf_counter()
        r = trial(model, seed, args.frames)
        dt = time.perf_counter() - t0
        res = r["result"]
        diffs.append(r["calibrated"] - r["true"])
        print(
            f"| {seed} | {r['true']:.3f} | {r['cad']:.3f} | {r['calibrated']:.3f} | {diffs[-1]:+.3f} | "
            f"{res.rms_before:.3f} / {res.rms:.3f} | "
            f"{res.iterations} | {dt:.1f} |"
        )
    print(f"\nlargest calibrated - true: {max(diffs):+.3f} mm")


if __name__ == "__main__":
    main()
