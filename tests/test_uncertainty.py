"""Each tracked pose's uncertainty (``pose_uncertainty``, ``BoneTracker(uncertainty=True)``):
its predicted spread against the spread of poses over repeated noisy frames on simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import echovox as ev
from echovox import transforms as tf
from echovox.demo import sample_bone
from echovox.registration import pose_uncertainty


def spread(n: int, sigma: float, trials: int, kernel: str = "tukey", scale: float = 2.0, seed: int = 1):
    """A brace of ``n`` transducers on the sample bone, its true echo depths plus N(0, sigma) mm
    along the beams, registered by ICP from the true pose ``trials`` times: (predicted
    covariance (the mean of the trials'), observed covariance), both of the pose's correction
    about the points' centre with rotations at their RMS radius (mm), and the predicted
    uncertainties."""
    model = ev.SurfaceModel(*sample_bone())
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=n)
    truth = tf.invert(bone_to_brace)
    depth = ev.amode.simulate_rf(brace, model, bone_to_brace, snr=20.0).depth
    rng = np.random.default_rng(seed)
    errors, predicted, uncertainty = [], [], []
    for _ in range(trials):
        points = brace.points(depth + rng.normal(0.0, sigma, depth.shape))
        r = ev.icp(model, points, truth, kernel=kernel, kernel_scale=scale, tolerance=1e-4, max_iterations=50)
        u = pose_uncertainty(model, points, r.transform, kernel=kernel, kernel_scale=scale)
        d = r.transform @ np.linalg.inv(truth)
        s = np.r_[np.full(3, u.radius), np.ones(3)]
        errors.append(
            np.r_[Rotation.from_matrix(d[:3, :3]).as_rotvec() * u.radius, d[:3, :3] @ u.centre + d[:3, 3] - u.centre]
        )
        predicted.append(u.covariance * s[:, None] * s[None, :])
        uncertainty.append(u.uncertainty)
    return np.mean(predicted, 0), np.cov(np.array(errors).T), np.array(uncertainty)


def ratios(predicted: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Observed over predicted standard deviation along each predicted principal direction,
    largest first."""
    vals, vecs = np.linalg.eigh(predicted)
    order = np.argsort(vals)[::-1]
    return np.array([np.sqrt(vecs[:, i] @ observed @ vecs[:, i] / vals[i]) for i in order])


@pytest.mark.parametrize("n, sigma", [(26, 0.3), (12, 0.3), (26, 0.6)])
def test_the_predicted_spread_matches_the_observed(n, sigma):
    """Along every principal direction of the predicted covariance (the weakest first: the
    rotation about the bone's long axis), the observed spread of 300 noisy frames' poses is
    within 30% of the prediction."""
    predicted, observed, _ = spread(n, sigma, 300)
    r = ratios(predicted, observed)
    assert np.all((r > 0.7) & (r < 1.3)), r


def test_the_tracker_carries_and_flags_its_uncertainty():
    model = ev.SurfaceModel(*sample_bone())
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=26)
    depth = ev.amode.simulate_rf(brace, model, bone_to_brace, snr=20.0).depth
    rng = np.random.default_rng(3)
    frames = np.stack([brace.points(depth + rng.normal(0, 0.3, depth.shape)) for _ in range(5)])
    loose = ev.BoneTracker(model, tf.invert(bone_to_brace), kernel="tukey", kernel_scale=2.0, max_uncertainty=50.0)
    tight = ev.BoneTracker(model, tf.invert(bone_to_brace), kernel="tukey", kernel_scale=2.0, max_uncertainty=0.05)
    for i, f in enumerate(frames):
        a, b = loose.update(f, timestamp=float(i)), tight.update(f, timestamp=float(i))
        assert a.status == "tracked" and not a.uncertain and b.uncertain
        assert 0.05 < a.uncertainty.uncertainty < 50 and a.uncertainty.covariance.shape == (6, 6)
        assert np.isclose(np.linalg.norm(a.uncertainty.weakest), 1.0) and a.uncertainty.points == 26
    many = ev.BoneTracker(
        model, tf.invert(bone_to_brace), kernel="tukey", kernel_scale=2.0, max_uncertainty=0.05
    ).update_many(frames, np.arange(5.0))
    assert many.statuses == ["tracked"] * 5 and many.uncertain.all() and many.covariance.shape == (5, 6, 6)
    assert np.allclose(
        many.uncertainty,
        [
            u.uncertainty
            for u in (
                ev.registration.pose_uncertainty(model, f, m, kernel="tukey", kernel_scale=2.0)
                for f, m in zip(frames, many.transform)
            )
        ],
    )
    plain = ev.BoneTracker(model, tf.invert(bone_to_brace)).update(frames[0], timestamp=0.0)
    assert plain.uncertainty is None and not plain.uncertain


def test_points_that_cannot_fix_a_pose_are_infinitely_uncertain():
    model = ev.SurfaceModel(*sample_bone())
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=26)
    depth = ev.amode.simulate_rf(brace, model, bone_to_brace, snr=20.0).depth
    points = brace.points(depth)
    u = pose_uncertainty(model, points[:5], tf.invert(bone_to_brace))
    assert u.uncertainty == np.inf and u.exceeds(1e9) and u.points == 5
    far = pose_uncertainty(model, points + 100.0, tf.invert(bone_to_brace), max_distance=1.0)
    assert far.uncertainty == np.inf
    with pytest.raises(ValueError, match="kernel must be"):
        pose_uncertainty(model, points, tf.invert(bone_to_brace), kernel="box")
    with pytest.raises(ValueError, match="max_uncertainty"):
        ev.BoneTracker(model, tf.invert(bone_to_brace), max_uncertainty=-1.0)
