"""Leg velocity and acceleration from quantised encoder positions (0.01 mm at 1 kHz).

Design: one critically damped alpha-beta-gamma filter per leg (the steady-state Kalman filter of
a constant-acceleration model; "fading-memory" / Brookner g-h-k gains), with all three closed-loop
poles at ``theta = exp(-2 pi f_b T)`` for a bandwidth ``f_b``:

    g = 1 - theta^3,  h = 1.5 (1 - theta)^2 (1 + theta),  k = 0.5 (1 - theta)^3

    predict:  x += T v + T^2/2 a,  v += T a
    correct:  r = z - x;  x += g r;  v += h / T r;  a += 2 k / T^2 r

The gains are recomputed from the measured period when it changes (lockstep and real time both
give T from the stamps). One bandwidth for position/velocity, and a separate first-order
low-pass on the acceleration estimate (``accel_cutoff_hz``): quantisation noise through a double
differentiation grows like f^2, so the acceleration needs more smoothing than the velocity.
Residual noise on synthetic quantised trajectories is measured by ``test/test_estimation.py``
and ``benchmarks/bench_control.py`` and quoted in the README.

The state is preallocated; :meth:`LegEstimator.update` allocates nothing.
"""

from __future__ import annotations

import math

import numpy as np

from haptic_control._estimation_kernels import abg_update

__all__ = ['LegEstimator', 'abg_gains', 'abg_update', 'lowpass_alpha']


def abg_gains(bandwidth_hz: float, dt: float) -> tuple[float, float, float]:
    """(g, h/T, 2k/T^2) of the critically damped filter with poles at exp(-2 pi f_b T)."""
    theta = math.exp(-2.0 * math.pi * bandwidth_hz * dt)
    g = 1.0 - theta**3
    h = 1.5 * (1.0 - theta) ** 2 * (1.0 + theta)
    k = 0.5 * (1.0 - theta) ** 3
    return g, h / dt, 2.0 * k / (dt * dt)


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Smoothing factor of the discrete first-order low-pass y += alpha (u - y)."""
    if cutoff_hz <= 0.0:
        return 1.0
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)


class LegEstimator:
    """Position, velocity and acceleration of the six legs from quantised samples."""

    def __init__(self, bandwidth_hz: float = 40.0, accel_cutoff_hz: float = 25.0) -> None:
        self.bandwidth_hz = float(bandwidth_hz)
        self.accel_cutoff_hz = float(accel_cutoff_hz)
        self.state = np.zeros((4, 6))
        self.gains = np.zeros(3)
        self._gain_dt = -1.0
        self._accel_alpha = 1.0
        self.initialised = False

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

    def configure(self, bandwidth_hz: float, accel_cutoff_hz: float) -> None:
        self.bandwidth_hz = float(bandwidth_hz)
        self.accel_cutoff_hz = float(accel_cutoff_hz)
        self._gain_dt = -1.0

    def reset(self, legs: np.ndarray) -> None:
        """Start at rest at ``legs``."""
        self.state[:] = 0.0
        self.state[0] = legs
        self.initialised = True

    def update(self, legs: np.ndarray, dt: float) -> None:
        """Fold in one sample taken ``dt`` seconds after the previous one."""
        if not self.initialised:
            self.reset(legs)
            return
        if abs(dt - self._gain_dt) > 1e-9:
            g, h, k = abg_gains(self.bandwidth_hz, dt)
            self.gains[0], self.gains[1], self.gains[2] = g, h, k
            self._accel_alpha = lowpass_alpha(self.accel_cutoff_hz, dt)
            self._gain_dt = dt
        abg_update(legs, dt, self.gains, self.state, self._accel_alpha)
