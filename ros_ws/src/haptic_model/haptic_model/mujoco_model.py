"""MuJoCo closed-chain model of the 6-PSU device, generated from a :class:`DeviceModel`.

An independent multibody engine to check the paper's Lagrangian model against (the paper used
Adams View, sec. 3) and the plant of the simulated device. ROS-free like the rest of
haptic_model; ``mujoco`` is imported lazily, so ``import haptic_model`` works without it.

Bodies (all generated from ``config/device.yaml`` through the :class:`DeviceModel`):

* ``slider_i``: a slide joint ``slide_i`` along +z. The body sits at ``base_points[i] +
  home_leg e_z`` and the joint's ``ref`` is ``home_leg``, so the joint value *is* the actuator
  coordinate ``q_i`` (qpos0 = home). Range = stroke (MuJoCo limit constraint). Mass
  ``slider_mass`` as a point mass (it has weight); its rotational inertia is irrelevant because
  the body cannot turn (1e-9 kg m^2, MuJoCo needs a positive value). The motor rotor's inertia
  reflected through the capstan, ``reflected_inertia`` = J / r^2, is the slide joint's
  ``armature``: MuJoCo adds it to the joint's diagonal of the mass matrix (kinetic energy
  J w^2 / 2 of a rotor geared to the joint), which gives it inertia and no weight -- the rotors
  turn in place on the base. Optional ``damping`` and ``frictionloss`` (viscous and Coulomb
  friction of the actuator), one value for all legs or one per leg.
* ``link_i``: child of the slider, jointed at the slider's spherical-joint point. Mass
  ``link_mass`` at ``link_com_distance`` from the platform joint; slender-rod inertia:
  ``link_inertia_transverse`` perpendicular to the link and ``LINK_AXIAL_INERTIA`` = 1e-9 kg m^2
  about it (MuJoCo needs a positive definite inertia; a rod's axial inertia is negligible).
  The platform end is a ``connect`` (point) constraint, so the joint at the slider decides
  whether the link can spin about its own axis:

  - ``link_joint='universal'`` (default): two hinges ``ux_i``, ``uy_i`` (axes perpendicular to
    the home link direction) -- the paper's mechanism with the universal joint moved to the
    other end of the link, which is kinematically the same (a link with a spherical joint at
    one end and a universal joint at the other cannot spin). The link's angular velocity then
    has a small axial component set by the joint geometry, which only the 1e-9 kg m^2 axial
    inertia sees (relative effect ~1e-9). 24 degrees of freedom, the cheaper model
    (mj_step ~15 % faster), used by the simulated device.
  - ``link_joint='ball'``: a ball joint ``ball_i``; the spin is a free degree of freedom, which
    for an axisymmetric rod decouples exactly (Euler's equation for the axial component has no
    driving term and connect forces pass through the ball centre): with zero initial spin it
    stays zero and the dynamics equal the universal-joint mechanism's with the link's angular
    velocity perpendicular to it, exactly as the paper's model has it. 30 degrees of freedom.

* ``platform``: a free body (freejoint) at the home pose, mass/inertia/CoM of the device, sites
  ``platform_joint_i`` at ``platform_points[i]`` and ``tcp`` at ``tcp_offset``. With
  ``extra_tool_mass > 0`` a welded child ``tool_load`` at the TCP carries extra mass and an
  isotropic inertia (the user's hand), gravity-compensated (``gravcomp=1``: the arm carries the
  hand's weight, see haptic_model.user) unless ``extra_tool_gravity`` is true.
* six ``connect`` equalities between ``link_end_i`` (link body) and ``platform_joint_i``, stiff
  (``solref`` time constant 2 timesteps, the smallest MuJoCo allows without overrides,
  impedance 0.9999): closure errors stay around 1e-8 m for accelerations of a few m/s^2.
* six ``motor`` actuators ``motor_i`` with gear 1 on the slide joints: ``ctrl`` = actuator
  force [N] along +z (unlimited).

Integrator: ``implicitfast`` by default -- joint damping (the viscous friction) is integrated
implicitly, so it stays stable for any damping, and it costs one mj_step (~11 us), which the
simulated device needs for its real-time budget. Energy checks use ``RK4`` (fourth order, no
numerical dissipation of the mechanical energy beyond the constraint stabilisation).
No contacts (``contype = conaffinity = 0`` and the contact flag disabled).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import TYPE_CHECKING

import numpy as np

from haptic_model.device import LEG_COUNT, DeviceModel
from haptic_model.kinematics import as_pose, as_vector, inverse_kinematics, jacobian

if TYPE_CHECKING:  # pragma: no cover
    import mujoco

LINK_AXIAL_INERTIA = 1e-9  # kg m^2, about the link axis (see the module docstring)
SLIDER_ROTATIONAL_INERTIA = 1e-9  # kg m^2, irrelevant: the slider only translates
INTEGRATORS = ('implicitfast', 'RK4', 'Euler', 'implicit')
LINK_JOINTS = ('universal', 'ball')


def _fmt(values) -> str:
    return ' '.join(repr(float(v)) for v in np.ravel(values))


def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] of a rotation matrix (MuJoCo's convention)."""
    import mujoco

    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return quat


