"""Stability of the sampled closed loop at home: inertia-compensation limits and Z-width.

    python -m haptic_model.stability [--out results/analysis] [--control override.yaml]

The whole loop, linearised at the home pose (6 DoF, coupled, no per-axis simplification):

* **plant** (continuous, exact zero-order-hold discretisation): the full Lagrangian mass matrix
  M(X) of the mechanism plus the hand's mass at the TCP, viscous friction per leg, and per leg
  the amplifier and motor ``L di/dt = gain (i_set - i) - R i - Ke q_dot / r`` (the current
  falls short by the static gain and by back-EMF: the device's physical electrical damping);
  the hand is a mass-spring-damper at the TCP (translation and rotation) to a fixed intended
  pose. Coulomb friction is left out: it is a constant force while sliding (no effect on the
  linearisation) and stiction at rest, which only adds dissipation; for an oscillation of a
  known size :meth:`LinearPlant.with_coulomb` adds its describing function (what the
  validation against the simulated device uses).
* **controller** (discrete, one sample period T): the leg estimator
  (:mod:`haptic_model.estimators`), the computed-torque feed-forward of eq. (15) -- simplified
  mass matrix times the estimated acceleration, scaled per TCP direction, friction and
  back-EMF terms on the estimated velocity -- and the PI loop on the low-passed measured
  currents; exactly the arithmetic of ``haptic_control``'s kernel with gravity removed
  (a constant). The command acts ``command_delay`` after the sample (the default, one
  period, is a board that applies it at the next tick; the lockstep simulator applies it at
  once, a real-time driver ~0.3 ms after the sample).
* **virtual wall** (optional): a spring-damper along a normal, from the TCP pose and twist the
  controller publishes, answered one period later (``virtual_env`` renders the previous
  ``measured_cp``), as ``servo_cf``.

From the eigenvalues of the closed-loop transition matrix: the largest stable
inertia-compensation scale against the hand's stiffness and damping (a released hand to the
paper's firm grip), and the Z-width (Colgate & Brown): the virtual-wall stiffness and damping
the device renders stably, per strategy. A released hand leaves six rigid-body modes at
exactly z = 1 (the device may rest anywhere); they are not counted as unstable.

Figures and ``stability.json`` go to ``--out``; the README quotes the table this prints.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
import json
import math
from pathlib import Path
import sys
from typing import Any

import numpy as np
from scipy.linalg import expm

from haptic_common import yaml_text
from haptic_model.device import DeviceModel
from haptic_model.dynamics import cartesian_terms
from haptic_model.estimators import STATE_SIZE, EstimatorDesign, lowpass_alpha
from haptic_model.kinematics import jacobian
from haptic_model.paths import default_config_path

STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
# (feed-forward weight, PI weight) of each strategy; gravity is a constant and drops out of
# the linearisation, so gravity compensation is open loop here.
_WEIGHTS = {
    'open_loop': (0.0, 0.0),
    'gravity_compensation': (0.0, 0.0),
    'computed_torque': (1.0, 0.0),
    'computed_torque_pi': (1.0, 1.0),
}
AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
RIGID_MODE_TOLERANCE = 1e-7  # |z - 1| below which an eigenvalue is a rigid-body mode
N_LEGS = 6


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def tcp_adjoint(device: DeviceModel) -> np.ndarray:
    """(6, 6) map from the platform twist [v, w] to the TCP twist at the home pose."""
    offset = device.home_pose[:3, :3] @ device.tcp_offset
    ad = np.eye(6)
    ad[:3, 3:] = -_skew(offset)
    return ad


# -- the hand -------------------------------------------------------------------------------

@dataclass(frozen=True)
class LinearHand:
    """The hand at the TCP, per axis (isotropic): zero everywhere for a released hand."""

    name: str
    mass: float = 0.0  # kg
    damping: float = 0.0  # N s/m
    stiffness: float = 0.0  # N/m
    inertia: float = 0.0  # kg m^2
    rotational_damping: float = 0.0  # N m s/rad
    rotational_stiffness: float = 0.0  # N m/rad

    @classmethod
    def from_parameters(cls, name: str, params: Any | None) -> LinearHand:
        """From :class:`haptic_model.user.HandParameters` (None: the hand is released)."""
        if params is None:
            return cls(name)
        return cls(name, params.mass, params.damping, params.stiffness, params.inertia,
                   params.rotational_damping, params.rotational_stiffness)

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mass, damping and stiffness (6, 6) at the TCP, base frame."""
        def diag(t: float, r: float) -> np.ndarray:
            return np.diag([t, t, t, r, r, r])

        return (diag(self.mass, self.inertia), diag(self.damping, self.rotational_damping),
                diag(self.stiffness, self.rotational_stiffness))

    @property
    def released(self) -> bool:
        return self.stiffness == 0.0 and self.rotational_stiffness == 0.0


def load_hands(path: str | Path | None = None) -> dict[str, LinearHand]:
    """The hands of ``config/hands.yaml`` by name (``null`` = released)."""
    from haptic_model.user import HandParameters

    path = Path(path) if path is not None else default_config_path('hands.yaml')
    data = yaml_text.safe_load(Path(path).read_text())
    hands = data.get('hands') if isinstance(data, dict) else None
    if not isinstance(hands, dict) or not hands:
        raise ValueError(f'{path}: expected a mapping "hands:" of named hands')
    return {name: LinearHand.from_parameters(
                name, None if values is None else HandParameters.from_dict(values))
            for name, values in hands.items()}


# -- the plant ------------------------------------------------------------------------------

