"""Rotation matrix <-> quaternion, the one implementation of the workspace (ROS-free).

Quaternions are (x, y, z, w), the order of geometry_msgs/Quaternion. The ``*_into`` kernels
are numba functions that other packages' kernels call directly; the plain functions are for
Python code.
"""

from __future__ import annotations

import numpy as np

from haptic_common._rotation_kernels import (
    matrix_from_quaternion_into,
    quaternion_from_matrix_into,
)

__all__ = [
    'matrix_from_quaternion',
    'matrix_from_quaternion_into',
    'quaternion_from_matrix',
    'quaternion_from_matrix_into',
]


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (x, y, z, w) of a rotation matrix (3x3, or a 4x4 transform)."""
    out = np.empty(4)
    quaternion_from_matrix_into(np.asarray(R, dtype=np.float64), out, 0)
    return out


def matrix_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w), normalised first (must be non-zero)."""
    R = np.empty((3, 3))
    matrix_from_quaternion_into(float(x), float(y), float(z), float(w), R)
    return R
