"""Kinematics of the 6-PSU device: closed-form inverse, Newton-Raphson forward, Jacobian.

Conventions (SI, base frame z up): ``pose`` is the 4x4 homogeneous transform of the platform
frame in the base frame, ``twist`` = [v, w] of the platform origin in the base frame, and leg
``i``'s actuator coordinate ``q_i`` moves its spherical joint from ``base_points[i]`` along +z.
The Jacobian maps the twist to leg rates, ``q_dot = J @ twist``; by virtual work the actuator
forces ``f`` (N, along +z) produce the platform wrench ``J.T @ f`` (force at the platform
origin, torque about it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from haptic_model import _kernels
from haptic_model.errors import (
    ForwardKinematicsError,
    InvalidInputError,
    SingularConfigurationError,
    StrokeLimitError,
    UnreachablePoseError,
)

if TYPE_CHECKING:  # annotations only: device.py imports this module in its methods
    from haptic_model.device import DeviceModel

FK_TOLERANCE_M = 1e-10
FK_MAX_ITERATIONS = 30

_POSE_PROBLEMS = {
    _kernels.POSE_NOT_FINITE: 'contains NaN or inf',
    _kernels.POSE_BAD_LAST_ROW: 'last row is not [0, 0, 0, 1]',
    _kernels.POSE_NOT_ORTHONORMAL: (
        f'rotation part is not orthonormal (tolerance {_kernels.ORTHONORMAL_TOLERANCE})'
    ),
    _kernels.POSE_NOT_RIGHT_HANDED: 'rotation part has determinant -1 (a reflection)',
}


@dataclass(frozen=True)
class ForwardKinematicsResult:
    """Outcome of :func:`solve_forward_kinematics`."""

    pose: np.ndarray  # (4, 4)
    iterations: int  # Newton steps taken (0 when the guess already fits)
    residual_m: float  # largest leg error |q(pose) - legs| [m]


def as_pose(pose: object) -> np.ndarray:
    """Return ``pose`` as a float64 (4, 4) array, or raise :class:`InvalidInputError`."""
    array = np.asarray(pose, dtype=np.float64)
    if array.shape != (4, 4):
        raise InvalidInputError(
            f'pose must be a 4x4 homogeneous transform, got shape {array.shape}'
        )
    status = _kernels.pose_status(array)
    if status != _kernels.POSE_OK:
        raise InvalidInputError(f'pose {_POSE_PROBLEMS[status]}')
    return array


def as_vector(value: object, length: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of ``length``, or raise."""
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (length,):
        raise InvalidInputError(f'{name} must have shape ({length},), got {array.shape}')
    if not np.all(np.isfinite(array)):
        raise InvalidInputError(f'{name} contains NaN or inf: {array}')
    return array


def check_stroke(model: DeviceModel, legs: np.ndarray) -> None:
    """Raise :class:`StrokeLimitError` naming the first leg outside ``model.stroke``."""
    low, high = model.stroke
    for i, q in enumerate(legs):
        if not low <= q <= high:
            raise StrokeLimitError(
                f'leg_{i + 1} at {q:.6f} m is outside the stroke [{low}, {high}] m'
            )


