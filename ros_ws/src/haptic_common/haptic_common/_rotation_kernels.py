"""numba kernels of :mod:`haptic_common.rotations` (the public names are there)."""

from __future__ import annotations

import math

import numba
import numpy as np

from haptic_common.jit import JIT_OPTIONS


@numba.njit(**JIT_OPTIONS)
def quaternion_from_matrix_into(R, out, at):
    """Write the unit quaternion (x, y, z, w) of the rotation matrix ``R`` (3x3, or the upper
    left of a 4x4) into ``out[at:at + 4]`` (Shepperd's method: divides by the largest of the
    four candidates, so it is accurate for every rotation)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        qw = 0.25 * s
        qx = (R[2, 1] - R[1, 2]) / s
        qy = (R[0, 2] - R[2, 0]) / s
        qz = (R[1, 0] - R[0, 1]) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        qw = (R[2, 1] - R[1, 2]) / s
        qx = 0.25 * s
        qy = (R[0, 1] + R[1, 0]) / s
        qz = (R[0, 2] + R[2, 0]) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        qw = (R[0, 2] - R[2, 0]) / s
        qx = (R[0, 1] + R[1, 0]) / s
        qy = 0.25 * s
        qz = (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        qw = (R[1, 0] - R[0, 1]) / s
        qx = (R[0, 2] + R[2, 0]) / s
        qy = (R[1, 2] + R[2, 1]) / s
        qz = 0.25 * s
    out[at] = qx
    out[at + 1] = qy
    out[at + 2] = qz
    out[at + 3] = qw


@numba.njit(**JIT_OPTIONS)
def matrix_from_quaternion_into(x, y, z, w, R):
    """Write the rotation matrix of the quaternion (x, y, z, w) into ``R`` (3x3); the
    quaternion need not be normalised but must not be zero."""
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w * n, x * n, y * n, z * n
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@numba.njit(**JIT_OPTIONS)
def rotation_vector_from_matrix_into(E, out):
    """Write the rotation vector [rad] of the rotation matrix ``E`` (its log) into ``out``
    (3,); robust near 0 and pi."""
    sx = 0.5 * (E[2, 1] - E[1, 2])
    sy = 0.5 * (E[0, 2] - E[2, 0])
    sz = 0.5 * (E[1, 0] - E[0, 1])
    c = 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)
    s = math.sqrt(sx * sx + sy * sy + sz * sz)
    th = math.atan2(s, c)
    if th < 3.0:
        k = th / s if s > 1e-12 else 1.0 + s * s / 6.0
        out[0], out[1], out[2] = k * sx, k * sy, k * sz
        return
    j = 0
    for m in range(1, 3):
        if E[m, m] > E[j, j]:
            j = m
    axis = np.zeros(3)
    axis[j] = math.sqrt(max((E[j, j] - c) / (1.0 - c), 0.0))
    for m in range(3):
        if m != j:
            axis[m] = 0.5 * (E[m, j] + E[j, m]) / ((1.0 - c) * axis[j])
    if axis[0] * sx + axis[1] * sy + axis[2] * sz < 0.0:
        axis = -axis
    out[0], out[1], out[2] = th * axis[0], th * axis[1], th * axis[2]


@numba.njit(**JIT_OPTIONS)
def matrix_from_rotation_vector_into(x, y, z, R):
    """Write the rotation matrix of the rotation vector (x, y, z) [rad] into ``R`` (3x3)
    (Rodrigues; a series below 1e-8 rad, exact to rounding)."""
    th2 = x * x + y * y + z * z
    if th2 < 1e-16:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    R[0, 0] = 1.0 - b * (y * y + z * z)
    R[0, 1] = b * x * y - a * z
    R[0, 2] = b * x * z + a * y
    R[1, 0] = b * x * y + a * z
    R[1, 1] = 1.0 - b * (x * x + z * z)
    R[1, 2] = b * y * z - a * x
    R[2, 0] = b * x * z - a * y
    R[2, 1] = b * y * z + a * x
    R[2, 2] = 1.0 - b * (x * x + y * y)