def _link_directions(device: DeviceModel, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leg coordinates (6,) and link vectors a = P - s (6, 3) at ``pose``."""
    legs = inverse_kinematics(device, pose, check_limits=False)
    joints = pose[:3, :3] @ device.platform_points.T + pose[:3, 3:4]
    sliders = device.base_points.copy()
    sliders[:, 2] += legs
    return legs, joints.T - sliders


def build_mjcf(
    device: DeviceModel,
    *,
    timestep: float = 1e-4,
    integrator: str = 'implicitfast',
    link_joint: str = 'universal',
    extra_tool_mass: float = 0.0,
    extra_tool_inertia: float = 0.0,
    extra_tool_gravity: bool = False,
    slider_damping: float | Sequence[float] = 0.0,
    slider_frictionloss: float | Sequence[float] = 0.0,
    constraint_timeconst: float | None = None,
    constraint_impedance: float = 0.9999,
    limit_timeconst: float = 0.002,
    solver_iterations: int = 50,
    solver_tolerance: float = 1e-10,
) -> str:
    """MJCF text of the closed-chain device at its home pose (see the module docstring).

    ``constraint_timeconst`` defaults to two timesteps (MuJoCo's stability floor).
    ``extra_tool_mass`` [kg] and ``extra_tool_inertia`` [kg m^2] are welded at the TCP.
    ``slider_damping`` [N s/m] and ``slider_frictionloss`` [N] act on each slide joint: one
    value for all six or a sequence of six; ``limit_timeconst`` [s] is the stiffness of the
    stroke-end stops (MuJoCo solreflimit).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f'integrator must be one of {INTEGRATORS}, got {integrator!r}')
    if link_joint not in LINK_JOINTS:
        raise ValueError(f'link_joint must be one of {LINK_JOINTS}, got {link_joint!r}')
    if not timestep > 0.0:
        raise ValueError(f'timestep must be > 0, got {timestep}')
    for name, value in (
        ('extra_tool_mass', extra_tool_mass),
        ('extra_tool_inertia', extra_tool_inertia),
    ):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f'{name} must be finite and >= 0, got {value}')
    damping = _per_leg('slider_damping', slider_damping)
    frictionloss = _per_leg('slider_frictionloss', slider_frictionloss)
    armature = device.reflected_inertia
    timeconst = 2.0 * timestep if constraint_timeconst is None else constraint_timeconst
    home = device.home_pose
    home_leg_values, links = _link_directions(device, home)
    low, high = device.stroke
    lam = device.link_com_distance / device.link_length
    it, ia = device.link_inertia_transverse, LINK_AXIAL_INERTIA
    no_contact = 'contype="0" conaffinity="0"'

    lines = [
        '<mujoco model="haptic_6psu">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{timestep!r}" integrator="{integrator}" '
        f'gravity="0 0 {-device.gravity!r}" iterations="{solver_iterations}" '
        f'tolerance="{solver_tolerance!r}">',
        '    <flag contact="disable" island="disable"/>',
        '  </option>',
        '  <worldbody>',
    ]
    for i in range(LEG_COUNT):
        q0 = float(home_leg_values[i])
        slider_pos = device.base_points[i] + np.array([0.0, 0.0, q0])
        a = links[i]
        u = a / np.linalg.norm(a)
        si = SLIDER_ROTATIONAL_INERTIA
        lines += [
            f'    <body name="slider_{i}" pos="{_fmt(slider_pos)}">',
            f'      <joint name="slide_{i}" type="slide" axis="0 0 1" ref="{q0!r}" '
            f'range="{low!r} {high!r}" damping="{damping[i]!r}" '
            f'frictionloss="{frictionloss[i]!r}" armature="{armature!r}" '
            f'solreflimit="{limit_timeconst!r} 1"/>',
            f'      <inertial pos="0 0 0" mass="{device.slider_mass!r}" '
            f'diaginertia="{si!r} {si!r} {si!r}"/>',
            f'      <geom type="box" size="0.008 0.008 0.008" {no_contact} group="1"/>',
        ]
        if link_joint == 'ball':
            # World-aligned link frame; rod inertia I_t (1 - u u^T) + I_a u u^T in it.
            inertia = it * (np.eye(3) - np.outer(u, u)) + ia * np.outer(u, u)
            full = (inertia[0, 0], inertia[1, 1], inertia[2, 2],
                    inertia[0, 1], inertia[0, 2], inertia[1, 2])
            end = a
            lines += [
                f'      <body name="link_{i}" pos="0 0 0">',
                f'        <joint name="ball_{i}" type="ball" pos="0 0 0"/>',
                f'        <inertial pos="{_fmt((1.0 - lam) * a)}" mass="{device.link_mass!r}" '
                f'fullinertia="{_fmt(full)}"/>',
            ]
        else:
            # Link frame z along the home link; hinges about its x, then the turned y axis.
            end = np.array([0.0, 0.0, device.link_length])
            quat = _quat_from_matrix(_minimal_rotation(np.array([0.0, 0.0, 1.0]), u))
            lines += [
                f'      <body name="link_{i}" pos="0 0 0" quat="{_fmt(quat)}">',
                f'        <joint name="ux_{i}" type="hinge" axis="1 0 0" pos="0 0 0"/>',
                f'        <joint name="uy_{i}" type="hinge" axis="0 1 0" pos="0 0 0"/>',
                f'        <inertial pos="{_fmt((1.0 - lam) * end)}" '
                f'mass="{device.link_mass!r}" diaginertia="{it!r} {it!r} {ia!r}"/>',
            ]
        lines += [
            f'        <geom type="capsule" fromto="0 0 0 {_fmt(end)}" size="0.003" '
            f'{no_contact} group="1"/>',
            f'        <site name="link_end_{i}" pos="{_fmt(end)}" size="0.002"/>',
            '      </body>',
            '    </body>',
        ]
    pi = np.diag(device.platform_inertia) if np.allclose(
        device.platform_inertia, np.diag(np.diag(device.platform_inertia))) else None
    if pi is not None:
        platform_inertial = f'diaginertia="{_fmt(pi)}"'
    else:
        m = device.platform_inertia
        six = (m[0, 0], m[1, 1], m[2, 2], m[0, 1], m[0, 2], m[1, 2])
        platform_inertial = f'fullinertia="{_fmt(six)}"'
    lines += [
        f'    <body name="platform" pos="{_fmt(home[:3, 3])}" '
        f'quat="{_fmt(_quat_from_matrix(home[:3, :3]))}">',
        '      <freejoint name="platform_free"/>',
        f'      <inertial pos="{_fmt(device.platform_com)}" mass="{device.platform_mass!r}" '
        f'{platform_inertial}/>',
        f'      <geom type="cylinder" size="{_platform_radius(device)!r} 0.002" '
        f'{no_contact} group="1"/>',
        f'      <site name="tcp" pos="{_fmt(device.tcp_offset)}" size="0.003"/>',
    ]
    for i in range(LEG_COUNT):
        lines.append(f'      <site name="platform_joint_{i}" '
                     f'pos="{_fmt(device.platform_points[i])}" size="0.002"/>')
    if extra_tool_mass > 0.0:
        ti = max(extra_tool_inertia, 1e-12)
        gravcomp = '0' if extra_tool_gravity else '1'
        lines += [
            f'      <body name="tool_load" pos="{_fmt(device.tcp_offset)}" '
            f'gravcomp="{gravcomp}">',
            f'        <inertial pos="0 0 0" mass="{extra_tool_mass!r}" '
            f'diaginertia="{ti!r} {ti!r} {ti!r}"/>',
            '      </body>',
        ]
    lines += ['    </body>', '  </worldbody>', '  <equality>']
    for i in range(LEG_COUNT):
        lines.append(
            f'    <connect name="closure_{i}" site1="link_end_{i}" site2="platform_joint_{i}" '
            f'solref="{timeconst!r} 1" solimp="{constraint_impedance!r} '
            f'{constraint_impedance!r} 0.001 0.5 2"/>'
        )
    lines += ['  </equality>', '  <actuator>']
    for i in range(LEG_COUNT):
        lines.append(f'    <motor name="motor_{i}" joint="slide_{i}" gear="1"/>')
    lines += ['  </actuator>', '</mujoco>', '']
    return '\n'.join(lines)


