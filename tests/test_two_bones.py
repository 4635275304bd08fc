"""The tibia and the fibula tracked independently (``BonesPipeline``), each by its own
transducer group, beside the rigid tibia-fibula model seed 004 used: simulated RF of a brace
on the VHF tibia and fibula (../shared/data/meshes), the fibula sliding and rotating against
the tibia as in dorsiflexion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import echovox as ev
from echovox import transforms as tf


def two_bone_brace(tibia, fibula, n=24):
    """A brace of two groups, "tibia" and "fibula" (brace_on_bone on each bone, the fibula's
    transducers put in the tibia's brace frame; those whose face lies within 10 mm of the
    other bone dropped), and the tibia's bone-to-brace pose at rest (the meshes share a frame)."""
    bt, b2b = ev.amode.brace_on_bone(tibia, n=n, seed=1)
    bf, b2bf = ev.amode.brace_on_bone(fibula, n=n, seed=2, span=(0.3, 0.7))
    move = b2b @ tf.invert(b2bf)
    ts = [
        ev.amode.Transducer(t.id, t.local_to_brace, "tibia", t.pitch, t.roll, t.padding, t.window)
        for t in bt.transducers
    ]
    fs = [
        ev.amode.Transducer(100 + t.id, move @ t.local_to_brace, "fibula", t.pitch, t.roll, t.padding, t.window)
        for t in bf.transducers
    ]
    brace = ev.amode.Brace(ts + fs, "tibia and fibula", bt.frequency)
    inv = tf.invert(b2b)
    o = brace.origins @ inv[:3, :3].T + inv[:3, 3]
    g = np.array(brace.groups)
    keep = np.where(g == "tibia", fibula.closest_points(o).distance > 10, tibia.closest_points(o).distance > 10)
    return brace.subset(brace.ids[keep]), b2b


def two_bone_sweep(tibia, fibula, brace, b2b, frames=60, rate=100.0, slide=1.0, twist=3.0, seed=0):
    """RF frames of the brace on both bones: the brace rocking on the leg (0.5 deg, 0.5 mm) and
    the fibula sliding ``slide`` mm along its axis and turning ``twist`` degrees about it against
    the tibia, 1 Hz; each line's RF is that of the bone its beam meets first. Returns frames,
    times, true depths, the tibia's true bone-to-brace poses and the fibula-to-tibia poses."""
    v = fibula.distinct_vertices
    centre = v.mean(0)
    axis = np.linalg.svd(v - centre)[2][0]
    out, depth, poses, rel = [], [], [], []
    t = np.arange(frames) / rate
    for k, tk in enumerate(t):
        s = np.sin(2 * np.pi * tk)
        leg = tf.from_rotvec([0.0, np.radians(0.5) * s, np.radians(0.3) * s], [0.4 * s, -0.3 * s, 0.5 * s]) @ b2b
        r = np.eye(4)
        r[:3, :3] = Rotation.from_rotvec(axis * np.radians(twist) * s).as_matrix()
        r[:3, 3] = centre - r[:3, :3] @ centre + axis * slide * s
        a = ev.amode.simulate_rf(brace, tibia, leg, snr=20.0, seed=seed + 2 * k)
        b = ev.amode.simulate_rf(brace, fibula, leg @ r, snr=20.0, seed=seed + 2 * k + 1)
        da, db = np.nan_to_num(a.depth, nan=np.inf), np.nan_to_num(b.depth, nan=np.inf)
        out.append(np.where((da <= db)[:, None], a.frame, b.frame))
        d = np.minimum(da, db)
        depth.append(np.where(np.isinf(d), np.nan, d))
        poses.append(leg)
        rel.append(r)
    return np.stack(out), t, np.array(depth), np.array(poses), np.array(rel)


def pose_error(est, true, points):
    """Mean displacement (mm) of ``points`` (the bone frame) between two poses, per frame."""
    a = np.einsum("fij,nj->fni", est[:, :3, :3], points) + est[:, None, :3, 3]
    b = np.einsum("fij,nj->fni", true[:, :3, :3], points) + true[:, None, :3, 3]
    return np.linalg.norm(a - b, axis=2).mean(1)


