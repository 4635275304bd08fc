import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

import echovox as ev
from echovox import transforms as tf


def trajectory(n, seed=0, rate=200.0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n)) / rate
    rv = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
    tr = np.cumsum(rng.normal(0, 1.0, (n, 3)), axis=0)
    return t, tf.from_rotvec(rv, tr)


def scipy_reference(t, poses, q):
    slerp = Slerp(t, Rotation.from_matrix(poses[:, :3, :3]))
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = slerp(q).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(q, t, poses[:, k, 3])
    out[:, 3, 3] = 1
    return out


def test_equals_scipy_slerp_and_interp():
    t, poses = trajectory(500)
    q = np.random.default_rng(1).uniform(t[0], t[-1], 20000)
    got, valid = ev.resample_poses(t, poses, q, max_gap=1.0)
    assert valid.all()
    np.testing.assert_allclose(got, scipy_reference(t, poses, q), atol=1e-9, rtol=0)


def test_invalid_outside_range_and_in_gaps():
    t = np.array([0.0, 0.1, 0.2, 1.2, 1.3])
    poses = tf.from_rotvec(np.zeros((5, 3)), np.arange(15.0).reshape(5, 3))
    q = np.array([-0.5, 0.05, 0.7, 1.25, 2.0])
    got, valid = ev.resample_poses(t, poses, q, max_gap=0.5)
    assert valid.tolist() == [False, True, False, True, False]
    np.testing.assert_array_equal(got[0], poses[0])
    np.testing.assert_array_equal(got[-1], poses[-1])


@pytest.mark.parametrize(
    "times, poses_fn, q, gap, match",
    [
        ([0.0, 0.0], lambda: np.tile(np.eye(4), (2, 1, 1)), [0.0], 1.0, r"times\[1\]"),
        ([0.0, np.nan], lambda: np.tile(np.eye(4), (2, 1, 1)), [0.0], 1.0, r"times\[1\]"),
        ([0.0, 1.0], lambda: np.tile(np.eye(4), (2, 1, 1)), [np.inf], 1.0, r"query_times\[0\]"),
        ([0.0, 1.0], lambda: np.stack([np.eye(4), np.diag([2.0, 1, 1, 1])]), [0.0], 1.0, r"poses\[1\] is not a rigid"),
        ([0.0, 1.0], lambda: np.tile(np.eye(4), (3, 1, 1)), [0.0], 1.0, r"shape \(2, 4, 4\)"),
        ([0.0, 1.0], lambda: np.tile(np.eye(4), (2, 1, 1)), [0.0], -1.0, "max_gap"),
    ],
)
def test_bad_input_raises_value_error_naming_it(times, poses_fn, q, gap, match):
    with pytest.raises(ValueError, match=match):
        ev.resample_poses(times, poses_fn(), q, max_gap=gap)


def test_type_errors():
    with pytest.raises(TypeError, match="times"):
        ev.resample_poses(["a", "b"], np.tile(np.eye(4), (2, 1, 1)), [0.0])


def test_nearest_indices():
    idx, dt = ev.nearest_indices([0.0, 1.0, 2.0], [-1.0, 0.5, 0.6, 5.0])
    assert idx.tolist() == [0, 0, 1, 2]
    np.testing.assert_allclose(dt, [1.0, -0.5, 0.4, -3.0])


def test_resample_sequence_transform_skips_invalid_frames():
    seq = ev.io.TrackedSequence(
        images=np.zeros((4, 0, 0), np.uint8),
        timestamps=[0.0, 1.0, 2.0, 3.0],
        transforms={"ProbeToTracker": tf.from_rotvec(np.zeros((4, 3)), [[0, 0, 0], [999, 0, 0], [2, 0, 0], [3, 0, 0]])},
        transform_valid={"ProbeToTracker": [True, False, True, True]},
    )
    poses, valid = ev.resample_sequence_transform(seq, "ProbeToTracker", [1.0, 2.5], max_gap=2.5)
    assert valid.tolist() == [True, True]
    np.testing.assert_allclose(poses[:, 0, 3], [1.0, 2.5])
    _, valid = ev.resample_sequence_transform(seq, "ProbeToTracker", [1.0], max_gap=1.5)
    assert not valid[0]
    with pytest.raises(KeyError, match="ProbeToTracker"):
        ev.resample_sequence_transform(seq, "StylusToTracker", [1.0])