def _per_leg(name: str, value: float | Sequence[float]) -> list[float]:
    """Six finite, non-negative floats from one value or a sequence of six."""
    values = np.broadcast_to(np.asarray(value, dtype=np.float64), (LEG_COUNT,)) if np.ndim(
        value) == 0 else np.asarray(value, dtype=np.float64)
    if values.shape != (LEG_COUNT,) or not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ValueError(f'{name} must be one or {LEG_COUNT} finite values >= 0, got {value!r}')
    return [float(v) for v in values]


def _platform_radius(device: DeviceModel) -> float:
    return float(np.max(np.linalg.norm(device.platform_points[:, :2], axis=1)))


def load_model(device: DeviceModel, **kwargs) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile :func:`build_mjcf` (same keyword arguments); data at the home pose, at rest."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(build_mjcf(device, **kwargs))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@dataclass(frozen=True)
class ModelIndex:
    """qpos/qvel addresses of the joints and ids of the bodies and sites of a compiled model."""

    slide_qpos: np.ndarray  # (6,) int
    slide_dof: np.ndarray  # (6,) int
    link_joint: str  # 'universal' or 'ball'
    link_qpos: np.ndarray  # (6,) int, first qpos entry of the link joint(s) (2 or 4 entries)
    link_dof: np.ndarray  # (6,) int, first dof of the link joint(s) (2 or 3 entries)
    free_qpos: int  # first of 7 (position, quaternion)
    free_dof: int  # first of 6 (linear velocity world, angular velocity local)
    platform_body: int
    link_bodies: np.ndarray  # (6,) int
    link_end_sites: np.ndarray  # (6,) int
    platform_joint_sites: np.ndarray  # (6,) int
    tcp_site: int
    tool_load_body: int  # -1 without extra tool mass
    actuators: np.ndarray  # (6,) int


