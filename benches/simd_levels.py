"""The hot paths at every SIMD level this CPU has (ECHOVOX_SIMD's levels, set in-process), in
turns on the same data: steady-state per-frame insertion of compare.py's sweep (one thread, the
cases PLUS is quoted for), STICK hole filling, pose resampling beside scipy (compare.py's case). PLUS's figures are
those measured on a 2-core AMD EPYC with AVX2 and no AVX-512 (issue 19's table).

    python benches/simd_levels.py [--rounds 15]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare  # noqa: E402  (the sweep, the fan and the timing helpers)

import echovox as ev  # noqa: E402
from echovox import _core  # noqa: E402

#: PLUS/IGSIO's C++ reconstructor, one thread, ms per 820 x 616 frame, on the AVX2-only EPYC
PLUS_AVX2 = {"NN-MEAN": 7.01, "LN-MAX": 50.2, "NN-LATE fan": 1.71, "LN-MEAN fan": 13.6}
PLUS_STICK_AVX2 = 681.0  # ms, STICK (9, 1) at 0.5 mm


def levels() -> list[str]:
    best = ev.simd.LEVELS.index(ev.best_simd_level())
    return list(ev.simd.LEVELS[:best + 1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    before = ev.simd_level()
    lv = levels()
    images, mats, source = compare._spine()
    spacing = np.array([0.5, 0.5, 0.5])
    origin, dims = ev.grid_from_frames(mats, (images.shape[2], images.shape[1]), spacing)
    fan_opts = dict(fan=ev.Fan(**compare.TRUS_FAN), clip_rectangle=compare.TRUS_CLIP)
    setups = [("NN-MEAN", dict(interpolation="nearest", compounding="mean")),
              ("LN-MAX", dict(interpolation="linear", compounding="max")),
              ("NN-LATE fan", dict(interpolation="nearest", compounding="latest", **fan_opts)),
              ("LN-MEAN fan", dict(interpolation="linear", compounding="mean", **fan_opts))]
    rows, samplers = [], []
    for name, opts in setups:
        for plus in (True, False):
            for level in lv:
                def sample(opts=opts, plus=plus, level=level):
                    _core.set_simd_level(level)
                    r = ev.VolumeReconstructor(spacing, origin=origin, dimensions=dims, plus_compatible=plus, threads=1, **opts)
                    r.insert_many(images, mats)
                    t0 = time.perf_counter()
                    r.insert_many(images, mats)
                    return (time.perf_counter() - t0) / len(images)
                samplers.append(sample)
                rows.append(dict(case=name, path="PLUS-compatible" if plus else "double", level=level))
    stick = [ev.HoleFilling("stick", stick_length_limit=9, sticks=1)]
    filled = ev.VolumeReconstructor(spacing, origin=origin, dimensions=dims, plus_compatible=True, threads=1)
    filled.insert_many(images, mats)
    for level in lv:
        def stick_sample(level=level):
            _core.set_simd_level(level)
            t0 = time.perf_counter()
            filled.fill_holes(stick)
            return time.perf_counter() - t0
        samplers.append(stick_sample)
        rows.append(dict(case="STICK (9, 1)", path="PLUS-compatible", level=level))
    # compare.py's resampling case: 120,000 poses at 200 Hz, 1,000,000 sorted random query times
    t, poses = compare.trajectory(600.0)
    q = np.sort(np.random.default_rng(1).uniform(t[0], t[-1], 1_000_000))
    for level in lv:
        def resample_sample(level=level):
            _core.set_simd_level(level)
            t0 = time.perf_counter()
            ev.resample_poses(t, poses, q, max_gap=1.0)
            return time.perf_counter() - t0
        samplers.append(resample_sample)
        rows.append(dict(case=f"resample_poses ({len(t):,} poses -> {len(q):,})", path="-", level=level))

    def scipy_sample():
        t0 = time.perf_counter()
        compare.scipy_resample(t, poses, q)
        return time.perf_counter() - t0
    samplers.append(scipy_sample)  # in the turns too: the machine's spells fall on both alike
    times = compare.round_robin(samplers, args.rounds)
    scipy_t = statistics.median(times.pop())
    _core.set_simd_level(before)
    print(f"{source}, {len(images)} frames, one thread; medians of {args.rounds} turns; CPU best level {ev.best_simd_level()}")
    print("| case | path | level | echovox | PLUS (AVX2 EPYC) / scipy | ratio |")
    print("|---|---|---|---|---|---|")
    for r, ts in zip(rows, times):
        m = statistics.median(ts)
        if r["case"] in PLUS_AVX2:
            peer, ratio = f"{PLUS_AVX2[r['case']]:.2f} ms", PLUS_AVX2[r["case"]] / 1e3 / m
            ours = f"{m * 1e3:.2f} ms/frame"
        elif r["case"].startswith("STICK"):
            peer, ratio, ours = f"{PLUS_STICK_AVX2:.0f} ms", PLUS_STICK_AVX2 / 1e3 / m, f"{m * 1e3:.1f} ms"
        else:
            peer, ratio, ours = f"scipy {scipy_t * 1e3:.1f} ms", scipy_t / m, f"{m * 1e3:.2f} ms"
        print(f"| {r['case']} | {r['path']} | {r['level']} | {ours} | {peer} | {ratio:.1f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
