"""Rotation helpers against scipy (an independent implementation), every branch of Shepperd."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_common.rotations import (
    matrix_from_quaternion,
    matrix_from_quaternion_into,
    quaternion_from_matrix,
)

unit = st.floats(-1.0, 1.0, allow_nan=False)


def _same_rotation(q, expected):
    # q and -q are the same rotation
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-12


@settings(max_examples=300, deadline=None)
@given(st.tuples(unit, unit, unit, unit).filter(lambda q: sum(c * c for c in q) > 1e-3))
def test_round_trip_and_scipy(q):
    q = np.asarray(q) / np.linalg.norm(q)
    R = matrix_from_quaternion(*q)
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-13)
    _same_rotation(quaternion_from_matrix(R), q)


@pytest.mark.parametrize('rotvec', [
    [0.0, 0.0, 0.0],  # trace > 0
    [np.pi, 0.0, 0.0],  # R00 largest
    [0.0, np.pi, 0.0],  # R11 largest
    [0.0, 0.0, np.pi],  # R22 largest
    [2.0, -1.0, 0.5],
])
def test_every_branch(rotvec):
    rotation = Rotation.from_rotvec(rotvec)
    q = quaternion_from_matrix(rotation.as_matrix())
    _same_rotation(q, rotation.as_quat())
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)


def test_a_transform_and_an_unnormalised_quaternion():
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.1, 0.2, 0.3]).as_matrix()
    T[:3, 3] = [1.0, 2.0, 3.0]
    _same_rotation(quaternion_from_matrix(T), Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat())
    R = np.empty((3, 3))
    matrix_from_quaternion_into(0.0, 0.0, 3.0, 3.0, R)  # 90 deg about z, scaled by 4.24
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