def model_index(model: mujoco.MjModel) -> ModelIndex:
    import mujoco

    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def bid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    def sid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)

    slides = [jid(f'slide_{i}') for i in range(LEG_COUNT)]
    kind = 'ball' if jid('ball_0') >= 0 else 'universal'
    first = 'ball' if kind == 'ball' else 'ux'
    balls = [jid(f'{first}_{i}') for i in range(LEG_COUNT)]
    free = jid('platform_free')
    return ModelIndex(
        slide_qpos=np.array([model.jnt_qposadr[j] for j in slides]),
        slide_dof=np.array([model.jnt_dofadr[j] for j in slides]),
        link_joint=kind,
        link_qpos=np.array([model.jnt_qposadr[j] for j in balls]),
        link_dof=np.array([model.jnt_dofadr[j] for j in balls]),
        free_qpos=int(model.jnt_qposadr[free]),
        free_dof=int(model.jnt_dofadr[free]),
        platform_body=bid('platform'),
        link_bodies=np.array([bid(f'link_{i}') for i in range(LEG_COUNT)]),
        link_end_sites=np.array([sid(f'link_end_{i}') for i in range(LEG_COUNT)]),
        platform_joint_sites=np.array([sid(f'platform_joint_{i}') for i in range(LEG_COUNT)]),
        tcp_site=sid('tcp'),
        tool_load_body=bid('tool_load'),
        actuators=np.array([
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f'motor_{i}')
            for i in range(LEG_COUNT)
        ]),
    )