def leg_geometry(
    model: DeviceModel, pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Closed-form IK at a validated pose: (legs (6,), links a (6, 3), rotated platform points
    r (6, 3), first unreachable leg or -1). The one place the kernel's buffers are made."""
    legs = np.empty(6)
    links = np.empty((6, 3))
    rotated = np.empty((6, 3))
    bad = _kernels.legs_and_links(
        pose, model.base_points, model.platform_points, model.link_length, legs, links, rotated
    )
    return legs, links, rotated, bad


def inverse_kinematics(
    model: DeviceModel, pose: np.ndarray, check_limits: bool = True
) -> np.ndarray:
    """Actuator coordinates [m] (6,) that put the platform at ``pose``.

    Raises :class:`UnreachablePoseError` when a link cannot span the horizontal distance, and
    :class:`StrokeLimitError` when an actuator would leave its stroke (unless
    ``check_limits`` is false).
    """
    legs, _, _, bad = leg_geometry(model, as_pose(pose))
    if bad >= 0:
        raise UnreachablePoseError(
            f'leg_{bad + 1} cannot reach the pose: its platform joint is more than the link '
            f'length {model.link_length} m from the actuator axis'
        )
    if check_limits:
        check_stroke(model, legs)
    return legs


def jacobian(model: DeviceModel, pose: np.ndarray) -> np.ndarray:
    """(6, 6) Jacobian with ``q_dot = J @ [v, w]``; rows ``[a, r x a] / a_z`` per leg."""
    _, links, rotated, bad = leg_geometry(model, as_pose(pose))
    if bad >= 0:
        raise UnreachablePoseError(f'leg_{bad + 1} cannot reach the pose')
    jac = np.empty((6, 6))
    _kernels.jacobian_from_links(links, rotated, jac)
    return jac


def solve_forward_kinematics(
    model: DeviceModel,
    legs: np.ndarray,
    guess: np.ndarray | None = None,
    tolerance_m: float = FK_TOLERANCE_M,
    max_iterations: int = FK_MAX_ITERATIONS,
) -> ForwardKinematicsResult:
    """Platform pose for actuator coordinates ``legs`` by Newton-Raphson from ``guess``.

    ``guess`` defaults to the home pose; pass the previous cycle's pose to warm-start (two or
    three iterations at 1 kHz). Converges until every leg equation holds to ``tolerance_m``.
    """
    legs = as_vector(legs, 6, 'legs')
    start = model.home_pose if guess is None else as_pose(guess)
    pose = np.empty((4, 4))
    iterations, residual, status = _kernels.forward_kinematics(
        legs,
        start,
        model.base_points,
        model.platform_points,
        model.link_length,
        tolerance_m,
        max_iterations,
        pose,
    )
    if status != 0:
        reason = {
            1: 'an iterate left the reachable set',
            2: 'the Jacobian became singular',
            3: f'no convergence to {tolerance_m} m in {max_iterations} iterations',
        }[status]
        raise ForwardKinematicsError(
            f'forward kinematics failed for legs {np.array2string(legs, precision=6)} m: '
            f'{reason} (residual {residual:.3e} m after {iterations} iterations)'
        )
    return ForwardKinematicsResult(pose=pose, iterations=int(iterations), residual_m=residual)


def forward_kinematics(
    model: DeviceModel, legs: np.ndarray, guess: np.ndarray | None = None
) -> np.ndarray:
    """Platform pose (4x4) for actuator coordinates [m]; see :func:`solve_forward_kinematics`."""
    return solve_forward_kinematics(model, legs, guess).pose


def characteristic_length(model: DeviceModel) -> float:
    """Length [m] that makes rotational and translational Jacobian columns comparable."""
    return float(np.linalg.norm(model.platform_points[0]))


def singularity_measure(model: DeviceModel, pose: np.ndarray) -> float:
    """Inverse condition number in (0, 1] of J with angular columns scaled by the platform radius.

    1 is isotropic; it tends to 0 at a singularity, where the device cannot resist some
    wrench (or loses a direction of motion). Scaling makes the number independent of units.
    """
    jac = jacobian(model, pose)
    scaled = jac.copy()
    scaled[:, 3:] /= characteristic_length(model)
    singular_values = np.linalg.svd(scaled, compute_uv=False)
    return float(singular_values[-1] / singular_values[0])


def leg_forces_for_wrench(model: DeviceModel, pose: np.ndarray, wrench: np.ndarray) -> np.ndarray:
    """Actuator forces [N] that make the platform exert ``wrench`` (at its origin): J^-T w."""
    jac = jacobian(model, pose)
    wrench = as_vector(wrench, 6, 'wrench')
    forces = np.empty(6)
    if not _kernels.solve6_transposed(jac, wrench, forces, np.empty((6, 7))):
        raise SingularConfigurationError('Jacobian is singular at this pose')
    return forces


def wrench_from_leg_forces(model: DeviceModel, pose: np.ndarray, forces: np.ndarray) -> np.ndarray:
    """Platform wrench (force at the origin, torque about it) produced by actuator forces."""
    return jacobian(model, pose).T @ as_vector(forces, 6, 'forces')


def shift_wrench(wrench: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Re-express a wrench given at point A as the same wrench about point B = A + offset.

    The force is unchanged and the torque gains ``(A - B) x f = -offset x f``.
    """
    out = np.array(wrench, dtype=np.float64)
    out[3:] -= np.cross(offset, out[:3])
    return out
