"""Rotation helpers against scipy (an independent implementation), every branch of Shepperd."""

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_common.rotations import (
    matrix_from_quaternion,
    matrix_from_quaternion_into,
    matrix_from_rotation_vector,
    matrix_from_rpy,
    quaternion_from_matrix,
    rotation_vector_from_matrix,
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


@settings(max_examples=200, deadline=None)
@given(st.tuples(unit, unit, unit))
def test_rotation_vector_round_trip_and_scipy(rv):
    rv = np.asarray(rv) * 3.0  # up to ~5 rad: both branches of the log (near pi too)
    R = matrix_from_rotation_vector(*rv)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)
    back = rotation_vector_from_matrix(R)
    np.testing.assert_allclose(matrix_from_rotation_vector(*back), R, atol=1e-9)
    assert np.linalg.norm(back) <= np.pi + 1e-9


def test_rotation_vector_near_zero_and_pi():
    tiny = matrix_from_rotation_vector(1e-10, 0.0, 0.0)
    np.testing.assert_allclose(rotation_vector_from_matrix(tiny), [1e-10, 0.0, 0.0], atol=1e-20)
    half_turn = Rotation.from_rotvec([0.0, np.pi - 1e-9, 0.0]).as_matrix()
    np.testing.assert_allclose(np.abs(rotation_vector_from_matrix(half_turn)),
                               [0.0, np.pi - 1e-9, 0.0], atol=1e-7)


def test_rpy_is_fixed_axis_xyz_as_scipy():
    for rpy in ([0.1, -0.2, 0.3], [np.pi / 2, 0.0, -1.0], [0.0, 0.0, 0.0]):
        np.testing.assert_allclose(matrix_from_rpy(*rpy),
                                   Rotation.from_euler('xyz', rpy).as_matrix(), atol=1e-15)