def _minimal_rotation(u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
    """Rotation matrix of the smallest rotation turning unit vector u0 onto u1."""
    axis = np.cross(u0, u1)
    s = np.linalg.norm(axis)
    c = float(u0 @ u1)
    if s < 1e-15:
        return np.eye(3)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


@dataclass(frozen=True)
class MechanismState:
    """Joint-level state of the whole mechanism for a platform (pose, twist[, twist_dot])."""

    qpos: np.ndarray  # (nq,)
    qvel: np.ndarray  # (nv,)
    qacc: np.ndarray  # (nv,), zeros unless twist_dot was given


def mechanism_state(
    device: DeviceModel,
    model: mujoco.MjModel,
    pose: np.ndarray,
    twist: np.ndarray,
    twist_dot: np.ndarray | None = None,
    index: ModelIndex | None = None,
) -> MechanismState:
    """Consistent qpos/qvel(/qacc) of every joint for a platform motion, links without spin.

    Sliders from inverse kinematics and ``J @ twist``. Universal link joints: the two hinge
    angles that point the link along ``a = P - s`` and their first and second derivatives.
    Ball link joints: the smallest rotation from the home link direction onto ``a``, angular
    velocity ``a x a_dot / L^2`` (perpendicular to the link, no spin) and acceleration
    ``a x a_ddot / L^2``. The free joint from the pose and twist.
    """
    index = model_index(model) if index is None else index
    pose = as_pose(pose)
    twist = as_vector(twist, 6, 'twist')
    v, w = twist[:3], twist[3:]
    R = pose[:3, :3]
    legs, links = _link_directions(device, pose)
    qd = jacobian(device, pose) @ twist
    _, home_links = _link_directions(device, device.home_pose)
    qpos = model.qpos0.copy()
    qvel = np.zeros(model.nv)
    qacc = np.zeros(model.nv)
    if twist_dot is not None:
        from haptic_model.dynamics import leg_acceleration_bias

        twist_dot = as_vector(twist_dot, 6, 'twist_dot')
        dv, dw = twist_dot[:3], twist_dot[3:]
        qdd = jacobian(device, pose) @ twist_dot + leg_acceleration_bias(device, pose, twist)
    L = device.link_length
    L2 = L * L
    ez = np.array([0.0, 0.0, 1.0])
    for i in range(LEG_COUNT):
        qpos[index.slide_qpos[i]] = legs[i]
        qvel[index.slide_dof[i]] = qd[i]
        a = links[i]
        r = R @ device.platform_points[i]
        joint_velocity = v + np.cross(w, r)
        a_dot = joint_velocity - np.array([0.0, 0.0, qd[i]])
        if twist_dot is not None:
            qacc[index.slide_dof[i]] = qdd[i]
            joint_acc = dv + np.cross(dw, r) + np.cross(w, np.cross(w, r))
            a_ddot = joint_acc - np.array([0.0, 0.0, qdd[i]])
        u_home = home_links[i] / np.linalg.norm(home_links[i])
        qa, da = index.link_qpos[i], index.link_dof[i]
        if index.link_joint == 'ball':
            Rl = _minimal_rotation(u_home, a / np.linalg.norm(a))
            qpos[qa:qa + 4] = _quat_from_matrix(Rl)
            qvel[da:da + 3] = Rl.T @ (np.cross(a, a_dot) / L2)
            if twist_dot is not None:
                qacc[da:da + 3] = Rl.T @ (np.cross(a, a_ddot) / L2)
            continue
        # Universal joint: link direction in the link's home frame is
        # Rx(t1) Ry(t2) e_z = [sin t2, -sin t1 cos t2, cos t1 cos t2].
        R0 = _minimal_rotation(ez, u_home)
        n = R0.T @ (a / L)
        nd = R0.T @ (a_dot / L)
        t2 = math.asin(max(-1.0, min(1.0, n[0])))
        t1 = math.atan2(-n[1], n[2])
        c2, s2 = math.cos(t2), math.sin(t2)
        den = n[1] ** 2 + n[2] ** 2
        num = n[1] * nd[2] - n[2] * nd[1]
        t2d = nd[0] / c2
        t1d = num / den
        qpos[qa], qpos[qa + 1] = t1, t2
        qvel[da], qvel[da + 1] = t1d, t2d
        if twist_dot is not None:
            ndd = R0.T @ (a_ddot / L)
            num_d = n[1] * ndd[2] - n[2] * ndd[1]
            den_d = 2.0 * (n[1] * nd[1] + n[2] * nd[2])
            qacc[da] = (num_d * den - num * den_d) / den**2
            qacc[da + 1] = (ndd[0] + s2 * t2d**2) / c2
    f = index.free_qpos
    qpos[f:f + 3] = pose[:3, 3]
    qpos[f + 3:f + 7] = _quat_from_matrix(R)
    d = index.free_dof
    qvel[d:d + 3] = v
    qvel[d + 3:d + 6] = R.T @ w
    if twist_dot is not None:
        qacc[d:d + 3] = dv
        qacc[d + 3:d + 6] = R.T @ dw
    return MechanismState(qpos, qvel, qacc)


def set_state(
    device: DeviceModel,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pose: np.ndarray,
    twist: np.ndarray | None = None,
    index: ModelIndex | None = None,
) -> None:
    """Put the mechanism at the platform ``pose`` moving with ``twist`` (consistent joints)."""
    import mujoco

    state = mechanism_state(device, model, pose, np.zeros(6) if twist is None else twist,
                            index=index)
    data.qpos[:] = state.qpos
    data.qvel[:] = state.qvel
    data.qacc_warmstart[:] = 0.0
    mujoco.mj_forward(model, data)


def platform_pose(data: mujoco.MjData, index: ModelIndex) -> np.ndarray:
    """Platform frame in the base frame (4x4) from the free joint."""
    import mujoco

    f = index.free_qpos
    pose = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, data.qpos[f + 3:f + 7])
    pose[:3, :3] = R.reshape(3, 3)
    pose[:3, 3] = data.qpos[f:f + 3]
    return pose


