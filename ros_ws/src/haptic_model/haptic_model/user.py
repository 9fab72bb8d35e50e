"""The user's hand holding the tool: impedance, scripted intended motion, applied wrench.

Seed paper, section 3, eq. (14): ``Mh x'' + dh x' + kh x = Factive + Fa``. The hand is a
mass-spring-damper attached to the tool; the spring and damper pull the tool towards the pose
the user *intends* (a moving set-point), ``Factive`` is the user's intentional force and ``Fa``
the device force. Identified values (5 users, firm grasp): Mh = 0.05 kg, kh = 14 N/mm,
dh = 1.5 N s/mm. The paper is 1-DoF; we apply it per Cartesian axis (isotropic) and add a
rotational analogue, whose values the paper does not give (see :class:`HandParameters`).

Conventions (base frame, SI units, REP 103):

* All vectors are in the base frame; the wrench is ``[fx, fy, fz, tx, ty, tz]`` in N and N m,
  acting on the tool at the TCP (tool centre point).
* :func:`hand_wrench` is the wrench the user's *arm* applies, through the hand, to the
  hand-plus-tool body: ``grip * (k (p_int - p) + d (v_int - v) + F_active)`` and
  ``grip * (k_r log(R_int R^T) + d_r (w_int - w))``. It is positive along the direction the
  hand pulls the tool: a tool below its intended pose is pushed up (+z).
* The hand's mass and inertia are NOT in :func:`hand_wrench`: the simulator adds them rigidly to
  the tool (they move together while gripped; see :func:`attached_inertia`). The arm carries the
  hand's own weight, so the simulator adds the hand mass as inertia only, without gravity.
* The wrench the tool exerts on the hand (what a force sensor between them would read, what
  the user "feels") follows from Newton on the hand mass:
  ``felt = M_h a - hand_wrench`` (see :func:`felt_wrench`).
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from itertools import pairwise
import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from haptic_common import yaml_text
from haptic_common.rotations import (
    matrix_from_quaternion,
    matrix_from_rotation_vector,
    matrix_from_rpy,
    quaternion_from_matrix,
    rotation_vector_from_matrix,
)


class UserModelError(ValueError):
    """Invalid user-model input (parameters, motion script, data)."""


class HandParameterError(UserModelError):
    """A hand parameter is missing, unknown, non-numeric, non-finite or not positive."""


class MotionScriptError(UserModelError):
    """The intended-motion script is malformed."""


@dataclass(frozen=True)
class HandParameters:
    """Impedance of the hand holding the tool (per axis, isotropic), SI units.

    Translational values are the paper's (sec. 3): Mh = 0.05 kg, dh = 1.5 N s/mm = 1500 N s/m,
    kh = 14 N/mm = 14000 N/m. The paper gives no rotational values; ours are order-of-magnitude
    estimates for a pen (precision) grasp of a dental handpiece, where rotations are resisted by
    the fingertip pads a few centimetres apart rather than by the wrist:

    * ``rotational_stiffness`` 2.0 N m/rad: the fingertip pads (~10 mm apart on the handpiece
      shaft, contact stiffness of the order of 10 N/mm each) give k_r ~ k_pad r^2 ~ 1-3 N m/rad;
      2 N m/rad is also at the low end of reported wrist stiffness, as it should be for a relaxed
      pen grasp. With 15 deg of error the hand applies 0.5 N m.
    * ``rotational_damping`` 0.02 N m s/rad: the same time constant order as the stiffness
      (d_r / k_r = 10 ms), about critically damped with the fingers' inertia below.
    * ``inertia`` 2e-5 kg m^2: fingertips and the part of the hand that turns with the tool,
      ~0.05 kg (the paper's Mh) at ~20 mm from the tool axis: 0.05 * 0.02^2 = 2e-5 kg m^2.
      Isotropic (a scalar), so there is no gyroscopic term.
    """

    mass: float = 0.05  # kg, Mh (paper)
    damping: float = 1500.0  # N s/m, dh = 1.5 N s/mm (paper)
    stiffness: float = 14000.0  # N/m, kh = 14 N/mm (paper)
    inertia: float = 2.0e-5  # kg m^2 (our estimate, see the class docstring)
    rotational_damping: float = 0.02  # N m s/rad (our estimate)
    rotational_stiffness: float = 2.0  # N m/rad (our estimate)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            # bool is an int subclass; True as a mass is a typo, not a number.
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise HandParameterError(f'hand parameter {f.name!r} must be a number, '
                                         f'got {value!r}')
            if not math.isfinite(value) or value <= 0.0:
                raise HandParameterError(f'hand parameter {f.name!r} must be positive and '
                                         f'finite, got {value!r}')
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> HandParameters:
        """Build from a flat mapping; missing keys keep the defaults, unknown keys raise."""
        if not isinstance(data, Mapping):
            raise HandParameterError(f'hand parameters must be a mapping, got {type(data)}')
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise HandParameterError(f'unknown hand parameter {key!r} '
                                         f'(known: {sorted(known)})')
        return cls(**dict(data))

    @classmethod
    def from_yaml(cls, path: str | Path) -> HandParameters:
        """Read a YAML file: the mapping under ``hand:`` (or the top-level mapping)."""
        data = _load_yaml(path, HandParameterError)
        if isinstance(data, Mapping) and 'hand' in data:
            data = data['hand']
        return cls.from_dict(data if data is not None else {})


def attached_inertia(params: HandParameters, grip: float) -> tuple[float, float]:
    """Mass [kg] and scalar inertia [kg m^2] the simulator adds rigidly to the tool at the TCP.

    Scaled by ``grip`` so a released hand (grip 0) no longer loads the tool.
    """
    return params.mass * grip, params.inertia * grip


class IntendedState(NamedTuple):
    """Intended hand state at one instant (base frame, SI)."""

    position: np.ndarray  # (3,) m, intended TCP position
    R: np.ndarray  # (3, 3) intended TCP orientation (base <- tool)
    velocity: np.ndarray  # (3,) m/s
    angular_velocity: np.ndarray  # (3,) rad/s, base frame
    grip: float  # 0 (released) .. 1 (firm grasp of the paper's identification)
    active_force: np.ndarray  # (3,) N, Factive of eq. (14)


@dataclass(frozen=True)
class Waypoint:
    """One scripted waypoint, already resolved to the base frame."""

    time: float  # s
    position: np.ndarray  # (3,) m, base frame
    R: np.ndarray  # (3, 3)
    grip: float  # [0, 1]
    active_force: np.ndarray  # (3,) N, base frame


class _Segment(NamedTuple):
    p0: list[float]
    dp: list[float]
    R0: list[list[float]]
    phi: list[float]
    omega_dir: list[float]
    grip0: float
    dgrip: float
    f0: list[float]
    df: list[float]

    @classmethod
    def between(cls, a: Waypoint, b: Waypoint) -> _Segment:
        phi = rotation_vector_from_matrix(a.R.T @ b.R)
        return cls(a.position.tolist(), (b.position - a.position).tolist(), a.R.tolist(),
                   phi.tolist(), (a.R @ phi).tolist(), a.grip, b.grip - a.grip,
                   a.active_force.tolist(), (b.active_force - a.active_force).tolist())


_WAYPOINT_KEYS = frozenset({'time', 'position', 'orientation', 'rpy', 'grip', 'active_force'})


class IntendedMotion:
    """Scripted intended motion of the hand: waypoints joined by quintic (minimum-jerk) blends.

    Between waypoints i and i+1 every quantity moves along ``s(tau) = 10 tau^3 - 15 tau^4 +
    6 tau^5`` (tau = normalised time), so velocity and acceleration are zero at every waypoint:
    position linearly in s, orientation along the geodesic ``R_i Exp(s phi)`` with
    ``phi = log(R_i^T R_{i+1})``, grip and active force linearly in s (releasing or pressing takes
    the segment's duration, no force steps). Before the first waypoint the state is the first
    waypoint's; after the last it holds the last.

    Script (YAML; the session's is haptic_bringup's config/user_session.yaml)::

        intended_motion:
          reference: home        # 'home': offsets from the home TCP pose; 'base': absolute
          waypoints:
            - {time: 1.0, position: [0.0, 0.0, -0.010], grip: 1.0, active_force: [0, 0, -2.0]}

    Waypoint keys: ``time`` [s] (required, strictly increasing, >= 0); ``position`` [m];
    ``orientation`` (rotation vector [rad]) or ``rpy`` ([rad], R = Rz(yaw) Ry(pitch) Rx(roll));
    ``grip`` [0..1]; ``active_force`` [N]. An omitted key keeps the previous waypoint's value
    (hold, keep gripping, keep pushing). With reference 'home' a position is an offset from the
    home TCP position in the base frame and an orientation is a base-frame rotation applied to
    the home orientation (``R = R_offset R_home``). If the first waypoint is after t = 0, an
    implicit waypoint at t = 0 holds the home pose with grip 1 and no active force.

    Pushing into a surface: either script ``active_force`` (the paper's Factive) with the target
    on the surface, or put the target below the surface; both give the same static force,
    ``F = k_h * depth + Factive`` shared with the wall spring. The example script uses Factive.
    """

    def __init__(self, waypoints: Sequence[Waypoint]) -> None:
        if not waypoints:
            raise MotionScriptError('an intended motion needs at least one waypoint')
        times = [w.time for w in waypoints]
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise MotionScriptError(f'waypoint {i}: time {times[i]} s is not after the '
                                        f'previous waypoint ({times[i - 1]} s)')
        self._waypoints = tuple(waypoints)
        self._times = times
        # Per segment, as plain floats for the hot path: rotation vector phi of R_i^T R_{i+1}
        # (body frame of R_i) and its base-frame image R_i phi.
        self._segments = [_Segment.between(a, b) for a, b in pairwise(waypoints)]
        self._static = [self._frozen_state(w) for w in waypoints]
        # Segments whose ends agree are holds: answer them with the shared frozen state.
        self._hold = [bool(np.array_equal(a.position, b.position) and np.array_equal(a.R, b.R)
                           and a.grip == b.grip
                           and np.array_equal(a.active_force, b.active_force))
                      for a, b in pairwise(waypoints)]

    @property
    def waypoints(self) -> tuple[Waypoint, ...]:
        return self._waypoints

    @property
    def duration(self) -> float:
        """Time of the last waypoint [s]; the hand holds still after it."""
        return self._times[-1]

    @staticmethod
    def _frozen_state(w: Waypoint) -> IntendedState:
        # Shared by every call that lands on a hold: read-only so a caller cannot corrupt it.
        arrays = [w.position.copy(), w.R.copy(), np.zeros(3), np.zeros(3), w.active_force.copy()]
        for a in arrays:
            a.flags.writeable = False
        p, R, v, om, fa = arrays
        return IntendedState(p, R, v, om, w.grip, fa)

    @classmethod
    def hold(cls, home_position: Sequence[float], home_R: np.ndarray | None = None
             ) -> IntendedMotion:
        """The default: hold the tool still at the home pose, firm grip, no active force."""
        p, R = _home(home_position, home_R)
        return cls([Waypoint(0.0, p, R, 1.0, np.zeros(3))])

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, home_position: Sequence[float],
                  home_R: np.ndarray | None = None) -> IntendedMotion:
        """Build from the mapping under ``intended_motion`` (or that mapping's parent)."""
        p_home, R_home = _home(home_position, home_R)
        if data is None:
            return cls.hold(p_home, R_home)
        if not isinstance(data, Mapping):
            raise MotionScriptError(f'intended motion must be a mapping, got {type(data)}')
        if 'intended_motion' in data:
            data = data['intended_motion']
            if not isinstance(data, Mapping):
                raise MotionScriptError("'intended_motion' must be a mapping")
        unknown = set(data) - {'reference', 'waypoints'}
        if unknown:
            raise MotionScriptError(f'unknown intended_motion key(s) {sorted(unknown)}')
        reference = data.get('reference', 'home')
        if reference not in ('home', 'base'):
            raise MotionScriptError(f"'reference' must be 'home' or 'base', got {reference!r}")
        raw = data.get('waypoints')
        if raw is None or (isinstance(raw, Sequence) and not raw):
            return cls.hold(p_home, R_home)
        if not isinstance(raw, Sequence) or isinstance(raw, str):
            raise MotionScriptError("'waypoints' must be a list")
        relative = reference == 'home'
        # Running values: omitted keys carry over. Start = home pose, firm grip, no push.
        pos = np.zeros(3) if relative else p_home.copy()
        rot = np.eye(3) if relative else R_home.copy()
        grip, force = 1.0, np.zeros(3)
        waypoints: list[Waypoint] = []
        for i, item in enumerate(raw):
            if not isinstance(item, Mapping):
                raise MotionScriptError(f'waypoint {i} must be a mapping, got {item!r}')
            unknown = set(item) - _WAYPOINT_KEYS
            if unknown:
                raise MotionScriptError(f'waypoint {i}: unknown key(s) {sorted(unknown)} '
                                        f'(known: {sorted(_WAYPOINT_KEYS)})')
            if 'time' not in item:
                raise MotionScriptError(f"waypoint {i}: missing 'time'")
            t = _scalar(item['time'], i, 'time')
            if t < 0.0:
                raise MotionScriptError(f"waypoint {i}: 'time' must be >= 0 s, got {t}")
            if waypoints and not t > waypoints[-1].time:
                # Checked here too so the message counts the script's waypoints, not ours.
                raise MotionScriptError(f'waypoint {i}: time {t} s is not after the previous '
                                        f'waypoint ({waypoints[-1].time} s)')
            if 'orientation' in item and 'rpy' in item:
                raise MotionScriptError(f"waypoint {i}: give 'orientation' or 'rpy', not both")
            if 'position' in item:
                pos = _vector3(item['position'], i, 'position')
            if 'orientation' in item:
                rv = _vector3(item['orientation'], i, 'orientation')
                if np.linalg.norm(rv) >= math.pi:
                    raise MotionScriptError(f"waypoint {i}: 'orientation' angle must be < pi "
                                            'rad')
                rot = matrix_from_rotation_vector(*rv)
            if 'rpy' in item:
                rot = matrix_from_rpy(*_vector3(item['rpy'], i, 'rpy'))
            if 'grip' in item:
                grip = _scalar(item['grip'], i, 'grip')
                if not 0.0 <= grip <= 1.0:
                    raise MotionScriptError(f"waypoint {i}: 'grip' must be in [0, 1], "
                                            f'got {grip}')
            if 'active_force' in item:
                force = _vector3(item['active_force'], i, 'active_force')
            if relative:
                wp = Waypoint(t, p_home + pos, rot @ R_home, grip, force.copy())
            else:
                wp = Waypoint(t, pos.copy(), rot.copy(), grip, force.copy())
            if not waypoints and t > 0.0:
                waypoints.append(Waypoint(0.0, p_home.copy(), R_home.copy(), 1.0, np.zeros(3)))
            waypoints.append(wp)
        return cls(waypoints)

    @classmethod
    def from_yaml(cls, path: str | Path, home_position: Sequence[float],
                  home_R: np.ndarray | None = None) -> IntendedMotion:
        return cls.from_dict(_load_yaml(path, MotionScriptError), home_position, home_R)

    def intended_state(self, t: float) -> IntendedState:
        """Intended pose, twist, grip and active force at time ``t`` [s]."""
        times = self._times
        i = bisect_right(times, t) - 1
        if i < 0:
            return self._static[0]
        if i >= len(times) - 1:
            return self._static[-1]
        if self._hold[i]:
            return self._static[i]
        T = times[i + 1] - times[i]
        tau = (t - times[i]) / T
        if tau <= 0.0:
            return self._static[i]
        tau2 = tau * tau
        s = tau * tau2 * (10.0 - 15.0 * tau + 6.0 * tau2)
        ds = 30.0 * tau2 * (1.0 - 2.0 * tau + tau2) / T
        seg = self._segments[i]
        p0, dp, f0, df, om = seg.p0, seg.dp, seg.f0, seg.df, seg.omega_dir
        phi = seg.phi
        return IntendedState(
            np.array((p0[0] + s * dp[0], p0[1] + s * dp[1], p0[2] + s * dp[2])),
            np.array(_matmul(seg.R0, matrix_from_rotation_vector(
                s * phi[0], s * phi[1], s * phi[2]).tolist())),
            np.array((ds * dp[0], ds * dp[1], ds * dp[2])),
            # d/dt [R_i Exp(s phi)] = [ds R_i phi]x R(t): base-frame rate along R_i phi.
            np.array((ds * om[0], ds * om[1], ds * om[2])),
            seg.grip0 + s * seg.dgrip,
            np.array((f0[0] + s * df[0], f0[1] + s * df[1], f0[2] + s * df[2])),
        )

    __call__ = intended_state


def hand_wrench(params: HandParameters, intended: IntendedState, tcp_position: np.ndarray,
                tcp_R: np.ndarray, tcp_velocity: np.ndarray, tcp_omega: np.ndarray,
                out: np.ndarray | None = None) -> np.ndarray:
    """Wrench [N, N m] (6,) the hand applies to the tool at the TCP, base frame.

    ``grip * [k (p_int - p) + d (v_int - v) + F_active,  k_r log(R_int R^T) + d_r (w_int - w)]``.
    ``log(R_int R^T)`` is the base-frame rotation vector that turns the tool onto its intended
    orientation, so the torque turns the tool towards the intended pose. Excludes the hand's
    inertia (added rigidly to the tool by the simulator) and its weight (carried by the arm).
    Pass ``out`` (6,) to reuse a buffer in a tight simulation loop.
    """
    if out is None:
        out = np.empty(6)
    g = intended.grip
    if g <= 0.0:
        out[:] = 0.0
        return out
    # Plain-float arithmetic: on 3-vectors every numpy call costs ~1 us, more than the maths.
    k, d = params.stiffness, params.damping
    px, py, pz = intended.position.tolist()
    qx, qy, qz = tcp_position.tolist()
    vx, vy, vz = intended.velocity.tolist()
    ux, uy, uz = tcp_velocity.tolist()
    fx, fy, fz = intended.active_force.tolist()
    # rotation vector of E = R_intended R_tcp^T (base frame)
    ex, ey, ez = rotation_vector_from_matrix(intended.R @ tcp_R.T).tolist()
    wx, wy, wz = intended.angular_velocity.tolist()
    ox, oy, oz = tcp_omega.tolist()
    kr, dr = params.rotational_stiffness, params.rotational_damping
    out[:] = (g * (k * (px - qx) + d * (vx - ux) + fx),
              g * (k * (py - qy) + d * (vy - uy) + fy),
              g * (k * (pz - qz) + d * (vz - uz) + fz),
              g * (kr * ex + dr * (wx - ox)),
              g * (kr * ey + dr * (wy - oy)),
              g * (kr * ez + dr * (wz - oz)))
    return out


def felt_wrench(params: HandParameters, grip: float, applied: np.ndarray,
                tcp_acceleration: np.ndarray, tcp_angular_acceleration: np.ndarray
                ) -> np.ndarray:
    """Wrench [N, N m] (6,) the tool exerts on the hand (interaction force, base frame).

    Newton on the hand (mass M_h, scalar inertia I_h, both scaled by grip, riding on the TCP):
    ``M_h a = applied + felt`` where ``applied`` is :func:`hand_wrench`, hence
    ``felt = M_h a - applied`` (torque part: ``I_h alpha - applied_torque``; an isotropic
    inertia has no gyroscopic term). Pushing down on a wall at rest: applied fz < 0, felt
    fz > 0 (the wall pushes back up).
    """
    m, inertia = attached_inertia(params, grip)
    felt = -np.asarray(applied, dtype=float)
    felt[:3] += m * np.asarray(tcp_acceleration, dtype=float)
    felt[3:] += inertia * np.asarray(tcp_angular_acceleration, dtype=float)
    return felt


class HandTargetError(UserModelError):
    """A live hand target (pose or grip) is not finite, not a rotation, or out of range.

    ``reason`` names the problem for counting (haptic_common.validation's words):
    ``not_numbers``, ``non_finite`` (the position, or the grip), ``bad_quaternion`` (not a
    finite non-zero quaternion), ``out_of_range`` (a grip outside [0, 1]), ``bad_limits``.
    """

    def __init__(self, message: str, reason: str = 'bad_limits') -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class TargetLimits:
    """How fast and how far a :class:`FollowedTarget` lets the intended motion go (SI).

    The simulated hand pulls the tool towards its intended pose with 14 N/mm (the paper's
    grip), so a step of the target would be a force step of 14 N per mm: the intended pose
    moves towards the target with bounded speed and acceleration instead (a velocity that
    brakes in time, ``min(max_speed, sqrt(2 max_acceleration d))`` for the distance ``d``
    left), and the target itself is kept inside a sphere about the home TCP and a cone of
    orientations about the home orientation. Defaults: a quick dental hand movement (0.2 m/s,
    reached in 0.1 s), inside the controller's 45 mm workspace sphere.
    """

    max_speed: float = 0.2  # m/s
    max_acceleration: float = 2.0  # m/s^2
    max_angular_speed: float = 2.0  # rad/s
    max_angular_acceleration: float = 20.0  # rad/s^2
    workspace_radius: float = 0.03  # m, target positions kept within this of the home TCP
    max_tilt: float = 0.5  # rad, target orientations kept within this angle of home
    grip_rate: float = 2.0  # 1/s, grip changes take at least 0.5 s from 0 to 1
    max_step: float = 0.1  # s, a longer gap between calls is integrated as this long

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0.0:
                raise HandTargetError(f'target limit {f.name!r} must be positive and finite, '
                                      f'got {value!r}')
            object.__setattr__(self, f.name, float(value))


class TargetUpdate(NamedTuple):
    """What :meth:`FollowedTarget.set_target` made of a target (after the limits)."""

    position: np.ndarray  # (3,) m, the target actually followed
    R: np.ndarray  # (3, 3)
    grip: float
    position_clamped: bool  # the given position was outside the workspace sphere
    orientation_clamped: bool  # the given orientation was tilted more than max_tilt


class FollowedTarget:
    """Intended motion that follows a live target (e.g. a browser's mouse), smoothly and safely.

    An intended-motion source like :class:`IntendedMotion` (``intended_state(t)``), for the
    simulated hand: :meth:`set_target` may be called at any rate from another thread (it
    replaces one immutable tuple, which is atomic under the GIL), and every
    :meth:`intended_state` call (the simulator's, once a period, ``t`` non-decreasing) moves
    the intended pose towards the newest target within :class:`TargetLimits`: position and
    orientation each with a braking velocity profile (bounded speed and acceleration, no
    overshoot), grip at ``grip_rate``. The intended velocity is the motion's own, so the
    hand's damper sees a consistent set-point. Until the first target the hand holds the home
    pose with a firm grip; a target that is not finite, not a rotation or has a grip outside
    [0, 1] raises :class:`HandTargetError` and changes nothing; a target outside the workspace
    sphere or the tilt cone is moved onto its boundary and counted (``clamped``).
    """

    def __init__(self, home_position: Sequence[float], home_R: np.ndarray | None = None,
                 limits: TargetLimits | None = None) -> None:
        p, R = _home(home_position, home_R)
        self.limits = limits if limits is not None else TargetLimits()
        self.home_position = p
        self.home_R = R
        self._home_list = p.tolist()
        self._home_R_list = R.tolist()
        # the newest target: (position, R) as nested lists, grip; replaced whole
        self._target: tuple[list[float], list[list[float]], float] = (
            p.tolist(), R.tolist(), 1.0)
        self._p = p.tolist()
        self._R = R.tolist()
        self._v = [0.0, 0.0, 0.0]
        self._w = [0.0, 0.0, 0.0]
        self._grip = 1.0
        self._t: float | None = None
        self._rest: IntendedState | None = None  # shared state while at rest on the target
        self.accepted = 0
        self.rejected = 0
        self.clamped = 0

    # -- input (any thread) --------------------------------------------------------------

    def set_target(self, position: Sequence[float], quaternion_xyzw: Sequence[float] | None
                   = None, grip: float | None = None) -> TargetUpdate:
        """Follow this TCP pose (base frame, m; orientation as a unit quaternion x, y, z, w,
        normalised here; None keeps the current target orientation) and grip (None keeps it)."""
        try:
            p = [float(v) for v in position]
            q = None if quaternion_xyzw is None else [float(v) for v in quaternion_xyzw]
            g = None if grip is None else float(grip)
        except (TypeError, ValueError) as exc:
            self.rejected += 1
            raise HandTargetError(f'hand target must be numbers: {exc}', 'not_numbers') from exc
        if len(p) != 3 or not all(math.isfinite(v) for v in p):
            self.rejected += 1
            raise HandTargetError(f'target position must be 3 finite numbers [m], got {p!r}',
                                  'non_finite')
        _, R_old, g_old = self._target
        if q is None:
            R = R_old
        else:
            norm = math.sqrt(sum(v * v for v in q)) if len(q) == 4 else math.nan
            if not math.isfinite(norm) or norm < 1e-6:
                self.rejected += 1
                raise HandTargetError('target orientation must be a finite non-zero quaternion '
                                      f'(x, y, z, w), got {q!r}', 'bad_quaternion')
            R = _quat_matrix([v / norm for v in q])
        if g is None:
            g = g_old
        elif not (math.isfinite(g) and 0.0 <= g <= 1.0):
            self.rejected += 1
            raise HandTargetError(f'grip must be in [0, 1], got {g!r}',
                                  'out_of_range' if math.isfinite(g) else 'non_finite')
        lim = self.limits
        h = self._home_list
        d = [p[0] - h[0], p[1] - h[1], p[2] - h[2]]
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        p_clamped = dist > lim.workspace_radius
        if p_clamped:
            s = lim.workspace_radius / dist
            p = [h[0] + s * d[0], h[1] + s * d[1], h[2] + s * d[2]]
        # tilt from home: the rotation vector of R R_home^T, shortened to max_tilt
        tx, ty, tz = _rotation_error(R, self._home_R_list)
        tilt = math.sqrt(tx * tx + ty * ty + tz * tz)
        r_clamped = tilt > lim.max_tilt
        if r_clamped:
            s = lim.max_tilt / tilt
            R = _matmul(_rotmat_list(s * tx, s * ty, s * tz), self._home_R_list)
        self._target = (p, R, g)
        self.accepted += 1
        if p_clamped or r_clamped:
            self.clamped += 1
        return TargetUpdate(np.array(p), np.array(R), g, p_clamped, r_clamped)

    def set_grip(self, grip: float) -> TargetUpdate:
        """Change only the grip (0 released .. 1 firm)."""
        p, _, _ = self._target
        return self.set_target(p, None, grip)

    def home(self) -> TargetUpdate:
        """Target the home pose with a firm grip (the 'reset tool' of a front end)."""
        return self.set_target(self._home_list, _matrix_quat(self._home_R_list), 1.0)

    @property
    def target(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The target being followed: (position (3,), R (3, 3), grip)."""
        p, R, g = self._target
        return np.array(p), np.array(R), g

    # -- the motion (the simulator's thread) ----------------------------------------------

    def intended_state(self, t: float) -> IntendedState:
        """Intended pose, twist, grip (and zero active force) at time ``t`` [s]."""
        if self._t is None:
            self._t = t
        dt = min(t - self._t, self.limits.max_step)
        if dt <= 0.0:
            return self._state()
        self._t = t
        target_p, target_R, target_g = self._target
        if (self._rest is not None and target_p == self._p and target_R == self._R
                and target_g == self._grip):
            return self._rest
        lim = self.limits
        p, v = self._p, self._v
        e = [target_p[0] - p[0], target_p[1] - p[1], target_p[2] - p[2]]
        _approach(e, v, dt, lim.max_speed, lim.max_acceleration)
        self._p = p = [p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt]
        if e == [0.0, 0.0, 0.0] and v == [0.0, 0.0, 0.0]:
            self._p = p = list(target_p)
        else:
            self._p = p = self._inside_workspace(p, v)
        w = self._w
        er = list(_rotation_error(target_R, self._R))
        _approach(er, w, dt, lim.max_angular_speed, lim.max_angular_acceleration)
        if er == [0.0, 0.0, 0.0] and w == [0.0, 0.0, 0.0]:
            self._R = target_R
        else:
            self._R = self._inside_tilt(
                _matmul(_rotmat_list(w[0] * dt, w[1] * dt, w[2] * dt), self._R))
        dg = target_g - self._grip
        step = lim.grip_rate * dt
        self._grip = target_g if abs(dg) <= step else self._grip + math.copysign(step, dg)
        self._rest = None
        state = self._state()
        if (p == target_p and self._R == target_R and self._grip == target_g
                and v == [0.0, 0.0, 0.0] and w == [0.0, 0.0, 0.0]):
            self._rest = state  # at rest on the target: the same (read-only) state from now on
        return state

    __call__ = intended_state

    def _inside_workspace(self, p: list[float], v: list[float]) -> list[float]:
        """Keep the intended position in the workspace sphere although the target is: a turn
        between two targets near the boundary would carry it outside by up to v^2 / (2 a).
        On the boundary the outward velocity is removed (in place): the hand slides along it."""
        h = self._home_list
        d = [p[0] - h[0], p[1] - h[1], p[2] - h[2]]
        r = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        radius = self.limits.workspace_radius
        if r <= radius:
            return p
        n = [d[0] / r, d[1] / r, d[2] / r]
        out = v[0] * n[0] + v[1] * n[1] + v[2] * n[2]
        if out > 0.0:
            v[:] = [v[0] - out * n[0], v[1] - out * n[1], v[2] - out * n[2]]
        return [h[0] + radius * n[0], h[1] + radius * n[1], h[2] + radius * n[2]]

    def _inside_tilt(self, R: list[list[float]]) -> list[list[float]]:
        """Keep the intended orientation in the tilt cone although the target is: the
        rotation towards a new target, started while turning, can carry it past max_tilt
        (by ~1 mrad). The angular velocity is left to the braking profile (removing its
        outward part at once would be an acceleration step)."""
        tx, ty, tz = _rotation_error(R, self._home_R_list)
        tilt = math.sqrt(tx * tx + ty * ty + tz * tz)
        limit = self.limits.max_tilt
        if tilt <= limit:
            return R
        s = limit / tilt
        return _matmul(_rotmat_list(s * tx, s * ty, s * tz), self._home_R_list)

    def _state(self) -> IntendedState:
        if self._rest is not None:
            return self._rest
        arrays = [np.array(self._p), np.array(self._R), np.array(self._v), np.array(self._w),
                  np.zeros(3)]
        for a in arrays:
            a.flags.writeable = False
        p, R, v, w, f = arrays
        return IntendedState(p, R, v, w, self._grip, f)


def _approach(error: list[float], velocity: list[float], dt: float, max_speed: float,
              max_acceleration: float) -> None:
    """Update ``velocity`` (in place) to move along ``error`` [m or rad] without overshoot.

    Wanted velocity: towards the goal at the highest speed from which braking by ``a dt`` a
    call still stops at the goal -- the discrete form of sqrt(2 a d),
    ``a dt (sqrt(1/4 + 2 d / (a dt^2)) - 1/2)`` -- capped by ``max_speed`` and ``d / dt`` (land
    on it); the change per call is bounded by ``a dt``. A goal reached (d and the velocity
    below 1e-9) zeroes both, so a resting target rests exactly.
    """
    ex, ey, ez = error
    d = math.sqrt(ex * ex + ey * ey + ez * ez)
    vx, vy, vz = velocity
    if d < 1e-9 and vx * vx + vy * vy + vz * vz < 1e-18:
        error[:] = [0.0, 0.0, 0.0]
        velocity[:] = [0.0, 0.0, 0.0]
        return
    adt = max_acceleration * dt
    speed = min(max_speed, adt * (math.sqrt(0.25 + 2.0 * d / (adt * dt)) - 0.5), d / dt)
    k = speed / d if d > 0.0 else 0.0
    dx, dy, dz = k * ex - vx, k * ey - vy, k * ez - vz
    dv = math.sqrt(dx * dx + dy * dy + dz * dz)
    if dv > adt:
        s = adt / dv
        dx, dy, dz = s * dx, s * dy, s * dz
    velocity[:] = [vx + dx, vy + dy, vz + dz]


def _quat_matrix(q: list[float]) -> list[list[float]]:
    """Unit quaternion (x, y, z, w) -> nested-list rotation matrix."""
    return matrix_from_quaternion(*q).tolist()


def _matrix_quat(R: list[list[float]]) -> list[float]:
    """Nested-list rotation matrix -> unit quaternion (x, y, z, w)."""
    return quaternion_from_matrix(np.array(R)).tolist()


def _rotmat_list(x: float, y: float, z: float) -> list[list[float]]:
    """Rodrigues: rotation vector [rad] -> nested-list rotation matrix."""
    return matrix_from_rotation_vector(x, y, z).tolist()


def _rotation_error(A: list[list[float]], B: list[list[float]]) -> tuple[float, float, float]:
    """Rotation vector [rad] of E = A B^T (base frame), from nested-list matrices."""
    x, y, z = rotation_vector_from_matrix(np.array(A) @ np.array(B).T).tolist()
    return x, y, z


# --- rotations (Rodrigues and its log: haptic_common.rotations) ------------------------------

def _matmul(A: list[list[float]], B: list[list[float]]) -> list[list[float]]:
    b0, b1, b2 = B
    return [[r[0] * b0[0] + r[1] * b1[0] + r[2] * b2[0],
             r[0] * b0[1] + r[1] * b1[1] + r[2] * b2[1],
             r[0] * b0[2] + r[1] * b1[2] + r[2] * b2[2]] for r in A]


# --- input checking ----------------------------------------------------------------------

def _home(position: Sequence[float], R: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    p = np.array(position, dtype=float).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise MotionScriptError(f'home position must be 3 finite numbers [m], got {position!r}')
    Rm = np.eye(3) if R is None else np.array(R, dtype=float)
    if Rm.shape != (3, 3) or not np.allclose(Rm @ Rm.T, np.eye(3), atol=1e-6):
        raise MotionScriptError('home orientation must be a 3x3 rotation matrix')
    return p, Rm


def _scalar(value: Any, index: int, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise MotionScriptError(f'waypoint {index}: {key!r} must be a finite number, '
                                f'got {value!r}')
    return float(value)


def _vector3(value: Any, index: int, key: str) -> np.ndarray:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != 3:
        raise MotionScriptError(f'waypoint {index}: {key!r} must be a list of 3 numbers, '
                                f'got {value!r}')
    return np.array([_scalar(v, index, key) for v in value])


def _load_yaml(path: str | Path, error: type[UserModelError]) -> Any:
    try:
        with open(path, encoding='utf-8') as f:
            return yaml_text.safe_load(f)
    except OSError as exc:
        raise error(f'{path}: cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise error(f'{path}: invalid YAML: {exc}') from exc
