"""The tibia and the fibula tracked independently (``BonesPipeline``) beside one rigid model of
both (seed 004's), on simulated RF of a brace on the VHF tibia and fibula, the fibula sliding
1 mm and turning 3 degrees against the tibia (tests/test_two_bones.py's simulation).

    python benches/two_bones.py [--frames 100]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_two_bones import run  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    r = run(MESHES, args.frames)
    g = r["groups"]
    ok = np.isfinite(r["predicted"])
    q = r["relative"][ok] / r["predicted"][ok]
    print(
        f"{args.frames} frames at 100 frames/s; {int((g == 'tibia').sum())} tibia and {int((g == 'fibula').sum())} "
        f"fibula transducers; "
        f"statuses { ({k: s.statuses.count('tracked') for k, s in r['states'].items()}) } tracked"
    )
    print("| quantity | median (mm) | max (mm) |")
    print("|---|---|---|")
    for name, v in (
        ("fibula's true motion against the tibia, at its echoes", r["motion"]),
        ("independent: fibula-to-tibia pose error", r["relative"]),
        ("independent: its predicted uncertainty (both poses)", r["predicted"]),
        ("independent: tibia pose error", r["tibia"]),
        ("rigid tibia-fibula model: tibia pose error", r["rigid_tibia"]),
    ):
        print(f"| {name} | {np.nanmedian(v):.3f} | {np.nanmax(v):.3f} |")
    print(
        f"\nrelative error over predicted uncertainty: median {np.median(q):.2f}, 90th percentile "
        f"{np.percentile(q, 90):.2f}, "
        f"95th {np.percentile(q, 95):.2f}"
    )


if __name__ == "__main__":
    main()
