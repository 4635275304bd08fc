"""First calls beside warm ones (issue 30): each case runs in a fresh process (so that nothing is
built, cached or warmed before it), its inputs prepared before the clock starts; the first call,
then the median of the next ones. Cases: a SurfaceModel of the VHF tibia and its first 20,000
closest points (surface vertices moved 0.5 mm along their normals) beside trimesh's
`proximity.closest_point` on the same points (it too builds what it needs in its first call); a
fresh model and one 26-point ICP; a fresh BoneTracker's first frames on compare.py's swinging
tibia (and its frames 2000-3000, once the band's blocks it uses are built); a VolumeReconstructor's first frames of
compare.py's sweep; an EchoDetector's first frame.

    python benches/first_call.py [--runs 3] [--cases model,icp] [--engines old_tree/python,python]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TIBIA = HERE.parent.parent / "shared" / "data" / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl"

CASE = r"""
import json, sys, time
sys.path.insert(0, {here!r})
import numpy as np
import echovox as ev
case = {case!r}
out = {{}}
clock = time.perf_counter
if case in ("closest", "icp", "tracker", "model"):
    mesh = ev.io.read_mesh({tibia!r})
    v, f = mesh.vertices, mesh.faces
if case == "closest":
    idx = np.linspace(0, len(v) - 1, 20000).astype(int)
    helper = ev.SurfaceModel(v, f, band=None)
    q = v[idx] + 0.5 * helper.nearest_vertices(v[idx]).normal
    del helper
    t0 = clock(); m = ev.SurfaceModel(v, f); t1 = clock(); r = m.closest_points(q); t2 = clock()
    out["model_ms"], out["first_ms"] = (t1 - t0) * 1e3, (t2 - t1) * 1e3
    warm = []
    for _ in range(5):
        t = clock(); r2 = m.closest_points(q); warm.append(clock() - t)
    out["warm_ms"] = sorted(warm)[2] * 1e3
    out["same_bits"] = bool(np.array_equal(r.points, r2.points) and np.array_equal(r.distance, r2.distance))
    t = clock(); m.build_band(); out["band_build_ms"] = (clock() - t) * 1e3
    warm = []
    for _ in range(5):
        t = clock(); r3 = m.closest_points(q); warm.append(clock() - t)
    out["warm_built_ms"] = sorted(warm)[2] * 1e3
    same = np.array_equal(r.points, r3.points) and np.array_equal(r.distance, r3.distance)
    out["same_bits"] = out["same_bits"] and bool(same)
    plain = ev.SurfaceModel(v, f, band=None)
    t = clock(); plain.closest_points(q); out["tree_only_ms"] = (clock() - t) * 1e3
    try:
        import trimesh
        tm = trimesh.Trimesh(v, f, process=False)
        t = clock(); trimesh.proximity.closest_point(tm, q); out["trimesh_first_ms"] = (clock() - t) * 1e3
        t = clock(); trimesh.proximity.closest_point(tm, q); out["trimesh_second_ms"] = (clock() - t) * 1e3
    except ImportError:
        pass
elif case == "model":
    # the making alone, with its page faults and CPU time (fresh memory is most of it on a VM)
    import resource
    helper = ev.SurfaceModel(v, f, band=None)
    del helper
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    t0 = clock(); m = ev.SurfaceModel(v, f); t1 = clock()
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    out["model_ms"], out["page_faults"] = (t1 - t0) * 1e3, r1.ru_minflt - r0.ru_minflt
    out["user_ms"], out["system_ms"] = (r1.ru_utime - r0.ru_utime) * 1e3, (r1.ru_stime - r0.ru_stime) * 1e3
