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


def quintic_move(stroke=0.02, duration=0.3, total=1.2, start=0.4):
    """One leg: rest, a quintic move of ``stroke`` in ``duration``, rest; quantised samples."""
    t = np.arange(0.0, total, PERIOD)
    tau = np.clip((t - start) / duration, 0.0, 1.0)
    inside = (t >= start) & (t <= start + duration)
    q = 0.065 + stroke * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    v = np.where(inside, stroke * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration, 0.0)
    a = np.where(inside, stroke * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2, 0.0)
    return np.round(q / QUANTUM) * QUANTUM, v, a


def replay_with_input(estimator, z, known):
    acc = np.empty(len(z))
    legs, a_u = np.empty(6), np.empty(6)
    for n in range(len(z)):
        legs[:] = z[n]
        a_u[:] = known[n]
        estimator.update(legs, PERIOD, a_u)
        acc[n] = estimator.acceleration[0]
    return acc


def best_lag(estimate, truth, max_lag=40):
    """Whole periods of delay that best align the estimate with the truth."""
    errors = [np.mean((estimate[lag:] - truth[:len(truth) - lag]) ** 2)
              for lag in range(max_lag + 1)]
    return int(np.argmin(errors))


@pytest.mark.parametrize(('kind', 'bandwidth', 'cutoff', 'max_lag_ms'), [
    ('alpha_beta_gamma', 40.0, 30.0, 18),  # the estimator before issue 11: ~16 ms
    ('force_observer', 150.0, 40.0, 7),
])
def test_acceleration_bias_and_lag_when_the_hand_drives(kind, bandwidth, cutoff, max_lag_ms):
    """No force is known (the hand moves the leg): both lag like their filter, without bias."""
    z, _v, a = quintic_move()
    acc = replay_with_input(LegEstimator(bandwidth, cutoff, kind), z, np.zeros(len(z)))
    assert abs(np.mean(acc[300:] - a[300:])) < 0.005  # m/s^2, over a 2.7 m/s^2 peak
    assert best_lag(acc, a) <= max_lag_ms
    assert best_lag(acc, a) >= (10 if kind == 'alpha_beta_gamma' else 3)


def test_force_observer_predicts_what_the_motors_cause():
    """The measured force causes the whole acceleration (known through a mass 5 % off): only
    the observer's output low-pass delays its estimate (40 Hz: 4 ms), without bias; the
    alpha-beta-gamma filter with the same bandwidth and low-pass, which does not use the
    force, adds the lag of its triple pole (6 ms in all), and the 40 Hz + 30 Hz filter of
    before 16 ms."""
    z, _v, a = quintic_move()
    known = a / 1.05
    observer = replay_with_input(LegEstimator(150.0, 40.0, 'force_observer'), z, known)
    plain = replay_with_input(LegEstimator(150.0, 40.0, 'alpha_beta_gamma'), z, known)
    assert best_lag(observer, a) <= 4
    assert best_lag(plain, a) >= best_lag(observer, a) + 2
    assert abs(np.mean(observer[300:] - a[300:])) < 0.005
    rms = float(np.sqrt(np.mean((observer[300:] - a[300:]) ** 2)))
    assert rms < 0.15  # m/s^2: quantisation through the 150 Hz disturbance estimate


def test_force_observer_starts_balanced():
    """Reset at rest with a force holding the weight: zero acceleration, the input balanced by
    the disturbance, so the inertia compensation does not kick at start-up."""
    est = LegEstimator(150.0, 40.0, 'force_observer')
    legs = np.full(6, 0.065)
    weight = np.full(6, 3.2)  # m/s^2, what the gravity current alone would accelerate
    est.update(legs, PERIOD, weight)
    for _ in range(50):
        est.update(legs, PERIOD, weight)
    np.testing.assert_allclose(est.acceleration, 0.0, atol=1e-9)
    np.testing.assert_allclose(est.state[2], -weight, atol=1e-9)


def test_the_node_offers_exactly_the_designed_estimators():
    from haptic_control.controller import CONTROL_NODE_PARAMETERS
    from haptic_control.estimation import ESTIMATOR_KINDS

    assert set(CONTROL_NODE_PARAMETERS['estimator'].choices) == set(ESTIMATOR_KINDS)
