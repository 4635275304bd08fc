"""The SIMD switch: ECHOVOX_SIMD caps the dispatch level at import (never above the CPU), and
every level this machine can run gives the same bits: reconstruction (PLUS-compatible and
double, nearest and linear, every compounding, fans, hole filling), echo detection (every
method and envelope), the recording codec, the narrow band's closest points, ICP and the
bone tracker."""

import os
import subprocess
import sys

import numpy as np
import pytest

import echovox as ev
from echovox import _core
from echovox.demo import sample_bone, sample_sequence

LEVELS = [lv for lv in ev.simd.LEVELS if ev.simd.LEVELS.index(lv) <= ev.simd.LEVELS.index(ev.best_simd_level())]


@pytest.fixture
def at_level():
    """Runs a function at each level this CPU has; restores the level afterwards."""
    before = ev.simd_level()

    def run(fn):
        out = {}
        for lv in LEVELS:
            assert _core.set_simd_level(lv) == lv
            out[lv] = fn()
        return out

    yield run
    _core.set_simd_level(before)


def same_bits(results):
    first = next(iter(results.values()))
    for lv, r in results.items():
        for a, b in zip(first, r):
            a, b = np.asarray(a), np.asarray(b)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), lv


def test_the_environment_caps_the_level_at_import():
    env = dict(os.environ)
    for wanted, expect in (
        ("scalar", "scalar"),
        ("AVX2", min("avx2", ev.best_simd_level(), key=ev.simd.LEVELS.index)),
        ("avx512", ev.best_simd_level()),
    ):
        env["ECHOVOX_SIMD"] = wanted
        r = subprocess.run(
            [sys.executable, "-c", "import echovox; print(echovox.simd_level())"],
            env=env,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0 and r.stdout.strip() == expect, (wanted, r.stdout, r.stderr)
    env["ECHOVOX_SIMD"] = "sse4"
    r = subprocess.run(
        [sys.executable, "-c", "import echovox; print(echovox.simd_level())"], env=env, capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.strip() == ev.best_simd_level() and "ECHOVOX_SIMD must be one of" in r.stderr
    with pytest.raises(ValueError, match="scalar, avx2 or avx512"):
        _core.set_simd_level("neon")


def test_reconstruction_is_the_same_at_every_level(at_level):
    seq = sample_sequence(frames=24, width=96, height=72)
    repo = ev.TransformRepository()
    repo.set_from_sequence(seq)
    repo.set("ImageToProbe", np.fromstring(seq.fields["ImageToProbeTransform"], sep=" ").reshape(4, 4))
    poses = repo.get("ImageToReference")[0]
    cases = []
    for plus in (False, True):
        for interp in ("nearest", "linear"):
            for comp in ("mean", "max", "latest"):
                cases.append(dict(interpolation=interp, compounding=comp, plus_compatible=plus))
        cases.append(
            dict(
                interpolation="linear",
                compounding="mean",
                plus_compatible=plus,
                fan={"origin": (48, -10), "angles_deg": (-30, 30), "radius_start": 10, "radius_stop": 90},
            )
        )

    def build():
        out = []
        for opts in cases:
            origin, dims = ev.grid_from_frames(poses, seq.frame_size, 0.5, plus_compatible=opts["plus_compatible"])
            rec = ev.VolumeReconstructor(0.5, origin, dims, threads=1, **opts)
            rec.insert_many(seq.images, poses)
            vol = rec.volume()
            out += [vol.data, vol.accumulation if vol.accumulation is not None else np.zeros(1)]
            if opts["interpolation"] == "nearest" and opts["compounding"] == "mean":
                filled = rec.fill_holes([ev.HoleFilling("stick")])
                out.append(filled.data)
        return out

    same_bits(at_level(build))


def test_echo_detection_is_the_same_at_every_level(at_level):
    v, f = sample_bone(length=60.0, sections=20, around=16)
    model = ev.SurfaceModel(v, f)
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=12, seed=2)
    frames = [ev.amode.simulate_rf(brace, model, bone_to_brace, seed=k).frame for k in range(3)]
    pulse = ev.amode.barker_pulse(5e6, 50e6, 13)
    detectors = [
        ev.amode.EchoDetector(50e6, method=m, envelope=e, **({"template": pulse} if m == "matched" else {}))
        for m in ("onset", "peak", "matched")
        for e in ("rectified", "hilbert")
    ]
    detectors += [ev.amode.EchoDetector(50e6, method=m, zero_phase=True) for m in ("onset", "peak")]

    def detect():
        out = []
        for d in detectors:
            for fr in frames:
                e = d.detect(fr)
                out += [e.depth, e.confidence, e.valid]
                sig, env = d.filtered(fr)
                out += [sig, env]
        return out

    same_bits(at_level(detect))


def test_closest_points_icp_and_tracking_are_the_same_at_every_level(at_level):
    v, f = sample_bone(length=80.0, sections=40, around=32)
    rng = np.random.default_rng(4)
    q = v[f[rng.integers(0, len(f), 5000)]].mean(axis=1) + rng.normal(scale=1.5, size=(5000, 3))
    pts = v[f[rng.integers(0, len(f), 25)]].mean(axis=1) + rng.normal(scale=0.2, size=(25, 3))
    start = ev.transforms.from_rotvec(np.radians([1.0, -0.5, 0.5]), [0.6, -0.4, 0.3])
    frames = np.stack([pts + [0.0, 0.0, 0.02 * k] for k in range(30)])

    def run():
        # a model of its own each time: its band is built at that level
        model = ev.SurfaceModel(v, f, band=3.0)
        c = model.closest_points(q, 3.0)
        r = ev.icp(model, pts, start, tolerance=1e-6)
        walked = ev.icp(model, pts, start, tolerance=1e-6, correspondence="walk")
        states = ev.BoneTracker(model, np.eye(4)).update_many(frames, np.arange(30) * 0.01)
        exact = ev.BoneTracker(model, np.eye(4), correspondence="mesh").update_many(frames, np.arange(30) * 0.01)
        return (
            c.points,
            c.distance,
            c.triangle,
            c.smooth_normal,
            r.transform,
            r.iterations,
            walked.transform,
            walked.iterations,
            states.transform,
            states.status,
            exact.transform,
        )

    same_bits(at_level(run))


def test_recording_codec_is_the_same_at_every_level(at_level):
    rng = np.random.default_rng(4)
    frame = rng.integers(0, 256, (72, 128, 3), dtype=np.uint8)
    frame[20:40] = 17  # runs for the run finder
    flat = frame.reshape(-1)

    def encode():
        return [
            np.frombuffer(_core.deflate_frame(flat, strips, 1, rgb, 1)[0], np.uint8)
            for strips in (1, 3)
            for rgb in (False, True)
        ]

    same_bits(at_level(encode))


def test_reconstruction_of_plus_data_is_the_same_at_every_level(at_level, plus_images):
    seq = ev.io.read_sequence(plus_images / "SpinePhantomFreehand.igs.mha")
    configs = sorted(
        (plus_images.parent / "ConfigFiles" / "Testing").glob(
            "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_*.xml"
        )
    )
    assert len(configs) >= 4

    def build():
        return [ev.reconstruct(seq, c, plus_compatible=plus, threads=1).data for c in configs for plus in (True, False)]

    same_bits(at_level(build))
