"""Kinematics: IK/FK round trips, Jacobian against finite differences, bad input."""

from hypothesis import assume, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from haptic_model import (
    ForwardKinematicsError,
    InvalidInputError,
    StrokeLimitError,
    UnreachablePoseError,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    singularity_measure,
    solve_forward_kinematics,
)
from haptic_model.kinematics import leg_forces_for_wrench, shift_wrench, wrench_from_leg_forces

from .conftest import offset_pose, random_pose

vectors = st.tuples(*[st.floats(-1.0, 1.0)] * 3)


@settings(max_examples=200, deadline=None)
@given(translation=vectors, rotation=vectors)
def test_fk_inverts_ik_over_the_workspace(device, translation, rotation):
    pose = offset_pose(
        device, np.array(translation) * [0.025, 0.025, 0.02], np.array(rotation) * 0.25
    )
    legs = inverse_kinematics(device, pose, check_limits=False)
    assume(np.all((legs >= device.stroke[0]) & (legs <= device.stroke[1])))
    result = solve_forward_kinematics(device, legs)  # cold start from home
    assert result.residual_m <= 1e-10
    np.testing.assert_allclose(result.pose, pose, atol=1e-9)
    np.testing.assert_allclose(inverse_kinematics(device, result.pose), legs, atol=1e-10)


def test_warm_start_converges_in_few_iterations(device):
    rng = np.random.default_rng(1)
    pose = random_pose(device, rng)
    # A 1 kHz neighbour: 0.2 mm and 2 mrad away.
    nearby = offset_pose(device, pose[:3, 3] - device.home_pose[:3, 3] + 2e-4, [2e-3, 0, 0])
    from scipy.spatial.transform import Rotation

    nearby[:3, :3] = Rotation.from_rotvec([2e-3, 0, 0]).as_matrix() @ pose[:3, :3]
    result = solve_forward_kinematics(device, inverse_kinematics(device, nearby), guess=pose)
    assert 1 <= result.iterations <= 3
    assert result.residual_m <= 1e-10


def test_exact_guess_takes_zero_iterations(device):
    legs = inverse_kinematics(device, device.home_pose)
    assert solve_forward_kinematics(device, legs, guess=device.home_pose).iterations == 0


def test_jacobian_matches_finite_differences(device):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(2)
    for _ in range(20):
        pose = random_pose(device, rng)
        jac = jacobian(device, pose)
        step = 1e-6
        numeric = np.empty((6, 6))
        for k in range(6):
            twist = np.zeros(6)
            twist[k] = step
            plus, minus = pose.copy(), pose.copy()
            plus[:3, 3] += twist[:3]
            minus[:3, 3] -= twist[:3]
            plus[:3, :3] = Rotation.from_rotvec(twist[3:]).as_matrix() @ pose[:3, :3]
            minus[:3, :3] = Rotation.from_rotvec(-twist[3:]).as_matrix() @ pose[:3, :3]
            numeric[:, k] = (
                inverse_kinematics(device, plus) - inverse_kinematics(device, minus)
            ) / (2 * step)
        np.testing.assert_allclose(jac, numeric, atol=1e-7)


def test_virtual_work_maps_forces_and_wrenches_both_ways(device):
    rng = np.random.default_rng(3)
    pose = random_pose(device, rng)
    wrench = np.array([1.0, -2.0, 3.0, 0.05, -0.02, 0.01])
    forces = leg_forces_for_wrench(device, pose, wrench)
    np.testing.assert_allclose(wrench_from_leg_forces(device, pose, forces), wrench, atol=1e-12)
    # Power: forces . q_dot == wrench . twist for any twist.
    twist = rng.normal(size=6)
    assert forces @ (jacobian(device, pose) @ twist) == pytest.approx(wrench @ twist)


def test_shift_wrench_keeps_force_and_moves_torque():
    wrench = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])  # 10 N down at point A
    about_b = shift_wrench(wrench, np.array([0.0, 0.0, -0.04]))  # B 40 mm below A
    np.testing.assert_allclose(about_b, wrench)  # collinear: no torque
    about_c = shift_wrench(wrench, np.array([-0.02, 0.0, 0.0]))  # C 20 mm in -x of A
    # Torque about C = (A - C) x f = (0.02, 0, 0) x (0, 0, -10) = (0, 0.2, 0).
    np.testing.assert_allclose(about_c, [0, 0, -10, 0, 0.2, 0], atol=1e-15)


def test_singularity_measure_drops_towards_the_workspace_edge(device):
    home = singularity_measure(device, device.home_pose)
    assert 0.2 < home <= 1.0
    # Platform raised until the links are nearly vertical... no: lowered until nearly flat.
    low = device.home_pose.copy()
    low[2, 3] = device.home_pose[2, 3] - 0.0
    tilted = offset_pose(device, [0.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    assert singularity_measure(device, tilted) < home


def test_stroke_violation_names_the_leg(device):
    pose = device.home_pose.copy()
    pose[2, 3] += 0.07  # every actuator 70 mm up: beyond the 130 mm stroke
    with pytest.raises(StrokeLimitError, match=r'leg_1 at 0\.135000 m is outside the stroke'):
        inverse_kinematics(device, pose)
    assert inverse_kinematics(device, pose, check_limits=False)[0] == pytest.approx(0.135)


def test_unreachable_pose_raises(device):
    pose = device.home_pose.copy()
    pose[0, 3] += 0.2
    with pytest.raises(UnreachablePoseError, match='cannot reach'):
        inverse_kinematics(device, pose)
    assert issubclass(UnreachablePoseError, ValueError)


@pytest.mark.parametrize(
    ('mutate', 'message'),
    [
        (lambda p: p.__setitem__((0, 3), np.nan), 'NaN or inf'),
        (lambda p: p.__setitem__((1, 1), 1.1), 'not orthonormal'),
        (lambda p: p.__setitem__((2, 2), -1.0) or p.__setitem__((1, 1), 1.0), 'determinant'),
        (lambda p: p.__setitem__((3, 0), 1.0), 'last row'),
    ],
)
def test_bad_poses_are_rejected(device, mutate, message):
    pose = device.home_pose.copy()
    mutate(pose)
    with pytest.raises(InvalidInputError, match=message):
        inverse_kinematics(device, pose)
    with pytest.raises(InvalidInputError):
        jacobian(device, pose)


def test_bad_leg_vectors_are_rejected(device):
    with pytest.raises(InvalidInputError, match=r'shape \(6,\)'):
        forward_kinematics(device, np.zeros(5))
    with pytest.raises(InvalidInputError, match='NaN or inf'):
        forward_kinematics(device, np.array([0.065] * 5 + [np.inf]))
    with pytest.raises(InvalidInputError, match='4x4'):
        inverse_kinematics(device, np.eye(3))


def test_fk_of_impossible_legs_fails_clearly(device):
    legs = np.array([0.0, 0.13, 0.0, 0.13, 0.0, 0.13])
    legs[0] = -0.5
    with pytest.raises(ForwardKinematicsError, match='forward kinematics failed'):
        forward_kinematics(device, legs)
