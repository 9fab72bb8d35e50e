"""The quintic motion: end conditions and twist consistent with the pose."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_model import InvalidInputError
from haptic_model.trajectory import QuinticMotion

START = np.array([-0.01, 0.01, -0.01, 0.1, -0.1, 0.2])
END = np.array([0.01, -0.01, 0.01, -0.1, 0.15, -0.2])


@pytest.fixture
def motion(device):
    return QuinticMotion(device.home_pose, START, END, 0.8)


def test_rest_at_both_ends(motion, device):
    for t, offset in ((0.0, START), (0.8, END)):
        pose, twist, twist_dot = motion.sample(t)
        np.testing.assert_allclose(twist, 0.0, atol=1e-12)
        np.testing.assert_allclose(twist_dot, 0.0, atol=1e-9)
        np.testing.assert_allclose(pose[:3, 3], device.home_pose[:3, 3] + offset[:3])
        np.testing.assert_allclose(Rotation.from_matrix(pose[:3, :3]).as_rotvec(), offset[3:])


@pytest.mark.parametrize('t', [0.1, 0.33, 0.61])
def test_twist_is_the_derivative_of_the_pose(motion, t):
    h = 1e-6
    before, after = motion.sample(t - h)[0], motion.sample(t + h)[0]
    pose, twist, twist_dot = motion.sample(t)
    np.testing.assert_allclose((after[:3, 3] - before[:3, 3]) / (2 * h), twist[:3], atol=1e-7)
    # Base-frame angular velocity: R_dot R^T = [w]x.
    skew = (after[:3, :3] - before[:3, :3]) / (2 * h) @ pose[:3, :3].T
    np.testing.assert_allclose([skew[2, 1], skew[0, 2], skew[1, 0]], twist[3:], atol=1e-6)
    twist_rate = (motion.sample(t + h)[1] - motion.sample(t - h)[1]) / (2 * h)
    np.testing.assert_allclose(twist_rate, twist_dot, atol=1e-4)


def test_bad_duration(device):
    with pytest.raises(InvalidInputError, match='duration'):
        QuinticMotion(device.home_pose, START, END, 0.0)
