"""Pre-registration on the VHF tibia: landmarks in model regions, and multi-start ICP."""

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf


@pytest.fixture(scope="module")
def tibia(shared_data):
    return ev.SurfaceModel.from_file(shared_data / "meshes" / "VHF_Left_Bone_Tibia_smooth.stl")


def landmarks(model):
    """Five vertices spread over the distal 40% of the tibia (the distal end is at -z)."""
    v = model.distinct_vertices
    z = v[:, 2]
    span = z.max() - z.min()

    def at(fraction, direction):
        band = v[np.abs(z - (z.min() + fraction * span)) < 3]
        return band[np.argmax(band[:, :2] @ direction)]

    return np.stack([at(0.05, [1, 0]), at(0.12, [-1, 0]), at(0.25, [0, 1]), at(0.35, [0, -1]), at(0.3, [1, 1])])


def brace_points(model, rng):
    c = model.vertices[model.faces].mean(axis=1)
    on = c[rng.choice(np.flatnonzero(c[:, 2] < np.percentile(c[:, 2], 40)), 25, replace=False)]
    return on + rng.normal(scale=0.3, size=(25, 1)) * model.closest_points(on).normal


def moved(points, m):
    return points @ m[:3, :3].T + m[:3, 3]


def test_noise_free_landmarks_in_tight_regions_give_the_exact_pose(tibia):
    # regions of 3 mm about the true landmarks: the exact combination (fiducial error 0) must
    # come out on top, and its pose is the true one
    rng = np.random.default_rng(0)
    lm = landmarks(tibia)
    truth = tf.from_rotvec([0.4, -1.0, 0.3], [20.0, -40.0, 10.0])  # PointsToModel
    measured = moved(lm, tf.invert(truth))
    regions = [rng.permutation(ev.region_points(tibia, p, 3.0)) for p in lm]
    best = ev.landmark_preregister(measured, regions)[0]
    assert best.fre < 1e-6
    assert np.allclose(best.transform, truth, atol=1e-6)
    assert np.allclose(best.model_points, lm)
    assert all(np.array_equal(regions[k][i], lm[k]) for k, i in enumerate(best.matches))


def test_landmarks_in_regions_then_icp_reach_the_optimum(tibia):
    # the landmarks measured with 0.5 mm noise, each region a 10 mm patch about a point 3 mm
    # off the true landmark (where an anatomical region would be drawn); landmarks can slide
    # together over a smooth bone with hardly a change in their distances, so the best
    # candidate is a pose a few mm off, close enough for ICP with the brace's 25 points
    rng = np.random.default_rng(1)
    lm = landmarks(tibia)
    reached = 0
    for _ in range(8):
        truth = tf.from_rotvec(rng.normal(size=3), rng.normal(size=3) * 50)
        local = tf.invert(truth)
        measured = moved(lm + rng.normal(scale=0.5, size=lm.shape), local)
        regions = [ev.region_points(tibia, p + rng.normal(scale=3, size=3), 10.0) for p in lm]
        pts = moved(brace_points(tibia, rng), local)
        candidates = ev.landmark_preregister(measured, regions)
        assert len(candidates) >= 1 and all(a.fre <= b.fre for a, b in zip(candidates, candidates[1:]))
        best = candidates[0]
        assert np.linalg.norm(moved(pts, best.transform) - moved(pts, truth), axis=1).mean() < 10.0
        ref = ev.icp(tibia, pts, truth)
        res = ev.icp(tibia, pts, best.transform)
        reached += np.linalg.norm(moved(pts, res.transform) - moved(pts, ref.transform), axis=1).max() < 0.1
    assert reached == 8


def test_multistart_icp_finds_the_optimum_where_plain_icp_fails(tibia):
    # starts 10 mm and 25 degrees off: plain ICP often ends in another minimum, multi-start not
    rng = np.random.default_rng(2)
    plain_failed, found = 0, 0
    trials = 15
    for _ in range(trials):
        noisy = brace_points(tibia, rng)
        truth = tf.from_rotvec(rng.normal(size=3), rng.normal(size=3) * 30)
        pts = moved(noisy, tf.invert(truth))
        ref = ev.icp(tibia, pts, truth)
        c = noisy.mean(axis=0)
        ax, d = rng.normal(size=3), rng.normal(size=3)
        init = tf.compose(
            tf.from_rotvec(np.zeros(3), c + 10 * d / np.linalg.norm(d)),
            tf.from_rotvec(np.radians(25) * ax / np.linalg.norm(ax)),
            tf.from_rotvec(np.zeros(3), -c),
            truth,
        )

        def err(m):
            return np.linalg.norm(moved(pts, m) - moved(pts, ref.transform), axis=1).max()

        plain_failed += err(ev.icp(tibia, pts, init).transform) > 0.1
        candidates = ev.multistart_icp(tibia, pts, init)
        assert 1 <= len(candidates) <= 5
        assert all(
            (a.inlier_fraction, -a.rms) >= (b.inlier_fraction, -b.rms) for a, b in zip(candidates, candidates[1:])
        )
        found += err(candidates[0].transform) < 0.1
    assert plain_failed >= 3, plain_failed  # the problem is hard for plain ICP
    assert found == trials


def test_same_input_same_bits(tibia):
    rng = np.random.default_rng(3)
    lm = landmarks(tibia)
    measured = moved(lm + rng.normal(scale=0.5, size=lm.shape), tf.from_rotvec([0.2, 0.1, 0.0], [5.0, 0.0, 0.0]))
    regions = [ev.region_points(tibia, p, 8.0) for p in lm]
    a, b = ev.landmark_preregister(measured, regions), ev.landmark_preregister(measured, regions)
    assert [x.fre for x in a] == [x.fre for x in b] and all(
        np.array_equal(x.transform, y.transform) for x, y in zip(a, b)
    )
    pts = moved(brace_points(tibia, rng), tf.invert(a[0].transform))
    m1, m2 = ev.multistart_icp(tibia, pts, a[0].transform), ev.multistart_icp(tibia, pts, a[0].transform)
    assert all(np.array_equal(x.transform, y.transform) and x.votes == y.votes for x, y in zip(m1, m2))


def test_bad_arguments_raise_clear_errors(tibia):
    lm = landmarks(tibia)
    regions = [ev.region_points(tibia, p, 8.0) for p in lm]
    with pytest.raises(ValueError, match="at least 3 landmarks"):
        ev.landmark_preregister(lm[:2], regions[:2])
    with pytest.raises(ValueError, match="one region per landmark"):
        ev.landmark_preregister(lm, regions[:3])
    with pytest.raises(ValueError, match="region 1 holds no model point"):
        ev.landmark_preregister(lm[:3], [regions[0], np.zeros((0, 3)), regions[2]])
    with pytest.raises(ValueError, match="grid"):
        ev.landmark_preregister(lm, regions, grid=0.0)
    with pytest.raises(ValueError, match="more than 10 combinations"):
        ev.landmark_preregister(lm, regions, max_combinations=10)
    with pytest.raises(ValueError, match="regions\\[0\\] must have shape"):
        ev.landmark_preregister(lm, [np.zeros((4, 2))] + regions[1:])
    with pytest.raises(ValueError, match="init"):
        ev.multistart_icp(tibia, lm, np.eye(3))
    with pytest.raises(ValueError, match="kernel"):
        ev.multistart_icp(tibia, lm, np.eye(4), kernel="bogus")
    with pytest.raises(TypeError, match="SurfaceModel"):
        ev.region_points("tibia", lm[0], 5.0)
