"""Leg estimator: residual noise and lag on synthetic quantised trajectories (0.01 mm, 1 kHz)."""

import numpy as np
import pytest

from haptic_control.estimation import LegEstimator, abg_gains

QUANTUM = 1e-5  # m, encoder resolution of the paper's device
PERIOD = 1e-3


def quantised_sine(amplitude, frequency, duration=3.0):
    t = np.arange(0.0, duration, PERIOD)
    phase = 2 * np.pi * frequency * t
    q = 0.065 + amplitude * np.sin(phase)
    v = amplitude * 2 * np.pi * frequency * np.cos(phase)
    a = -amplitude * (2 * np.pi * frequency) ** 2 * np.sin(phase)
    return t, np.round(q / QUANTUM) * QUANTUM, v, a


def run(estimator, samples):
    vel, acc = np.empty(len(samples)), np.empty(len(samples))
    legs = np.empty(6)
    for n, z in enumerate(samples):
        legs[:] = z
        estimator.update(legs, PERIOD)
        vel[n] = estimator.velocity[0]
        acc[n] = estimator.acceleration[0]
    return vel, acc


def residual_rms(estimate, truth, settle=1000):
    return float(np.sqrt(np.mean((estimate[settle:] - truth[settle:]) ** 2)))


def test_gains_are_stable_and_critically_damped():
    g, h_t, k_t2 = abg_gains(40.0, PERIOD)
    h, k = h_t * PERIOD, k_t2 * PERIOD**2 / 2
    # Closed-loop matrix of the predictor-corrector; all poles at theta.
    transition = np.array([[1, PERIOD, PERIOD**2 / 2], [0, 1, PERIOD], [0, 0, 1]])
    gain = np.array([[g], [h / PERIOD], [2 * k / PERIOD**2]])
    closed = (np.eye(3) - gain @ np.array([[1.0, 0.0, 0.0]])) @ transition
    poles = np.linalg.eigvals(closed)
    theta = np.exp(-2 * np.pi * 40.0 * PERIOD)
    np.testing.assert_allclose(np.abs(poles), theta, rtol=2e-3)


@pytest.mark.parametrize(
    ('amplitude', 'frequency', 'max_vel_rms', 'max_acc_rms'),
    [
        # Slow hand motion: quantisation dominates (steps every few samples).
        (0.0005, 0.2, 1.0e-3, 0.04),
        # Typical free-space motion: 10 mm at 1 Hz (63 mm/s, 0.39 m/s^2 peak).
        (0.010, 1.0, 1.0e-3, 0.05),
        # Brisk 2 mm at 5 Hz (63 mm/s, 2 m/s^2 peak): lag dominates.
        (0.002, 5.0, 3.0e-3, 0.9),
    ],
)
def test_residual_noise_on_quantised_sines(amplitude, frequency, max_vel_rms, max_acc_rms):
    _t, z, v, a = quantised_sine(amplitude, frequency)
    vel, acc = run(LegEstimator(), np.repeat(z[:, None], 6, axis=1))
    assert residual_rms(vel, v) < max_vel_rms
    assert residual_rms(acc, a) < max_acc_rms


def test_raw_differences_are_much_noisier():
    """Backward differences of the quantised signal: the reason for the filter."""
    _t, z, v, a = quantised_sine(0.0005, 0.2)
    raw_v = np.diff(z, prepend=z[0]) / PERIOD
    raw_a = np.diff(raw_v, prepend=raw_v[0]) / PERIOD
    vel, acc = run(LegEstimator(), np.repeat(z[:, None], 6, axis=1))
    assert residual_rms(raw_v, v) > 3 * residual_rms(vel, v)
    assert residual_rms(raw_a, a) > 100 * residual_rms(acc, a)


def test_constant_velocity_is_tracked_without_bias():
    t = np.arange(0.0, 1.0, PERIOD)
    z = np.round((0.05 + 0.03 * t) / QUANTUM) * QUANTUM
    vel, acc = run(LegEstimator(), np.repeat(z[:, None], 6, axis=1))
    assert abs(np.mean(vel[500:]) - 0.03) < 2e-4
    assert abs(np.mean(acc[500:])) < 0.02


def test_first_sample_initialises_at_rest():
    est = LegEstimator()
    est.update(np.full(6, 0.07), PERIOD)
    np.testing.assert_array_equal(est.position, 0.07)
    np.testing.assert_array_equal(est.velocity, 0.0)
    np.testing.assert_array_equal(est.acceleration, 0.0)
