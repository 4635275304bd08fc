"""Side-by-side comparison of echovox with the tools a user would otherwise pick, in one
process, on the same inputs. Writes benches/RESULTS.md (medians, ratios, machine).

    python benches/compare.py [--repeats 7] [--quick]

Each case checks that both tools give the same result before timing them.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import scipy
from scipy.signal import savgol_filter
from scipy.spatial.transform import Rotation, Slerp

import echovox as ev
from echovox import transforms as tf

HERE = Path(__file__).resolve().parent


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def trajectory(seconds: float, rate: float = 200.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    t = np.arange(n) / rate
    rv = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    tr = np.cumsum(rng.normal(0, 0.2, (n, 3)), axis=0)
    return t, tf.from_rotvec(rv, tr)


def scipy_resample(t, poses, q):
    slerp = Slerp(t, Rotation.from_matrix(poses[:, :3, :3]))
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = slerp(q).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(q, t, poses[:, k, 3])
    out[:, 3, 3] = 1.0
    return out


def case_resample(repeats, quick):
    t, poses = trajectory(60.0 if quick else 600.0)
    n_query = 100_000 if quick else 1_000_000
    q = np.sort(np.random.default_rng(1).uniform(t[0], t[-1], n_query))
    mine, valid = ev.resample_poses(t, poses, q, max_gap=1.0)
    ref = scipy_resample(t, poses, q)
    assert valid.all()
    diff = float(np.abs(mine - ref).max())
    assert diff < 1e-9, diff
    a = median_time(lambda: ev.resample_poses(t, poses, q, max_gap=1.0), repeats)
    b = median_time(lambda: scipy_resample(t, poses, q), repeats)
    return dict(case=f"resample_poses: {len(t):,} poses at 200 Hz -> {n_query:,} query times",
                peer="scipy Slerp + np.interp", ours=a, theirs=b, diff=diff)


def case_savgol(repeats, quick):
    n = 200_000 if quick else 2_000_000
    x = np.cumsum(np.random.default_rng(2).normal(size=(n, 3)), axis=0)
    mine = ev.savgol(x, 21, 3, axis=0)
    ref = savgol_filter(x, 21, 3, axis=0, mode="interp")
    diff = float(np.abs(mine - ref).max() / max(np.abs(ref).max(), 1.0))
    assert diff < 1e-12, diff
    a = median_time(lambda: ev.savgol(x, 21, 3, axis=0), repeats)
    b = median_time(lambda: savgol_filter(x, 21, 3, axis=0, mode="interp"), repeats)
    return dict(case=f"savgol: {n:,} x 3 samples, window 21, order 3", peer="scipy.signal.savgol_filter",
                ours=a, theirs=b, diff=diff, diff_kind="relative")


def case_savgol_stream(repeats, quick):
    n = 5_000 if quick else 20_000
    x = np.cumsum(np.random.default_rng(3).normal(size=(n, 3)), axis=0)

    def ours():
        s = ev.SavgolStream(21, 3, dim=3)
        return np.array([s.push(row) for row in x])

    def theirs():  # without echovox: refit the last full window at every new sample
        out = x.copy()
        for i in range(20, len(x)):
            out[i] = savgol_filter(x[i - 20: i + 1], 21, 3, axis=0, mode="interp")[-1]
        return out

    a_out, b_out = ours(), theirs()
    diff = float(np.abs(a_out[20:] - b_out[20:]).max() / np.abs(b_out).max())
    assert diff < 1e-12, diff
    a = median_time(ours, max(3, repeats // 2))
    b = median_time(theirs, max(3, repeats // 2))
    return dict(case=f"SavgolStream.push: {n:,} live samples of dim 3, window 21, one call per sample",
                peer="scipy savgol_filter on the last 21 samples, per sample", ours=a, theirs=b, diff=diff,
                diff_kind="relative")


CASES = [case_resample, case_savgol, case_savgol_stream]


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}; "
            f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
            f"echovox {ev.__version__}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="smaller inputs (a smoke run; does not write RESULTS.md)")
    ap.add_argument("--output", default=str(HERE / "RESULTS.md"))
    args = ap.parse_args(argv)
    rows = []
    for case in CASES:
        r = case(args.repeats, args.quick)
        r["ratio"] = r["theirs"] / r["ours"]
        print(f"{r['case']}: echovox {r['ours'] * 1e3:.2f} ms, {r['peer']} {r['theirs'] * 1e3:.2f} ms, "
              f"{r['ratio']:.1f}x, max diff {r['diff']:.1e}", flush=True)
        rows.append(r)
    if args.quick:
        return 0
    lines = [
        "# Benchmarks: echovox beside its peers",
        "",
        "Written by `python benches/compare.py` (do not edit by hand). Each row runs both tools in one",
        "process on the same input, checks that the results agree (max diff column), then times each",
        f"call {args.repeats} times after a warm-up; the table quotes medians. ratio = peer time / echovox time.",
        "The machine is shared and noisy: compare ratios, not absolute times.",
        "",
        f"- machine: {machine()}",
        f"- date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}",
        "",
        "| case | peer | echovox median | peer median | ratio | max diff |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        kind = f" ({r['diff_kind']})" if "diff_kind" in r else ""
        lines.append(f"| {r['case']} | {r['peer']} | {r['ours'] * 1e3:.2f} ms | {r['theirs'] * 1e3:.2f} ms | "
                     f"{r['ratio']:.1f}x | {r['diff']:.1e}{kind} |")
    Path(args.output).write_text("\n".join(lines) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
