"""The hot paths at every SIMD level this CPU has (ECHOVOX_SIMD's levels, set in-process), in
turns on the same data: steady-state per-frame insertion of compare.py's sweep (one thread, the
cases PLUS is quoted for), STICK hole filling, pose resampling and echo detection beside scipy (compare.py's
cases, scipy in the same turns). PLUS's figures are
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

#: PLUS/IGSIO's C++ reconstructor, one thread, ms per 820 x 616 frame, timed side by side with
#: echovox on the AVX2-only EPYC (../shared/data/plus/peer_timings.json; empty without it)
PLUS_AVX2, _PLUS_STICK, _, _ = compare.plus_quoted()
PLUS_STICK_AVX2 = _PLUS_STICK.get(0.5)  # ms, STICK (9, 1) at 0.5 mm
PLUS_NAME = "PLUS (AVX2 EPYC, side by side, peer_timings.json)"
#: echo detection calls per turn (one call is too short to time alone between the long cases)
BURST = 20


def levels() -> list[str]:
    best = ev.simd.LEVELS.index(ev.best_simd_level())
    return list(ev.simd.LEVELS[: best + 1])


def measure(rounds: int, level_names: list[str] | None = None) -> tuple[list[dict], str]:
    """Every case at each level (all the CPU has by default), in turns: rows with the case, path,
    level, echovox's median and the peer's (PLUS quoted, or scipy timed in the same turns), and
    the header line naming the data."""
    before = ev.simd_level()
    lv = level_names or levels()
    images, mats, source = compare._spine()
    spacing = np.array([0.5, 0.5, 0.5])
    origin, dims = ev.grid_from_frames(mats, (images.shape[2], images.shape[1]), spacing)
    fan_opts = dict(fan=ev.Fan(**compare.TRUS_FAN), clip_rectangle=compare.TRUS_CLIP)
    setups = [
        ("NN-MEAN", dict(interpolation="nearest", compounding="mean")),
        ("LN-MAX", dict(interpolation="linear", compounding="max")),
        ("NN-LATE fan", dict(interpolation="nearest", compounding="latest", **fan_opts)),
        ("LN-MEAN fan", dict(interpolation="linear", compounding="mean", **fan_opts)),
    ]
    rows, samplers = [], []
    for name, opts in setups:
        for plus in (True, False):
            for level in lv:

                def sample(opts=opts, plus=plus, level=level):
                    _core.set_simd_level(level)
                    r = ev.VolumeReconstructor(
                        spacing, origin=origin, dimensions=dims, plus_compatible=plus, threads=1, **opts
                    )
                    r.insert_many(images, mats)
                    t0 = time.perf_counter()
                    r.insert_many(images, mats)
                    return (time.perf_counter() - t0) / len(images)

                samplers.append(sample)
                rows.append(
                    dict(
                        case=name,
                        path="PLUS-compatible" if plus else "double",
                        level=level,
                        peer=PLUS_AVX2[name] / 1e3 if name in PLUS_AVX2 else None,
                        peer_name=PLUS_NAME,
                        unit="ms/frame",
                    )
                )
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
        rows.append(
            dict(
                case="STICK (9, 1)",
                path="PLUS-compatible",
                level=level,
                peer=PLUS_STICK_AVX2 / 1e3 if PLUS_STICK_AVX2 else None,
                peer_name=PLUS_NAME,
                unit="ms",
            )
        )
    # the peers timed in the same turns, so that the machine's spells fall on both alike
    peers = []
    # compare.py's resampling case: 120,000 poses at 200 Hz, 1,000,000 sorted random query times
    t, poses = compare.trajectory(600.0)
    q = np.sort(np.random.default_rng(1).uniform(t[0], t[-1], 1_000_000))
    resample_rows = []
    for level in lv:

        def resample_sample(level=level):
            _core.set_simd_level(level)
            # the second of two calls: the first after another case pays the page faults of a
            # fresh 128 MB output (30-80 ms here, with the machine's memory state), as scipy's does
            ev.resample_poses(t, poses, q, max_gap=1.0)
            t0 = time.perf_counter()
            ev.resample_poses(t, poses, q, max_gap=1.0)
            return time.perf_counter() - t0

        samplers.append(resample_sample)
        rows.append(
            dict(
                case=f"resample_poses ({len(t):,} poses -> {len(q):,})",
                path="-",
                level=level,
                peer_name="scipy Slerp + np.interp",
                unit="ms",
            )
        )
        resample_rows.append(rows[-1])

    def scipy_resample():
        compare.scipy_resample(t, poses, q)
        t0 = time.perf_counter()
        compare.scipy_resample(t, poses, q)
        return time.perf_counter() - t0

    peers.append((scipy_resample, resample_rows))
    # compare.py's echo detection case: one 30 x 1500 int16 frame, the default onset method
    _, frame, _, onset, _, scipy_onset = compare.amode_setup()
    detect_rows = []
    for level in lv:

        def detect_sample(level=level):
            _core.set_simd_level(level)
            t0 = time.perf_counter()
            for _ in range(BURST):
                onset.detect(frame)
            return (time.perf_counter() - t0) / BURST

        samplers.append(detect_sample)
        rows.append(
            dict(
                case="echo detection (30 x 1500 int16, onset)",
                path="-",
                level=level,
                peer_name="scipy.signal + numpy",
                unit="us",
            )
        )
        detect_rows.append(rows[-1])

    def scipy_detect():
        t0 = time.perf_counter()
        for _ in range(BURST):
            scipy_onset()
        return (time.perf_counter() - t0) / BURST

    peers.append((scipy_detect, detect_rows))
    times = compare.round_robin(samplers + [p for p, _ in peers], rounds)
    for (_, owners), ts in zip(peers, times[len(samplers) :]):
        for r in owners:
            r["peer"] = statistics.median(ts)
    for r, ts in zip(rows, times):
        r["ours"] = statistics.median(ts)
    _core.set_simd_level(before)
    return (
        rows,
        f"{source}, {len(images)} frames, one thread; medians of {rounds} turns; CPU best level {ev.best_simd_level()}",
    )


def table(rows: list[dict]) -> list[str]:
    """The markdown table of `measure`'s rows."""
    scale = {"ms/frame": 1e3, "ms": 1e3, "us": 1e6}
    out = ["| case | path | level | echovox | peer | peer time | ratio |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        k = scale[r["unit"]]
        peer_unit = "ms" if r["unit"] == "ms/frame" else r["unit"]
        if r["peer"] is None:  # no peer_timings.json here
            out.append(f"| {r['case']} | {r['path']} | {r['level']} | {r['ours'] * k:.2f} {r['unit']} | - | - | - |")
            continue
        out.append(
            f"| {r['case']} | {r['path']} | {r['level']} | {r['ours'] * k:.2f} {r['unit']} | {r['peer_name']} | "
            f"{r['peer'] * k:.2f} {peer_unit} | {r['peer'] / r['ours']:.1f}x |"
        )
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--levels", help="comma-separated levels to run (default: every level the CPU has)")
    args = ap.parse_args()
    chosen = args.levels.split(",") if args.levels else None
    if chosen and any(x not in levels() for x in chosen):
        ap.error(f"--levels must be among {', '.join(levels())} on this CPU")
    rows, header = measure(args.rounds, chosen)
    print(header)
    print("\n".join(table(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
