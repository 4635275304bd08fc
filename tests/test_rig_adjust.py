"""Rig layout calibration from images (`tracking.adjust_rig`): a perturbed dodecahedron layout is
brought back to the rendered one from the corners of several views; bad input is refused."""

import numpy as np
import pytest

import echovox as ev
from echovox import transforms as tf


def kabsch_residual(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between point sets a and b after the rigid motion that fits a to b best."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1, 1, d]) @ u.T
    return float(np.linalg.norm((a - ca) @ r.T + cb - b, axis=1).max())


@pytest.fixture(scope="module")
def views():
    cam = ev.tracking.Camera([[900.0, 0, 640], [0, 900, 360], [0, 0, 1]], [-0.05, 0.01, 0, 0, 0], (1280, 720))
    rig = ev.tracking.MarkerRig.dodecahedron(40.0, 25.0)
    rng = np.random.default_rng(4)
    found = []
    for k in range(20):
        rv = rng.normal(size=3)
        rv *= rng.uniform(0.3, np.pi) / np.linalg.norm(rv)
        m = tf.from_rotvec(rv, [rng.uniform(-30, 30), rng.uniform(-20, 20), rng.uniform(280, 340)])
        img = ev.tracking.render_rig(cam, rig, m, blur=1.0, noise=2.0, seed=k)
        found.append(ev.tracking.detect_markers(img, rig.dictionary, "edges", camera=cam))
    return cam, rig, found


def test_a_perturbed_layout_is_brought_back_to_the_true_one(views):
    cam, rig, found = views
    rng = np.random.default_rng(9)
    wrong = {}
    for i, c in rig.markers.items():
        r = tf.from_rotvec(rng.normal(0, np.radians(1.0), 3), rng.normal(0, 0.5, 3))
        centre = c.mean(axis=0)
        wrong[i] = (c - centre) @ r[:3, :3].T + centre + r[:3, 3]
    start = ev.tracking.MarkerRig("wrong", wrong, rig.dictionary)
    fit = ev.tracking.adjust_rig(start, cam, found)
    assert fit.views == 20 and fit.corners == 4 * sum(len(f) for f in found)
    # the markers seen in at least three views (the corners' noise is about 0.35 px)
    seen = [i for i in rig.ids if sum(i in f for f in found) >= 3]
    assert len(seen) >= 10
    before = kabsch_residual(
        np.concatenate([start.markers[i] for i in seen]), np.concatenate([rig.markers[i] for i in seen])
    )
    after = kabsch_residual(
        np.concatenate([fit.rig.markers[i] for i in seen]), np.concatenate([rig.markers[i] for i in seen])
    )
    assert before > 1.0 and after < 0.3, (before, after)
    truth = ev.tracking.adjust_rig(rig, cam, found).rms_before
    assert fit.rms_after < 0.25 * fit.rms_before and fit.rms_after < truth + 0.02, (
        fit.rms_before,
        fit.rms_after,
        truth,
    )
    # the fixed marker keeps its corners; every marker stays its square
    assert np.array_equal(fit.rig.markers[fit.fixed], start.markers[fit.fixed])
    for i in rig.ids:
        assert np.allclose(
            np.linalg.norm(np.diff(fit.rig.markers[i], axis=0, append=fit.rig.markers[i][:1]), axis=1), 25.0
        )


def test_bad_input_is_refused(views):
    cam, rig, found = views
    with pytest.raises(ValueError, match="at least two views"):
        ev.tracking.adjust_rig(rig, cam, found[:1])
    with pytest.raises(TypeError, match="dict"):
        ev.tracking.adjust_rig(rig, cam, [found[0], "corners"])
    with pytest.raises(ValueError, match=r"\(4, 2\)"):
        ev.tracking.adjust_rig(rig, cam, [found[0], {next(iter(found[1])): np.zeros((3, 2))}])
    with pytest.raises(ValueError, match="fixed marker"):
        ev.tracking.adjust_rig(rig, cam, found, fixed=10_000)
    with pytest.raises(TypeError, match="MarkerRig"):
        ev.tracking.adjust_rig("rig", cam, found)
