"""Apparent mass and felt force on fast free-space moves, per axis and strategy (issue 11).

    python benchmarks/bench_transparency.py [--seeds 3] [--move 0.3]   # workspace sourced

The shipped controller core drives the shipped (mismatched) simulated plant while the firm
hand of config/hands.yaml makes fast moves: 12-24 mm (0.07-0.14 rad) out and back in 0.3 s per
move, one DoF at a time, in random order of sign and size (``--seeds`` scripts, none of them in
the repository). From ground truth only (the true TCP pose and the wrench the tool exerts on
the hand), per axis over the samples where that axis moves: a least-squares fit of the felt
force against the axis' acceleration, velocity, Coulomb term tanh(v / 2 mm/s), position and
an offset, with period-mean kinematics (as the simulator's felt wrench is a period mean). The
table gives the apparent mass (inertia) per axis and the felt force RMS over the whole run,
and their ratio to open loop.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_estimators import fast_move_script  # noqa: E402

PERIOD = 1e-3
AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
ROTATION_LENGTH = 0.1  # m: 0.1 rad counts as 10 mm when deciding which axis moves


def run(strategy: str, seed: int, move_s: float, config_overrides: dict | None = None):
    """True TCP position (rotation vector), period-mean velocity and acceleration, felt."""
    from scipy.spatial.transform import Rotation
    import yaml

    from haptic_common.paths import package_file
    from haptic_control.controller import Controller, ControllerConfig
    from haptic_driver.sim_device import SimConfig, SimulatedDevice
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.calibration import DeviceCalibration
    from haptic_model.user import HandParameters, IntendedMotion

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    sim_config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    hands = yaml.safe_load(default_config_path('hands.yaml').read_text())['hands']
    # control_node's default: the calibration identified on the shipped plant.
    calibration = DeviceCalibration.from_yaml(package_file('haptic_control', 'config',
                                                           'calibration.yaml'))
    motion = IntendedMotion.from_dict(fast_move_script(seed, move_s), device.home_tcp_position,
                                      device.home_pose[:3, :3])
    sim = SimulatedDevice(device, sim_config, hand=HandParameters.from_dict(hands['firm']),
                          motion=motion, seed=seed + 10)
    ctrl = Controller(device, ControllerConfig(strategy=strategy, **(config_overrides or {})),
                      calibration)
    sample = sim.step(np.zeros(6))
    n = int(motion.duration / PERIOD)
    felt, pos, vel = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    home_r = device.home_pose[:3, :3]
    for k in range(n):
        ctrl.set_reference(np.zeros(6), sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        sample = sim.step(ctrl.current_command)
        offset = sample.tcp_pose[:3, 3] - sample.platform_pose[:3, 3]
        tw = sample.platform_twist
        felt[k] = sample.felt_wrench
        pos[k, :3] = sample.tcp_pose[:3, 3] - device.home_tcp_position
        pos[k, 3:] = Rotation.from_matrix(sample.tcp_pose[:3, :3] @ home_r.T).as_rotvec()
        vel[k, :3] = tw[:3] + np.cross(tw[3:], offset)
        vel[k, 3:] = tw[3:]
    # Period means: the velocity from the pose difference, the acceleration from the twists.
    mean_vel = np.vstack([np.zeros(6), np.diff(pos, axis=0) / PERIOD])
    mean_acc = np.vstack([np.zeros(6), np.diff(vel, axis=0) / PERIOD])
    return pos, mean_vel, mean_acc, felt


def fit_axes(pos, vel, acc, felt, start: int = 500) -> np.ndarray:
    """(6, 2): apparent mass (inertia) and damping per axis (see the module docstring)."""
    weight = np.array([1.0, 1.0, 1.0, ROTATION_LENGTH, ROTATION_LENGTH, ROTATION_LENGTH])
    speed = np.abs(vel[start:]) * weight
    out = np.empty((6, 2))
    for i in range(6):
        others = np.max(np.delete(speed, i, axis=1), axis=1)
        sel = (speed[:, i] > 0.2 * speed[:, i].max()) & (others < 0.5 * speed[:, i])
        width = 0.002 / weight[i]
        a, v, x = acc[start:][sel, i], vel[start:][sel, i], pos[start:][sel, i]
        design = np.c_[a, v, np.tanh(v / width), x, np.ones(len(a))]
        coef, *_ = np.linalg.lstsq(design, -felt[start:][sel, i], rcond=None)
        out[i] = coef[:2]
    return out


def measure(seeds: int, move_s: float) -> dict[str, dict[str, np.ndarray | float]]:
    results: dict[str, dict] = {}
    for strategy in STRATEGIES:
        fits, felt_rms, torque_rms = [], [], []
        for seed in range(seeds):
            pos, vel, acc, felt = run(strategy, seed, move_s)
            fits.append(fit_axes(pos, vel, acc, felt))
            felt_rms.append(float(np.sqrt(np.mean(np.sum(felt[500:, :3] ** 2, axis=1)))))
            torque_rms.append(float(np.sqrt(np.mean(np.sum(felt[500:, 3:] ** 2, axis=1)))))
        results[strategy] = {'fit': np.mean(fits, axis=0), 'fit_spread': np.ptp(fits, axis=0),
                             'felt_rms': float(np.mean(felt_rms)),
                             'torque_rms': float(np.mean(torque_rms))}
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=3, help='random move scripts')
    parser.add_argument('--move', type=float, default=0.3, help='s per move')
    args = parser.parse_args()
    results = measure(args.seeds, args.move)
    ol = results['open_loop']
    print(f'Fast free-space moves ({args.move:g} s per 12-24 mm / 0.07-0.14 rad move, '
          f'{args.seeds} scripts), firm hand, shipped plant:')
    print('| strategy | ' + ' | '.join(f'{a} [{"kg" if i < 3 else "kg m^2"}]'
                                      for i, a in enumerate(AXES))
          + ' | felt force RMS [N] | felt torque RMS [N m] |')
    print('|---|' + '---:|' * 8)
    for strategy, r in results.items():
        cells = []
        for i in range(6):
            m = r['fit'][i, 0]
            ratio = m / ol['fit'][i, 0]
            cells.append(f'{m:.3f} ({ratio:.0%})' if i < 3 else f'{m * 1e3:.2f}e-3 ({ratio:.0%})')
        print(f'| {strategy} | ' + ' | '.join(cells)
              + f' | {r["felt_rms"]:.2f} ({r["felt_rms"] / ol["felt_rms"]:.0%}) | '
              f'{r["torque_rms"]:.3f} ({r["torque_rms"] / ol["torque_rms"]:.0%}) |')
    print('apparent damping [N s/m, N m s/rad] per axis:')
    for strategy, r in results.items():
        print(f'  {strategy}: ' + ', '.join(f'{a} {r["fit"][i, 1]:.3g}'
                                            for i, a in enumerate(AXES)))
    return 0


def test_transparency_fast_moves():
    """One fast-move script: computed_torque_pi's apparent mass <= 30 % of open loop's along
    every translation and its felt force RMS <= 20 % (issue 11's acceptance)."""
    fits = {}
    felt = {}
    for strategy in ('open_loop', 'computed_torque_pi'):
        pos, vel, acc, f = run(strategy, 7, 0.3)
        fits[strategy] = fit_axes(pos, vel, acc, f)
        felt[strategy] = float(np.sqrt(np.mean(np.sum(f[500:, :3] ** 2, axis=1))))
    ratio = fits['computed_torque_pi'][:, 0] / fits['open_loop'][:, 0]
    assert np.all(ratio[:3] <= 0.3), ratio
    assert felt['computed_torque_pi'] <= 0.2 * felt['open_loop']


if __name__ == '__main__':
    sys.exit(main())
