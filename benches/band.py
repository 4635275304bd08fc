"""Exact closest points through the narrow band against the BVH, and what that does to the
registration calls, side by side in one process on the VHF tibia (59,456 triangles):

- the band's build (all cores) and what it holds;
- 200,000 random closest-point queries within 5 mm of the surface on one thread
  (`SurfaceModel.closest_points`, band and `band=None`), checked equal bit for bit;
- the call overhead: `echovox.icp` and `BoneTracker.update` with no work to do (every point
  NaN), and Python's own empty call;
- 25-point ICP from 1 mm / 1 deg and 5 mm / 5 deg off (compare.py's problems) with the band,
  without it, and small_gicp / Open3D when installed, in turns (each tool over all problems,
  three rounds);
- the same with `correspondence="walk"` (closest points walked on the mesh between steps, exact
  at the end), and how many of the walked results are the exact ones' bits;
- BoneTracker over compare.py's swinging tibia (25 points, 100 frames/s): `update_many` and
  `update` called frame by frame, with exact pairs and walked ones;
- with --cells, the cell size's trade-off: for cells of 0.5 to 1.4 times the mean edge, the
  build time, memory and candidates per cell, the random queries and the 1 mm ICP calls.

    RAYON_NUM_THREADS=1 python benches/band.py [--quick] [--cells]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import echovox as ev  # noqa: E402
from compare import _tibia_problems, cpu_features, registration_peers, swinging_tibia  # noqa: E402


def per_call(f, n: int, rounds: int = 5) -> float:
    """Median over rounds of the time per call of `f` (seconds)."""
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        times.append((time.perf_counter() - t0) / n)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cells", action="store_true", help="measure the cell size's trade-off as well")
    args = ap.parse_args()
    path = (
        Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data"))
        / "meshes"
        / "VHF_Left_Bone_Tibia_smooth.stl"
    )
    model = ev.SurfaceModel.from_file(path)
    plain = ev.SurfaceModel.from_file(path, band=None)
    print(
        f"CPU: {cpu_features()}; RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS', 'all')}; "
        f"ECHOVOX_SIMD={os.environ.get('ECHOVOX_SIMD', 'best')}"
    )
    t0 = time.perf_counter()
    stats = model.build_band()
    print(
        f"band: built in {time.perf_counter() - t0:.2f} s; {stats.cells} cells of {stats.cell:.3f} mm reaching "
        f"{stats.reach} mm, "
        f"{stats.mean_candidates:.1f} triangles per cell (at most {stats.max_candidates}), {stats.bytes / 2**20:.1f} "
        f"MiB"
    )

    rng = np.random.default_rng(1)
    v, f = model.vertices, model.faces
    n = 50_000 if args.quick else 200_000
    on = v[f[rng.integers(0, len(f), n)]].mean(axis=1)
    d = rng.normal(size=on.shape)
    d /= np.linalg.norm(d, axis=1)[:, None]
    q = np.ascontiguousarray(on + d * rng.uniform(0, 5, size=(n, 1)))
    rates = {"band": [], "BVH": []}
    for _ in range(3):
        for name, m in (("band", model), ("BVH", plain)):
            t0 = time.perf_counter()
            out = m.closest_points(q, 5.0)
            rates[name].append(n / (time.perf_counter() - t0))
            if name == "band":
                banded = out
            else:
                same = all(np.array_equal(getattr(banded, k), getattr(out, k), equal_nan=True) for k in vars(out))
    print(
        f"closest points within 5 mm, {n} random queries: band {statistics.median(rates['band']) / 1e6:.2f} M/s, "
        f"BVH {statistics.median(rates['BVH']) / 1e6:.3f} M/s "
        f"({statistics.median(rates['band']) / statistics.median(rates['BVH']):.1f}x), "
        f"same bits: {same}"
    )

    nan = np.full((25, 3), np.nan)
    tracker = ev.BoneTracker(model, np.eye(4))
    calls = 5_000 if args.quick else 20_000
    print(
        f"empty call: echovox.icp {per_call(lambda: ev.icp(model, nan, np.eye(4)), calls) * 1e6:.2f} us, "
        f"BoneTracker.update {per_call(lambda: tracker.update(nan, timestamp=0.0), calls) * 1e6:.2f} us, "
        f"Python's empty call {per_call(lambda: None, calls) * 1e6:.2f} us"
    )

    tools = {
        "echovox icp (band)": lambda pts, init: ev.icp(model, pts, init, tolerance=1e-4).transform,
        "echovox icp (BVH)": lambda pts, init: ev.icp(plain, pts, init, tolerance=1e-4).transform,
        "echovox icp (walk)": lambda pts, init: (
            ev.icp(model, pts, init, tolerance=1e-4, correspondence="walk").transform
        ),
    }
    tools |= {
        k: (lambda run: lambda pts, init: run(pts, init, 10.0, 1e-4))(run)
        for k, run in registration_peers(model).items()
    }
    for mm in (1.0, 5.0):
        problems = _tibia_problems(model, 30 if args.quick else 100, 25, 0.3, mm, mm, seed=25 + int(mm))
        times = {k: [] for k in tools}
        iterations = [ev.icp(model, pts, init, tolerance=1e-4).iterations for pts, _, init, _ in problems]
        walked_same = sum(
            np.array_equal(tools["echovox icp (band)"](pts, init), tools["echovox icp (walk)"](pts, init))
            for pts, _, init, _ in problems
        )
        # the tools in turns, each over every problem at a time (one tool's call between two
        # of another's would leave it a cold cache: Open3D's 9 ms calls evict the others' data)
        for _ in range(3):
            for name, run in tools.items():
                for pts, _, init, _ in problems:
                    t0 = time.perf_counter()
                    run(pts, init)
                    times[name].append(time.perf_counter() - t0)
        med = {k: statistics.median(t) for k, t in times.items()}
        print(
            f"25-point ICP from {mm:g} mm / {mm:g} deg (mean {np.mean(iterations):.2f} steps): "
            + ", ".join(f"{k} {t * 1e6:.0f} us" for k, t in med.items())
            + "".join(
                f"; band vs {k} {med[k] / med['echovox icp (band)']:.2f}x" for k in med if not k.startswith("echovox")
            )
            + "".join(
                f"; walk vs {k} {med[k] / med['echovox icp (walk)']:.2f}x" for k in med if not k.startswith("echovox")
            )
            + f"; walk vs band {med['echovox icp (band)'] / med['echovox icp (walk)']:.2f}x, the same bits in "
            f"{walked_same} of {len(problems)}"
        )

    if args.cells:
        cell_sizes(path, q, _tibia_problems(model, 30 if args.quick else 100, 25, 0.3, 1.0, 1.0, seed=26))

    frames, t, poses = swinging_tibia(model, 1000 if args.quick else 5000)
    rates = {(c, k): [] for c in ("mesh", "walk") for k in ("update_many", "update")}
    for _ in range(3):
        for c in ("mesh", "walk"):
            tr = ev.BoneTracker(model, poses[0], correspondence=c)
            t0 = time.perf_counter()
            tr.update_many(frames, t)
            rates[c, "update_many"].append(len(t) / (time.perf_counter() - t0))
            tr = ev.BoneTracker(model, poses[0], correspondence=c)
            t0 = time.perf_counter()
            for fr, tt in zip(frames, t):
                tr.update(fr, timestamp=tt)
            rates[c, "update"].append(len(t) / (time.perf_counter() - t0))
    for c in ("mesh", "walk"):
        print(
            f"BoneTracker ({c}), {len(t)} frames of 25 points: update_many "
            f"{statistics.median(rates[c, 'update_many']):,.0f} frames/s, "
            f"update frame by frame {statistics.median(rates[c, 'update']):,.0f} frames/s"
        )


def cell_sizes(path: Path, q: np.ndarray, problems: list) -> None:
    """The band's cell size against what it costs and gives: build (all of it), memory,
    candidates per cell, random queries and 1 mm ICP calls (each problem in turn), per cell of
    0.5 to 1.4 times the mean edge."""
    mean_edge = ev.SurfaceModel.from_file(path)._core.mean_edge
    print(
        "cell (x mean edge) | cell mm | build s | MiB | candidates per cell (most) | random queries M/s | 1 mm ICP us"
    )
    for factor in (0.5, 0.7, 1.0, 1.4):
        m = ev.SurfaceModel.from_file(path, band_cell=factor * mean_edge)
        t0 = time.perf_counter()
        stats = m.build_band()
        build = time.perf_counter() - t0
        rate = []
        for _ in range(3):
            t0 = time.perf_counter()
            m.closest_points(q, 5.0)
            rate.append(len(q) / (time.perf_counter() - t0))
        icp = []
        for _ in range(3):
            for pts, _, init, _ in problems:
                t0 = time.perf_counter()
                ev.icp(m, pts, init, tolerance=1e-4)
                icp.append(time.perf_counter() - t0)
        print(
            f"{factor:g} | {stats.cell:.3f} | {build:.1f} | {stats.bytes / 2**20:.0f} | {stats.mean_candidates:.1f} "
            f"({stats.max_candidates}) | "
            f"{statistics.median(rate) / 1e6:.2f} | {statistics.median(icp) * 1e6:.0f}"
        )
        del m


if __name__ == "__main__":
    main()
