"""A brace that calibrates itself (``self_calibrate``): the CAD's holder poses off by 1-2 mm
and 2-5 degrees each, refined from a recording and the bone model; tracking with the refined
brace against tracking with the true geometry, on simulated echoes of the VHF tibia."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import echovox as ev
from echovox import transforms as tf


def perturbed(brace, rng, shift=(1.0, 2.0), turn=(2.0, 5.0)):
    """The brace with each holder (group) moved rigidly about its centre by ``shift`` mm and
    ``turn`` degrees (uniform), about a random axis, in a random direction."""
    groups = np.array(brace.groups)
    moves = {}
    for g in sorted(set(brace.groups)):
        c = brace.origins[groups == g].mean(0)
        axis = rng.normal(size=3)
        r = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(rng.uniform(*turn))).as_matrix()
        t = rng.normal(size=3)
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = c - r @ c + t / np.linalg.norm(t) * rng.uniform(*shift)
        moves[g] = m
    return ev.amode.Brace(
        [replace(t, local_to_brace=moves[t.group] @ t.local_to_brace) for t in brace.transducers],
        "CAD",
        brace.frequency,
    )


def recording(model, brace, b2b, frames, rng, noise=0.2):
    """Echo depths of the bone moving in the brace (the leg in its soft tissue: up to 4-5 degrees
    and 3 mm, two frequencies) plus N(0, noise) mm, and the true PointsToModel poses."""
    t = np.arange(frames) / 100.0
    a, b = np.sin(2 * np.pi * 0.5 * t), np.sin(2 * np.pi * 0.8 * t + 1)
    poses = np.array(
        [tf.from_rotvec(np.radians([4 * x, 3 * y, 5 * x * y]), [3 * y, 2 * x, 2.5 * x]) @ b2b for x, y in zip(a, b)]
    )
    depths = []
    for p in poses:
        inv = tf.invert(p)
        h = model.raycast(
            brace.origins @ inv[:3, :3].T + inv[:3, 3],
            brace.directions @ inv[:3, :3].T,
            max_distance=60,
            cull_back_faces=True,
        )
        depths.append(np.where(h.found, h.distance, np.nan) + rng.normal(0, noise, len(brace)))
    return np.array(depths), t, tf.invert(poses)


def motion_error(model, brace, depths, times, truth, est_brace):
    """Mean error (mm) at the bone's echo points of the bone's motion against the brace since
    the first frame, tracked with ``est_brace`` (the frame-invariant part of tracking: a rigid
    error of the whole brace moves no motion)."""
    pts = np.array([est_brace.points(d) for d in depths])
    est = (
        ev.BoneTracker(model, truth[0], kernel="tukey", kernel_scale=2.0, max_speed=1e4)
        .update_many(pts, times)
        .transform
    )
    on = model.closest_points(brace.points(np.nanmedian(depths, 0)) @ truth[0][:3, :3].T + truth[0][:3, 3]).points
    e = np.einsum("fij,jk->fik", est, tf.invert(est[0]))
    t = np.einsum("fij,jk->fik", truth, tf.invert(truth[0]))
    a = np.einsum("fij,nj->fni", e[:, :3, :3], on) + e[:, None, :3, 3]
    b = np.einsum("fij,nj->fni", t[:, :3, :3], on) + t[:, None, :3, 3]
    return np.linalg.norm(a - b, axis=2).mean()


def trial(model, seed, frames=200):
    rng = np.random.default_rng(seed)
    brace, b2b = ev.amode.brace_on_bone(model, n=26, seed=1)
    cad = perturbed(brace, rng)
    depths, times, truth = recording(model, brace, b2b, frames, rng)
    result = ev.amode.self_calibrate(cad, model, depths, truth[0])
    return dict(
        true=motion_error(model, brace, depths, times, truth, brace),
        cad=motion_error(model, brace, depths, times, truth, cad),
        calibrated=motion_error(model, brace, depths, times, truth, result.brace),
        result=result,
    )


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def test_a_self_calibrated_brace_tracks_as_well_as_the_true_geometry(tibia):
    r = trial(tibia, seed=2, frames=150)
    assert r["cad"] > r["true"] + 0.3  # the CAD's errors show in tracking
    assert r["calibrated"] <= r["true"] + 0.1, r
    res = r["result"]
    assert res.rms < 0.5 * res.rms_before and np.allclose(res.corrections[res.reference], np.eye(4))
    assert len(res.points_to_model) == 150 and res.brace.groups == r["result"].brace.groups


def test_bad_input_to_self_calibration_is_refused(tibia):
    brace, b2b = ev.amode.brace_on_bone(tibia, n=12)
    init = tf.invert(b2b)
    with pytest.raises(ValueError, match="one column per transducer"):
        ev.amode.self_calibrate(brace, tibia, np.zeros((5, 3)), init)
    with pytest.raises(ValueError, match="many frames"):
        ev.amode.self_calibrate(brace, tibia, np.zeros((1, 12)), init)
    with pytest.raises(ValueError, match="reference must be one of"):
        ev.amode.self_calibrate(brace, tibia, np.zeros((5, 12)), init, reference="knee")
    one = ev.amode.Brace([replace(t, group="all") for t in brace.transducers])
    with pytest.raises(ValueError, match="at least two groups"):
        ev.amode.self_calibrate(one, tibia, np.zeros((5, 12)), init)