def test_plus_transform_interpolation_case(plus_images):
    """PLUS's TransformInterpolationTest: at 5x the frame rate consecutive poses differ by less
    than 1 degree and 0.5 mm."""
    seq = ev.io.read_sequence(plus_images / "TransformInterpolationTest.igs.mha")
    t = seq.timestamps
    q = np.linspace(t[0], t[-1], 5 * (len(t) - 1) + 1)
    poses, valid = ev.resample_sequence_transform(seq, "ProbeToTracker", q)
    assert valid.all()
    rel = np.einsum("nji,njk->nik", poses[:-1, :3, :3], poses[1:, :3, :3])
    angles = np.degrees(Rotation.from_matrix(rel).magnitude())
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert angles.max() < 1.0
    assert steps.max() < 0.5
    # queries on sample times give the file's matrices; the others agree with scipy
    keep = seq.transform_valid["ProbeToTracker"]
    hits = np.isin(q, t[keep])
    idx = np.searchsorted(t, q[hits])
    np.testing.assert_array_equal(poses[hits], seq.transforms["ProbeToTracker"][idx])
    # the clock reads ~1.9e6 s, where float64 resolves 2e-10 s; both tools lose digits of the
    # interpolation fraction there, differently, so the comparison runs on times from zero
    t0 = t[0]
    mine, _ = ev.resample_poses(t[keep] - t0, seq.transforms["ProbeToTracker"][keep], q[~hits] - t0)
    ref = scipy_reference(t[keep] - t0, _orthonormal(seq.transforms["ProbeToTracker"][keep]), q[~hits] - t0)
    np.testing.assert_allclose(mine, ref, atol=1e-9, rtol=0)


def _orthonormal(poses):
    # the file stores 6 digits; scipy (like echovox) projects to the nearest rotation
    out = poses.copy()
    out[:, :3, :3] = Rotation.from_matrix(poses[:, :3, :3]).as_matrix()
    return out


# --- properties ----------------------------------------------------------------------------
rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
translations = st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)


@settings(max_examples=60, deadline=None)
@given(rotvecs, translations, rotvecs, translations, st.floats(0.0, 1.0))
def test_interpolation_stays_on_the_geodesic(r0, t0, r1, t1, alpha):
    poses = tf.from_rotvec([r0, r1], [t0, t1])
    got, valid = ev.resample_poses([0.0, 1.0], poses, [0.0, alpha, 1.0], max_gap=2.0)
    assert valid.all()
    np.testing.assert_array_equal(got[0], poses[0])  # endpoints exact
    np.testing.assert_array_equal(got[2], poses[1])
    rel = Rotation.from_matrix(poses[0, :3, :3]).inv() * Rotation.from_matrix(poses[1, :3, :3])
    total = rel.magnitude()
    a = (Rotation.from_matrix(poses[0, :3, :3]).inv() * Rotation.from_matrix(got[1, :3, :3])).magnitude()
    b = (Rotation.from_matrix(got[1, :3, :3]).inv() * Rotation.from_matrix(poses[1, :3, :3])).magnitude()
    # on the shortest arc: the two parts add up to the whole and split it at alpha
    assert abs(a + b - total) < 1e-7
    assert abs(a - alpha * total) < 1e-7
    np.testing.assert_allclose(got[1, :3, 3], np.add(t0, alpha * np.subtract(t1, t0)), atol=1e-9)
    assert tf.is_rigid(got).all()


def test_a_trajectory_grown_sample_by_sample_gives_the_bits_of_resample_poses():
    from echovox import transforms as tf

    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.004, 0.006, 3000))
    t[2000:] += 0.5  # a gap
    p = tf.from_rotvec(np.column_stack([np.sin(t), np.cos(0.3 * t), 0.1 * t]), np.column_stack([t, 2 * t, np.sin(t)]))
    q = rng.uniform(t[0] - 0.2, t[-1] + 0.2, 5000)
    want, want_ok = ev.resample_poses(t, p, q, max_gap=0.1)
    whole = ev.Trajectory(t, p, max_gap=0.1)
    grown = ev.Trajectory(max_gap=0.1)
    for ti, pi in zip(t, p):
        grown.append(ti, pi)
    for tr in (whole, grown):
        got, ok = tr.at(q)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(ok, want_ok)
    one, valid = grown.at(float(q[7]))
    np.testing.assert_array_equal(one, want[7])
    assert valid == want_ok[7] and len(grown) == 3000 and grown.last_time == t[-1]
    # refused samples change nothing
    with pytest.raises(ValueError, match="time order"):
        grown.append(t[-1], p[0])
    with pytest.raises(ValueError, match="rigid"):
        grown.append(t[-1] + 1, np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="4x4"):
        grown.append(t[-1] + 1, np.stack([np.eye(4)] * 2))
    assert len(grown) == 3000
    with pytest.raises(ValueError, match="no sample"):
        ev.Trajectory().at([0.0])
    with pytest.raises(ValueError, match="max_gap"):
        ev.Trajectory(max_gap=0)