@dataclass(frozen=True)
class LinearPlant:
    """What the simulated (or real) device is, per leg: mechanism, motors, amplifiers."""

    device: DeviceModel  # geometry and masses of the plant (may differ from the model)
    force_constant: np.ndarray  # (6,) N/A, Kt / r
    back_emf_constant: np.ndarray  # (6,) V s/rad
    resistance: np.ndarray  # (6,) ohm
    inductance: np.ndarray  # (6,) H
    amplifier_gain: np.ndarray  # (6,) V/A
    viscous: np.ndarray  # (6,) N s/m, mechanical viscous friction per leg

    @classmethod
    def from_device(cls, device: DeviceModel, **per_leg: Any) -> LinearPlant:
        """The nominal plant of ``device``; keyword arguments override per-leg values."""
        m, a, f = device.motor, device.amplifier, device.friction
        values = {
            'force_constant': m.torque_constant / m.pulley_radius,
            'back_emf_constant': m.back_emf_constant,
            'resistance': m.winding_resistance,
            'inductance': m.winding_inductance,
            'amplifier_gain': a.gain,
            'viscous': f.viscous,
        }
        values.update(per_leg)
        return cls(device, **{k: np.broadcast_to(np.asarray(v, dtype=float), (N_LEGS,)).copy()
                              for k, v in values.items()})

    @classmethod
    def from_parameters(cls, params: Any) -> LinearPlant:
        """From a simulator's plant description (``haptic_driver.plant.PlantParameters``:
        ``device``, per-leg motor and amplifier arrays, ``viscous_up``/``viscous_down``)."""
        return cls.from_device(
            params.device, force_constant=params.force_constant,
            back_emf_constant=params.back_emf_constant, resistance=params.winding_resistance,
            inductance=params.winding_inductance, amplifier_gain=params.amplifier_gain,
            viscous=0.5 * (np.asarray(params.viscous_up) + np.asarray(params.viscous_down)))

    @classmethod
    def from_calibration(cls, device: DeviceModel, calibration: Any) -> LinearPlant:
        """The device a calibration describes (``haptic_model.calibration``): the nominal masses
        and geometry with the identified actuators -- Kt/r, the amplifier's static gain (its
        gain for device.yaml's winding resistance), the back-EMF damping (its constant) and the
        viscous friction, rising and lowering alike. With ``DeviceCalibration.nominal`` this is
        :meth:`from_device`."""
        motor = device.motor
        r, resistance = motor.pulley_radius, motor.winding_resistance
        kf = np.asarray(calibration.force_constant, dtype=float)
        static = np.asarray(calibration.current_gain, dtype=float)
        gain = resistance * static / (1.0 - static)
        damping = np.asarray(calibration.back_emf_damping, dtype=float)
        back_emf = damping * r * (gain + resistance) / kf
        viscous = 0.5 * (np.asarray(calibration.viscous_up) + np.asarray(calibration.viscous_down))
        return cls.from_device(device, force_constant=kf, back_emf_constant=back_emf,
                               amplifier_gain=gain, viscous=viscous)

    def with_coulomb(self, coulomb: Any, leg_speed_amplitude: Any,
                     compensated: float = 0.0) -> LinearPlant:
        """This plant with per-leg Coulomb friction ``coulomb`` [N] linearised by its
        describing function at the leg speed amplitude ``leg_speed_amplitude`` [m/s]
        (:func:`coulomb_equivalent_damping`), ``compensated`` of it cancelled by the
        controller's Coulomb feed-forward: added to the viscous friction."""
        extra = coulomb_equivalent_damping(coulomb, leg_speed_amplitude, compensated)
        return replace(self, viscous=self.viscous + extra)

    @property
    def electrical_damping(self) -> np.ndarray:
        """(6,) N s/m: the force the amplifier loses to back-EMF per unit leg speed."""
        r = self.device.motor.pulley_radius
        return self.force_constant * self.back_emf_constant / (
            r * (self.amplifier_gain + self.resistance))

    def continuous(self, hand: LinearHand) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, E) of the state [q (6), q_dot (6), i (6)]: B takes the current set-points,
        E a wrench applied to the tool at the TCP (base frame)."""
        dev = self.device
        jac_inv = np.linalg.inv(jacobian(dev, dev.home_pose))
        ad = tcp_adjoint(dev)
        m_hand, d_hand, k_hand = hand.matrices()
        mass = cartesian_terms(dev, dev.home_pose, np.zeros(6), 'full').inertia
        to_legs = jac_inv.T @ ad.T
        m_q = jac_inv.T @ mass @ jac_inv + to_legs @ m_hand @ to_legs.T
        d_q = to_legs @ d_hand @ to_legs.T + np.diag(self.viscous)
        k_q = to_legs @ k_hand @ to_legs.T
        m_inv = np.linalg.inv(m_q)
        r = dev.motor.pulley_radius
        n = N_LEGS
        A = np.zeros((3 * n, 3 * n))
        B = np.zeros((3 * n, n))
        A[:n, n:2 * n] = np.eye(n)
        A[n:2 * n, :n] = -m_inv @ k_q
        A[n:2 * n, n:2 * n] = -m_inv @ d_q
        A[n:2 * n, 2 * n:] = m_inv @ np.diag(self.force_constant)
        A[2 * n:, n:2 * n] = -np.diag(self.back_emf_constant / (r * self.inductance))
        A[2 * n:, 2 * n:] = -np.diag((self.amplifier_gain + self.resistance) / self.inductance)
        B[2 * n:, :] = np.diag(self.amplifier_gain / self.inductance)
        E = np.zeros((3 * n, 6))
        E[n:2 * n, :] = m_inv @ to_legs
        return A, B, E


# -- the controller -------------------------------------------------------------------------

def coulomb_equivalent_damping(coulomb: Any, speed_amplitude: Any,
                               compensated: float = 0.0) -> np.ndarray:
    """Viscous damping [N s/m] that dissipates per cycle what Coulomb friction ``coulomb`` [N]
    does on a sinusoidal motion of speed amplitude ``speed_amplitude`` [m/s] (its describing
    function, 4 F_c / (pi V)), less the fraction ``compensated`` the controller's Coulomb
    feed-forward cancels. The linear analysis leaves Coulomb friction out (it errs on the
    stable side: the describing function vanishes at large amplitudes); this term says how
    much more a device renders stably when an oscillation of a given size is what counts,
    e.g. the simulated device kicked at a known speed (haptic_bringup.stability_validation)."""
    f = np.asarray(coulomb, dtype=float)
    v = np.asarray(speed_amplitude, dtype=float)
    if np.any(f < 0.0) or not np.all(np.isfinite(f)):
        raise ValueError(f'coulomb must be finite and >= 0 N, got {coulomb!r}')
    if np.any(v <= 0.0) or not np.all(np.isfinite(v)):
        raise ValueError(f'speed_amplitude must be finite and > 0 m/s, got {speed_amplitude!r}')
    if not 0.0 <= compensated <= 1.0:
        raise ValueError(f'compensated must be in [0, 1], got {compensated!r}')
    return 4.0 * (1.0 - compensated) * f / (math.pi * v)


def shipped_parameters(override_file: str | Path | None = None) -> dict[str, Any]:
    """control_node's parameter values: the defaults of its spec (read as package data, the
    one declaration, haptic_common.parameter_spec), with those of a ROS parameter file
    (``control_node: ros__parameters:``, e.g. config/control.yaml) on top."""
    from haptic_common.parameter_spec import NodeParameters

    values = NodeParameters.from_package('haptic_control',
                                         'control_node_parameters.yaml').defaults()
    if override_file is not None:
        data = yaml_text.safe_load(Path(override_file).read_text())
        try:
            values.update(data['control_node']['ros__parameters'])
        except (KeyError, TypeError) as err:
            raise ValueError(f'{override_file}: no control_node.ros__parameters mapping') \
                from err
    return values


@dataclass(frozen=True)
class ControlLaw:
    """The controller's settings that shape the loop (control.yaml names, SI units).

    The defaults describe a bare loop (the paper's alpha-beta-gamma era, no virtual damping);
    :meth:`shipped` reads control_node's defaults.
    """

    strategy: str = 'computed_torque_pi'
    estimator: EstimatorDesign = field(
        default_factory=lambda: EstimatorDesign('alpha_beta_gamma', 40.0, 30.0))
    current_filter_hz: float = 200.0
    kp: float = 0.3
    ki: float = 150.0
    inertia_scale: tuple[float, ...] = (1.0,) * 6  # at the TCP: x, y, z, rx, ry, rz
    friction_compensation: float = 1.0
    back_emf_compensation: float = 1.0
    damping: tuple[float, ...] = (0.0,) * 6  # virtual damping at the TCP [N s/m, N m s/rad]

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f'strategy must be one of {STRATEGIES}, got {self.strategy!r}')
        if len(self.inertia_scale) != 6:
            raise ValueError('inertia_scale needs 6 values (x, y, z, rx, ry, rz)')

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], **overrides: Any) -> ControlLaw:
        """From control_node parameter values by name (all the ones the loop depends on)."""
        translation = float(params['inertia_compensation'])
        rotation = float(params.get('rotational_inertia_compensation', translation))
        damping = float(params.get('virtual_damping', 0.0))
        rotational_damping = float(params.get('rotational_virtual_damping', 0.0))
        law = cls(
            strategy=str(params['strategy']),
            estimator=EstimatorDesign(str(params.get('estimator', 'alpha_beta_gamma')),
                                      float(params['estimator_bandwidth_hz']),
                                      float(params['accel_cutoff_hz'])),
            current_filter_hz=float(params['current_filter_hz']),
            kp=float(params['kp']),
            ki=float(params['ki']),
            inertia_scale=(translation,) * 3 + (rotation,) * 3,
            friction_compensation=float(params['friction_compensation']),
            back_emf_compensation=float(params['back_emf_compensation']),
            damping=(damping,) * 3 + (rotational_damping,) * 3,
        )
        return replace(law, **overrides)

    @classmethod
    def shipped(cls, override_file: str | Path | None = None, **overrides: Any) -> ControlLaw:
        """control_node's defaults (its parameter spec, haptic_control's
        control_node_parameters.yaml), changed by a ROS parameter file if given."""
        return cls.from_parameters(shipped_parameters(override_file), **overrides)

    @property
    def compensates(self) -> bool:
        """True for the strategies with the dynamics feed-forward (inertia, ff, damping)."""
        return _WEIGHTS[self.strategy][0] > 0.0

    def in_contact(self) -> ControlLaw:
        """The law while the reference says the tool touches (``contact_force_threshold``):
        the controller switches the inertia compensation and the compensation of the device's
        viscous friction and back-EMF off (its virtual damping and the PI stay)."""
        if not self.compensates:
            return self
        return replace(self.with_scale(0.0), friction_compensation=0.0,
                       back_emf_compensation=0.0)

    def with_scale(self, translation: float, rotation: float | None = None) -> ControlLaw:
        rotation = translation if rotation is None else rotation
        return replace(self, inertia_scale=(translation,) * 3 + (rotation,) * 3)


@dataclass(frozen=True)
class LoopTiming:
    """Sample period and delays of the loop."""

    period_s: float = 1e-3
    command_delay_s: float = 1e-3  # sample -> the command acts (0: at once, as lockstep)
    reference_delay_periods: int = 1  # servo_cf answers the previous cycle's pose (0 or 1)

    def __post_init__(self) -> None:
        if not self.period_s > 0.0 or self.command_delay_s < 0.0:
            raise ValueError('need period_s > 0 and command_delay_s >= 0')
        if self.reference_delay_periods not in (0, 1):
            raise ValueError('reference_delay_periods must be 0 or 1')


@dataclass(frozen=True)
class Wall:
    """A virtual wall (spring-damper along ``normal``) in contact, at the TCP."""

    stiffness: float  # N/m
    damping: float  # N s/m
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)


# -- the closed loop ------------------------------------------------------------------------

class _Layout:
    """Index ranges of the closed-loop state vector."""

    def __init__(self, n_buffer: int) -> None:
        sizes = [('plant', 18), ('buffer', 6 * n_buffer), ('estimator', 6 * STATE_SIZE),
                 ('current_filter', 6), ('integrator', 6), ('reference', 6)]
        self.slices: dict[str, slice] = {}
        start = 0
        for name, size in sizes:
            self.slices[name] = slice(start, start + size)
            start += size
        self.size = start

    def select(self, name: str, rows: slice | None = None) -> np.ndarray:
        """Selection matrix of a block (optionally of rows within it)."""
        block = self.slices[name]
        index = np.arange(block.start, block.stop)
        if rows is not None:
            index = index[rows]
        out = np.zeros((len(index), self.size))
        out[np.arange(len(index)), index] = 1.0
        return out


@dataclass(frozen=True)
class _Discrete:
    phi: np.ndarray
    gamma_late: np.ndarray  # input that acts from the delay's fraction of the period on
    gamma_early: np.ndarray  # the one before it, at the start of the period
    whole_periods: int
    gamma_wrench: np.ndarray  # a TCP wrench held over the period


def _discretise(A: np.ndarray, B: np.ndarray, E: np.ndarray, timing: LoopTiming
                ) -> _Discrete:
    T = timing.period_s
    whole = int(math.floor(timing.command_delay_s / T + 1e-9))
    frac = timing.command_delay_s - whole * T
    if frac < 1e-12 * T:
        frac = 0.0
    n, m = A.shape[0], B.shape[1]

    def zoh(h: float) -> tuple[np.ndarray, np.ndarray]:
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = A * h
        aug[:n, n:] = B * h
        e = expm(aug)
        return e[:n, :n], e[:n, n:]

    phi, _ = zoh(T)
    aug = np.zeros((n + 6, n + 6))
    aug[:n, :n] = A * T
    aug[:n, n:] = E * T
    gamma_wrench = expm(aug)[:n, n:]
    phi_rest, gamma_rest = zoh(T - frac)
    if frac > 0.0:
        _, gamma_first = zoh(frac)
        early = phi_rest @ gamma_first
    else:
        early = np.zeros((n, m))
    return _Discrete(phi, gamma_rest, early, whole, gamma_wrench)


class LoopModel:
    """The linearised closed loop for one device model, plant and timing (hands, laws and
    walls vary per call). ``model`` is what the controller knows, ``plant`` what is there."""

    def __init__(self, model: DeviceModel, plant: LinearPlant | None = None,
                 timing: LoopTiming | None = None, calibration: Any | None = None) -> None:
        from haptic_model.calibration import DeviceCalibration

        self.model = model
        self.plant = plant if plant is not None else LinearPlant.from_device(model)
        self.timing = timing if timing is not None else LoopTiming()
        # What the controller knows of the actuators (haptic_model.calibration, per leg).
        cal = calibration if calibration is not None else DeviceCalibration.nominal(model)
        self.calibration = cal
        self.force_constant = np.asarray(cal.force_constant, dtype=float)
        self._current_gain = np.asarray(cal.current_gain, dtype=float)
        self._bemf = np.asarray(cal.back_emf_damping, dtype=float)
        # Viscous friction feed-forward: rising and lowering legs alike in the linearisation.
        self._viscous = 0.5 * (np.asarray(cal.viscous_up) + np.asarray(cal.viscous_down))
        pose = model.home_pose
        jac = jacobian(model, pose)
        self._jac_inv = np.linalg.inv(jac)
        self._jac_inv_t = self._jac_inv.T
        plant_dev = self.plant.device
        self._plant_jac_inv = np.linalg.inv(jacobian(plant_dev, plant_dev.home_pose))
        self._ad = tcp_adjoint(model)
        self._ad_inv = np.linalg.inv(self._ad)
        self._mass_s = cartesian_terms(model, pose, np.zeros(6), 'simplified').inertia
        # Leg-space simplified mass matrix: the observer's model of what the force causes.
        self._leg_mass_inv = np.linalg.inv(self._jac_inv_t @ self._mass_s @ self._jac_inv)
        self._plant_cache: dict[LinearHand, _Discrete] = {}

    def _plant(self, hand: LinearHand) -> _Discrete:
        found = self._plant_cache.get(hand)
        if found is None:
            A, B, E = self.plant.continuous(hand)
            found = _discretise(A, B, E, self.timing)
            self._plant_cache[hand] = found
        return found

    def _wall_map(self, wall: Wall | None, legs: np.ndarray, velocity: np.ndarray
                  ) -> np.ndarray:
        """(6, nz) TCP wrench Fe of the wall from leg-position and leg-velocity maps."""
        if wall is None:
            return np.zeros((6, legs.shape[1]))
        n = np.asarray(wall.normal, dtype=float)
        n = n / np.linalg.norm(n)
        to_tcp = (self._ad @ self._jac_inv)[:3]
        out = np.zeros((6, legs.shape[1]))
        out[:3] = -np.outer(n, n) @ (wall.stiffness * (to_tcp @ legs)
                                     + wall.damping * (to_tcp @ velocity))
        return out

    def transition(self, hand: LinearHand, law: ControlLaw, wall: Wall | None = None
                   ) -> np.ndarray:
        """Closed-loop transition matrix: state of cycle k+1 from that of cycle k."""
        return self._closed_loop(hand, law, wall)[0]

    def _closed_loop(self, hand: LinearHand, law: ControlLaw, wall: Wall | None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(transition, input matrix of a TCP wrench on the tool, TCP pose output)."""
        disc = self._plant(hand)
        T = self.timing.period_s
        n_buffer = disc.whole_periods + (1 if np.any(disc.gamma_early) else 0)
        lay = _Layout(n_buffer)
        nz = lay.size
        wff, wpi = _WEIGHTS[law.strategy]
        kf = self.force_constant

        legs = lay.select('plant', slice(0, 6))
        current = lay.select('plant', slice(12, 18))
        est = law.estimator.leg_state_space(T).legs(N_LEGS)
        a_u = (self._leg_mass_inv @ (kf[:, None] * current)) if law.estimator.uses_force \
            else np.zeros((6, nz))
        est_new = est['A'] @ lay.select('estimator') + est['B_position'] @ legs \
            + est['B_input'] @ a_u
        v_hat = est['C_velocity'] @ est_new
        a_hat = est['C_acceleration'] @ est_new
        alpha = lowpass_alpha(law.current_filter_hz, T)
        filt_new = (1.0 - alpha) * lay.select('current_filter') + alpha * current

        if self.timing.reference_delay_periods == 1:
            fe_tcp = lay.select('reference')
        else:
            fe_tcp = self._wall_map(wall, legs, v_hat)
        fe_next = self._wall_map(wall, legs, v_hat)

        # Feed-forward: simplified mass times the acceleration, scaled per TCP direction.
        scale = np.diag(law.inertia_scale)
        comp = self._jac_inv_t @ self._mass_s @ self._ad_inv @ scale @ self._ad @ self._jac_inv
        # Virtual damping at the TCP on the estimated twist (a dynamics term: weighted by wff).
        damp = self._jac_inv_t @ self._ad.T @ np.diag(law.damping) @ self._ad @ self._jac_inv
        f_des = self._jac_inv_t @ (self._ad.T @ fe_tcp) + wff * (comp @ a_hat - damp @ v_hat)
        friction = wff * law.friction_compensation * (self._viscous[:, None] * v_hat)
        i_des = (f_des + friction) / kf[:, None]
        bemf = (self._bemf / kf)[:, None] * v_hat
        # The PI regulates towards the current that should flow: i_des, less the back-EMF
        # loss the feed-forward leaves on purpose (so that the loop keeps that damping).
        err = i_des - (1.0 - wff * law.back_emf_compensation) * bemf - filt_new
        integ = lay.select('integrator')
        u = (i_des + wff * law.back_emf_compensation * bemf + wpi * (law.kp * err + integ)) \
            / self._current_gain[:, None]
        integ_new = integ + T * law.ki * err if wpi > 0.0 else np.zeros((6, nz))

        def command(age: int) -> np.ndarray:  # u_{k - age} as a map of the state
            if age == 0:
                return u
            return lay.select('buffer', slice(6 * (age - 1), 6 * age))

        plant_new = disc.phi @ lay.select('plant') + disc.gamma_late @ command(
            disc.whole_periods)
        if np.any(disc.gamma_early):
            plant_new = plant_new + disc.gamma_early @ command(disc.whole_periods + 1)

        out = np.zeros((nz, nz))
        out[lay.slices['plant']] = plant_new
        if n_buffer:
            rows = [u] + [command(j) for j in range(1, n_buffer)]
            out[lay.slices['buffer']] = np.vstack(rows)
        out[lay.slices['estimator']] = est_new
        out[lay.slices['current_filter']] = filt_new
        out[lay.slices['integrator']] = integ_new
        out[lay.slices['reference']] = fe_next
        wrench_in = np.zeros((nz, 6))
        wrench_in[lay.slices['plant']] = disc.gamma_wrench
        tcp_out = self._ad @ self._plant_jac_inv @ legs
        return out, wrench_in, tcp_out

    def apparent_impedance(self, law: ControlLaw, frequencies_hz: np.ndarray,
                           hand: LinearHand | None = None) -> np.ndarray:
        """(n, 6, 6) complex impedance the hand feels at the TCP, wrench / twist.

        The driving-point impedance of the closed loop (device and controller, plus ``hand``
        if given, else released) for a wrench applied at the TCP: Z = (j w G)^-1 with G the
        pose response. Apparent mass ``Im(Z_ii) / w``, damping ``Re(Z_ii)``.
        """
        phi, b, c = self._closed_loop(hand or LinearHand('released'), law, None)
        T = self.timing.period_s
        n = phi.shape[0]
        out = np.empty((len(frequencies_hz), 6, 6), dtype=complex)
        for i, f in enumerate(np.asarray(frequencies_hz, dtype=float)):
            w = 2.0 * math.pi * f
            z = np.exp(1j * w * T)
            # Wrench of period k acts over [t_k, t_k+1]: pose response at the samples.
            g = c @ np.linalg.solve(z * np.eye(n) - phi, b)
            out[i] = np.linalg.inv(1j * w * g)
        return out

    def analyse(self, hand: LinearHand, law: ControlLaw, wall: Wall | None = None
                ) -> LoopResult:
        """Eigenvalues of the loop: growth rate, slowest decay, the unstable direction."""
        phi = self.transition(hand, law, wall)
        values, vectors = np.linalg.eig(phi)
        # Where nothing holds the device (a released hand, a direction no spring acts on) it
        # may rest anywhere: those rigid-body modes sit at z = 1 to rounding. Not growth.
        rigid = np.abs(values - 1.0) < RIGID_MODE_TOLERANCE
        live = ~rigid
        mags = np.abs(values[live])
        worst = int(np.argmax(mags))
        T = self.timing.period_s
        growth = math.log(max(mags[worst], 1e-300)) / T
        value = values[live][worst]
        vector = vectors[:, live][:, worst]
        # Direction of the worst mode: its leg motion mapped to the TCP (rotations in
        # metres at the characteristic length of the platform).
        tcp = self._ad @ self._jac_inv @ vector[:6]
        weights = np.abs(tcp) * np.array([1, 1, 1] + [np.linalg.norm(
            self.model.platform_points[0])] * 3)
        return LoopResult(
            growth_rate=growth,
            frequency_hz=abs(np.angle(value)) / (2 * math.pi * T),
            direction=AXES[int(np.argmax(weights))],
            rigid_modes=int(np.count_nonzero(rigid)),
        )

    def is_stable(self, hand: LinearHand, law: ControlLaw, wall: Wall | None = None) -> bool:
        return self.analyse(hand, law, wall).growth_rate < 0.0

    def max_stable_scale(self, hand: LinearHand, law: ControlLaw, axes: str = 'all',
                         upper: float = 2.0, steps: int = 12) -> float:
        """Largest inertia-compensation scale below which the loop is stable (from 0 up).

        ``axes``: 'all' scales every TCP direction together; 'translation' / 'rotation' scale
        those three and keep the others at the law's values. Returns ``upper`` if stable
        throughout and 0 if unstable without compensation.
        """
        def law_at(s: float) -> ControlLaw:
            old = law.inertia_scale
            if axes == 'all':
                return law.with_scale(s)
            if axes == 'translation':
                return replace(law, inertia_scale=(s,) * 3 + tuple(old[3:]))
            if axes == 'rotation':
                return replace(law, inertia_scale=tuple(old[:3]) + (s,) * 3)
            raise ValueError(f"axes must be 'all', 'translation' or 'rotation', got {axes!r}")

        return _first_unstable(lambda s: self.is_stable(hand, law_at(s)), 0.0, upper, 16,
                               steps)

    def max_wall_stiffness(self, hand: LinearHand, law: ControlLaw, damping: float,
                           normal: tuple[float, float, float] = (0.0, 0.0, 1.0),
                           low: float = 1e2, high: float = 1e7, steps: int = 14) -> float:
        """Largest wall stiffness [N/m] rendered stably with wall damping ``damping``."""
        def stable(log_k: float) -> bool:
            return self.is_stable(hand, law, Wall(10.0**log_k, damping, normal))

        return 10.0 ** _first_unstable(stable, math.log10(low), math.log10(high), 24, steps)


