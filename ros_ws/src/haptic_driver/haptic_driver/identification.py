"""The paper's user-model identification experiment (section 3), run on the simulated device.

    python -m haptic_driver.identification [--out results/identification] [--amplitude N]

The simulated hand holds the tool firmly at the home pose with no intentional force
(Factive = 0). On top of gravity compensation the actuators get a reference current of varying
frequency and amplitude (``haptic_model.identify_user.excitation_current``) that pushes the
tool along +x; the TCP velocity is recorded at 1 kHz the way a real device sees it (forward
kinematics of the quantised encoders, differenced). The force the device applies comes from
the set-points through the force constant, the amplifier's static gain and the Jacobian. The
record is written as ``time,force,velocity`` CSV and fitted with
``haptic_model.identify_user`` (M x_dd + d x_d + k x = F), with the device's effective mass
along x subtracted: the result is compared with the hand parameters the simulator used.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import json
from pathlib import Path
import sys

import numpy as np

from haptic_model import DeviceModel, cartesian_terms, default_config_path
from haptic_model.dynamics import inverse_dynamics
from haptic_model.identify_user import UserModelFit, excitation_current, fit_user_model
from haptic_model.kinematics import leg_forces_for_wrench, solve_forward_kinematics
from haptic_model.user import HandParameters

PERIOD_S = 1e-3
# The excitation spans 0.5-40 Hz; the encoder velocity (0.01 m/s steps) is low-passed above it.
LOWPASS_HZ = 80.0


@dataclass(frozen=True)
class IdentificationRecord:
    """What the experiment measured, sampled at 1 kHz."""

    time_s: np.ndarray
    force_n: np.ndarray  # force the device applies along +x at the TCP
    velocity_m_s: np.ndarray  # TCP x velocity from the encoders
    device_mass_kg: float  # effective mass of the mechanism along x at the TCP (home pose)
    hand: HandParameters


def device_mass_along_x(device: DeviceModel) -> float:
    """Mechanism mass [kg] felt when the TCP translates along x at home (no rotation)."""
    return float(cartesian_terms(device, device.home_pose, np.zeros(6)).inertia[0, 0])


def run_experiment(
    device: DeviceModel,
    hand: HandParameters,
    duration_s: float = 10.0,
    amplitude_n: float = 20.0,
    seed: int = 0,
) -> IdentificationRecord:
    """Drive the simulated device with the excitation and record force and velocity."""
    from haptic_driver.sim_device import SimConfig, SimulatedDevice

    sim = SimulatedDevice(device, SimConfig(seed=seed), hand=hand, motion=None, seed=seed)
    gain = sim.plant.static_current_gain
    force_constant = device.motor.force_constant
    offset = device.tcp_offset
    n = int(round(duration_s / PERIOD_S))
    times = np.arange(n) * PERIOD_S
    forces = excitation_current(times, amplitude=amplitude_n, duration=duration_s)
    velocity = np.zeros(n)
    pose = device.home_pose.copy()
    previous_x = None
    gravity = inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6))
    for k in range(n):
        # A force along x at the TCP is that force at the platform origin plus a torque
        # (tcp_offset rotated) x f about it.
        lever = pose[:3, :3] @ offset
        wrench = np.zeros(6)
        wrench[0] = forces[k]
        wrench[3:] = np.cross(lever, wrench[:3])
        legs_force = gravity + leg_forces_for_wrench(device, pose, wrench)
        sample = sim.step(legs_force / (force_constant * gain), PERIOD_S)
        pose = solve_forward_kinematics(device, sample.positions_m, guess=pose).pose
        tcp_x = float(pose[0, :3] @ offset + pose[0, 3])
        velocity[k] = 0.0 if previous_x is None else (tcp_x - previous_x) / PERIOD_S
        previous_x = tcp_x
    # The force of period k acts over [t_k, t_k+1]; the velocity is known at its end.
    return IdentificationRecord(times + PERIOD_S, forces, velocity, device_mass_along_x(device),
                                hand)


def write_csv(record: IdentificationRecord, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = np.c_[record.time_s, record.force_n, record.velocity_m_s]
    np.savetxt(path, data, delimiter=',', header='time,force,velocity', comments='',
               fmt='%.9g')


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('results/identification'))
    parser.add_argument('--duration', type=float, default=10.0, help='record length [s]')
    parser.add_argument('--amplitude', type=float, default=20.0, help='peak force [N]')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    hand = HandParameters.from_yaml(default_config_path('user.yaml'))
    record = run_experiment(device, hand, args.duration, args.amplitude, args.seed)
    csv_path = args.out / 'identification.csv'
    write_csv(record, csv_path)
    fit = fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                         device_mass=record.device_mass_kg, lowpass_hz=LOWPASS_HZ)
    result = {
        'csv': str(csv_path),
        'device_mass_kg': record.device_mass_kg,
        'comparison': compare(fit, hand),
        'r_squared': fit.r_squared,
        'total_mass_kg': fit.total_mass,
    }
    (args.out / 'identification.json').write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
