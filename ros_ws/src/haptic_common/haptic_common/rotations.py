"""Rotation matrix <-> quaternion and <-> rotation vector: the one implementation of the
workspace (ROS-free).

Quaternions are (x, y, z, w), the order of geometry_msgs/Quaternion. The ``*_into`` kernels
are numba functions that other packages' kernels call directly; the plain functions are for
Python code.
"""

from __future__ import annotations

import math

import numpy as np

from haptic_common._rotation_kernels import (
    matrix_from_quaternion_into,
    matrix_from_rotation_vector_into,
    quaternion_from_matrix_into,
    rotation_vector_from_matrix_into,
)

__all__ = [
    'matrix_from_quaternion',
    'matrix_from_quaternion_into',
    'matrix_from_rotation_vector',
    'matrix_from_rotation_vector_into',
    'matrix_from_rpy',
    'quaternion_from_matrix',
    'quaternion_from_matrix_into',
    'rotation_vector_from_matrix',
    'rotation_vector_from_matrix_into',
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


def matrix_from_rotation_vector(x: float, y: float, z: float) -> np.ndarray:
    """(3, 3) rotation matrix of the rotation vector (x, y, z) [rad] (Rodrigues)."""
    R = np.empty((3, 3))
    matrix_from_rotation_vector_into(float(x), float(y), float(z), R)
    return R


def rotation_vector_from_matrix(R: np.ndarray) -> np.ndarray:
    """(3,) rotation vector [rad] of a rotation matrix (its log; robust near 0 and pi)."""
    out = np.empty(3)
    rotation_vector_from_matrix_into(np.ascontiguousarray(R, dtype=np.float64)[:3, :3], out)
    return out


def matrix_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) rotation of fixed-axis roll, pitch, yaw [rad]: Rz(yaw) Ry(pitch) Rx(roll)
    (REP 103)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])