def _first_unstable(stable, low: float, high: float, scan: int, bisect: int) -> float:
    """Scan [low, high] for the first point where ``stable`` turns false, then bisect."""
    grid = np.linspace(low, high, scan + 1)
    if not stable(grid[0]):
        return low
    previous = grid[0]
    for x in grid[1:]:
        if not stable(x):
            a, b = previous, x
            for _ in range(bisect):
                mid = 0.5 * (a + b)
                if stable(mid):
                    a = mid
                else:
                    b = mid
            return 0.5 * (a + b)
        previous = x
    return high


@dataclass(frozen=True)
class LoopResult:
    growth_rate: float  # 1/s, largest ln|z| / T over the non-rigid modes (< 0: stable)
    frequency_hz: float  # of that mode
    direction: str  # TCP axis the mode moves most
    rigid_modes: int

    @property
    def stable(self) -> bool:
        return self.growth_rate < 0.0

    @property
    def settling_time_s(self) -> float:
        """Time for the slowest mode to decay to 2 % (4 time constants)."""
        return 4.0 / -self.growth_rate if self.growth_rate < 0.0 else math.inf


# -- the command ------------------------------------------------------------------------------

def hand_grid(points: int) -> tuple[np.ndarray, np.ndarray]:
    """Hand stiffness [N/m] and damping [N s/m] from released (0) to beyond the firm grip."""
    stiffness = np.concatenate([[0.0], np.geomspace(30.0, 3e4, points - 1)])
    damping = np.concatenate([[0.0], np.geomspace(1.0, 3e3, points - 1)])
    return stiffness, damping


