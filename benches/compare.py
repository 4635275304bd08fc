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
from scipy.signal import savgol_coeffs, savgol_filter
from scipy.spatial.transform import Rotation, Slerp

import echovox as ev
from echovox import transforms as tf

HERE = Path(__file__).resolve().parent
# RESULTS.md below this line holds figures from other scripts (record_rate.py, tests/fuzzing.py),
# written up by hand; compare.py rewrites what is above it and keeps the rest
HAND_WRITTEN = "<!-- compare.py writes the sections above this line and keeps those below -->"


def median_time(fn, repeats: int, seconds: float = 0.0, most: int = 1000) -> float:
    """Median time of `fn` over at least `repeats` calls after a warm-up, and more (up to
    `most`) until the calls add up to `seconds`: the machine is shared, and its slow spells
    last seconds, so a short case needs samples spread over a few seconds for a stable median."""
    fn()  # warm-up
    times = []
    while len(times) < repeats or (sum(times) < seconds and len(times) < most):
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
    return dict(
        case=f"resample_poses: {len(t):,} poses at 200 Hz -> {n_query:,} query times",
        peer="scipy Slerp + np.interp",
        ours=a,
        theirs=b,
        diff=diff,
    )


def case_savgol(repeats, quick):
    n = 200_000 if quick else 2_000_000
    x = np.cumsum(np.random.default_rng(2).normal(size=(n, 3)), axis=0)
    mine = ev.savgol(x, 21, 3, axis=0)
    ref = savgol_filter(x, 21, 3, axis=0, mode="interp")
    diff = float(np.abs(mine - ref).max() / max(np.abs(ref).max(), 1.0))
    assert diff < 1e-12, diff
    a = median_time(lambda: ev.savgol(x, 21, 3, axis=0), repeats)
    b = median_time(lambda: savgol_filter(x, 21, 3, axis=0, mode="interp"), repeats)
    return dict(
        case=f"savgol: {n:,} x 3 samples, window 21, order 3",
        peer="scipy.signal.savgol_filter",
        ours=a,
        theirs=b,
        diff=diff,
        diff_kind="relative",
    )


