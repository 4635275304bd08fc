"""Two builds of the engine side by side in one process, in turns: the way to tell whether an
engine change is faster on this shared, noisy machine, where the same build's speed drifts by
20-30% over minutes and two processes run minutes apart cannot be compared.

Each build's `_core` library is loaded as a module of its own (a copy of the file, so each keeps
its own statics); before each sample every `echovox` module's `_core` is pointed at the build
being timed, so the objects of that sample are made by it. Cases: compare.py's reconstruction
sweep (SpinePhantomFreehand, PLUS's configurations, both paths, one thread; per-frame time of a
second pass of the 21 frames) and the BoneTracker over compare.py's swinging tibia (3,000 frames,
`update_many`, a model per build with its band built whole beforehand). Each case
reports both medians, their ratio, and whether the two builds gave the same volume bits or the
same poses.

    cp python/echovox/_core.abi3.so /tmp/before.so     # then change, rebuild, and
    python benches/engine_ab.py --before /tmp/before.so [--after other.so] [--rounds 9]
        [--cases nn-mean nn-late ln-mean ln-max tracker]
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare  # noqa: E402  (the sweep, the fan, the swinging tibia and the rounds in turns)

import echovox as ev  # noqa: E402
from echovox import _core as installed  # noqa: E402

MESHES = Path(__file__).resolve().parents[2] / "shared" / "data" / "meshes"
RECONSTRUCTION = {
    "nn-mean": dict(interpolation="nearest", compounding="mean"),
    "nn-late": dict(interpolation="nearest", compounding="latest", fan=True),
    "ln-mean": dict(interpolation="linear", compounding="mean", fan=True),
    "ln-max": dict(interpolation="linear", compounding="max"),
}


def load(path: Path, into: Path):
    """The engine library at `path` as a module of its own (loaded from a copy in `into`)."""
    into.mkdir(parents=True, exist_ok=True)
    copy = into / "_core.abi3.so"
    shutil.copy(path, copy)
    spec = importlib.util.spec_from_file_location("echovox._core", copy)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def use(engine) -> None:
    """Points every loaded echovox module that holds the engine at `engine`."""
    for name, module in list(sys.modules.items()):
        if name.startswith("echovox") and getattr(module, "_core", None) is not None and name != "echovox._core":
            module._core = engine


def reconstruction_sampler(name: str, plus: bool):
    images, mats, _ = compare._spine()
    spacing = np.array([0.5, 0.5, 0.5])
    origin, dims = ev.grid_from_frames(mats, (images.shape[2], images.shape[1]), spacing)
    opts = dict(RECONSTRUCTION[name])
    if opts.pop("fan", False):
        opts.update(fan=ev.Fan(**compare.TRUS_FAN), clip_rectangle=compare.TRUS_CLIP)

    def sample(engine):
        r = ev.VolumeReconstructor(spacing, origin=origin, dimensions=dims, plus_compatible=plus, threads=1, **opts)
        r.insert_many(images, mats)
        t0 = time.perf_counter()
        r.insert_many(images, mats)
        ms = (time.perf_counter() - t0) / len(images) * 1e3
        return ms, r.volume(accumulation=False).data.tobytes()

    return sample


def tracker_sampler():
    path = MESHES / "VHF_Left_Bone_Tibia_smooth.stl"
    models, state = {}, {}

    def sample(engine):
        # one model per build, its band built whole before the first sample (not timed)
        if id(engine) not in models:
            models[id(engine)] = ev.SurfaceModel.from_file(path)
            models[id(engine)].build_band()
        model = models[id(engine)]
        if "frames" not in state:
            state["frames"] = compare.swinging_tibia(model, 3000)
        frames, t, poses = state["frames"]
        tr = ev.BoneTracker(model, poses[0])
        t0 = time.perf_counter()
        states = tr.update_many(frames, t)
        us = (time.perf_counter() - t0) / len(t) * 1e6
        return us, np.asarray(states.transform).tobytes()

    return sample


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", type=Path, required=True, help="the engine library to compare with (a _core .so)")
    ap.add_argument("--after", type=Path, help="the other one (default: the installed echovox._core)")
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument(
        "--cases", nargs="+", choices=[*RECONSTRUCTION, "tracker"], default=["nn-mean", "nn-late", "ln-mean"]
    )
    args = ap.parse_args()
    for p in (args.before, args.after):
        if p is not None and not p.is_file():
            sys.exit(f"error: no engine library at {p}")
    with tempfile.TemporaryDirectory() as tmp:
        engines = {"before": load(args.before, Path(tmp) / "before")}
        engines["after"] = load(args.after, Path(tmp) / "after") if args.after else installed
        samplers = []
        for case in args.cases:
            if case == "tracker":
                samplers.append(("tracker", "-", "us/frame", tracker_sampler()))
            else:
                for plus in (True, False):
                    path = "PLUS-compatible" if plus else "double"
                    samplers.append((case, path, "ms/frame", reconstruction_sampler(case, plus)))
        outputs = {}

        def timed(k, tag, sample):
            def run():
                use(engines[tag])
                t, outputs[(k, tag)] = sample(engines[tag])
                return t

            return run

        keys = [(k, tag) for k in range(len(samplers)) for tag in engines]
        runs = [timed(k, tag, samplers[k][3]) for k, tag in keys]
        times = dict(zip(keys, compare.round_robin(runs, args.rounds)))
        use(installed)
        print(f"{args.rounds} rounds in turns after a warm-up round, medians; CPU level {ev.simd_level()}")
        print("| case | path | before | after | before / after | same output |")
        print("|---|---|---|---|---|---|")
        for k, (case, path, unit, _) in enumerate(samplers):
            b, a = statistics.median(times[(k, "before")]), statistics.median(times[(k, "after")])
            same = outputs[(k, "before")] == outputs[(k, "after")]
            print(f"| {case} | {path} | {b:.3f} {unit} | {a:.3f} {unit} | {b / a:.3f} | {'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