def platform_twist(data: mujoco.MjData, index: ModelIndex) -> np.ndarray:
    """Platform twist [v, w] (origin velocity, angular velocity; base frame)."""
    import mujoco

    d = index.free_dof
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, data.qpos[index.free_qpos + 3:index.free_qpos + 7])
    twist = np.empty(6)
    twist[:3] = data.qvel[d:d + 3]
    twist[3:] = R.reshape(3, 3) @ data.qvel[d + 3:d + 6]
    return twist


def slider_positions(data: mujoco.MjData, index: ModelIndex) -> np.ndarray:
    """Actuator coordinates q (6,) [m]."""
    return data.qpos[index.slide_qpos].copy()


def slider_velocities(data: mujoco.MjData, index: ModelIndex) -> np.ndarray:
    """Actuator rates (6,) [m/s]."""
    return data.qvel[index.slide_dof].copy()


def apply_actuator_forces(data: mujoco.MjData, index: ModelIndex, forces: np.ndarray) -> None:
    """Actuator forces [N] along +z through the motor actuators (``ctrl``, gear 1)."""
    data.ctrl[index.actuators] = forces


def closure_error(data: mujoco.MjData, index: ModelIndex) -> float:
    """Largest distance [m] between a link end and its platform joint."""
    return float(np.max(np.linalg.norm(
        data.site_xpos[index.link_end_sites] - data.site_xpos[index.platform_joint_sites],
        axis=1)))


