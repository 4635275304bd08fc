"""The release profile's link-time optimisation and codegen units against build time and the hot
paths: builds the extension from nothing and the criterion benches under each setting (each in a
target folder of its own, so every build starts cold as `pip install .` does), then runs the
benches' binaries in turns, setting after setting, and prints the medians.

    python benches/build_profiles.py [--rounds 2] [--work /tmp/echovox-profiles]

Takes about 25 minutes on 2 cores; the geometric mean of each bench binary's functions is
given as a ratio of times to the profile's (below 1 is faster). The figures go into benches/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = {  # name: (lto, codegen-units)
    "thin LTO, 1 unit (the profile)": ("thin", "1"),
    "no LTO, 16 units (cargo's default)": ("false", "16"),
    "fat LTO, 1 unit": ("fat", "1"),
}
BENCHES = ["volume", "amode", "resample", "savgol"]


def slug(name: str) -> str:
    return re.sub(r"\W+", "-", name).strip("-")


def env_for(lto: str, units: str, target: Path) -> dict[str, str]:
    env = dict(os.environ, CARGO_TARGET_DIR=str(target))
    for profile in ("RELEASE", "BENCH"):
        env[f"CARGO_PROFILE_{profile}_LTO"] = lto
        env[f"CARGO_PROFILE_{profile}_CODEGEN_UNITS"] = units
    return env


def timed(cmd: list[str], env: dict[str, str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start


def bench_binaries(target: Path) -> dict[str, Path]:
    found = {}
    for name in BENCHES:
        exes = [
            p
            for p in (target / "release" / "deps").glob(f"{name}-*")
            if p.is_file() and os.access(p, os.X_OK) and p.suffix == ""
        ]
        found[name] = max(exes, key=lambda p: p.stat().st_mtime)
    return found


def run_bench(exe: Path, out: Path) -> dict[str, float]:
    """Criterion's point estimates of the median (ns) for each bench function of ``exe``."""
    subprocess.run(
        [str(exe), "--bench", "--warm-up-time", "1", "--measurement-time", "2", "--noplot"],
        cwd=ROOT,
        env=dict(os.environ, CRITERION_HOME=str(out)),
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    medians = {}
    for est in out.glob("**/new/estimates.json"):
        bench = json.loads((est.parent / "benchmark.json").read_text())
        medians[bench["full_id"]] = json.loads(est.read_text())["median"]["point_estimate"]
    return medians


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--work", default="/tmp/echovox-profiles")
    args = ap.parse_args()
    work = Path(args.work)
    builds, binaries = {}, {}
    for name, (lto, units) in SETTINGS.items():
        target = work / slug(name)
        env = env_for(lto, units, target)
        builds[name] = timed(["cargo", "build", "--release", "-p", "echovox-python"], env)
        timed(["cargo", "bench", "-p", "echovox-benches", "--no-run"], env)
        binaries[name] = bench_binaries(target)
        print(f"{name}: extension built from nothing in {builds[name]:.0f} s", flush=True)
    times: dict[str, dict[tuple[str, str], list[float]]] = {name: {} for name in SETTINGS}
    for r in range(args.rounds):
        for bench in BENCHES:
            for name in SETTINGS:  # in turns: each setting's binary, then the next's
                out = work / "criterion" / f"{r}-{bench}-{slug(name)}"
                for fn, ns in run_bench(binaries[name][bench], out).items():
                    times[name].setdefault((bench, fn), []).append(ns)
        print(f"round {r + 1} of {args.rounds} done", flush=True)
    base = next(iter(SETTINGS))
    print("\n| setting | extension built from nothing | " + " | ".join(f"`{b}` benches" for b in BENCHES) + " |")
    print("|---|---|" + "---|" * len(BENCHES))
    for name in SETTINGS:
        cells = []
        for bench in BENCHES:
            ratios = [
                statistics.median(v) / statistics.median(times[base][key])
                for key, v in times[name].items()
                if key[0] == bench
            ]
            cells.append(f"{statistics.geometric_mean(ratios):.3f}x the time ({len(ratios)})")
        print(f"| {name} | {builds[name]:.0f} s | " + " | ".join(cells) + " |")
    print("\nper bench function (median ns over the rounds):")
    for key in sorted(times[base]):
        print(
            f"  {key[0]} {key[1]}: "
            + ", ".join(f"{name.split(',')[0]} {statistics.median(times[name][key]):,.0f}" for name in SETTINGS)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
