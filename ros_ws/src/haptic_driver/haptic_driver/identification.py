"""Identification on the simulated device from what a device measures: ``make identify``.

    python -m haptic_driver.identification [--out results/identification]
        [--sim-config driver.yaml]
        [--write-calibration ros_ws/src/haptic_control/config/calibration.yaml]

Two experiments, both using only what a real device has -- the set-points it commands, the
encoder positions and the measured motor currents -- and never the simulator's state:

1. **The device's own identification**, the hand absent
   (:mod:`haptic_driver.device_identification`): current-sensor zeros, amplifier static
   gains and back-EMF losses, Kt/r per leg (with a calibration mass at the TCP), friction per
   leg and direction, moving mass and static load. Its result is the controller's
   calibration (``calibration.yaml``; ``--write-calibration`` also writes it where
   control_node's ``calibration_file`` default reads it).
2. **The paper's hand identification (section 3)**: the simulated hand holds the tool at home
   (Factive = 0); on top of gravity compensation the actuators get a reference of varying
   frequency and amplitude along +x (``haptic_model.identify_user.excitation_current``). The
   force along x is what the measured currents make through the *calibrated* Kt/r and the
   Jacobian of the encoders' forward kinematics, the TCP velocity is differenced from that
   forward kinematics; ``haptic_model.identify_user`` fits M x_dd + d x_d + k x + c +
   Fc tanh(x_d / v_c) = F with the device's nominal mass along x subtracted (the Coulomb term
   takes the device's own friction, which a linear fit would count as hand damping).

Both are compared with the simulated plant's true values in the JSON files (the truth is read
after the identification, for the report only). Figures: ``device_friction.png`` (force vs
speed per leg, identified and true), ``hand_fit.png``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import json
from pathlib import Path
import sys
import time

import numpy as np

from haptic_common.paths import package_file
from haptic_model import DeviceModel, cartesian_terms, default_config_path
from haptic_model.calibration import DeviceCalibration
from haptic_model.dynamics import inverse_dynamics
from haptic_model.identify_user import UserModelFit, excitation_current, fit_user_model
from haptic_model.kinematics import jacobian, leg_forces_for_wrench, solve_forward_kinematics
from haptic_model.user import HandParameters

PERIOD_S = 1e-3
# The excitation spans 0.5-40 Hz; the encoder velocity (0.01 m/s steps) is low-passed above it.
LOWPASS_HZ = 80.0
# Width of the Coulomb term's tanh in the hand fit [m/s]. The stiff, damped hand keeps the TCP
# slow (3.4 mm/s RMS in the 20 N record), so the tanh must be much narrower than that to act
# like friction: with 0.5 mm/s the device's Coulomb force along x comes out at 1.1 N (the plant's
# is ~1.15 N) and the damping within 0.1 %; with 3 mm/s the term starts to take over damping
# (-21 %), without it the friction counts as damping (+22 %).
COULOMB_VELOCITY_M_S = 0.0005


@dataclass(frozen=True)
class IdentificationRecord:
    """What the hand experiment measured, sampled at 1 kHz."""

    time_s: np.ndarray
    force_n: np.ndarray  # force along +x at the TCP from the measured currents (calibrated)
    commanded_force_n: np.ndarray  # the excitation the controller asked for
    velocity_m_s: np.ndarray  # TCP x velocity from the encoders' forward kinematics
    device_mass_kg: float  # effective mass of the mechanism along x at the TCP (nominal)
    hand: HandParameters


def device_mass_along_x(device: DeviceModel) -> float:
    """Mechanism mass [kg] felt when the TCP translates along x at home (no rotation)."""
    return float(cartesian_terms(device, device.home_pose, np.zeros(6)).inertia[0, 0])


def _tcp_force_x(device: DeviceModel, pose: np.ndarray, leg_forces: np.ndarray) -> float:
    """x force of the actuators' wrench (the force is the same at the TCP and the origin)."""
    return float(jacobian(device, pose)[:, 0] @ leg_forces)