def actuator_forces_from_tree_inverse(
    device: DeviceModel,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pose: np.ndarray,
    twist: np.ndarray,
    twist_dot: np.ndarray,
    index: ModelIndex | None = None,
) -> tuple[np.ndarray, float]:
    """Actuator forces [N] for a motion, from MuJoCo's recursive Newton-Euler (``mj_inverse``).

    The open tree (closure constraints disabled) is put in the consistent state of the motion;
    ``mj_inverse`` returns the generalised forces ``Q`` the joints would need. The closed chain
    delivers them as ``B f + J_c^T lambda`` (actuator forces ``f`` on the slide joints plus the
    closure forces ``lambda`` of the six connects, ``J_c`` = difference of the two sites'
    Jacobians), solved by least squares. Returns ``(f, residual)`` with the residual norm of
    that over-determined system relative to |Q| (0 for a consistent motion).
    """
    import mujoco

    index = model_index(model) if index is None else index
    state = mechanism_state(device, model, pose, twist, twist_dot, index=index)
    saved = model.opt.disableflags
    model.opt.disableflags = saved | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    try:
        data.qpos[:] = state.qpos
        data.qvel[:] = state.qvel
        data.qacc[:] = state.qacc
        data.qfrc_applied[:] = 0.0
        data.xfrc_applied[:] = 0.0
        mujoco.mj_inverse(model, data)
        Q = data.qfrc_inverse.copy()
    finally:
        model.opt.disableflags = saved
    nv = model.nv
    A = np.zeros((nv, LEG_COUNT + 3 * LEG_COUNT))
    for i in range(LEG_COUNT):
        A[index.slide_dof[i], i] = 1.0
        jac1 = np.zeros((3, nv))
        jac2 = np.zeros((3, nv))
        mujoco.mj_jacSite(model, data, jac1, None, int(index.link_end_sites[i]))
        mujoco.mj_jacSite(model, data, jac2, None, int(index.platform_joint_sites[i]))
        A[:, LEG_COUNT + 3 * i:LEG_COUNT + 3 * i + 3] = (jac1 - jac2).T
    solution, *_ = np.linalg.lstsq(A, Q, rcond=None)
    residual = float(np.linalg.norm(A @ solution - Q) / max(np.linalg.norm(Q), 1e-300))
    return solution[:LEG_COUNT], residual


__all__ = [
    'INTEGRATORS',
    'LINK_AXIAL_INERTIA',
    'MechanismState',
    'ModelIndex',
    'actuator_forces_from_tree_inverse',
    'apply_actuator_forces',
    'build_mjcf',
    'closure_error',
    'load_model',
    'mechanism_state',
    'model_index',
    'platform_pose',
    'platform_twist',
    'set_state',
    'slider_positions',
    'slider_velocities',
]
