"""rigid_register: recovers any rigid (and similarity) transform, with and without weights,
never returns a reflection, and refuses what cannot be registered."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import echovox as ev
from echovox import transforms as tf


def _rot(q):
    q = np.asarray(q, float)
    return tf.from_quaternion(q / np.linalg.norm(q))[:3, :3]


def pose(rot, t, s=1.0):
    m = np.eye(4)
    m[:3, :3] = s * rot
    m[:3, 3] = t
    return m


def apply(m, p):
    return p @ m[:3, :3].T + m[:3, 3]


quaternions = arrays(np.float64, 4, elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)
translations = arrays(np.float64, 3, elements=st.floats(-500, 500))
clouds = st.integers(3, 40).flatmap(lambda n: arrays(np.float64, (n, 3), elements=st.floats(-100, 100)))


def well_spread(p):
    c = p - p.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return s[1] > 1.0


@settings(max_examples=200, deadline=None)
@given(quaternions, translations, clouds, st.booleans(), st.floats(0.2, 5.0), st.integers(0, 2**31))
def test_recovers_any_rigid_or_similarity_transform(q, t, src, scaled, s, seed):
    if not well_spread(src):
        return
    truth = pose(_rot(q), t, s if scaled else 1.0)
    dst = apply(truth, src)
    rng = np.random.default_rng(seed)
    weights = rng.uniform(0.1, 3.0, len(src)) if seed % 2 else None
    fit = ev.rigid_register(src, dst, weights=weights, scale=scaled)
    scale_err = abs(fit.scale - (s if scaled else 1.0))
    assert scale_err < 1e-9 * max(1.0, s)
    assert np.allclose(fit.transform, truth, rtol=0, atol=1e-8 * (1 + np.abs(t).max()))
    assert fit.fre < 1e-7 * (1 + np.abs(dst).max())
    assert fit.residuals.shape == (len(src),)
    assert np.linalg.det(fit.transform[:3, :3]) > 0


def test_weights_choose_the_fit_and_zero_weights_are_ignored():
    rng = np.random.default_rng(3)
    src = rng.uniform(-50, 50, (12, 3))
    truth = pose(_rot(rng.normal(size=4)), [10.0, -4.0, 7.0])
    dst = apply(truth, src)
    dst[0] += [30.0, -20.0, 10.0]  # an outlier
    w = np.ones(12)
    w[0] = 0.0
    fit = ev.rigid_register(src, dst, weights=w)
    assert np.allclose(fit.transform, truth, atol=1e-9)
    assert fit.fre < 1e-9
    assert fit.residuals[0] > 30.0  # the ignored point is still reported
    unweighted = ev.rigid_register(src, dst)
    assert unweighted.fre > 1.0


def test_least_squares_optimum_under_noise():
    # the closed form is the least-squares optimum: no small perturbation of it does better
    rng = np.random.default_rng(7)
    src = rng.uniform(-40, 40, (30, 3))
    truth = pose(_rot(rng.normal(size=4)), [1.0, 2.0, 3.0])
    dst = apply(truth, src) + rng.normal(scale=0.5, size=src.shape)
    w = rng.uniform(0.5, 2.0, 30)
    fit = ev.rigid_register(src, dst, weights=w)

    def cost(m):
        return np.sum(w * np.sum((apply(m, src) - dst) ** 2, axis=1)) / w.sum()

    assert np.isclose(np.sqrt(cost(fit.transform)), fit.fre)
    for _ in range(200):
        delta = pose(_rot(np.r_[rng.normal(scale=1e-3, size=3), 1.0]), rng.normal(scale=1e-2, size=3))
        assert cost(delta @ fit.transform) >= cost(fit.transform) - 1e-12


def test_coplanar_points_and_a_mirrored_target_give_a_rotation():
    src = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0], [5, 2, 0]], float)
    mirrored = src * [1, 1, -1] + [0, 0, 5]
    fit = ev.rigid_register(src, mirrored * [-1, 1, 1])
    assert np.isclose(np.linalg.det(fit.transform[:3, :3]), 1.0)
    fit = ev.rigid_register(src, src @ np.diag([-1.0, 1.0, 1.0]))
    assert np.isclose(np.linalg.det(fit.transform[:3, :3]), 1.0)
    assert fit.fre > 0  # a reflection cannot be fitted exactly by a rotation


@pytest.mark.parametrize(
    "source, target, kwargs, message",
    [
        (np.zeros((2, 3)), np.zeros((2, 3)), {}, "at least 3"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], {}, "collinear"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 0], [1, 0, 0], [3, 0, 0]], {}, "collinear"),
        (np.ones((4, 3)), np.ones((4, 3)), {}, "one place"),
        (np.eye(3), np.eye(3)[:2], {}, "pair up"),
        (np.eye(3), np.eye(3), {"weights": [1, 1, 0]}, "at least 3"),
        (np.eye(3), np.eye(3), {"weights": [1, -1, 1]}, ">= 0"),
        (np.eye(3), np.eye(3), {"weights": [1, 1]}, "shape"),
        (np.zeros((3, 2)), np.zeros((3, 2)), {}, "shape"),
        ([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]], np.eye(3), {}, "non-finite"),
    ],
)
def test_bad_input_raises_a_clear_error(source, target, kwargs, message):
    with pytest.raises(ValueError, match=message):
        ev.rigid_register(source, target, **kwargs)


def test_wrong_types():
    with pytest.raises(TypeError):
        ev.rigid_register(np.eye(3), np.eye(3), scale="yes")
    with pytest.raises(TypeError):
        ev.rigid_register([["a", "b", "c"]] * 3, np.eye(3))
