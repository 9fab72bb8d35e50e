"""Per-call cost of the haptic_model hot path (issue 2 budget: IK 10, FK 30, J 15, simplified
ID 40, full ID 150 us median). Run: make bench, or
python -m pytest benchmarks/bench_core.py --benchmark-enable."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_model import (
    inverse_dynamics,
    inverse_kinematics,
    jacobian,
    solve_forward_kinematics,
)


@pytest.fixture(scope='module')
def motion(device):
    pose = device.home_pose.copy()
    pose[:3, 3] += [0.01, -0.008, 0.012]
    pose[:3, :3] = Rotation.from_rotvec([0.1, -0.05, 0.12]).as_matrix()
    nearby = pose.copy()
    nearby[:3, 3] += 2e-4  # one 1 kHz cycle of a fast hand away
    nearby[:3, :3] = Rotation.from_rotvec([2e-3, -1e-3, 0]).as_matrix() @ pose[:3, :3]
    return pose, inverse_kinematics(device, nearby), np.full(6, 0.1), np.full(6, 0.5)


def test_inverse_kinematics(benchmark, device, motion):
    benchmark(inverse_kinematics, device, motion[0])


def test_forward_kinematics_warm(benchmark, device, motion):
    pose, legs = motion[0], motion[1]
    result = benchmark(solve_forward_kinematics, device, legs, pose)
    assert result.residual_m <= 1e-10


def test_jacobian(benchmark, device, motion):
    benchmark(jacobian, device, motion[0])


def test_inverse_dynamics_simplified(benchmark, device, motion):
    pose, _, twist, twist_dot = motion
    benchmark(inverse_dynamics, device, pose, twist, twist_dot, 'simplified')


def test_inverse_dynamics_full(benchmark, device, motion):
    pose, _, twist, twist_dot = motion
    benchmark(inverse_dynamics, device, pose, twist, twist_dot, 'full')
