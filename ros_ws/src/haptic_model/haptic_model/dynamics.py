"""Inverse dynamics of the 6-PSU device: the paper's full Lagrangian model and eq. (15).

Cartesian form, eq. (1) and (12b): ``F = M(X) X_dd + V(X, X_d) + G(X)`` is the generalised force
(force at the platform origin, torque about it, base frame) that the actuators must deliver to
move the mechanism along ``X`` in free space without friction. The actuator forces follow from
``J^T tau = F`` (eq. 13's joint-space form is exposed too). ``full`` keeps every body and every
velocity-product term; ``simplified`` is eq. (15): link masses lumped into sliders and platform
joints, Coriolis/centrifugal terms dropped; :func:`velocity_compensation` is its ``ff(X_d)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from haptic_model import _kernels
from haptic_model.errors import InvalidInputError, SingularConfigurationError, UnreachablePoseError
from haptic_model.kinematics import as_pose, as_vector, jacobian, leg_geometry

if TYPE_CHECKING:  # annotations only: device.py imports this module in its methods
    from haptic_model.device import DeviceModel

MODELS = ('full', 'simplified')


@dataclass(frozen=True)
class DynamicsTerms:
    """The terms of ``F = M X_dd + V + G`` (Cartesian) or ``tau = M q_dd + V + G`` (joints)."""

    inertia: np.ndarray  # (6, 6) kg, kg m, kg m^2 blocks
    velocity_product: np.ndarray  # (6,) Coriolis and centrifugal
    gravity: np.ndarray  # (6,)


def _full(model: DeviceModel, pose, twist, twist_dot, gravity: float, out) -> None:
    bad = _kernels.cartesian_force_full(
        pose,
        twist,
        twist_dot,
        gravity,
        model.base_points,
        model.platform_points,
        model.link_length,
        model.platform_mass,
        model.platform_inertia,
        model.platform_com,
        model.slider_mass,
        model.reflected_inertia,
        model.link_mass,
        model.link_com_distance,
        model.link_inertia_transverse,
        out,
    )
    if bad >= 0:
        raise UnreachablePoseError(f'leg_{bad + 1} cannot reach the pose')


def _simplified(model: DeviceModel, pose, twist_dot, gravity: float, out) -> None:
    bad = _kernels.cartesian_force_simplified(
        pose,
        twist_dot,
        gravity,
        model.base_points,
        model.platform_points,
        model.link_length,
        model.platform_mass,
        model.platform_inertia,
        model.platform_com,
        model.slider_mass,
        model.reflected_inertia,
        model.link_mass,
        model.link_mass_fraction_to_actuator,
        out,
    )
    if bad >= 0:
        raise UnreachablePoseError(f'leg_{bad + 1} cannot reach the pose')


def cartesian_force(
    device: DeviceModel,
    pose: np.ndarray,
    twist: np.ndarray,
    twist_dot: np.ndarray,
    model: str = 'full',
    gravity: bool = True,
) -> np.ndarray:
    """Generalised Cartesian force F (6,) [N, N m] at the platform origin, base frame."""
    pose = as_pose(pose)
    twist = as_vector(twist, 6, 'twist')
    twist_dot = as_vector(twist_dot, 6, 'twist_dot')
    g = device.gravity if gravity else 0.0
    out = np.empty(6)
    if model == 'full':
        _full(device, pose, twist, twist_dot, g, out)
    elif model == 'simplified':
        _simplified(device, pose, twist_dot, g, out)
    else:
        raise InvalidInputError(f'model must be one of {MODELS}, got {model!r}')
    return out


def inverse_dynamics(
    device: DeviceModel,
    pose: np.ndarray,
    twist: np.ndarray,
    twist_dot: np.ndarray,
    model: str = 'full',
    gravity: bool = True,
) -> np.ndarray:
    """Actuator forces [N] along +z (6,) for the motion (pose, twist, twist_dot) in free space.

    ``model='full'`` is the paper's Lagrangian model (eq. 1-13), ``'simplified'`` eq. (15)
    without the friction term. No friction, no contact force.
    """
    force = cartesian_force(device, pose, twist, twist_dot, model, gravity)
    return _to_joint(jacobian(device, pose), force)


def _to_joint(jac: np.ndarray, force: np.ndarray) -> np.ndarray:
    tau = np.empty(6)
    if not _kernels.solve6_transposed(jac, force, tau, np.empty((6, 7))):
        raise SingularConfigurationError('Jacobian is singular at this pose')
    return tau


def cartesian_terms(
    device: DeviceModel, pose: np.ndarray, twist: np.ndarray, model: str = 'full'
) -> DynamicsTerms:
    """M(X), V(X, X_d), G(X) of eq. (1): F = M X_dd + V + G, Cartesian (platform origin)."""
    pose = as_pose(pose)
    twist = as_vector(twist, 6, 'twist')
    zero = np.zeros(6)
    inertia = np.empty((6, 6))
    column = np.empty(6)
    unit = np.zeros(6)
    for k in range(6):
        unit[:] = 0.0
        unit[k] = 1.0
        if model == 'full':
            _full(device, pose, zero, unit, 0.0, column)
        else:
            _simplified(device, pose, unit, 0.0, column)
        inertia[:, k] = column
    velocity_product = np.zeros(6)
    gravity_force = np.empty(6)
    if model == 'full':
        _full(device, pose, twist, zero, 0.0, velocity_product)
        _full(device, pose, zero, zero, device.gravity, gravity_force)
    elif model == 'simplified':
        _simplified(device, pose, zero, device.gravity, gravity_force)
    else:
        raise InvalidInputError(f'model must be one of {MODELS}, got {model!r}')
    return DynamicsTerms(inertia, velocity_product, gravity_force)


def leg_acceleration_bias(device: DeviceModel, pose: np.ndarray, twist: np.ndarray) -> np.ndarray:
    """J_dot @ X_d (6,) [m/s^2]: the leg accelerations when the twist is held constant."""
    pose = as_pose(pose)
    twist = as_vector(twist, 6, 'twist')
    _, links, rotated, bad = leg_geometry(device, pose)
    if bad >= 0:
        raise UnreachablePoseError(f'leg_{bad + 1} cannot reach the pose')
    v, w = twist[:3], twist[3:]
    bias = np.empty(6)
    jac = np.empty((6, 6))
    _kernels.jacobian_from_links(links, rotated, jac)
    rates = jac @ twist
    for i in range(6):
        joint_velocity = v + np.cross(w, rotated[i])
        joint_acceleration = np.cross(w, np.cross(w, rotated[i]))
        link_rate = joint_velocity - np.array([0.0, 0.0, rates[i]])
        bias[i] = (links[i] @ joint_acceleration + link_rate @ link_rate) / links[i, 2]
    return bias


def joint_terms(
    device: DeviceModel, pose: np.ndarray, twist: np.ndarray, model: str = 'full'
) -> DynamicsTerms:
    """M(l), V(l, l_d), G(l) of eq. (13): tau = M q_dd + V + G in actuator coordinates.

    From tau = J^-T F and X_dd = J^-1 (q_dd - J_dot X_d): M_l = J^-T M J^-1,
    V_l = J^-T (V - M J^-1 J_dot X_d), G_l = J^-T G.
    """
    terms = cartesian_terms(device, pose, twist, model)
    jac = jacobian(device, pose)
    jac_inv = np.linalg.inv(jac)
    inertia = jac_inv.T @ terms.inertia @ jac_inv
    bias = leg_acceleration_bias(device, pose, twist) if model == 'full' else np.zeros(6)
    velocity_product = jac_inv.T @ (terms.velocity_product - terms.inertia @ (jac_inv @ bias))
    return DynamicsTerms(inertia, velocity_product, jac_inv.T @ terms.gravity)


def forward_dynamics(
    device: DeviceModel,
    pose: np.ndarray,
    twist: np.ndarray,
    actuator_forces: np.ndarray,
    external_wrench: np.ndarray | None = None,
) -> np.ndarray:
    """Platform acceleration X_dd (6,) of the full model: M X_dd = J^T tau + W_ext - V - G.

    ``external_wrench`` acts at the platform origin (force, torque about it), base frame.
    """
    terms = cartesian_terms(device, pose, twist, 'full')
    jac = jacobian(device, pose)
    rhs = jac.T @ as_vector(actuator_forces, 6, 'actuator_forces')
    if external_wrench is not None:
        rhs = rhs + as_vector(external_wrench, 6, 'external_wrench')
    return np.linalg.solve(terms.inertia, rhs - terms.velocity_product - terms.gravity)


def kinetic_energy(device: DeviceModel, pose: np.ndarray, twist: np.ndarray) -> float:
    """Kinetic energy [J] of the whole mechanism, 0.5 X_d^T M(X) X_d (full model)."""
    terms = cartesian_terms(device, pose, twist, 'full')
    twist = np.asarray(twist, dtype=np.float64)
    return 0.5 * float(twist @ terms.inertia @ twist)


def potential_energy(device: DeviceModel, pose: np.ndarray) -> float:
    """Gravitational potential energy [J] relative to z = 0 (full model's bodies; the rotors
    turn in place and have none)."""
    pose = as_pose(pose)
    legs, _, rotated, bad = leg_geometry(device, pose)
    if bad >= 0:
        raise UnreachablePoseError(f'leg_{bad + 1} cannot reach the pose')
    com = pose[:3, :3] @ device.platform_com + pose[:3, 3]
    sliders = device.base_points[:, 2] + legs
    joints = pose[2, 3] + rotated[:, 2]
    lam = device.link_com_distance / device.link_length
    link_com = (1.0 - lam) * joints + lam * sliders
    height_mass = (
        device.platform_mass * com[2]
        + device.slider_mass * float(np.sum(sliders))
        + device.link_mass * float(np.sum(link_com))
    )
    return device.gravity * height_mass


def velocity_compensation(device: DeviceModel, leg_velocities: np.ndarray) -> np.ndarray:
    """ff(X_d) of eq. (15) in actuator coordinates [N] (6,): friction and back-EMF.

    Viscous + tanh-smoothed Coulomb friction per actuator, plus the force the amplifier loses to
    back-EMF: a proportional amplifier's current falls by ``Ke w / (gain + R)`` at motor speed
    ``w = q_dot / r``, i.e. a force ``Kt / r * Ke / (r (gain + R)) * q_dot``.
    """
    rates = as_vector(leg_velocities, 6, 'leg_velocities')
    friction = device.friction
    viscous = friction.viscous + back_emf_damping(device)
    return viscous * rates + friction.coulomb * np.tanh(rates / friction.coulomb_velocity_scale)


def back_emf_damping(device: DeviceModel) -> float:
    """Equivalent viscous coefficient [N s/m] of the back-EMF current loss (see above)."""
    motor, amplifier = device.motor, device.amplifier
    return (
        motor.force_constant
        * motor.back_emf_constant
        / (motor.pulley_radius * (amplifier.gain + motor.winding_resistance))
    )


def gravity_free(device: DeviceModel) -> DeviceModel:
    """The same device with gravity switched off (for energy and power checks)."""
    from dataclasses import replace

    return replace(device, gravity=0.0)


__all__ = [
    'MODELS',
    'DynamicsTerms',
    'back_emf_damping',
    'cartesian_force',
    'cartesian_terms',
    'forward_dynamics',
    'gravity_free',
    'inverse_dynamics',
    'joint_terms',
    'kinetic_energy',
    'leg_acceleration_bias',
    'potential_energy',
    'velocity_compensation',
]
