"""The leg-state estimators compared: bias, lag and noise of velocity and acceleration.

pytest-benchmark (``make bench``): the cost of one estimator step for six legs. As a script,
with the workspace environment sourced::

    python benchmarks/bench_estimators.py            # table of both experiments (README)

Two experiments, each estimator fed exactly the same samples:

* **known trajectories**: a leg moves 20 mm in 0.3 s along a quintic (the fast free-space
  moves), its position quantised to the 0.01 mm encoder counts at 1 kHz. Twice: moved by the
  hand (no known force: the force observer gets no input), and moved by the motors with the
  hand holding on (the force observer knows the actuator force through a mass 5 % off and
  with 10 mN of current noise, and half of the acceleration is the hand's);
* **the simulated device**: the closed loop (computed torque + PI, the firm hand) makes fast
  moves in all six DoF on the shipped plant; the encoder counts and measured currents are
  recorded and replayed to every estimator, against the plant's true leg motion.

Per estimator: RMS error, mean error (bias) and lag (the delay that best aligns the estimate
with the truth, in whole and fractional periods) of the velocity and the acceleration, and the
RMS noise with the device at rest.
"""

from __future__ import annotations

from pathlib import Path
import sys

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PERIOD = 1e-3
QUANTUM = 1e-5
CANDIDATES = {
    'alpha-beta-gamma 40 Hz + 30 Hz low-pass (before)': ('alpha_beta_gamma', 40.0, 30.0),
    'alpha-beta-gamma 80 Hz': ('alpha_beta_gamma', 80.0, 0.0),
    'force observer 80 Hz + 20 Hz low-pass': ('force_observer', 80.0, 20.0),
    'force observer 150 Hz + 40 Hz low-pass': ('force_observer', 150.0, 40.0),
}


def _estimator(kind: str, bandwidth: float, cutoff: float):
    from haptic_control.estimation import LegEstimator

    return LegEstimator(bandwidth, cutoff, kind)