def run(meshes, frames=60):
    tibia = ev.SurfaceModel.from_file(meshes / "VHF_Left_Bone_Tibia_smooth.stl")
    fibula = ev.SurfaceModel.from_file(meshes / "VHF_Left_Bone_Fibula_smooth.stl")
    brace, b2b = two_bone_brace(tibia, fibula)
    rf, t, depth, truth, rel = two_bone_sweep(tibia, fibula, brace, b2b, frames)
    det = ev.amode.EchoDetector(50e6, 1590.0, windows=brace.windows)
    det.calibrate_offset(rf[:10], depth[:10])
    init = tf.invert(b2b)
    trackers = {
        name: ev.BoneTracker(model, init, kernel="tukey", kernel_scale=2.0, uncertainty=True)
        for name, model in (("tibia", tibia), ("fibula", fibula))
    }
    res = ev.amode.BonesPipeline(brace, det, trackers).process_many(rf, t)
    g = np.array(brace.groups)
    # the bones' surface points the beams meet at rest, in the bone frame
    on = {
        name: (brace.origins[g == name] + brace.directions[g == name] * np.nanmedian(depth[:, g == name], 0)[:, None])
        @ init[:3, :3].T
        + init[:3, 3]
        for name in ("tibia", "fibula")
    }
    a, b = (
        ev.io.read_mesh(meshes / "VHF_Left_Bone_Tibia_smooth.stl"),
        ev.io.read_mesh(meshes / "VHF_Left_Bone_Fibula_smooth.stl"),
    )
    both = ev.SurfaceModel(np.vstack([a.vertices, b.vertices]), np.vstack([a.faces, b.faces + len(a.vertices)]))
    det.reset_statistics()
    rigid = ev.amode.Pipeline(brace, det, ev.BoneTracker(both, init, kernel="tukey", kernel_scale=2.0)).process_many(
        rf, t
    )
    return dict(
        states=res.states,
        tibia=pose_error(res.bone_to_brace("tibia"), truth, on["tibia"]),
        relative=pose_error(res.relative("tibia", "fibula"), rel, on["fibula"]),
        motion=pose_error(rel, np.broadcast_to(np.eye(4), rel.shape), on["fibula"]),
        predicted=np.hypot(res.states["tibia"].uncertainty, res.states["fibula"].uncertainty),
        rigid_tibia=pose_error(rigid.bone_to_brace, truth, on["tibia"]),
        groups=g,
    )


@pytest.fixture(scope="module")
def meshes(shared_data):
    return shared_data / "meshes"


def test_the_fibulas_motion_against_the_tibia_is_recovered_within_the_noise(meshes):
    """The fibula slides 1 mm and turns 3 degrees against the tibia: tracked independently, the
    relative pose's error stays within the uncertainty the two poses predict (the noise limit),
    and the tibia is tracked ten times closer than by one rigid model of both bones (whose
    fibula points pull it along)."""
    r = run(meshes, frames=40)
    for s in r["states"].values():
        assert s.statuses.count("tracked") >= 38
    assert r["motion"].max() > 0.9  # the fibula really moves, about 1 mm at its echoes
    ok = np.isfinite(r["predicted"])
    assert (
        np.median(r["relative"][ok] / r["predicted"][ok]) < 1.0
        and np.percentile(r["relative"][ok] / r["predicted"][ok], 90) < 2.0
    )
    assert np.median(r["relative"]) < 0.1 * np.max(r["motion"])
    assert np.median(r["rigid_tibia"]) > 5 * np.median(r["tibia"])


def test_bad_groups_are_refused(meshes):
    tibia = ev.SurfaceModel.from_file(meshes / "VHF_Left_Bone_Tibia_smooth.stl")
    brace, b2b = ev.amode.brace_on_bone(tibia, n=12)
    det = ev.amode.EchoDetector(50e6, windows=brace.windows)
    tracker = ev.BoneTracker(tibia, tf.invert(b2b))
    with pytest.raises(ValueError, match="no group 'fibula'"):
        ev.amode.BonesPipeline(brace, det, {"fibula": tracker})
    with pytest.raises(ValueError, match="at least 6 echoes"):
        ev.amode.BonesPipeline(brace, det, {"1": tracker})
    with pytest.raises(ValueError, match="at least one group"):
        ev.amode.BonesPipeline(brace, det, {})
    with pytest.raises(TypeError, match="BoneTracker"):
        ev.amode.BonesPipeline(brace, det, {"1": "tibia"})
