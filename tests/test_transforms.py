import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from echovox import transforms as tf

vec3 = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3)
pos3 = st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)


@settings(max_examples=80, deadline=None)
@given(vec3, pos3, vec3, pos3)
def test_inverse_of_composition(r1, t1, r2, t2):
    a, b = tf.from_rotvec(r1, t1), tf.from_rotvec(r2, t2)
    np.testing.assert_allclose(tf.invert(tf.compose(a, b)), tf.compose(tf.invert(b), tf.invert(a)), atol=1e-9)
    np.testing.assert_allclose(tf.compose(a, tf.invert(a)), np.eye(4), atol=1e-12)


@pytest.mark.filterwarnings("ignore:Gimbal lock")
@settings(max_examples=60, deadline=None)
@given(vec3, pos3)
def test_conversions_round_trip(rv, t):
    m = tf.from_rotvec(rv, t)
    assert tf.is_rigid(m)
    q, tt = tf.to_quaternion(m)
    assert q[3] >= 0
    np.testing.assert_allclose(tf.from_quaternion(q, tt), m, atol=1e-12)
    for seq in ("xyz", "ZYX", "zxz"):
        e, tt = tf.to_euler(m, seq)
        # near gimbal lock Euler angles resolve the rotation only to about sqrt(eps)
        np.testing.assert_allclose(tf.from_euler(seq, e, tt), m, atol=1e-6)
    r, tt = tf.to_rotvec(m)
    np.testing.assert_allclose(tf.from_rotvec(r, tt), m, atol=1e-9)


def test_known_values_and_stacks():
    m = tf.from_euler("zyx", [90.0, 0.0, 0.0], [1, 2, 3], degrees=True)
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 3, 3, 1], atol=1e-12)
    stack = tf.from_rotvec(np.zeros((5, 3)), np.arange(15.0).reshape(5, 3))
    assert stack.shape == (5, 4, 4)
    assert tf.compose(stack, np.eye(4)).shape == (5, 4, 4)
    np.testing.assert_array_equal(tf.translation(stack), np.arange(15.0).reshape(5, 3))
    q, _ = tf.to_quaternion(stack)
    np.testing.assert_array_equal(q, np.tile([0, 0, 0, 1.0], (5, 1)))
    ref = Rotation.from_euler("XYZ", [0.1, 0.2, 0.3]).as_matrix()
    np.testing.assert_allclose(tf.rotation(tf.from_euler("XYZ", [0.1, 0.2, 0.3])), ref, atol=1e-15)


def test_invert_handles_scaled_image_to_probe():
    image_to_probe = np.diag([0.2, 0.2, 0.2, 1.0])
    image_to_probe[:3, 3] = [5, 6, 7]
    inv = tf.invert(image_to_probe)
    np.testing.assert_allclose(inv @ image_to_probe, np.eye(4), atol=1e-14)
    assert not tf.is_rigid(image_to_probe)


def test_errors():
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        tf.invert(np.eye(3))
    with pytest.raises(ValueError, match="unit quaternion"):
        tf.from_quaternion([0, 0, 0, 2.0])
    with pytest.raises(ValueError, match="not a rigid"):
        tf.to_quaternion(np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ValueError, match="seq"):
        tf.from_euler("xyZ", [0, 0, 0])
    with pytest.raises(ValueError, match="equal lengths"):
        tf.compose(np.tile(np.eye(4), (2, 1, 1)), np.tile(np.eye(4), (3, 1, 1)))
    with pytest.raises(ValueError, match="non-finite"):
        tf.compose(np.full((4, 4), np.nan))
    assert tf.rigidity_error(np.diag([-1.0, 1, 1, 1])) == np.inf
