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

from haptic_common.rotations import (
    matrix_from_rotation_vector,
    matrix_from_rpy,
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
            return yaml.safe_load(f)
    except OSError as exc:
        raise error(f'{path}: cannot read: {exc.strerror}') from exc
    except yaml.YAMLError as exc:
        raise error(f'{path}: invalid YAML: {exc}') from exc