def run_experiment(
    device: DeviceModel,
    hand: HandParameters,
    duration_s: float = 10.0,
    amplitude_n: float = 20.0,
    seed: int = 0,
    sim_config=None,
    calibration: DeviceCalibration | None = None,
) -> IdentificationRecord:
    """Drive the simulated device with the excitation; record measured force and velocity.

    ``sim_config`` (default: the shipped driver.yaml) is the plant, ``calibration`` (default:
    device.yaml's nominal values) what the experiment knows of its actuators.
    """
    from haptic_driver.sim_device import SimConfig, SimulatedDevice

    if sim_config is None:
        sim_config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    cal = DeviceCalibration.nominal(device) if calibration is None else calibration
    sim = SimulatedDevice(device, replace(sim_config, seed=seed), hand=hand, motion=None,
                          seed=seed)
    per_newton = 1.0 / (cal.force_constant * cal.current_gain)
    offset = device.tcp_offset
    n = int(round(duration_s / PERIOD_S))
    times = np.arange(n) * PERIOD_S
    forces = excitation_current(times, amplitude=amplitude_n, duration=duration_s)
    measured = np.zeros(n)
    velocity = np.zeros(n)
    pose = device.home_pose.copy()
    previous_x = None
    for k in range(n):
        # A force along x at the TCP is that force at the platform origin plus a torque
        # (tcp_offset rotated) x f about it; gravity of the nominal model at the measured pose.
        lever = pose[:3, :3] @ offset
        wrench = np.zeros(6)
        wrench[0] = forces[k]
        wrench[3:] = np.cross(lever, wrench[:3])
        gravity = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6))
        legs_force = gravity + leg_forces_for_wrench(device, pose, wrench)
        sample = sim.step(legs_force * per_newton, PERIOD_S)
        # Measured: the actuator force from the currents through the calibration.
        actuator = cal.force_constant * (sample.currents_a - cal.current_offset)
        measured[k] = _tcp_force_x(device, pose, actuator)
        pose = solve_forward_kinematics(device, sample.positions_m, guess=pose).pose
        tcp_x = float(pose[0, :3] @ offset + pose[0, 3])
        velocity[k] = 0.0 if previous_x is None else (tcp_x - previous_x) / PERIOD_S
        previous_x = tcp_x
    # The force of period k acts over [t_k, t_k+1]; the velocity is known at its end.
    return IdentificationRecord(times + PERIOD_S, measured, forces, velocity,
                                device_mass_along_x(device), hand)


def write_csv(record: IdentificationRecord, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.c_[record.time_s, record.force_n, record.velocity_m_s, record.commanded_force_n]
    np.savetxt(path, data, delimiter=',', header='time,force,velocity,commanded_force',
               comments='', fmt='%.9g')


def fit_hand(record: IdentificationRecord, coulomb: bool = True) -> UserModelFit:
    """The paper's fit on the measured record (with the Coulomb term unless told not to)."""
    return fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                          device_mass=record.device_mass_kg, lowpass_hz=LOWPASS_HZ,
                          coulomb_velocity=COULOMB_VELOCITY_M_S if coulomb else 0.0)


def compare(fit: UserModelFit, hand: HandParameters) -> dict[str, dict[str, float | bool]]:
    """Fitted vs true hand parameters, with the fitter's identifiability verdicts."""
    truth = {'mass': hand.mass, 'damping': hand.damping, 'stiffness': hand.stiffness}
    fitted = {'mass': fit.mass, 'damping': fit.damping, 'stiffness': fit.stiffness}
    return {
        name: {
            'true': truth[name],
            'fitted': fitted[name],
            'relative_error': abs(fitted[name] - truth[name]) / truth[name],
            'identifiable': bool(fit.identifiable[name]),
        }
        for name in truth
    }


def compare_device(result, truth: dict) -> dict[str, dict[str, list[float] | float]]:
    """Identified vs true per-leg values, with the relative (offset: absolute) errors."""
    cal = result.calibration
    rows = {name: getattr(cal, name) for name in (
        'force_constant', 'current_gain', 'current_offset', 'back_emf_damping', 'coulomb_up',
        'coulomb_down', 'viscous_up', 'viscous_down')}
    rows['moving_mass'] = result.moving_mass_kg
    rows['static_load'] = result.static_load_n
    out: dict[str, dict[str, list[float] | float]] = {}
    for name, identified in rows.items():
        true = np.asarray(truth[name], dtype=float)
        entry: dict[str, list[float] | float] = {'identified': identified.tolist(),
                                                  'true': true.tolist()}
        if name == 'current_offset':
            entry['abs_error_max'] = float(np.max(np.abs(identified - true)))
        else:
            error = identified / true - 1.0
            entry['relative_error'] = error.tolist()
            entry['relative_error_max'] = float(np.max(np.abs(error)))
        out[name] = entry
    return out


