"""haptic_driver.tcp_guard: the driver's own wrench and speed limits at the TCP, checked
against the model's kinematics (haptic_model.kinematics), which the guard's kernel does not
use."""

import numpy as np
import pytest

from haptic_driver.tcp_guard import TcpGuard
from haptic_model import DeviceModel, default_config_path
from haptic_model.kinematics import (
    inverse_kinematics,
    jacobian,
    leg_forces_for_wrench,
    shift_wrench,
)
from haptic_model.trajectory import home_offset_pose as offset_pose


@pytest.fixture(scope='module')
def device():
    return DeviceModel.from_yaml(default_config_path('device.yaml'))


def currents_for(device, pose, force_tcp, torque_tcp=(0.0, 0.0, 0.0)):
    """Set-points that make this wrench at the TCP (nominal force constant and static gain)."""
    wrench_tcp = np.r_[force_tcp, torque_tcp]
    wrench_platform = shift_wrench(wrench_tcp, -(pose[:3, :3] @ device.tcp_offset))
    forces = leg_forces_for_wrench(device, pose, wrench_platform)
    amp = device.amplifier
    gain = amp.gain / (amp.gain + device.motor.winding_resistance)
    return forces / (gain * device.motor.force_constant)


@pytest.fixture
def posed(device):
    pose = offset_pose(device, [0.01, -0.005, 0.008], [0.1, -0.05, 0.2])
    return pose, inverse_kinematics(device, pose)


def test_wrench_within_the_limits_passes_unchanged(device, posed):
    pose, legs = posed
    guard = TcpGuard(device, 100.0, 5.0, 2.0)
    currents = currents_for(device, pose, [10.0, -20.0, 30.0], [0.1, 0.0, -0.2])
    out = guard.limit(currents, legs, np.zeros(6))
    np.testing.assert_array_equal(out, currents)
    assert guard.last_force_n == pytest.approx(np.linalg.norm([10.0, -20.0, 30.0]), rel=1e-6)
    assert guard.wrench_limited == 0


def test_too_large_a_force_is_scaled_to_the_limit_keeping_its_direction(device, posed):
    pose, legs = posed
    guard = TcpGuard(device, 100.0, 5.0, 2.0)
    currents = currents_for(device, pose, [0.0, 300.0, -400.0])  # 500 N
    out = guard.limit(currents, legs, np.zeros(6))
    np.testing.assert_allclose(out, currents * 100.0 / 500.0, rtol=1e-6)
    assert guard.wrench_limited == 1


def test_too_large_a_torque_is_scaled_to_the_limit(device, posed):
    pose, legs = posed
    guard = TcpGuard(device, 100.0, 1.0, 2.0)
    currents = currents_for(device, pose, [0.0, 0.0, 0.0], [0.0, 4.0, 0.0])
    out = guard.limit(currents, legs, np.zeros(6))
    np.testing.assert_allclose(out, currents / 4.0, rtol=1e-6)


@pytest.mark.parametrize(('speed', 'factor'), [(1.0, 1.0), (2.5, 0.5), (3.5, 0.0)])
def test_over_speed_fades_the_set_points(device, posed, speed, factor):
    pose, legs = posed
    guard = TcpGuard(device, 100.0, 5.0, 2.0)
    # a purely translational twist of the platform: the TCP moves at the same speed
    direction = np.array([0.6, 0.0, 0.8])
    rates = jacobian(device, pose) @ np.r_[speed * direction, 0.0, 0.0, 0.0]
    currents = currents_for(device, pose, [5.0, 0.0, 0.0])
    out = guard.limit(currents, legs, rates)
    assert guard.last_speed_m_s == pytest.approx(speed, rel=1e-6)
    np.testing.assert_allclose(out, factor * currents, atol=1e-12)
    assert guard.speed_limited == (0 if factor == 1.0 else 1)


def test_unreachable_legs_pass_and_are_counted(device):
    guard = TcpGuard(device, 100.0, 5.0, 2.0)
    out = guard.limit(np.ones(6), np.full(6, np.nan), np.zeros(6))
    np.testing.assert_array_equal(out, np.ones(6))
    assert guard.no_pose == 1
    # a non-finite rate alone: no pose either (the kernel checks both, leg by leg)
    rates = np.zeros(6)
    rates[4] = np.inf
    out = guard.limit(np.ones(6), device.home_legs, rates)
    np.testing.assert_array_equal(out, np.ones(6))
    assert guard.no_pose == 2


def test_limit_returns_a_new_array_each_call(device, posed):
    """The loop keeps the held and the updated set-points of one period: never one buffer."""
    pose, legs = posed
    guard = TcpGuard(device, 100.0, 5.0, 2.0)
    currents = currents_for(device, pose, [5.0, 0.0, 0.0])
    first = guard.limit(currents, legs, np.zeros(6))
    second = guard.limit(2.0 * currents, legs, np.zeros(6))
    assert first is not second and first is not currents
    np.testing.assert_allclose(first, currents, atol=1e-12)
    np.testing.assert_allclose(second, 2.0 * currents, atol=1e-12)
    assert guard.limit([0.0] * 6, legs, np.zeros(6)).dtype == np.float64  # a list is taken too
