"""Leg velocity and acceleration from quantised encoders (0.01 mm at 1 kHz), and the force.

Two estimators, one predictor-corrector per leg (design and gains:
:mod:`haptic_model.estimators`; compiled step: :mod:`haptic_control._estimation_kernels`):

* ``alpha_beta_gamma``: a critically damped alpha-beta-gamma filter (the steady-state Kalman
  filter of a constant-acceleration model) with all three poles at the bandwidth, and a
  first-order low-pass on the acceleration. The whole acceleration is estimated from the
  positions, so it lags by the filter's group delay (3 / (2 pi f_b) plus the low-pass).
* ``force_observer``: the same filter with the actuator force as a known input: the
  acceleration the measured motor currents cause, ``a_u = M_legs^-1 Kf (i - i0)``, is
  predicted, and only the rest (the hand, friction, model error) is estimated from the
  positions. ``M_legs`` is the leg-space mass matrix of the simplified model at home.

The gains are recomputed from the measured period when it changes (lockstep and real time both
give T from the stamps). The state is preallocated; :meth:`LegEstimator.update` allocates
nothing. Residual noise, bias and lag on quantised trajectories: ``test/test_estimation.py``
and ``benchmarks/bench_estimators.py`` (README).
"""

from __future__ import annotations

import numpy as np

from haptic_control._estimation_kernels import leg_estimate, leg_estimate_reset
from haptic_model.estimators import ESTIMATOR_KINDS, abg_gains, lowpass_alpha

__all__ = ['ESTIMATOR_KINDS', 'LegEstimator', 'abg_gains', 'lowpass_alpha']


class LegEstimator:
    """Position, velocity and acceleration of the six legs from quantised samples.

    With ``kind='force_observer'`` each update also takes the known input acceleration
    ``a_u`` (6,) [m/s^2] (see the module docstring); the alpha-beta-gamma filter ignores it.
    """

    def __init__(self, bandwidth_hz: float = 40.0, accel_cutoff_hz: float = 25.0,
                 kind: str = 'alpha_beta_gamma') -> None:
        self.state = np.zeros((4, 6))
        self.gains = np.zeros(3)
        self._zero_input = np.zeros(6)
        self.initialised = False
        self.configure(bandwidth_hz, accel_cutoff_hz, kind)

    @property
    def position(self) -> np.ndarray:
        return self.state[0]

    @property
    def velocity(self) -> np.ndarray:
        return self.state[1]

    @property
    def acceleration(self) -> np.ndarray:
        """Low-pass filtered acceleration estimate [m/s^2] (what the feed-forward uses)."""
        return self.state[3]

    @property
    def uses_force(self) -> bool:
        return self.kind == 'force_observer'

    def configure(self, bandwidth_hz: float, accel_cutoff_hz: float,
                  kind: str = 'alpha_beta_gamma') -> None:
        if kind not in ESTIMATOR_KINDS:
            raise ValueError(f'estimator must be one of {ESTIMATOR_KINDS}, got {kind!r}')
        self.bandwidth_hz = float(bandwidth_hz)
        self.accel_cutoff_hz = float(accel_cutoff_hz)
        self.kind = kind
        self._gain_dt = -1.0
        self._accel_alpha = 1.0

    def reset(self, legs: np.ndarray, input_acceleration: np.ndarray | None = None) -> None:
        """Start at rest at ``legs`` (the input, if any, balanced: zero acceleration)."""
        a_u = self._input(input_acceleration)
        leg_estimate_reset(np.asarray(legs, dtype=np.float64), a_u, self.state)
        self.initialised = True

    def update(self, legs: np.ndarray, dt: float,
               input_acceleration: np.ndarray | None = None) -> None:
        """Fold in one sample taken ``dt`` seconds after the previous one."""
        if not self.initialised:
            self.reset(legs, input_acceleration)
            return
        if abs(dt - self._gain_dt) > 1e-9:
            g, h, k = abg_gains(self.bandwidth_hz, dt)
            self.gains[0], self.gains[1], self.gains[2] = g, h, k
            self._accel_alpha = lowpass_alpha(self.accel_cutoff_hz, dt)
            self._gain_dt = dt
        leg_estimate(np.asarray(legs, dtype=np.float64), self._input(input_acceleration), dt,
                     self.gains, self.state, self._accel_alpha)

    def _input(self, input_acceleration: np.ndarray | None) -> np.ndarray:
        if input_acceleration is None or not self.uses_force:
            return self._zero_input
        return np.asarray(input_acceleration, dtype=np.float64)
