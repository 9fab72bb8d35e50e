"""Designs of the controller's leg-state estimators: gains and linear discrete-time forms.

The controller (haptic_control) runs the estimators at 1 kHz in compiled kernels; this module
holds what both the controller and the stability analysis (:mod:`haptic_model.stability`)
need: the gains for a sample period and the exact linear state-space of one estimator step.

Both estimators share one predictor-corrector per leg, with state ``[x, v, d, a_f]`` (position
[m], velocity [m/s], unknown acceleration [m/s^2] and the low-passed acceleration estimate)::

    predict:  x- = x + T v + T^2/2 (a_u + d),  v- = v + T (a_u + d),  d- = d
    correct:  r = z - x-;  x = x- + g r;  v = v- + h/T r;  d = d- + 2k/T^2 r
    filter:   a_f += alpha (a_u + d - a_f)
    output:   v_hat = v,  a_hat = a_f

* ``alpha_beta_gamma`` (``a_u = 0``): the critically damped alpha-beta-gamma filter, the
  steady-state Kalman filter of a constant-acceleration model; the whole acceleration is
  unknown and is estimated from the quantised positions, with the lag of a triple pole at the
  bandwidth plus the low-pass.
* ``force_observer`` (``a_u`` = the acceleration the measured actuator force causes): the same
  filter with the actuator force as a known input, ``a_u = M_legs^-1 Kf i_measured``. Only what
  the controller does not command -- the hand, friction, model errors -- is estimated from
  the positions, with the lag of the triple pole; the part of the motion the motors cause is
  predicted without it. ``d`` is then a disturbance (in acceleration units): with the input
  the filter is a disturbance observer whose disturbance estimate is ``M_legs d``. The
  low-pass acts on the whole estimate (measured force included): it bounds how fast the
  inertia compensation, which feeds this estimate back as force, may react.

All three poles of the error dynamics sit at ``theta = exp(-2 pi f_b T)`` (the gains are those
of the critically damped filter; the input does not change the error dynamics):

    g = 1 - theta^3,  h = 1.5 (1 - theta)^2 (1 + theta),  k = 0.5 (1 - theta)^3
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

ESTIMATOR_KINDS = ('alpha_beta_gamma', 'force_observer')
STATE_SIZE = 4  # x, v, d, a_f per leg


def abg_gains(bandwidth_hz: float, dt: float) -> tuple[float, float, float]:
    """(g, h/T, 2k/T^2) of the critically damped filter with poles at exp(-2 pi f_b T)."""
    theta = math.exp(-2.0 * math.pi * bandwidth_hz * dt)
    g = 1.0 - theta**3
    h = 1.5 * (1.0 - theta) ** 2 * (1.0 + theta)
    k = 0.5 * (1.0 - theta) ** 3
    return g, h / dt, 2.0 * k / (dt * dt)


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor of the discrete first-order low-pass y += alpha (u - y); 1 = none."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


@dataclass(frozen=True)
class EstimatorDesign:
    """One of :data:`ESTIMATOR_KINDS` with its bandwidth and acceleration low-pass."""

    kind: str  # 'alpha_beta_gamma' or 'force_observer'
    bandwidth_hz: float  # Hz, the triple pole of the error dynamics
    accel_cutoff_hz: float  # Hz, first-order low-pass of the acceleration estimate (0 = none)

    def __post_init__(self) -> None:
        if self.kind not in ESTIMATOR_KINDS:
            raise ValueError(f'estimator kind must be one of {ESTIMATOR_KINDS}, '
                             f'got {self.kind!r}')
        if not (math.isfinite(self.bandwidth_hz) and self.bandwidth_hz > 0.0):
            raise ValueError(f'estimator bandwidth must be > 0 Hz, got {self.bandwidth_hz!r}')
        if not (math.isfinite(self.accel_cutoff_hz) and self.accel_cutoff_hz >= 0.0):
            raise ValueError(f'acceleration cut-off must be >= 0 Hz, '
                             f'got {self.accel_cutoff_hz!r}')

    @property
    def uses_force(self) -> bool:
        return self.kind == 'force_observer'

    def leg_state_space(self, dt: float) -> LegStateSpace:
        """Exact linear form of one step for one leg (see :class:`LegStateSpace`)."""
        g, h, k = abg_gains(self.bandwidth_hz, dt)
        alpha = lowpass_alpha(self.accel_cutoff_hz, dt)
        # Prediction x- = F e + G a_u (e = [x, v, d, d_f]); correction adds L (z - x-).
        F = np.array([[1.0, dt, 0.5 * dt * dt, 0.0],
                      [0.0, 1.0, dt, 0.0],
                      [0.0, 0.0, 1.0, 0.0],
                      [0.0, 0.0, 0.0, 1.0]])
        G = np.array([0.5 * dt * dt, dt, 0.0, 0.0]) if self.uses_force else np.zeros(4)
        L = np.array([g, h, k, 0.0])
        H = np.array([1.0, 0.0, 0.0, 0.0])
        # After the correction: e' = (I - L H)(F e + G a_u) + L z; then
        # a_f += alpha (a_u + d - a_f).
        correct = np.eye(4) - np.outer(L, H)
        filt = np.eye(4)
        filt[3, 2] += alpha
        filt[3, 3] -= alpha
        A = filt @ correct @ F
        B_position = filt @ L
        B_input = filt @ correct @ G
        if self.uses_force:
            B_input[3] += alpha
        C_velocity = np.array([0.0, 1.0, 0.0, 0.0])
        C_acceleration = np.array([0.0, 0.0, 0.0, 1.0])
        return LegStateSpace(A, B_position, B_input, C_velocity, C_acceleration)


@dataclass(frozen=True)
class LegStateSpace:
    """One estimator step of one leg, ``e_k = A e_{k-1} + B_position z_k + B_input a_u,k``.

    Outputs from the updated state: ``v_hat = C_velocity e_k``, ``a_hat = C_acceleration e_k``.
    ``z`` is the encoder position [m], ``a_u`` the known input acceleration [m/s^2] (zero
    weight for the alpha-beta-gamma filter).
    """

    A: np.ndarray  # (4, 4)
    B_position: np.ndarray  # (4,)
    B_input: np.ndarray  # (4,)
    C_velocity: np.ndarray  # (4,)
    C_acceleration: np.ndarray  # (4,)

    def legs(self, count: int = 6) -> dict[str, np.ndarray]:
        """The same filter on ``count`` legs, states stacked state-major: ``e[s * count + i]``
        is state ``s`` of leg ``i`` (so row ``s`` of the controller's (4, 6) state block)."""
        eye = np.eye(count)
        return {
            'A': np.kron(self.A, eye),
            'B_position': np.kron(self.B_position[:, None], eye),
            'B_input': np.kron(self.B_input[:, None], eye),
            'C_velocity': np.kron(self.C_velocity[None, :], eye),
            'C_acceleration': np.kron(self.C_acceleration[None, :], eye),
        }


__all__ = [
    'ESTIMATOR_KINDS',
    'STATE_SIZE',
    'EstimatorDesign',
    'LegStateSpace',
    'abg_gains',
    'lowpass_alpha',
]