def grid_hand(template: LinearHand, stiffness: float, damping: float) -> LinearHand:
    """A hand of the given translational stiffness and damping, with ``template``'s mass and
    inertia and its rotational values in proportion (the same contacts at the same lever arm,
    config/hands.yaml). Zero stiffness and damping is the released hand."""
    if stiffness == 0.0 and damping == 0.0:
        return LinearHand('released')
    if template.stiffness <= 0.0 or template.damping <= 0.0:
        raise ValueError('the template hand needs translational stiffness and damping')
    ks, ds = stiffness / template.stiffness, damping / template.damping
    return LinearHand(f'k{stiffness:.0f}_d{damping:.1f}', template.mass, damping, stiffness,
                      template.inertia, template.rotational_damping * ds,
                      template.rotational_stiffness * ks)


def between(a: LinearHand, b: LinearHand, t: float) -> LinearHand:
    """A grip ``t`` of the way from ``a`` to ``b`` (0..1), every value interpolated
    geometrically (stiffness, damping and mass grow together from a light to a firm grip)."""
    def mix(x: float, y: float) -> float:
        return x * (y / x) ** t if x > 0.0 and y > 0.0 else x + (y - x) * t

    return LinearHand(f'{a.name}-{b.name} {t:.1f}', *(mix(getattr(a, f), getattr(b, f)) for f in (
        'mass', 'damping', 'stiffness', 'inertia', 'rotational_damping',
        'rotational_stiffness')))