def replay(estimator, legs: np.ndarray, input_acceleration: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration estimates (n, 6) for encoder samples ``legs`` (n, 6)."""
    n = len(legs)
    vel, acc = np.empty((n, 6)), np.empty((n, 6))
    for k in range(n):
        a_u = None if input_acceleration is None else input_acceleration[k]
        estimator.update(legs[k], PERIOD, a_u)
        vel[k] = estimator.velocity
        acc[k] = estimator.acceleration
    return vel, acc


def lag_periods(estimate: np.ndarray, truth: np.ndarray, max_lag: int = 40) -> float:
    """Delay [periods] that best aligns ``estimate`` with ``truth`` (least squares over whole
    periods, refined by a parabola through the three best), over all columns."""
    errors = []
    for lag in range(max_lag + 1):
        e = estimate[lag:] - truth[:len(truth) - lag]
        errors.append(float(np.mean(e**2)))
    best = int(np.argmin(errors))
    if 0 < best < max_lag:
        a, b, c = errors[best - 1], errors[best], errors[best + 1]
        denom = a - 2 * b + c
        if denom > 0:
            return best + 0.5 * (a - c) / denom
    return float(best)


def summarise(vel, acc, true_vel, true_acc, mask=None) -> dict[str, float]:
    mask = slice(None) if mask is None else mask
    ev, ea = vel[mask] - true_vel[mask], acc[mask] - true_acc[mask]
    return {
        'v_rms_mm_s': 1e3 * float(np.sqrt(np.mean(ev**2))),
        'v_bias_mm_s': 1e3 * float(np.mean(ev)),
        'v_lag_ms': PERIOD * 1e3 * lag_periods(vel, true_vel),
        'a_rms_m_s2': float(np.sqrt(np.mean(ea**2))),
        'a_bias_m_s2': float(np.mean(ea)),
        'a_lag_ms': PERIOD * 1e3 * lag_periods(acc, true_acc),
    }


def quintic_leg(duration: float = 0.3, stroke: float = 0.02, total: float = 2.0):
    """Position, velocity, acceleration of one leg: rest, a quintic move, rest, back."""
    t = np.arange(0.0, total, PERIOD)
    q, v, a = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    for start, sign in ((0.5, 1.0), (1.2, -1.0)):
        tau = np.clip((t - start) / duration, 0.0, 1.0)
        inside = (t >= start) & (t <= start + duration)
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
        dds = (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
        q += sign * stroke * s
        v += np.where(inside, sign * stroke * ds, 0.0)
        a += np.where(inside, sign * stroke * dds, 0.0)
    return t, 0.065 + q, v, a


def known_trajectories(rng: np.random.Generator) -> dict[str, dict[str, dict[str, float]]]:
    _t, q, v, a = quintic_leg()
    z = np.round(q / QUANTUM) * QUANTUM
    legs = np.repeat(z[:, None], 6, axis=1)
    true_v = np.repeat(v[:, None], 6, axis=1)
    true_a = np.repeat(a[:, None], 6, axis=1)
    # Motors drive half of the acceleration; the observer's force input carries a 5 % mass
    # error and the current-sensor noise (2 mA x 5 N/A over ~0.57 kg of leg mass).
    known = 0.5 * true_a / 1.05 + rng.normal(0.0, 0.010 / 0.57, true_a.shape)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name, spec in CANDIDATES.items():
        row = {}
        vel, acc = replay(_estimator(*spec), legs)
        row['hand-driven'] = summarise(vel, acc, true_v, true_a, slice(300, None))
        vel, acc = replay(_estimator(*spec), legs, known)
        row['motor-driven'] = summarise(vel, acc, true_v, true_a, slice(300, None))
        rest = np.full((2000, 6), 0.065 + 3e-6)  # an encoder at rest between two counts
        rest[::7] += QUANTUM  # occasional flicker to the next count
        vel, acc = replay(_estimator(*spec), rest)
        row['rest'] = {'v_noise_mm_s': 1e3 * float(np.std(vel[500:])),
                       'a_noise_m_s2': float(np.std(acc[500:]))}
        out[name] = row
    return out


def fast_move_script(seed: int, move_s: float = 0.3) -> dict:
    """Moves of 12-24 mm (or 0.07-0.14 rad) out and back, one DoF at a time, with holds."""
    rng = np.random.default_rng(seed)
    waypoints = [{'time': 0.5, 'position': [0.0, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.0]}]
    t = 0.5
    for i in range(12):
        axis = i % 6
        amplitude = rng.uniform(0.012, 0.024) * rng.choice([-1.0, 1.0])
        position, rotation = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        if axis < 3:
            position[axis] = amplitude
        else:
            rotation[axis - 3] = 6.0 * amplitude
        t += move_s
        waypoints.append({'time': t, 'position': position, 'orientation': rotation})
        t += 0.1
        waypoints.append({'time': t, 'position': position, 'orientation': rotation})
        t += move_s
        waypoints.append({'time': t, 'position': [0.0, 0.0, 0.0],
                          'orientation': [0.0, 0.0, 0.0]})
    waypoints.append({'time': t + 0.5, 'position': [0.0, 0.0, 0.0]})
    return {'intended_motion': {'reference': 'home', 'waypoints': waypoints}}


def simulated_device() -> dict[str, dict[str, float]]:
    from haptic_common.paths import package_file
    from haptic_control.controller import Controller, ControllerConfig, leg_mass_inverse
    from haptic_driver.sim_device import SimConfig, SimulatedDevice
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.calibration import DeviceCalibration
    from haptic_model.user import HandParameters, IntendedMotion

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    cal = DeviceCalibration.from_yaml(package_file('haptic_control', 'config',
                                                   'calibration.yaml'))
    motion = IntendedMotion.from_dict(fast_move_script(3), device.home_tcp_position,
                                      device.home_pose[:3, :3])
    sim = SimulatedDevice(device, config, hand=HandParameters(), motion=motion, seed=2)
    ctrl = Controller(device, ControllerConfig(), cal)
    sample = sim.step(np.zeros(6))
    n = int(motion.duration / PERIOD)
    legs, currents, true_v = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    for k in range(n):
        ctrl.set_reference(np.zeros(6), sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        sample = sim.step(ctrl.current_command)
        legs[k], currents[k], true_v[k] = (sample.positions_m, sample.currents_a,
                                           sample.true_velocities_m_s)
    # The true acceleration at a sample: the mean over the period before it (what both the
    # force and the position differences describe), from the true velocities.
    true_a = np.gradient(true_v, PERIOD, axis=0)
    known = (leg_mass_inverse(device) @ (cal.force_constant
                                         * (currents - cal.current_offset)).T).T
    out = {}
    for name, spec in CANDIDATES.items():
        vel, acc = replay(_estimator(*spec), legs, known)
        out[name] = summarise(vel, acc, true_v, true_a, slice(500, None))
    return out


def main() -> int:
    rng = np.random.default_rng(0)
    known = known_trajectories(rng)
    print('Known trajectory: one leg, 20 mm in 0.3 s (quintic), 0.01 mm counts, 1 kHz')
    print('| estimator | case | v RMS [mm/s] | v bias [mm/s] | v lag [ms] | a RMS [m/s^2] | '
          'a bias [m/s^2] | a lag [ms] |')
    print('|---|---|---:|---:|---:|---:|---:|---:|')
    for name, row in known.items():
        for case in ('hand-driven', 'motor-driven'):
            r = row[case]
            print(f'| {name} | {case} | {r["v_rms_mm_s"]:.2f} | {r["v_bias_mm_s"]:+.3f} | '
                  f'{r["v_lag_ms"]:.1f} | {r["a_rms_m_s2"]:.3f} | {r["a_bias_m_s2"]:+.4f} | '
                  f'{r["a_lag_ms"]:.1f} |')
    print()
    print('| estimator | at rest: v noise [mm/s] | a noise [m/s^2] |')
    print('|---|---:|---:|')
    for name, row in known.items():
        rest = row['rest']
        print(f'| {name} | {rest["v_noise_mm_s"]:.2f} | {rest["a_noise_m_s2"]:.3f} |')
    print()
    print('Simulated device (shipped plant, firm hand, fast moves in six DoF), replayed:')
    print('| estimator | v RMS [mm/s] | v lag [ms] | a RMS [m/s^2] | a lag [ms] |')
    print('|---|---:|---:|---:|---:|')
    for name, r in simulated_device().items():
        print(f'| {name} | {r["v_rms_mm_s"]:.2f} | {r["v_lag_ms"]:.1f} | '
              f'{r["a_rms_m_s2"]:.3f} | {r["a_lag_ms"]:.1f} |')
    return 0


def test_estimator_step(benchmark):
    from haptic_control.estimation import LegEstimator

    est = LegEstimator(150.0, 40.0, 'force_observer')
    legs = np.full(6, 0.065)
    a_u = np.zeros(6)
    est.update(legs, PERIOD, a_u)
    benchmark(est.update, legs, PERIOD, a_u)


if __name__ == '__main__':
    sys.exit(main())
