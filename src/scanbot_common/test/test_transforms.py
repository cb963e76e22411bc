"""SE(3)/SE(2) helpers: quaternion round trips, validation, inverses."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanbot_common.core import transforms as tf

unit_quats = (
    st.lists(st.floats(-1, 1), min_size=4, max_size=4)
    .filter(lambda q: np.linalg.norm(q) > 1e-3)
    .map(lambda q: np.asarray(q) / np.linalg.norm(q))
)


@settings(max_examples=300, deadline=None)
@given(q=unit_quats)
def test_quat_matrix_round_trip(q):
    R = tf.quat_to_matrix(q)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    q2 = tf.matrix_to_quat(R)
    # q and −q are the same rotation
    assert min(np.abs(q2 - q).max(), np.abs(q2 + q).max()) < 1e-6


def test_known_rotation_about_z():
    R = tf.quat_to_matrix([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("q", [[0, 0, 0, 0], [0, 0, 0, 2], [1, 1, 0, 0]])
def test_non_unit_quaternion_rejected(q):
    with pytest.raises(ValueError, match="orientation: quaternion norm"):
        tf.quat_to_matrix(q)


def test_nan_quaternion_rejected():
    with pytest.raises(ValueError, match="NaN"):
        tf.quat_to_matrix([0, 0, float("nan"), 1])


def test_invert_and_se2():
    T = tf.se2_to_matrix(1.0, -2.0, 0.7)
    np.testing.assert_allclose(tf.invert(T) @ T, np.eye(4), atol=1e-12)
    assert tf.matrix_to_se2(T) == pytest.approx((1.0, -2.0, 0.7))
    assert tf.wrap_angle(3 * math.pi) == pytest.approx(-math.pi)


def test_check_transform_rejects_bad_matrices():
    bad = np.eye(4)
    bad[0, 0] = 2
    with pytest.raises(ValueError, match="rotation"):
        tf.check_transform(bad)
    with pytest.raises(ValueError, match="last row"):
        tf.check_transform(np.ones((4, 4)))
    with pytest.raises(ValueError, match="shape"):
        tf.check_transform(np.eye(3))
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="proper rotation"):
        tf.check_transform(mirror)