def scale_map(loop: LoopModel, law: ControlLaw, template: LinearHand, points: int
              ) -> dict[str, Any]:
    """Largest stable scale (all TCP directions together) over the hand grid."""
    stiffness, damping = hand_grid(points)
    limits = [[loop.max_stable_scale(grid_hand(template, k, d), law, steps=7)
               for k in stiffness] for d in damping]
    return {'stiffness_n_m': stiffness.tolist(), 'damping_n_s_m': damping.tolist(),
            'max_scale': limits, 'hand_mass_kg': template.mass}


def zwidth(loop: LoopModel, law: ControlLaw, hand: LinearHand, damping: np.ndarray,
           normal: tuple[float, float, float] = (0.0, 0.0, 1.0)) -> list[float]:
    """Largest stable wall stiffness [N/m] for each wall damping, the law as in contact."""
    contact = law.in_contact()
    return [loop.max_wall_stiffness(hand, contact, float(b), normal, steps=10) for b in damping]


def _plot_scale_maps(maps: dict[str, dict], hands: dict[str, LinearHand], out: Path,
                     title: str) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    names = list(maps)
    cols = min(2, len(names))
    rows = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 4.6 * rows), squeeze=False)
    mesh = None
    for ax, name in zip(axes.flat, names, strict=False):
        data = maps[name]
        k = np.array(data['stiffness_n_m'])
        d = np.array(data['damping_n_s_m'])
        z = np.array(data['max_scale'])
        kx = np.where(k > 0, k, k[1] / 3)  # the released column/row drawn left/below
        dy = np.where(d > 0, d, d[1] / 3)
        mesh = ax.pcolormesh(kx, dy, z, shading='nearest', vmin=0.0, vmax=1.5, cmap='viridis')
        cs = ax.contour(kx, dy, z, levels=[0.8, 1.0], colors=['w', 'r'], linewidths=1.2)
        ax.clabel(cs, fmt={0.8: '0.8', 1.0: '1.0'}, fontsize=8)
        ax.set(xscale='log', yscale='log', xlabel='hand stiffness [N/m] (first column: 0)',
               ylabel='hand damping [N s/m] (first row: 0)', title=name)
        for hand in hands.values():
            hk = hand.stiffness if hand.stiffness > 0 else k[1] / 3
            hd = hand.damping if hand.damping > 0 else d[1] / 3
            ax.plot(hk, hd, 'r^')
            ax.annotate(hand.name, (hk, hd), color='r', fontsize=8, xytext=(4, 4),
                        textcoords='offset points')
    for ax in list(axes.flat)[len(names):]:
        ax.set_visible(False)
    fig.colorbar(mesh, ax=axes.ravel().tolist(),
                 label='largest stable inertia-compensation scale (all directions)')
    fig.suptitle(title, fontsize=10)
    path = out / 'stability_inertia_scale.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_zwidth(curves: dict[str, dict], wall: Wall, out: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colours = dict(zip(curves, plt.rcParams['axes.prop_cycle'].by_key()['color'], strict=False))
    for name, data in curves.items():
        for delay, style in (('0', '-'), ('1', '--')):
            ax.plot(data['damping_n_s_m'], np.array(data[f'max_stiffness_n_m_delay{delay}'])
                    * 1e-3, style, color=colours[name],
                    label=f'{name}, command delay {delay} period' + ('' if delay == '1' else ''))
    ax.plot([wall.damping], [wall.stiffness * 1e-3], 'k*', ms=12,
            label=f'shipped wall ({wall.stiffness * 1e-3:.0f} N/mm, {wall.damping:g} N s/m)')
    ax.set(xlabel='virtual wall damping B [N s/m]',
           ylabel='largest stable wall stiffness K [N/mm]', yscale='log', title=title)
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out / 'stability_zwidth.png'
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _limits_text(values: list[float], upper: float = 2.0) -> str:
    return ' / '.join('>= 2' if v >= upper else f'{v:.2f}' for v in values)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--config', type=Path, default=None, help='device.yaml (default: shipped)')
    parser.add_argument('--control', type=Path, default=None,
                        help="a control_node parameter file whose values replace the node's "
                             'defaults (its spec) before the analysis')
    parser.add_argument('--hands', type=Path, default=None, help='hands.yaml (default: shipped)')
    parser.add_argument('--out', type=Path, default=Path('results/analysis'))
    parser.add_argument('--command-delay', type=float, default=1e-3,
                        help='s from the sample to the command acting, for the figures '
                             '(default one period; the table gives 0 too)')
    parser.add_argument('--wall-stiffness', type=float, default=5e4, help='N/m (the paper: 50)')
    parser.add_argument('--wall-damping', type=float, default=30.0,
                        help='N s/m (virtual_env scenes/wall.yaml)')
    parser.add_argument('--grid', type=int, default=9, help='points per axis of the hand grid')
    parser.add_argument('--no-plots', action='store_true')
    args = parser.parse_args(argv)

    from haptic_model.calibration import DeviceCalibration

    device = DeviceModel.from_yaml(args.config or default_config_path('device.yaml'))
    if args.control is not None and not args.control.is_file():
        parser.error(f'{args.control}: no such control_node parameter file (--control)')
    params = shipped_parameters(args.control)
    shipped = ControlLaw.from_parameters(params)
    calibration = DeviceCalibration.load(str(params.get('calibration_file', 'nominal')), device)
    hands = load_hands(args.hands)
    if args.hands is None and 'session' not in hands:
        # The hand make demo simulates (user.yaml): stiff but little damped in rotation.
        from haptic_model.user import HandParameters

        hands['session'] = LinearHand.from_parameters(
            'session', HandParameters.from_yaml(default_config_path('user.yaml')))
    delays = (0.0, args.command_delay)
    # The plant is the device the calibration describes (identified actuators, nominal masses):
    # a calibration compensates what it measured, so analysing it on another device would show
    # the errors of that pairing, not of the controller.
    plant = LinearPlant.from_calibration(device, calibration)
    loops = {delay: LoopModel(device, plant, LoopTiming(command_delay_s=delay), calibration)
             for delay in delays}
    wall = Wall(args.wall_stiffness, args.wall_damping)
    template = next((h for h in hands.values() if h.name == 'light'),
                    next(h for h in hands.values() if not h.released))

    report: dict[str, Any] = {
        'command_delays_s': list(delays),
        'shipped': {'estimator': shipped.estimator.kind,
                    'estimator_bandwidth_hz': shipped.estimator.bandwidth_hz,
                    'accel_cutoff_hz': shipped.estimator.accel_cutoff_hz,
                    'inertia_scale': list(shipped.inertia_scale),
                    'virtual_damping': list(shipped.damping)},
        'calibration': calibration.source, 'hands': {}, 'zwidth': {}, 'scale_maps': {}}
    header = ('| strategy | hand | stable as shipped (delay 0 / 1 period) | slowest decay [s] | '
              'largest scale all / translation / rotation, delay 0 | ... delay 1 period | '
              f'wall K_max at B = {wall.damping:g} N s/m, delay 0 / 1 [N/mm] |')
    lines = [header, '|---|---|---|---:|---|---|---|']
    for strategy in STRATEGIES:
        law = replace(shipped, strategy=strategy)
        for hand in hands.values():
            entry: dict[str, Any] = {}
            states, limit_texts, walls = [], [], []
            for delay, loop in loops.items():
                res = loop.analyse(hand, law)
                limits = ([loop.max_stable_scale(hand, law, axes)
                           for axes in ('all', 'translation', 'rotation')]
                          if law.compensates else None)
                kmax = loop.max_wall_stiffness(hand, law.in_contact(), wall.damping)
                entry[f'delay_{delay:g}'] = {
                    'stable': res.stable, 'growth_rate_1_s': res.growth_rate,
                    'frequency_hz': res.frequency_hz, 'direction': res.direction,
                    'settling_time_s': res.settling_time_s if res.stable else None,
                    'max_scale': dict(zip(('all', 'translation', 'rotation'), limits,
                                          strict=True)) if limits else None,
                    'wall_max_stiffness_n_m': kmax}
                states.append('yes' if res.stable else
                              f'no ({res.direction}, {res.frequency_hz:.0f} Hz)')
                limit_texts.append(_limits_text(limits) if limits else 'n/a')
                walls.append(f'{kmax * 1e-3:.0f}')
                if delay == 0.0:
                    decay = f'{res.settling_time_s:.2f}' if res.stable else '-'
            report['hands'].setdefault(strategy, {})[hand.name] = entry
            lines.append(f'| {strategy} | {hand.name} | {" / ".join(states)} | {decay} | '
                         f'{limit_texts[0]} | {limit_texts[1]} | {" / ".join(walls)} |')
    table = '\n'.join(lines)
    print(f'Closed loop at home: estimator {shipped.estimator.kind} '
          f'{shipped.estimator.bandwidth_hz:g}/{shipped.estimator.accel_cutoff_hz:g} Hz, '
          f'inertia scale {shipped.inertia_scale[0]:g} / {shipped.inertia_scale[3]:g} '
          f'(translation / rotation), virtual damping {shipped.damping[0]:g} N s/m; '
          f'calibration: {calibration.source}')
    print(table)

    damping_grid = np.linspace(0.0, 150.0, 11)
    released = next((h for h in hands.values() if h.released), LinearHand('released'))
    for strategy in STRATEGIES:
        law = replace(shipped, strategy=strategy)
        curve: dict[str, Any] = {'hand': released.name, 'damping_n_s_m': damping_grid.tolist()}
        for delay, loop in loops.items():
            curve[f'max_stiffness_n_m_delay{delay / loop.timing.period_s:.0f}'] = zwidth(
                loop, law, released, damping_grid)
        report['zwidth'][strategy] = curve
    figure_loop = loops[args.command_delay]
    maps = {}
    for strategy in ('computed_torque', 'computed_torque_pi'):
        law = replace(shipped, strategy=strategy)
        maps[f'{strategy}, {shipped.estimator.kind}'] = scale_map(figure_loop, law, template,
                                                                  args.grid)
    # The grips between the light and the firm one (config/hands.yaml).
    if 'light' in hands and 'firm' in hands:
        path = np.linspace(0.0, 1.0, 11)
        report['light_to_firm'] = {'t': path.tolist()}
        for strategy in ('computed_torque', 'computed_torque_pi'):
            law = replace(shipped, strategy=strategy)
            for delay, loop in loops.items():
                limits = [loop.max_stable_scale(between(hands['light'], hands['firm'], t), law,
                                                steps=7) for t in path]
                report['light_to_firm'][f'{strategy}_delay_{delay:g}'] = limits
                print(f'grips from light to firm, {strategy}, command delay {delay * 1e3:g} '
                      f'ms: largest scale >= {min(limits):.2f} (at t = '
                      f'{path[int(np.argmin(limits))]:.1f})')
    before = replace(shipped, strategy='computed_torque_pi',
                     estimator=EstimatorDesign('alpha_beta_gamma', 40.0, 30.0),
                     damping=(0.0,) * 6)
    maps['computed_torque_pi, alpha-beta-gamma 40/30 Hz, no virtual damping (before)'] = \
        scale_map(figure_loop, before, template, args.grid)
    report['scale_maps'] = maps

    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'stability.json').write_text(json.dumps(report, indent=2))
    (args.out / 'stability.md').write_text(table + '\n')
    if not args.no_plots:
        title = (f'hand mass {template.mass:g} kg, rotations in proportion (hands.yaml); '
                 f'command delay {args.command_delay * 1e3:g} ms')
        print(f'wrote {_plot_scale_maps(maps, hands, args.out, title)}')
        print(f'wrote {_plot_zwidth(report["zwidth"], wall, args.out, "Z-width, hand released (inertia compensation off in contact, as the controller does)")}')  # noqa: E501
    print(f'wrote {args.out / "stability.json"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
