"""Helpers of the haptic_model tests: the shipped file and random reachable motions.

(The ``device`` fixture is the workspace's one, in the top-level conftest.py.)
"""

from pathlib import Path

import numpy as np

from haptic_model import DeviceModel
from haptic_model.trajectory import home_offset_pose as offset_pose

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'device.yaml'
__all__ = ['CONFIG', 'offset_pose', 'random_pose']


def random_pose(device: DeviceModel, rng: np.random.Generator, reach: float = 1.0) -> np.ndarray:
    """A pose inside the working volume: +-25 mm, +-20 mm in z, +-0.25 rad, scaled by reach."""
    translation = rng.uniform(-1, 1, 3) * np.array([0.025, 0.025, 0.020]) * reach
    return offset_pose(device, translation, rng.uniform(-1, 1, 3) * 0.25 * reach)