elif case == "icp":
    import compare
    helper = ev.SurfaceModel(v, f, band=None)
    pts, truth, start, noisy = compare._tibia_problems(helper, 1, 26, 0.3, 1.0, 1.0, seed=7)[0]
    del helper
    t0 = clock(); m = ev.SurfaceModel(v, f); t1 = clock(); ev.icp(m, pts, start); t2 = clock()
    out["model_ms"], out["first_icp_ms"] = (t1 - t0) * 1e3, (t2 - t1) * 1e3
    warm = []
    for _ in range(9):
        t = clock(); ev.icp(m, pts, start); warm.append(clock() - t)
    out["warm_icp_ms"] = sorted(warm)[4] * 1e3
elif case == "tracker":
    import compare
    m = ev.SurfaceModel(v, f)
    frames, times, poses = compare.swinging_tibia(ev.SurfaceModel(v, f, band=None), 3000)
    tr = ev.BoneTracker(m, poses[0])
    each = []
    for k in range(3000):
        t = clock(); tr.update(frames[k], timestamp=times[k]); each.append(clock() - t)
    out["first_ms"], out["second_ms"] = each[0] * 1e3, each[1] * 1e3
    out["warm_ms"] = sorted(each[10:60])[25] * 1e3
    # frames 2000-3000 (20-30 s of tracking at 100 frames/s): the blocks the bone's points
    # reach have been asked for often enough to be built in the background
    out["late_ms"] = sorted(each[2000:])[500] * 1e3
    out["blocks_built"] = m.band_stats.blocks_built
elif case == "reconstructor":
    import compare
    frames, i2r = compare._spine()[:2]
    rec = ev.VolumeReconstructor(0.5, interpolation="nearest", compounding="mean")
    rec.fit_grid(i2r, (frames.shape[2], frames.shape[1]))
    each = []
    for k in range(len(frames)):
        t = clock(); rec.insert(frames[k], i2r[k]); each.append(clock() - t)
    out["first_ms"], out["second_ms"] = each[0] * 1e3, each[1] * 1e3
    out["warm_ms"] = sorted(each[2:])[len(each[2:]) // 2] * 1e3
elif case == "detector":
    rf = np.random.default_rng(1).normal(size=(30, 1500)).astype(np.float32)
    det = ev.amode.EchoDetector(50e6, 1540.0)
    each = []
    for _ in range(30):
        t = clock(); det.detect(rf); each.append(clock() - t)
    out["first_ms"], out["second_ms"] = each[0] * 1e3, each[1] * 1e3
    out["warm_ms"] = sorted(each[2:])[len(each[2:]) // 2] * 1e3
print(json.dumps(out))
"""


def run_case(case: str, engine: str | None = None) -> dict:
    code = CASE.format(here=str(HERE), case=case, tibia=str(TIBIA))
    env = dict(os.environ, PYTHONPATH=engine) if engine else None
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument(
        "--cases",
        default="closest,icp,tracker,reconstructor,detector",
        help="also: model (its making alone, page faults, CPU time)",
    )
    p.add_argument(
        "--engines",
        help="folders holding an echovox package each (PYTHONPATH), comma-separated: each case runs "
        "in every one of them, in turns, process by process",
    )
    a = p.parse_args()
    engines = a.engines.split(",") if a.engines else [None]
    for case in a.cases.split(","):
        by_engine = {e: [] for e in engines}
        for _ in range(a.runs):
            for e in engines:
                by_engine[e].append(run_case(case, e))
        for e, runs in by_engine.items():
            report(f"{case} [{e}]" if e else case, runs)
    return 0


def report(label: str, runs: list) -> None:
    """Prints each figure's median (range) over the runs, and the flags true in all."""
    keys = [k for k in runs[0] if not isinstance(runs[0][k], bool)]
    cells = ", ".join(
        f"{k} {statistics.median(r[k] for r in runs):.1f} ({min(r[k] for r in runs):.1f}-{max(r[k] for r in runs):.1f})"
        for k in keys
    )
    flags = {k: all(r[k] for r in runs) for k in runs[0] if isinstance(runs[0][k], bool)}
    print(f"{label}: {cells}" + (f"; {flags}" if flags else ""), flush=True)


if __name__ == "__main__":
    sys.exit(main())