def _plot_friction(result, truth: dict, records, path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from haptic_driver.device_identification import PLATEAU, _kinematics

    cal = result.calibration
    fig, axes = plt.subplots(2, 3, figsize=(11, 6), sharex=True, sharey=True)
    speeds = np.linspace(-0.09, 0.09, 181)
    for leg, ax in enumerate(axes.ravel()):
        for record, colour in ((records[0], 'tab:blue'), (records[2], 'tab:orange')):
            v, _ = _kinematics(record, 30.0)
            force = cal.force_constant[leg] * (record.currents_a[:, leg]
                                               - cal.current_offset[leg])
            plateau = record.reference.kind == PLATEAU
            ax.plot(v[plateau, leg] * 1e3,
                    force[plateau] - record.gravity_sign * result.static_load_n[leg], '.',
                    ms=1, color=colour, alpha=0.3,
                    label=f'{record.name}: measured - static load')
        for values, style, label in (((cal.coulomb_up, cal.coulomb_down, cal.viscous_up,
                                       cal.viscous_down), 'k-', 'identified'),
                                     ((truth['coulomb_up'], truth['coulomb_down'],
                                       truth['viscous_up'], truth['viscous_down']), 'r--',
                                      'plant (true)')):
            up, down, b_up, b_down = (np.asarray(x)[leg] for x in values)
            model = np.where(speeds > 0, up + b_up * speeds, -down + b_down * speeds)
            ax.plot(speeds[speeds > 0] * 1e3, model[speeds > 0], style, label=label)
            ax.plot(speeds[speeds < 0] * 1e3, model[speeds < 0], style)
        ax.set_title(f'leg_{leg + 1}')
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel('leg speed [mm/s]')
    for ax in axes[:, 0]:
        ax.set_ylabel('friction force [N]')
    axes[0, 0].legend(fontsize=7, markerscale=8)
    fig.suptitle('Device identification: friction per leg and direction (constant-speed '
                 'plateaus)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_hand(record: IdentificationRecord, fit: UserModelFit, path: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    window = record.time_s < min(2.0, record.time_s[-1])
    top.plot(record.time_s[window], record.commanded_force_n[window], label='commanded')
    top.plot(record.time_s[window], record.force_n[window], label='from measured currents',
             alpha=0.8)
    top.set_ylabel('force along x [N]')
    top.legend(fontsize=8)
    top.grid(True, alpha=0.3)
    bottom.plot(record.time_s[window], record.velocity_m_s[window] * 1e3, lw=0.6)
    bottom.set(xlabel='time [s]', ylabel='TCP velocity x [mm/s]')
    bottom.grid(True, alpha=0.3)
    fig.suptitle(f'Hand identification: k = {fit.stiffness:.0f} N/m, d = {fit.damping:.0f} '
                 f'N s/m, Coulomb {fit.coulomb_force:.2f} N (first 2 s)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _json_ready(obj):
    if isinstance(obj, dict):
        return {k: _json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def main(argv: list[str] | None = None) -> int:
    from haptic_driver.device_identification import (
        IdentificationSettings,
        identify,
        plant_truth,
        run_procedure,
    )
    from haptic_driver.sim_device import SimConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('results/identification'))
    parser.add_argument('--sim-config', type=Path, default=None,
                        help='driver.yaml of the simulated device (default: the shipped one)')
    parser.add_argument('--duration', type=float, default=10.0,
                        help='hand record length [s]')
    parser.add_argument('--amplitude', type=float, default=20.0, help='peak force [N]')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--write-calibration', type=Path, default=None, metavar='PATH',
                        help='also write the identified calibration here (e.g. '
                        'ros_ws/src/haptic_control/config/calibration.yaml, the control '
                        'node default)')
    parser.add_argument('--skip-hand', action='store_true', help='device identification only')
    parser.add_argument('--no-plots', action='store_true')
    args = parser.parse_args(argv)
    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    sim_path = args.sim_config or package_file('haptic_driver', 'config', 'driver.yaml')
    sim_config = SimConfig.from_yaml(sim_path)
    args.out.mkdir(parents=True, exist_ok=True)

    settings = IdentificationSettings()
    start = time.monotonic()
    records = run_procedure(device, sim_config, settings, seed=args.seed)
    result = identify(records, device, settings)
    elapsed = time.monotonic() - start
    truth = plant_truth(device, sim_config)  # for the comparison only
    device_name = ('the default simulated device (config/driver.yaml)'
                   if args.sim_config is None else f'the simulated device {args.sim_config}')
    header = (f'Calibration of {device_name}, identified by\n'
              'python -m haptic_driver.identification (haptic_driver.device_identification)\n'
              'from set-points, encoder positions and measured currents only: per leg, SI.\n'
              'Results against the plant: results/identification/device_identification.json')
    cal_path = args.out / 'calibration.yaml'
    result.calibration.to_yaml(cal_path, header=header)
    if args.write_calibration is not None:
        result.calibration.to_yaml(args.write_calibration, header=header)
    device_report = {
        'sim_config': str(sim_path),
        'calibration': str(cal_path),
        'device_time_s': sum(r.setpoints_a.shape[0] for r in records) * PERIOD_S,
        'wall_time_s': elapsed,
        'comparison': compare_device(result, truth),
        'total_moving_mass_kg': {'identified': result.total_moving_mass_kg,
                                 'true': truth['total_moving_mass']},
        'weight_mass_kg': {'identified': result.weight_mass_kg(device.gravity),
                           'true': truth['weight_mass']},
        'reflected_inertia_kg': {'identified': result.reflected_inertia_kg(device.gravity),
                                 'true': truth['reflected_inertia'],
                                 'nominal': device.reflected_inertia},
        'friction_fit_rms_n': result.fit_rms_n,
        'samples': result.samples,
        'nominal': {
            'force_constant': device.motor.force_constant,
            'current_gain': float(DeviceCalibration.nominal(device).current_gain[0]),
            'coulomb': device.friction.coulomb, 'viscous': device.friction.viscous,
        },
    }
    (args.out / 'device_identification.json').write_text(
        json.dumps(_json_ready(device_report), indent=2))
    summary = {name: entry.get('relative_error_max', entry.get('abs_error_max'))
               for name, entry in device_report['comparison'].items()}
    print(json.dumps({'device_identification_worst_error': summary}, indent=2))
    if not args.no_plots:
        _plot_friction(result, truth, records, args.out / 'device_friction.png')
    if args.skip_hand:
        return 0

    hand = HandParameters.from_yaml(default_config_path('user.yaml'))
    record = run_experiment(device, hand, args.duration, args.amplitude, args.seed,
                            sim_config=sim_config, calibration=result.calibration)
    csv_path = args.out / 'identification.csv'
    write_csv(record, csv_path)
    fit = fit_hand(record)
    linear = fit_hand(record, coulomb=False)
    from haptic_driver.plant import PlantParameters

    plant = PlantParameters.from_device(device, sim_config)
    # The device's Coulomb friction along x at home, for comparison: legs move with
    # J[:, 0] v, each one's friction projects back with the same row.
    coulomb_x = float(np.sum(np.abs(jacobian(plant.device, device.home_pose)[:, 0])
                             * plant.coulomb_symmetric))
    hand_report = {
        'csv': str(csv_path),
        'device_mass_kg': record.device_mass_kg,
        'comparison': compare(fit, hand),
        'coulomb_force_n': {'fitted': fit.coulomb_force, 'true_device_along_x': coulomb_x},
        'r_squared': fit.r_squared,
        'total_mass_kg': fit.total_mass,
        'without_coulomb_term': compare(linear, hand),
    }
    (args.out / 'identification.json').write_text(json.dumps(hand_report, indent=2))
    print(json.dumps(hand_report, indent=2))
    if not args.no_plots:
        _plot_hand(record, fit, args.out / 'hand_fit.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