def case_savgol_stream(repeats, quick):
    n = 5_000 if quick else 20_000
    x = np.cumsum(np.random.default_rng(3).normal(size=(n, 3)), axis=0)
    coeffs = savgol_coeffs(21, 3, pos=20, use="dot")  # once, as a user would

    def ours():
        push = ev.SavgolStream(21, 3, dim=3).push
        return np.array([push(row) for row in x])

    # without echovox: the coefficients computed once, a ring of the last 21 samples, one numpy dot a sample
    def theirs():
        w = len(coeffs)
        ring, out, dot = np.zeros((2 * w, x.shape[1])), [], np.dot
        for i, row in enumerate(x):
            j = i % w
            ring[j] = row
            ring[j + w] = row  # the window is always one contiguous slice
            out.append(dot(coeffs, ring[j + 1 : j + 1 + w]))
        return np.array(out)

    a_out, b_out = ours(), theirs()
    diff = float(np.abs(a_out[20:] - b_out[20:]).max() / np.abs(b_out).max())
    assert diff < 1e-12, diff
    a = median_time(ours, max(3, repeats // 2))
    b = median_time(theirs, max(3, repeats // 2))
    return dict(
        case=f"SavgolStream.push: {n:,} live samples of dim 3, window 21, one call per sample",
        peer="scipy savgol_coeffs once, then a numpy dot on a ring of the last 21 samples, per sample",
        ours=a,
        theirs=b,
        diff=diff,
        diff_kind="relative",
    )


def _spine():
    """SpinePhantomFreehand (21 frames of 820 x 616 uint8) and its ImageToReference, from the
    reference data when present; otherwise a synthetic sweep of the same size."""
    from pathlib import Path

    data = Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data")) / "plus"
    seq_path = data / "TestImages" / "SpinePhantomFreehand.igs.mha"
    if seq_path.is_file():
        seq = ev.io.read_sequence(seq_path)
        cfg = ev.io.read_plus_config(
            data / "ConfigFiles" / "Testing" / "PlusDeviceSet_VolumeReconstructionOnly_SpinePhantom_NN_MEAN.xml"
        )
        repo = ev.TransformRepository()
        repo.set_from_sequence(seq)
        repo.set("ImageToProbe", cfg.transforms["ImageToProbe"])
        mats, valid = repo.get("ImageToReference")
        return seq.images, mats[valid], "SpinePhantomFreehand (PLUS test data)"
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (21, 616, 820), dtype=np.uint8)
    poses = tf.from_rotvec(
        np.column_stack([np.linspace(0, 0.4, 21), np.zeros(21), np.zeros(21)]),
        np.column_stack([np.zeros(21), np.linspace(0, 30, 21), np.zeros(21)]),
    )
    return images, poses @ np.diag([0.08, 0.08, 0.08, 1.0]), "synthetic 820 x 616 sweep"


def _pixels_and_index(images, origin, spacing, mask=None):
    """Homogeneous pixel coordinates of a frame (of `mask`'s pixels, in row-major order, when
    given) and the Reference -> voxel index matrix."""
    h, w = images.shape[1:]
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    if mask is not None:
        u, v = u[mask], v[mask]
    pix = np.stack([u.ravel(), v.ravel(), np.zeros(u.size), np.ones(u.size)])
    to_index = np.diag(np.r_[1.0 / spacing, 1.0])
    to_index[:3, 3] = -origin / spacing
    return pix, to_index


def numpy_nn(images, mats, origin, dims, spacing, mode, mask=None):
    """The fastest plain-numpy reconstruction a Python user would write: all pixels of a frame
    (those of `mask`, when given) mapped at once, np.bincount for MEAN, fancy assignment for
    LATEST."""
    nx, ny, nz = dims
    pix, to_index = _pixels_and_index(images, origin, spacing, mask)
    n = nx * ny * nz
    total = np.zeros(n)
    count = np.zeros(n)
    latest = np.zeros(n, images.dtype)
    for img, m in zip(images, mats):
        p = np.floor((to_index @ m @ pix)[:3] + 0.5).astype(np.int64)
        ok = np.all((p >= 0) & (p < np.array([[nx], [ny], [nz]])), axis=0)
        flat = (p[2, ok] * ny + p[1, ok]) * nx + p[0, ok]
        vals = (img.ravel() if mask is None else img[mask])[ok]
        if mode == "mean":
            total += np.bincount(flat, weights=vals, minlength=n)
            count += np.bincount(flat, minlength=n)
        else:
            latest[flat] = vals
            count[flat] = 1
    if mode == "mean":
        # means rounded half up, as echovox rounds (np.round would round ties to even)
        return np.floor(np.divide(total, count, out=np.zeros(n), where=count > 0) + 0.5).astype(images.dtype), count
    return latest, count


def numpy_linear_mean(images, mats, origin, dims, spacing, mask=None):
    nx, ny, nz = dims
    pix, to_index = _pixels_and_index(images, origin, spacing, mask)
    n = nx * ny * nz
    total = np.zeros(n)
    weight = np.zeros(n)
    for img, m in zip(images, mats):
        p = (to_index @ m @ pix)[:3]
        f = np.floor(p)
        t = p - f
        f = f.astype(np.int64)
        vals = (img.ravel() if mask is None else img[mask]).astype(np.float64)
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    x, y, z = f[0] + dx, f[1] + dy, f[2] + dz
                    wgt = (t[0] if dx else 1 - t[0]) * (t[1] if dy else 1 - t[1]) * (t[2] if dz else 1 - t[2])
                    ok = (x >= 0) & (x < nx) & (y >= 0) & (y < ny) & (z >= 0) & (z < nz) & (wgt > 0)
                    flat = (z[ok] * ny + y[ok]) * nx + x[ok]
                    total += np.bincount(flat, weights=vals[ok] * wgt[ok], minlength=n)
                    weight += np.bincount(flat, weights=wgt[ok], minlength=n)
    return np.floor(np.divide(total, weight, out=np.zeros(n), where=weight > 0) + 0.5).astype(images.dtype), weight


# PLUS's C++ reconstructor, one thread, as the issues quote it (ms per 820 x 616 frame; not
# measured here unless ECHOVOX_PLUS_BIN is set, see plus_cases): on the AVX-512 Xeon of the
# reconstruction issue, and on the AVX2-only EPYC of issue 19; the figures of the machine kind
# that matches this CPU are quoted
def plus_quoted():
    """(per-frame ms of PLUS's C++ reconstructor by case, STICK ms by voxel size, where they come
    from, whether this CPU is of the kind they were measured on): the medians of the runs in
    ../shared/data/plus/peer_timings.json (PLUS timed side by side with echovox, one thread, on a
    2-core AVX2 EPYC); empty without that file. Ratios are printed only on that kind of CPU."""
    import json

    path = Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data")) / "plus" / "peer_timings.json"
    if not path.is_file():
        return {}, {}, "(no peer_timings.json here)", False
    runs = json.loads(path.read_text())["runs"]
    ms = {}
    for run in runs:
        for row in run["rows"]:
            ms.setdefault(row["case"], []).append(row["plus_ms"])
    per_frame = {case: statistics.median(v) for case, v in ms.items() if not case.startswith("STICK")}
    # the one STICK case PLUS was timed on: its 0.5 mm grid
    stick = {0.5: statistics.median(v) for case, v in ms.items() if case.startswith("STICK")}  # noqa: B035
    return (
        per_frame,
        stick,
        f"a 2-core AMD EPYC with AVX2 ({path.name}, {len(runs)} runs side by side)",
        "avx512f" not in cpu_features(),
    )


TRUS_FAN = dict(origin=(380, 20), angles_deg=(-45, 45), radius_start=120, radius_stop=360)
TRUS_CLIP = (192, 16, 420, 580)


def fan_mask(shape, fan, clip):
    """The pixels inside a clip rectangle and a fan, by echovox's definition (pixel spacing 1)."""
    h, w = shape
    col, row = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    dx, dy = col - fan["origin"][0], row - fan["origin"][1]
    r, angle = np.hypot(dx, dy), np.arctan2(dx, dy)
    a0, a1 = np.radians(fan["angles_deg"])
    inside = (dy >= 0) & (r >= fan["radius_start"]) & (r <= fan["radius_stop"]) & (angle >= a0) & (angle <= a1)
    x0, y0, sx, sy = clip
    return inside & (col >= np.ceil(x0)) & (col < np.ceil(x0 + sx)) & (row >= np.ceil(y0)) & (row < np.ceil(y0 + sy))


def reconstruction_cases(repeats, quick):
    images, mats, source = _spine()
    if quick:
        images, mats = images[:6], mats[:6]
    nframes = len(images)
    spacing = np.array([0.5, 0.5, 0.5])
    origin, dims = ev.grid_from_frames(mats, (images.shape[2], images.shape[1]), spacing)
    fan = ev.Fan(**TRUS_FAN)
    mask = fan_mask(images.shape[1:], TRUS_FAN, TRUS_CLIP)
    fan_opts = dict(fan=fan, clip_rectangle=TRUS_CLIP)
    full = images.shape[1] * images.shape[2]
    rows = []
    setups = [
        (
            "NN-MEAN",
            dict(interpolation="nearest", compounding="mean"),
            full,
            lambda: numpy_nn(images, mats, origin, dims, spacing, "mean"),
        ),
        (
            "NN-LATE",
            dict(interpolation="nearest", compounding="latest"),
            full,
            lambda: numpy_nn(images, mats, origin, dims, spacing, "latest"),
        ),
        (
            "NN-LATE fan",
            dict(interpolation="nearest", compounding="latest", **fan_opts),
            int(mask.sum()),
            lambda: numpy_nn(images, mats, origin, dims, spacing, "latest", mask),
        ),
        (
            "LN-MEAN",
            dict(interpolation="linear", compounding="mean"),
            full,
            lambda: numpy_linear_mean(images, mats, origin, dims, spacing),
        ),
        (
            "LN-MEAN fan",
            dict(interpolation="linear", compounding="mean", **fan_opts),
            int(mask.sum()),
            lambda: numpy_linear_mean(images, mats, origin, dims, spacing, mask),
        ),
        ("LN-MAX", dict(interpolation="linear", compounding="max"), full, None),
    ]
    for name, opts, pixels, peer in setups:
        peer_time = ref = None
        if peer is not None:
            ref, _ = peer()
            peer_time = median_time(peer, max(3, repeats // 2))
        for plus in (False, True):
            for threads in (1, os.cpu_count() or 1):
                # (the loop's values bound now: the samplers run after the loop)
                def fresh(plus=plus, threads=threads, opts=opts):
                    return ev.VolumeReconstructor(
                        spacing, origin=origin, dimensions=dims, plus_compatible=plus, threads=threads, **opts
                    )

                def sweep(fresh=fresh):
                    r = fresh()
                    r.insert_many(images, mats)
                    return r

                r = sweep()
                diff = ""
                if ref is not None and not plus:
                    got = r.volume().data.ravel()
                    diff = f"{np.mean(got != ref) * 100:.3f}% voxels differ"
                t_sweep = median_time(sweep, repeats)

                # steady state: the sweep inserted again into a volume that already holds it once
                # (the live case, and what PLUS's per-frame figures measure); a new volume each
                # time, so that PLUS's accumulation never saturates (after about six sweeps it
                # would, and PLUS then blends instead of averaging)
                def live_sample(sweep=sweep):
                    live = sweep()
                    t0 = time.perf_counter()
                    live.insert_many(images, mats)
                    return time.perf_counter() - t0

                quoted = plus_quoted()[0].get(name) if threads == 1 else None
                rows.append(
                    dict(
                        case=f"{name} {'PLUS-compatible' if plus else 'double'}, {threads} "
                        f"thread{'s' if threads > 1 else ''}",
                        pixels=pixels,
                        sweep=t_sweep,
                        peer=peer_time,
                        diff=diff,
                        sample=live_sample,
                        quoted=quoted,
                    )
                )
    # the per-frame samples of all cases in turns, so that a slow spell of the shared machine
    # (they last seconds) is spread over every case instead of falling on one
    samples = round_robin([r.pop("sample") for r in rows], max(repeats, 15))
    for r, times in zip(rows, samples):
        r["frame"] = statistics.median(times) / nframes
        quoted = r.pop("quoted")
        same_kind = plus_quoted()[3]
        r["plus"] = (
            (f"{quoted:.2f} ms ({quoted / 1e3 / r['frame']:.1f}x)" if same_kind else f"{quoted:.2f} ms (another CPU)")
            if quoted
            else "-"
        )
    return rows, dict(frames=nframes, source=source, dims=dims)


def round_robin(samplers, rounds):
    """Calls each sampler (a function returning one time) once per round, after one warm-up
    round; returns each sampler's times."""
    for f in samplers:
        f()
    times = [[] for _ in samplers]
    for _ in range(rounds):
        for t, f in zip(times, samplers):
            t.append(f())
    return times


def stick_cases(repeats, quick):
    images, mats, source = _spine()
    rows, samplers = [], []
    stick = [ev.HoleFilling("stick", stick_length_limit=9, sticks=1)]
    for sp in (0.5,) if quick else (0.5, 0.2):
        spacing = np.array([sp] * 3)
        origin, dims = ev.grid_from_frames(mats, (images.shape[2], images.shape[1]), spacing)
        for threads in (1, os.cpu_count() or 1):
            r = ev.VolumeReconstructor(spacing, origin=origin, dimensions=dims, plus_compatible=True, threads=threads)
            r.insert_many(images, mats)

            def sample(r=r, n=7 if sp == 0.5 else 1):
                # a few calls per turn at 0.5 mm, where one takes a few tens of milliseconds
                t0 = time.perf_counter()
                for _ in range(n):
                    r.fill_holes(stick)
                return (time.perf_counter() - t0) / n

            samplers.append(sample)
            rows.append(
                dict(
                    case=f"STICK (9, 1) on the PLUS-compatible NN-MEAN volume, {sp} mm, "
                    f"{dims[0]}x{dims[1]}x{dims[2]} voxels, {threads} thread{'s' if threads > 1 else ''}",
                    sp=sp,
                )
            )
    for r, times in zip(rows, round_robin(samplers, max(repeats, 15))):
        t = statistics.median(times)
        quoted = plus_quoted()[1].get(r.pop("sp"))
        same_kind = plus_quoted()[3]
        r.update(
            ours=t,
            plus=(f"{quoted:.0f} ms ({quoted / 1e3 / t:.1f}x)" if same_kind else f"{quoted:.0f} ms (another CPU)")
            if quoted
            else "-",
        )
    return rows


PLUS_CONFIGS = [
    ("SpinePhantom_NN_MEAN", "SpinePhantomFreehand.igs.mha"),
    ("SpinePhantom_LN_MAXI", "SpinePhantomFreehand.igs.mha"),
    ("SonixRP_TRUS_D70mm_NN_LATE", "SpinePhantomFreehand.igs.mha"),
    ("SonixRP_TRUS_D70mm_LN_MEAN", "SpinePhantomFreehand.igs.mha"),
]


def plus_cases(repeats):
    """Side by side with PLUS's own VolumeReconstructor when ECHOVOX_PLUS_BIN names the folder
    that holds it: both command lines on the same config and sequence, timed as whole processes
    (reading, reconstructing, hole filling, writing), outputs compared voxel by voxel."""
    import shutil
    import subprocess
    import tempfile

    folder = os.environ.get("ECHOVOX_PLUS_BIN")
    if not folder:
        return []
    exe = shutil.which("VolumeReconstructor", path=folder)
    if exe is None:
        raise SystemExit(f"ECHOVOX_PLUS_BIN={folder} holds no VolumeReconstructor executable")
    ours_exe = shutil.which("echovox")
    if ours_exe is None:
        raise SystemExit("the echovox command is not on PATH (pip install .)")
    data = Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data")) / "plus"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, seq in PLUS_CONFIGS:
            config = data / "ConfigFiles" / "Testing" / f"PlusDeviceSet_VolumeReconstructionOnly_{name}.xml"
            source = data / "TestImages" / seq
            theirs_out, ours_out = Path(tmp) / f"plus_{name}.mha", Path(tmp) / f"echovox_{name}.mha"
            plus_cmd = [
                exe,
                f"--config-file={config}",
                f"--source-seq-file={source}",
                f"--output-volume-file={theirs_out}",
                "--image-to-reference-transform=ImageToReference",
            ]
            ours_cmd = [
                ours_exe,
                "reconstruct",
                "--config-file",
                str(config),
                "--source-seq-file",
                str(source),
                "--output-volume-file",
                str(ours_out),
                "--image-to-reference-transform",
                "ImageToReference",
                "--quiet",
            ]

            def run(cmd):
                return lambda: subprocess.run(cmd, check=True, capture_output=True)

            t_plus = median_time(run(plus_cmd), max(3, repeats // 2))
            t_ours = median_time(run(ours_cmd), max(3, repeats // 2))
            a, b = ev.io.read_volume(theirs_out), ev.io.read_volume(ours_out)
            same_grid = a.data.shape == b.data.shape and np.allclose(a.origin, b.origin)
            diff = int(np.max(np.abs(a.data.astype(np.int64) - b.data.astype(np.int64)))) if same_grid else None
            rows.append(
                dict(
                    case=name,
                    plus=t_plus,
                    ours=t_ours,
                    diff="grids differ" if diff is None else f"max voxel difference {diff}",
                )
            )
    return rows


CASES = [case_resample, case_savgol, case_savgol_stream]


def _tibia_problems(model, count, points, noise, mm, deg, seed):
    """`count` registration problems on the tibia: `points` surface points (distal 40%, not the
    posterior quarter when few, the whole bone for a cloud) with `noise` mm along the normal,
    in a random frame, and a start `mm` / `deg` off about their centre. Yields (points,
    truth PointsToModel, start, the noisy model-frame points)."""
    rng = np.random.default_rng(seed)
    v, f = model.vertices, model.faces
    centres = v[f].mean(axis=1)
    axis = np.linalg.svd(v - v.mean(axis=0), full_matrices=False)[2][0]
    s = (centres - v.mean(axis=0)) @ axis
    radial = centres - v.mean(axis=0) - np.outer(s, axis)
    posterior = radial @ [0.0, 1.0, 0.0] > np.cos(np.radians(45)) * np.linalg.norm(radial, axis=1)
    region = (
        np.flatnonzero((s > s.max() - 0.4 * (s.max() - s.min())) & ~posterior) if points < 1000 else np.arange(len(f))
    )
    out = []
    for _ in range(count):
        tri = rng.choice(region, points, replace=points > len(region))
        # uniform points on the chosen triangles
        a, b = rng.uniform(size=(2, points, 1))
        flip = (a + b) > 1
        a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
        on = v[f[tri, 0]] + a * (v[f[tri, 1]] - v[f[tri, 0]]) + b * (v[f[tri, 2]] - v[f[tri, 0]])
        noisy = on + rng.normal(scale=noise, size=(points, 1)) * model.closest_points(on).normal
        truth = tf.from_rotvec(rng.normal(size=3) * 0.5, rng.normal(size=3) * 30)
        local = tf.invert(truth)
        pts = noisy @ local[:3, :3].T + local[:3, 3]
        c = noisy.mean(axis=0)
        ax = rng.normal(size=3)
        d = rng.normal(size=3)
        move = tf.compose(
            tf.from_rotvec(np.zeros(3), c + mm * d / np.linalg.norm(d)),
            tf.from_rotvec(np.radians(deg) * ax / np.linalg.norm(ax)),
            tf.from_rotvec(np.zeros(3), -c),
        )
        out.append((np.ascontiguousarray(pts), truth, tf.compose(move, truth), noisy))
    return out


def _pose_error(m, pts, noisy, truth):
    """Mean point error (mm) and rotation error (degrees) of the pose `m` against the truth."""
    e = np.linalg.norm(pts @ m[:3, :3].T + m[:3, 3] - noisy, axis=1).mean()
    r = m[:3, :3] @ truth[:3, :3].T
    return e, np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


def registration_peers(model):
    """small_gicp point-to-plane (prebuilt tree, one thread) and Open3D point-to-plane ICP
    against the model's distinct vertices, those that are installed: {name: run(points, init,
    max_distance, tolerance) -> 4x4}."""
    verts, _ = np.unique(model.vertices, axis=0, return_index=True)
    normals = model.nearest_vertices(verts).normal
    tools = {}
    try:
        import small_gicp as sg

        target = sg.PointCloud(verts)
        tree = sg.KdTree(target)
        sg.estimate_normals(target, tree, num_neighbors=20)
        tools["small_gicp"] = lambda pts, init, md, tol: (
            sg.align(
                target,
                sg.PointCloud(pts),
                tree,
                init_T_target_source=init,
                registration_type="PLANE_ICP",
                max_correspondence_distance=md,
                num_threads=1,
                max_iterations=30,
                translation_epsilon=tol,
                rotation_epsilon=tol / 30.0,
            ).T_target_source
        )
    except ImportError:
        pass
    try:
        import open3d as o3d

        reg = o3d.pipelines.registration
        o3_target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(verts))
        o3_target.normals = o3d.utility.Vector3dVector(normals)
        criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-9, relative_rmse=1e-9, max_iteration=30)
        tools["Open3D"] = lambda pts, init, md, tol: np.asarray(
            reg.registration_icp(
                o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)),
                o3_target,
                md,
                init,
                reg.TransformationEstimationPointToPlane(),
                criteria,
            ).transformation
        )
        # registration_icp builds a KD-tree of the target in every call (its API takes no
        # prebuilt one): what that costs, for its time without the build
        tools["Open3D"].tree_build = lambda: o3d.geometry.KDTreeFlann(o3_target)
    except ImportError:
        pass
    return tools


def swinging_tibia(model, n: int):
    """A swinging tibia seen by 25 points at 100 frames/s (5 degrees at 0.5 Hz, 10 mm of slide
    at 0.25 Hz, 0.3 mm of noise along the normals): (frames (n, 25, 3), times, true poses)."""
    rng = np.random.default_rng(5)
    pts0, truth0, _, _ = _tibia_problems(model, 1, 25, 0.0, 0.0, 0.0, seed=99)[0]
    on = pts0 @ truth0[:3, :3].T + truth0[:3, 3]
    nrm = model.closest_points(on).normal
    t = np.arange(n) / 100.0
    c0 = pts0.mean(axis=0)
    poses = np.stack(
        [
            tf.compose(
                truth0,
                tf.from_rotvec(np.zeros(3), c0),
                tf.from_rotvec([np.radians(5) * np.sin(np.pi * tt), 0.0, 0.0]),
                tf.from_rotvec(np.zeros(3), [10 * np.sin(0.5 * np.pi * tt) - c0[0], -c0[1], -c0[2]]),
            )
            for tt in t
        ]
    )
    frames = np.stack(
        [(on + rng.normal(scale=0.3, size=(25, 1)) * nrm) @ tf.invert(m)[:3, :3].T + tf.invert(m)[:3, 3] for m in poses]
    )
    return frames, t, poses


def registration_cases(repeats, quick):
    """Per-frame registration of 25 points on the VHF tibia, a 20,000-point cloud, and the
    BoneTracker loop, beside small_gicp and Open3D when they are installed."""
    data = (
        Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data"))
        / "meshes"
        / "VHF_Left_Bone_Tibia_smooth.stl"
    )
    model = ev.SurfaceModel.from_file(data)
    # the narrow band built before the clocks start: these are the warm figures (a fresh
    # model's first calls, with the band's blocks built as queries ask for them, are
    # benches/first_call.py's)
    model.build_band()
    tools = registration_peers(model)
    tol = 1e-4
    rows = []
    for label, count, points, mm, deg, md in (
        ("25 points, start 1 mm / 1 deg off (a frame of tracking)", 20 if quick else 100, 25, 1.0, 1.0, 10.0),
        ("25 points, start 5 mm / 5 deg off", 20 if quick else 100, 25, 5.0, 5.0, 10.0),
        ("20,000-point cloud, start 2 mm / 2 deg off", 2 if quick else 6, 20000, 2.0, 2.0, 10.0),
    ):
        problems = _tibia_problems(model, count, points, 0.3, mm, deg, seed=points + int(mm))
        runners = {
            "echovox icp (exact mesh)": lambda pts, init, md, tol: (
                ev.icp(model, pts, init, max_distance=md, tolerance=tol).transform
            ),
            "echovox icp (nearest vertex)": lambda pts, init, md, tol: (
                ev.icp(model, pts, init, max_distance=md, tolerance=tol, correspondence="vertex").transform
            ),
        }
        if points > 1000:
            runners.pop("echovox icp (nearest vertex)")
        runners |= tools
        times = {k: [] for k in runners}
        errors = {k: [] for k in runners}
        rounds = 1 if points > 1000 else max(1, repeats // 3)
        for r in range(rounds):
            # the tools in turns, each over every problem at a time and in a new order each round
            # (the machine's slow spells fall on all alike; one tool's call between two of
            # another's would leave that one a cold cache: Open3D's 9 ms calls evict the data of
            # a 0.1 ms call)
            for name, run in list(runners.items())[::-1] if r % 2 else runners.items():
                for pts, truth, init, noisy in problems:
                    t0 = time.perf_counter()
                    m = run(pts, init, md, tol)
                    times[name].append(time.perf_counter() - t0)
                    if r == 0:
                        errors[name].append(_pose_error(m, pts, noisy, truth))
        for name in runners:
            e = np.median(errors[name], axis=0)
            rows.append(
                dict(case=label, tool=name, time=statistics.median(times[name]), error=e[0], angle=e[1], problems=count)
            )
            build = getattr(runners[name], "tree_build", None)
            if build is not None:
                tree = median_time(build, 20)
                rows.append(
                    dict(
                        case=label,
                        tool=f"{name} less its KD-tree build in each call ({tree * 1e6:.0f} us, timed apart)",
                        time=statistics.median(times[name]) - tree,
                        error=e[0],
                        angle=e[1],
                        problems=count,
                    )
                )
    # pre-registration: five landmarks (0.5 mm noise) in 10 mm regions about points 3 mm off
    # them, and multi-start ICP of 25 points from 10 mm / 25 degrees off
    rng = np.random.default_rng(7)
    dv = model.distinct_vertices
    z, span = dv[:, 2], dv[:, 2].max() - dv[:, 2].min()

    def at(fraction, direction):
        band = dv[np.abs(z - (z.min() + fraction * span)) < 3]
        return band[np.argmax(band[:, :2] @ direction)]

    lm = np.stack([at(0.05, [1, 0]), at(0.12, [-1, 0]), at(0.25, [0, 1]), at(0.35, [0, -1]), at(0.3, [1, 1])])
    pre = {"landmarks": [], "multistart": []}
    for pts, truth, _, noisy in _tibia_problems(model, 3 if quick else 10, 25, 0.3, 10.0, 25.0, seed=77):
        local = tf.invert(truth)
        measured = (lm + rng.normal(scale=0.5, size=lm.shape)) @ local[:3, :3].T + local[:3, 3]
        regions = [ev.region_points(model, p + rng.normal(scale=3, size=3), 10.0) for p in lm]
        t0 = time.perf_counter()
        ev.landmark_preregister(measured, regions)
        pre["landmarks"].append(time.perf_counter() - t0)
        c = noisy.mean(axis=0)
        start = tf.compose(
            tf.from_rotvec(np.zeros(3), c + [10.0, 0.0, 0.0]),
            tf.from_rotvec(np.radians([25.0, 0.0, 0.0])),
            tf.from_rotvec(np.zeros(3), -c),
            truth,
        )
        t0 = time.perf_counter()
        ev.multistart_icp(model, pts, start)
        pre["multistart"].append(time.perf_counter() - t0)
    # the tracker loop: a swinging bone, 25 points per frame, 100 frames/s
    n = 500 if quick else 5000
    frames, t, poses = swinging_tibia(model, n)
    tracker_times = []
    for _ in range(3):
        tracker = ev.BoneTracker(model, poses[0])
        t0 = time.perf_counter()
        states = tracker.update_many(frames, t)
        tracker_times.append(time.perf_counter() - t0)
    tracked = np.mean(states.status == 0)
    err = np.median(
        [_pose_error(m, f, (f @ p[:3, :3].T + p[:3, 3]), p)[0] for m, f, p in zip(states.transform, frames, poses)]
    )
    one = ev.BoneTracker(model, poses[0])
    t0 = time.perf_counter()
    for f, tt in zip(frames, t):
        one.update(f, timestamp=tt)
    per_call = (time.perf_counter() - t0) / n
    tracker_row = dict(
        vertices=len(model.distinct_vertices),
        frames=n,
        rate=n / statistics.median(tracker_times),
        per_call=per_call,
        tracked=tracked,
        error=err,
        iterations=float(np.median(states.iterations)),
        landmarks=statistics.median(pre["landmarks"]),
        multistart=statistics.median(pre["multistart"]),
    )
    return rows, tracker_row, sorted(tools)


def amode_setup():
    """One 30 x 1500 int16 frame of the sample bone, echovox's peak and onset detectors and
    their scipy.signal + numpy peers: (model, frame, det, onset, scipy_peak, scipy_onset)."""
    import scipy.signal as ss
    from echovox.demo.samples import sample_bone

    model = ev.SurfaceModel(*sample_bone())
    brace30, rest30 = ev.amode.brace_on_bone(model, n=30, window=4.0, seed=1)
    frame = ev.amode.simulate_rf(brace30, model, rest30, seed=1).frame
    win = brace30.windows
    # one frame on its own, as the peer computes it: validity from the fixed threshold only (the
    # recording's levels, on by default, need a recording; they cost about a microsecond a frame)
    det = ev.amode.EchoDetector(50e6, method="peak", windows=win, relative=0.0)
    onset = ev.amode.EchoDetector(50e6, method="onset", windows=win, relative=0.0)
    hp = ss.butter(2, 3.5e6, "highpass", fs=50e6, output="sos")
    lp = ss.butter(4, 1e6, fs=50e6, output="sos")
    step = det.depth_step
    n = np.arange(frame.shape[1])
    ring = n < np.ceil(2.0 / step)
    inside = (n[None, :] >= np.maximum(np.ceil(win[:, :1] / step), np.ceil(2.0 / step))) & (
        n[None, :] <= np.floor(win[:, 1:] / step)
    )

    def scipy_peak():
        y = ss.sosfilt(hp, frame.astype(np.float64), axis=1)
        y[:, ring] = 0.0
        e = ss.sosfilt(lp, np.abs(y), axis=1)
        k = np.argmax(np.where(inside, e, -np.inf), axis=1)
        rows = np.arange(len(e))
        a, b, c = e[rows, k - 1], e[rows, k], e[rows, k + 1]
        return (k + 0.5 * (a - c) / (a - 2 * b + c)) * step

    lo_all = np.argmax(inside, axis=1)
    hi_all = inside.shape[1] - np.argmax(inside[:, ::-1], axis=1)
    col = np.arange(frame.shape[1])[None, :]

    def scipy_onset():
        """The default detector's whole output (onset depth, confidence, validity) in scipy +
        numpy, vectorised over the lines throughout: the same filters, block statistics,
        dominance test, rising-slope walk (the last sample before the peak where the envelope
        stops falling backwards) and second-derivative peak."""
        y = ss.sosfilt(hp, frame.astype(np.float64), axis=1)
        y[:, ring] = 0.0
        e = ss.sosfilt(lp, np.abs(y), axis=1)
        s0 = int(np.ceil(2.0 / step))
        nb = (e.shape[1] - s0) // 96
        blocks = e[:, s0 : s0 + nb * 96].reshape(len(e), nb, 96)
        mean = blocks.mean(axis=2)
        sd = np.sqrt(np.maximum((blocks * blocks).mean(axis=2) - mean * mean, 0.0))
        level, spread = np.sort(mean, axis=1)[:, nb // 2], np.sort(sd, axis=1)[:, nb // 2]
        k = np.argmax(np.where(inside, e, -np.inf), axis=1)
        rows = np.arange(len(e))
        peak = e[rows, k]
        outside = np.where(~inside & ~ring[None, :], e, 0.0).max(axis=1)
        conf = (peak - level) / spread
        # the walk: j = one past the last n in [lo, k) where e[n] < 5% of the peak or e[n] > e[n + 1]
        stop = np.zeros_like(e, dtype=bool)
        stop[:, :-1] = (e[:, :-1] < 0.05 * peak[:, None]) | (e[:, :-1] > e[:, 1:])
        stop &= (col >= lo_all[:, None]) & (col < k[:, None])
        j = np.where(stop.any(axis=1), e.shape[1] - 1 - np.argmax(stop[:, ::-1], axis=1) + 1, lo_all)
        d2 = np.full_like(e, -np.inf)
        d2[:, 1:-1] = e[:, 2:] - 2 * e[:, 1:-1] + e[:, :-2]
        m = np.argmax(np.where((col >= np.maximum(j, 1)[:, None]) & (col < k[:, None]), d2, -np.inf), axis=1)
        a, b, c = d2[rows, np.maximum(m - 1, 0)], d2[rows, m], d2[rows, np.minimum(m + 1, e.shape[1] - 1)]
        ok = (k > lo_all) & (k < hi_all - 1) & (peak >= 0.5 * outside) & (j > lo_all) & (m > j) & (m < k) & (b > 0)
        den = a - 2 * b + c
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(den < 0, np.clip(0.5 * (a - c) / den, -0.5, 0.5), 0.0)
        depth = np.where(ok, (m + frac) * step, np.nan)
        return depth, conf, conf >= 6.0

    return model, frame, det, onset, scipy_peak, scipy_onset


def amode_cases(repeats, quick):
    """Echo detection of one 30 x 1500 int16 frame beside the same filters and peak search in
    scipy.signal + numpy, and the whole RF-to-pose pipeline in frames per second."""
    model, frame, det, onset, scipy_peak, scipy_onset = amode_setup()
    ours_onset = onset.detect(frame)
    ref_depth, ref_conf, ref_valid = scipy_onset()
    onset_diff = float(np.nanmax(np.abs(ours_onset.depth - ref_depth)))
    assert np.array_equal(np.isnan(ours_onset.depth), np.isnan(ref_depth)) and onset_diff < 1e-6, onset_diff
    assert np.array_equal(ours_onset.valid, ref_valid)
    ours = det.detect(frame)
    ref = scipy_peak()
    diff = float(np.nanmax(np.abs(ours.depth - ref)))
    assert diff < 1e-6, diff
    # the four calls in turns, one each per round (each echovox call right after a peer's, so
    # that it finds its caches as the peer left them), so that the shared machine's slow
    # spells fall on all of them alike
    calls = [scipy_peak, lambda: det.detect(frame), scipy_onset, lambda: onset.detect(frame)]
    for c in calls:
        c()
    spent = [[] for _ in calls]
    for _ in range(100 if quick else 600):
        for k, c in enumerate(calls):
            t0 = time.perf_counter()
            c()
            spent[k].append(time.perf_counter() - t0)
    b, a, b_onset, a_onset = (statistics.median(x) for x in spent)
    # and each repeated on its own (warm caches, as in a loop doing nothing else)
    warm = [median_time(c, 200, seconds=1.0) for c in (lambda: onset.detect(frame), scipy_onset)]
    detect_row = dict(
        case="echo detection, one 30 x 1500 int16 frame, peak method: the filters (high-pass, ring-down blanking, "
        "4th-order envelope low-pass) and the peak in each window",
        peer="scipy.signal.sosfilt + numpy, the same filters and peak search (no confidence)",
        ours=a,
        theirs=b,
        diff=diff,
    )
    onset_row = dict(
        case="echo detection, one 30 x 1500 int16 frame, the default onset method: depth, confidence and validity",
        peer="scipy.signal.sosfilt + numpy, the same filters, noise statistics, dominance test and onset search "
        "(vectorised)",
        ours=a_onset,
        theirs=b_onset,
        diff=onset_diff,
        warm=warm,
    )
    # the pipeline: 26 transducers on the sample bone, a swing at 100 frames/s
    brace, rest = ev.amode.brace_on_bone(model, n=26, tilt=3.0, window=4.0, seed=2)
    frames_n = 100 if quick else 500
    t = np.arange(frames_n) / 100.0
    poses = np.stack(
        [
            tf.compose(
                tf.from_rotvec(
                    [np.radians(3) * np.sin(np.pi * s), np.radians(2) * np.sin(0.7 * np.pi * s), 0.0],
                    [2 * np.sin(0.5 * np.pi * s), 1.5 * np.sin(np.pi * s), 0.5],
                ),
                rest,
            )
            for s in t
        ]
    )
    sims = [ev.amode.simulate_rf(brace, model, p, seed=i) for i, p in enumerate(poses)]
    frames = np.stack([x.frame for x in sims])
    detector = ev.amode.EchoDetector(50e6, windows=brace.windows, offset=-0.095)
    # warm figures: the band built before the clock (benches/rf_to_pose.py runs the pipeline
    # from a fresh model, as the command does)
    model.build_band()

    def pipeline():
        return ev.amode.Pipeline(
            brace, detector, ev.BoneTracker(model, tf.invert(poses[0]), kernel="tukey", kernel_scale=2.0)
        )

    many = []
    for _ in range(3):
        p = pipeline()
        t0 = time.perf_counter()
        res = p.process_many(frames, t)
        many.append(time.perf_counter() - t0)
    p = pipeline()
    t0 = time.perf_counter()
    for f, tt in zip(frames, t):
        p.process(f, tt)
    per_frame = (time.perf_counter() - t0) / frames_n
    est = res.bone_to_brace
    err = []
    for e, q, x in zip(est, poses, sims):
        h = x.points[x.hit]
        ea, qa = tf.invert(e), tf.invert(q)
        err.append(np.mean(np.linalg.norm((h @ ea[:3, :3].T + ea[:3, 3]) - (h @ qa[:3, :3].T + qa[:3, 3]), axis=1)))
    pipe_row = dict(
        frames=frames_n,
        rate=frames_n / statistics.median(many),
        per_frame=per_frame,
        tracked=float(np.mean(res.states.status == 0)),
        error=float(np.median(err)),
        valid=float(np.median(res.valid_points)),
    )
    return [onset_row, detect_row], pipe_row


def tracking_cases(repeats, quick):
    """ArUco tracking of a rendered 12-marker dodecahedron in 1280 x 720 frames, by corner
    refinement: accuracy against the rendered truth and where the time goes."""
    cam = ev.tracking.Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], np.zeros(5), (1280, 720))
    rig = ev.tracking.MarkerRig.dodecahedron(40.0, 25.0)
    rng = np.random.default_rng(3)
    frames = []
    for i in range(6 if quick else 24):
        rv = rng.normal(size=3)
        rv *= rng.uniform(0, np.pi) / np.linalg.norm(rv)
        truth = tf.from_rotvec(rv, [rng.uniform(-40, 40), rng.uniform(-30, 30), 300.0])
        frames.append((ev.tracking.render_rig(cam, rig, truth, blur=1.0, noise=2.0, seed=i), truth))
    rows = []
    for refine in ev.tracking.REFINEMENTS:
        t = ev.tracking.ArucoTracker(cam, rig, refine=refine)
        key = id(rig.aruco_dictionary)
        pos, rot, det_t, pose_t = [], [], [], []
        for img, truth in frames:
            seen = t.detect(img)[key]
            p = t.pose(rig, seen)
            if p.tracked:
                e = p.rig_to_camera
                pos.append(np.linalg.norm(e[:3, 3] - truth[:3, 3]))
                rot.append(np.degrees(np.arccos(np.clip((np.trace(e[:3, :3] @ truth[:3, :3].T) - 1) / 2, -1, 1))))
        n = 1 if refine == "apriltag" else max(3, repeats)
        for img, _ in frames[: 3 if refine == "apriltag" else len(frames)]:
            det_t.append(median_time(lambda: t.detect(img), n))
            seen = t.detect(img)[key]
            pose_t.append(median_time(lambda: t.pose(rig, seen), n))
        rows.append(
            dict(
                refine=refine,
                pos=float(np.median(pos)),
                rot=float(np.median(rot)),
                tracked=len(pos) / len(frames),
                detect=statistics.median(det_t),
                pose=statistics.median(pose_t),
                frames=len(frames),
            )
        )
    return rows


def memory_bandwidth() -> float:
    """GB/s of a large copy (bytes read plus bytes written), the median of five."""
    a = np.ones(1 << 25)
    b = np.empty_like(a)
    t = median_time(lambda: np.copyto(b, a), 5)
    return 2 * a.nbytes / t / 1e9


def simd_section(rounds: int) -> list[str]:
    """The targets at the AVX2 level beside the best level the CPU has: benches/simd_levels.py's
    cases, every level in turns, in a process of their own (in this one, the threads OpenCV and
    the peers leave spinning took the multithreaded cases to twice their time)."""
    import subprocess

    levels = list(dict.fromkeys(["avx2", ev.best_simd_level()])) if ev.best_simd_level() != "scalar" else ["scalar"]
    run = subprocess.run(
        [sys.executable, str(HERE / "simd_levels.py"), "--rounds", str(rounds), "--levels", ",".join(levels)],
        capture_output=True,
        text=True,
        check=True,
    )
    header, *table = run.stdout.strip().splitlines()
    return [
        "",
        "## Each target at the AVX2 level beside the best level",
        "",
        f"`python benches/simd_levels.py --levels {','.join(levels)}` run by compare.py in a process of its own: "
        f"`ECHOVOX_SIMD`'s",
        f"levels set in-process, every level in turns ({header}); the best level here is {ev.best_simd_level()} (CPU "
        f"features:",
        f"{cpu_features()}). PLUS's figures are quoted from PLUS/IGSIO's C++ reconstructor on a 2-core AVX2 EPYC, one",
        "thread; scipy is timed in the same turns.",
        "",
    ] + table


def cpu_features() -> str:
    """The SIMD features of this CPU that the engine's dispatch reads."""
    try:
        flags = next(line.split(":", 1)[1].split() for line in open("/proc/cpuinfo") if line.startswith("flags"))
    except (OSError, StopIteration):
        return "unknown"
    return (
        ", ".join(f for f in ("avx2", "fma", "avx512f", "avx512dq", "avx512bw", "avx512vl") if f in flags)
        or "none of AVX2 / AVX-512"
    )


def machine() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"echovox {ev.__version__}; SIMD: {cpu_features()}, engine level {ev.simd_level()}"
    )


def write_results(out: Path, lines: list[str]) -> None:
    """Writes ``lines`` to ``out``, keeping what an earlier file held after ``HAND_WRITTEN``."""
    kept = out.read_text().split(HAND_WRITTEN, 1) if out.exists() else []
    if len(kept) == 2:
        lines = [*lines, "", HAND_WRITTEN + kept[1].rstrip("\n")]
    out.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="smaller inputs (a smoke run; does not write RESULTS.md)")
    ap.add_argument("--output", default=str(HERE / "RESULTS.md"))
    ap.add_argument("--rounds-levels", type=int, default=9, help="turns of the per-SIMD-level table")
    args = ap.parse_args(argv)
    # the per-level table first, in a process of its own started before this one has any thread
    # that could spin (OpenCV's and the peers' took the multithreaded cases to twice their time)
    simd_lines = [] if args.quick else simd_section(args.rounds_levels)
    # A-mode and tracking next, in a fresh process: after the reconstruction cases (and Open3D's
    # OpenMP threads, which keep spinning after its calls) the 50-us detection call measured
    # 30-50% slower, the peers less so
    detect_rows, pipe_row = amode_cases(args.repeats, args.quick)
    for d in detect_rows:
        print(
            f"{d['case']}: echovox {d['ours'] * 1e6:.0f} us, {d['peer']} {d['theirs'] * 1e6:.0f} us, "
            f"{d['theirs'] / d['ours']:.1f}x",
            flush=True,
        )
    print(f"A-mode pipeline: {pipe_row}", flush=True)
    track_rows = tracking_cases(args.repeats, args.quick)
    for r in track_rows:
        print(f"tracking {r}", flush=True)
    rows = []
    for case in CASES:
        r = case(args.repeats, args.quick)
        r["ratio"] = r["theirs"] / r["ours"]
        print(
            f"{r['case']}: echovox {r['ours'] * 1e3:.2f} ms, {r['peer']} {r['theirs'] * 1e3:.2f} ms, "
            f"{r['ratio']:.1f}x, max diff {r['diff']:.1e}",
            flush=True,
        )
        rows.append(r)
    recon, info = reconstruction_cases(args.repeats, args.quick)
    for r in recon:
        peer = "-" if r["peer"] is None else f"{r['peer'] * 1e3:.1f} ms"
        print(
            f"{r['case']}: {r['frame'] * 1e3:.3f} ms/frame live, sweep {r['sweep'] * 1e3:.1f} ms, "
            f"peer {peer}, PLUS quoted {r['plus']} {r['diff']}",
            flush=True,
        )
    sticks = stick_cases(args.repeats, args.quick)
    for r in sticks:
        print(f"{r['case']}: {r['ours'] * 1e3:.1f} ms, PLUS quoted {r['plus']}", flush=True)
    plus_rows = plus_cases(args.repeats)
    for r in plus_rows:
        print(
            f"PLUS side by side {r['case']}: PLUS {r['plus']:.2f} s, echovox {r['ours']:.2f} s, {r['diff']}", flush=True
        )
    reg_rows, tracker_row, peers = registration_cases(args.repeats, args.quick)
    for r in reg_rows:
        print(
            f"{r['case']}: {r['tool']} {r['time'] * 1e6:.0f} us, error {r['error']:.3f} mm / {r['angle']:.3f} deg",
            flush=True,
        )
    print(f"BoneTracker: {tracker_row}", flush=True)
    bandwidth = memory_bandwidth()
    if args.quick:
        return 0
    lines = [
        "# Benchmarks: echovox beside its peers",
        "",
        "Written by `python benches/compare.py` down to the last sections, which say where their figures come from. "
        "Each row runs both tools in one",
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
        lines.append(
            f"| {r['case']} | {r['peer']} | {r['ours'] * 1e3:.2f} ms | {r['theirs'] * 1e3:.2f} ms | "
            f"{r['ratio']:.1f}x | {r['diff']:.1e}{kind} |"
        )
    dims = info["dims"]
    lines += [
        "",
        "## Volume reconstruction",
        "",
        f"Input: {info['frames']} frames of 820 x 616 uint8 ({info['source']}), grid sized from the frames at",
        f'0.5 mm ({dims[0]} x {dims[1]} x {dims[2]} voxels). "per frame" is the steady-state insertion time',
        "(`insert_many` of the whole sweep into a reconstruction that already holds it once, divided",
        "by the frames: the live case, and what PLUS's per-frame figures measure; a new reconstruction",
        "each time, so that PLUS's accumulation never saturates; the median of 15 such sweeps taken",
        "in turns with every other case, so that the shared machine's slow spells fall on all cases",
        "alike); its pixel rate counts",
        'the pixels a frame contributes (inside the fan and clip rectangle where given). "sweep" is',
        "the whole reconstruction from an empty volume, setup included, beside the numpy peer, which",
        "maps all pixels of a frame at once and accumulates with np.bincount (MEAN) or fancy",
        "assignment (LATEST); the agreement column compares it with echovox's double-precision path.",
        "",
        f"The PLUS column is PLUS's C++ reconstructor's per-frame time measured side by side with echovox on "
        f"{plus_quoted()[2]}",
        "(one thread, each configuration's own grid: ../shared/data/plus/peer_timings.json; the median of its runs), "
        "and in brackets",
        "how many times faster echovox's one-thread per-frame time is, only where this CPU is of that kind. PLUS "
        "itself was not run in this process"
        + (
            ": see the side-by-side table below."
            if plus_rows
            else " (set ECHOVOX_PLUS_BIN to the folder of PLUS's VolumeReconstructor to add a side-by-side run)."
        ),
        "",
        "| case | per frame | pixel rate | ns per pixel | PLUS quoted (echovox faster by) | sweep | numpy sweep | "
        "ratio | agreement with numpy |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in recon:
        peer = "-" if r["peer"] is None else f"{r['peer'] * 1e3:.0f} ms"
        ratio = "-" if r["peer"] is None else f"{r['peer'] / r['sweep']:.1f}x"
        lines.append(
            f"| {r['case']} | {r['frame'] * 1e3:.3f} ms | {r['pixels'] / r['frame'] / 1e6:.0f} Mpx/s | "
            f"{r['frame'] / r['pixels'] * 1e9:.2f} | {r['plus']} | {r['sweep'] * 1e3:.1f} ms | {peer} | {ratio} | "
            f"{r['diff'] or '-'} |"
        )
    lines += [
        "",
        "### Hole filling",
        "",
        "PLUS's STICK element of the NN_MEAN test configuration (length limit 9, one stick) on the",
        "PLUS-compatible NN-MEAN volume of the same sweep; the PLUS column is the issue's figure for",
        "PLUS (one thread) and how many times faster echovox is. Medians of 15 turns taken in rotation",
        "with the other STICK cases (a turn is the mean of 7 calls at 0.5 mm, one call at 0.2 mm).",
        "",
        "| case | echovox median | PLUS quoted (echovox faster by) |",
        "|---|---|---|",
    ]
    lines += [f"| {r['case']} | {r['ours'] * 1e3:.1f} ms | {r['plus']} |" for r in sticks]
    if plus_rows:
        lines += [
            "",
            "### Side by side with PLUS's VolumeReconstructor (whole processes)",
            "",
            "| config | PLUS | echovox | output |",
            "|---|---|---|---|",
        ]
        lines += [f"| {r['case']} | {r['plus']:.2f} s | {r['ours']:.2f} s | {r['diff']} |" for r in plus_rows]
    lines += [
        "",
        "## Registration",
        "",
        "ICP of noisy points (0.3 mm along the normal) on the VHF tibia model (59,456 triangles, its",
        f"{tracker_row['vertices']:,} distinct vertices the peers' target cloud, with echovox's vertex normals for "
        f"Open3D and",
        "small_gicp's own 20-neighbour normals for small_gicp), each problem in a random frame with a",
        "start off about the points' centre; the tools take turns, each over all the problems at a time",
        "(a call between two of another tool's would leave it a cold cache: Open3D's evicts the others'",
        "data). 25-point sets lie on",
        "the distal 40% of the bone, not its posterior quarter (where a brace sits). All stop at 1e-4 mm",
        "(small_gicp: translation 1e-4 mm, rotation 1e-4/30 rad; Open3D: relative fitness and RMSE",
        "1e-9), at most 30 iterations, pairs within 10 mm; small_gicp on one thread, Open3D on its own",
        "threads (both cores), echovox on one thread for 25 points and both cores for clouds of 512 points",
        "or more. Error: median over the problems of the mean",
        "distance of the points from where the true pose puts them, and of the rotation error."
        + (
            ""
            if peers
            else " small_gicp and Open3D were not installed (`pip install small_gicp open3d`; Open3D needs "
            "libusb-1.0-0)."
        ),
        "",
        "| problem | tool | median time | ratio to echovox (exact mesh) | median error | median rotation error |",
        "|---|---|---|---|---|---|",
    ]
    for r in reg_rows:
        base = next(x for x in reg_rows if x["case"] == r["case"] and x["tool"] == "echovox icp (exact mesh)")
        lines.append(
            f"| {r['case']} ({r['problems']} problems) | {r['tool']} | {r['time'] * 1e6:.0f} us | "
            f"{r['time'] / base['time']:.2f} | "
            f"{r['error']:.3f} mm | {r['angle']:.3f} deg |"
        )
    tr = tracker_row
    lines += [
        "",
        f"BoneTracker (`update_many`, one thread, its defaults: ICP to 0.01 mm) over {tr['frames']} frames of a "
        f"swinging tibia at 100 frames/s, 25 points",
        f"per frame: {tr['rate']:,.0f} frames/s (median of 3 runs), {tr['per_call'] * 1e6:.0f} us per frame when "
        f"`update` is called from",
        f"Python frame by frame; {tr['tracked'] * 100:.1f}% of frames tracked, median {tr['iterations']:.0f} ICP "
        f"iterations, median mean point error",
        f"{tr['error']:.3f} mm.",
        "",
        "Pre-registration (no starting pose): `landmark_preregister` of five landmarks (0.5 mm noise) in 10 mm",
        f"model regions, median {tr['landmarks'] * 1e3:.0f} ms; `multistart_icp` of 25 points from 10 mm / 25 degrees "
        f"off (59",
        f"ICP starts on both cores), median {tr['multistart'] * 1e3:.0f} ms.",
    ]
    pr = pipe_row
    lines += [
        "",
        "## A-mode",
        "",
        "Frames simulated by `echovox.amode.simulate_rf` on echovox's sample bone (20 dB SNR, 50 MHz, 1500 samples",
        "per line); echovox on one thread.",
        "",
        "| case | peer | echovox median | peer median | ratio | max diff |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {d['case']} | {d['peer']} | {d['ours'] * 1e6:.0f} us | {d['theirs'] * 1e6:.0f} us | "
        f"{d['theirs'] / d['ours']:.1f}x | {d['diff']:.1e} mm |"
        for d in detect_rows
    ]
    lines += [
        "",
        "Both peers give the same depths (max diff) and, for the onset method, the same valid flags; both are numpy",
        "vectorised over the 30 lines throughout (no Python loop). echovox runs one call from Python on one thread",
        "(AVX-512 or AVX2 with FMA where the CPU has them). The four calls take turns, one each per round, 600",
        "rounds, each echovox call right after a peer's (so with the caches the peer left); medians. Each repeated",
        f"on its own instead (warm caches), the onset detector takes {detect_rows[0]['warm'][0] * 1e6:.0f} us and its "
        f"peer "
        f"{detect_rows[0]['warm'][1] * 1e6:.0f} us ({detect_rows[0]['warm'][1] / detect_rows[0]['warm'][0]:.1f}x). "
        f"These cases run first in the",
        "process: after the multithreaded reconstruction cases the echovox call measured 30-50% slower (the peers "
        "about 15%).",
        "",
        f"RF to pose (`Pipeline.process_many`: detection, brace points, BoneTracker with a Tukey kernel) over "
        f"{pr['frames']} frames",
        f"of 26 transducers on a swinging bone: {pr['rate']:,.0f} frames/s (median of 3 runs; the study's system "
        f"reached 10 Hz),",
        f"{pr['per_frame'] * 1e6:.0f} us per frame when `process` is called from Python frame by frame; "
        f"{pr['tracked'] * 100:.1f}% of frames",
        f"tracked with a median of {pr['valid']:.0f} valid echoes, median mean point error {pr['error']:.3f} mm.",
    ]
    lines += [
        "",
        "## Optical tracking",
        "",
        "ArUco tracking (`echovox.tracking.ArucoTracker`) of a 12-marker dodecahedron (40 mm edge, 25 mm DICT_6X6_250 "
        "markers)",
        f"rendered by `render_rig` at 1280 x 720 (f = 900 px, 300 mm away, blur 1 px, noise 2 grey levels), "
        f"{track_rows[0]['frames']} random",
        "poses; errors against the rendered truth (position of the rig's centre, rotation). Detection is OpenCV's "
        "ArucoDetector",
        "with that corner refinement; pose is RANSAC PnP then Levenberg-Marquardt. Medians per frame.",
        "",
        "| refinement | detection | pose | total | frames tracked | median position error | median rotation error |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['refine']} | {r['detect'] * 1e3:.2f} ms | {r['pose'] * 1e3:.2f} ms | "
        f"{(r['detect'] + r['pose']) * 1e3:.2f} ms | "
        f"{r['tracked'] * 100:.0f}% | {r['pos']:.3f} mm | {r['rot']:.3f} deg |"
        for r in track_rows
    ]
    nn = next(r for r in recon if r["case"] == "NN-MEAN double, 1 thread")
    rate = nn["pixels"] / nn["frame"]
    # bytes per pixel: the pixel, and a 4-byte sum and a 4-byte weight read and written per run
    # of about six pixels (0.5 mm voxels, 0.08 mm pixels)
    per_pixel = 1 + 16 / 6
    lines += [
        "",
        "### Against the machine's limits",
        "",
        f"Memory bandwidth here (numpy copy of 256 MiB, read + write): {bandwidth:.1f} GB/s. Nearest-neighbour",
        "MEAN reads each pixel once (1 byte) and updates one voxel per run of about six pixels (a 4-byte",
        f"sum and a 4-byte weight, read and written): about {per_pixel:.1f} bytes per pixel, so its one-thread rate",
        f"of {rate / 1e6:.0f} Mpx/s ({nn['frame'] / nn['pixels'] * 1e9:.2f} ns, about "
        f"{nn['frame'] / nn['pixels'] * 2.6e9:.0f} cycles at 2.6 GHz, per pixel) moves",
        f"{rate * per_pixel / 1e9:.1f} GB/s, {rate * per_pixel / 1e9 / bandwidth * 100:.0f}% of the bandwidth. The "
        f"voxels a frame touches (a slab",
        "of a few hundred KiB) stay in the 2 MiB L2 cache, so insertion is bound by the instructions",
        "per pixel (index arithmetic, run detection), not by memory.",
    ]
    lines += simd_lines
    write_results(Path(args.output), lines)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
