"""The stability analysis' limits against the simulated device: three points of each plot.

    python benchmarks/validate_stability.py [--delay 0.001]     # workspace environment sourced

For each point the largest stable value is found twice: by :mod:`haptic_model.stability`
(linear, eigenvalues) and by bisection on the MuJoCo device (``haptic_driver.sim_device``:
Coulomb friction and stiction, quantised encoders, current noise, amplifier saturation), driven
by the real controller core. Both see the same plant (nominal by default, ``--plant shipped``
for config/driver.yaml's, ``--plant frictionless`` for that one without friction) and the same
command delay (the harness holds each command for the delay, as a board that applies it at
the next tick). The analysis leaves Coulomb friction out: on the device it damps small
oscillations (its describing function is 4 F_c / (pi A w) per leg), so near a limit the
simulated device can only be the more stable of the two.

* **inertia scale** (the scale map, computed_torque_pi as shipped): hands of the map's family
  (the light grip's mass and proportions) held still at home, a 2 mm / 20 mrad step of the
  intended pose at 0.2 s; unstable = the TCP speed still growing or ringing 2 s later.
* **Z-width** (computed_torque_pi in contact: inertia, viscous and back-EMF compensation off,
  hand released): a
  spring-damper along z at the home TCP rendered from the controller's own pose and twist one
  period late (as virtual_env answers measured_cp), the device kicked down at 50 mm/s.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
from pathlib import Path
import sys

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SETTLE_S = 2.5


def _setup(plant_name: str):
    from haptic_common.paths import package_file
    from haptic_driver.plant import PlantConfig, PlantParameters
    from haptic_driver.sim_device import SimConfig
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.stability import LinearPlant

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    if plant_name == 'nominal':
        config = replace(config, plant=PlantConfig())
    elif plant_name == 'frictionless':  # the shipped plant without its friction
        config = replace(config, plant=config.plant.frictionless())
    params = PlantParameters.from_device(device, config)
    return device, config, LinearPlant.from_parameters(params)


def _sim_hand(hand):
    from haptic_model.user import HandParameters

    if hand.released:
        return None
    return HandParameters(mass=hand.mass, damping=hand.damping, stiffness=hand.stiffness,
                          inertia=hand.inertia, rotational_damping=hand.rotational_damping,
                          rotational_stiffness=hand.rotational_stiffness)


def grows(speeds: np.ndarray, period: float = 1e-3) -> bool:
    """True if the TCP speed (n,) still rings or grows at the end of the run."""
    n = len(speeds)
    late = speeds[n - int(0.5 / period):]
    early = speeds[n - int(1.5 / period):n - int(1.0 / period)]
    late_rms = float(np.sqrt(np.mean(late**2)))
    early_rms = float(np.sqrt(np.mean(early**2)))
    return late_rms > 2e-3 and late_rms > 0.7 * early_rms or not np.isfinite(late_rms)


def simulate(device, config, controller_config, hand, delay_periods: int,
             wall: tuple[float, float] | None = None, seed: int = 1,
             calibration=None) -> np.ndarray:
    """TCP speeds (n,) of one run (with a wall: along its normal); ``wall`` = (K [N/m],
    B [N s/m]) along z at the home TCP."""
    from haptic_control.controller import Controller
    from haptic_driver.sim_device import SimulatedDevice
    from haptic_model.user import IntendedMotion

    hand_params = _sim_hand(hand)
    motion = None
    if hand_params is not None:
        motion = IntendedMotion.from_dict({'intended_motion': {'reference': 'home', 'waypoints': [
            {'time': 0.2, 'position': [0.0, 0.0, 0.0]},
            {'time': 0.25, 'position': [0.002, -0.001, 0.002], 'orientation': [0.02, 0.0, 0.01]},
        ]}}, device.home_tcp_position, device.home_pose[:3, :3])
    sim = SimulatedDevice(device, config, hand=hand_params, motion=motion, seed=seed)
    if wall is not None:
        sim.reset(twist=np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.0]))
    ctrl = Controller(device, controller_config, calibration)
    z0 = device.home_tcp_position[2]
    sample = sim.step(np.zeros(6))
    pending = [np.zeros(6)] * delay_periods
    fe = np.zeros(6)
    speeds = np.empty(int(SETTLE_S * 1000))
    for k in range(len(speeds)):
        ctrl.set_reference(fe, sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        if wall is not None:  # rendered from this cycle's pose, used in the next one
            fe = np.zeros(6)
            fe[2] = -wall[0] * (ctrl.tcp_pose[2] - z0) - wall[1] * ctrl.tcp_twist[2]
        pending.append(ctrl.current_command.copy())
        sample = sim.step(pending.pop(0))
        tw = sample.platform_twist
        if wall is not None:  # the wall's direction (the others are free: a drift is no ringing)
            speeds[k] = abs(float(tw[2]))
        else:
            speeds[k] = float(np.linalg.norm(tw[:3])) + 0.04 * float(np.linalg.norm(tw[3:]))
        if not np.isfinite(speeds[k]) or speeds[k] > 5.0:
            speeds[k:] = np.inf
            break
    return speeds


def bisect(stable, low: float, high: float, steps: int = 7) -> float:
    if not stable(low):
        return low
    if stable(high):
        return high
    for _ in range(steps):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return 0.5 * (low + high)


def validate(delay_s: float = 1e-3, plant_name: str = 'nominal') -> dict:
    from haptic_control.controller import ControllerConfig
    from haptic_model.calibration import DeviceCalibration
    from haptic_model.stability import ControlLaw, LoopModel, LoopTiming, grid_hand, load_hands

    device, config, plant = _setup(plant_name)
    delay_periods = int(round(delay_s / 1e-3))
    # Without plant friction the controller compensates none either (on both sides).
    friction = 0.0 if plant_name == 'frictionless' else None
    law = ControlLaw.shipped(strategy='computed_torque_pi')
    if friction is not None:
        law = replace(law, friction_compensation=friction)
    # The controller's calibration: exact for the nominal plant, as identified on the shipped
    # one (control_node's default), nominal without friction (none is compensated there).
    if plant_name == 'shipped':
        from haptic_common.paths import package_file

        calibration = DeviceCalibration.from_yaml(package_file('haptic_control', 'config',
                                                               'calibration.yaml'))
    else:
        calibration = DeviceCalibration.nominal(device)
    loop = LoopModel(device, plant, LoopTiming(1e-3, delay_s), calibration)
    hands = load_hands()
    light = hands['light']
    base = ControllerConfig(strategy='computed_torque_pi')
    if friction is not None:
        base = replace(base, friction_compensation=friction)
    rows = {'scale': [], 'zwidth': []}
    for k, d in ((500.0, 5.0), (3000.0, 10.0), (10000.0, 30.0)):
        hand = grid_hand(light, k, d)
        predicted = loop.max_stable_scale(hand, law, steps=10)

        def stable(scale, hand=hand):
            cfg = replace(base, inertia_compensation=scale,
                          rotational_inertia_compensation=scale)
            return not grows(simulate(device, config, cfg, hand, delay_periods,
                                      calibration=calibration))

        measured = bisect(stable, 0.2, 1.6)
        rows['scale'].append({'hand_stiffness_n_m': k, 'hand_damping_n_s_m': d,
                              'predicted': predicted, 'simulated': measured})
        print(f'scale limit, hand {k:g} N/m {d:g} N s/m: analysis {predicted:.2f}, '
              f'simulated {measured:.2f}', flush=True)
    released = hands['released']
    contact = law.in_contact()
    for damping in (15.0, 30.0, 90.0):
        predicted = loop.max_wall_stiffness(released, contact, damping, steps=12)

        def stable(log_k, damping=damping):
            # Always in contact (any reference force): the contact law throughout.
            cfg = replace(base, contact_force_threshold=0.0, contact_torque_threshold=0.0)
            return not grows(simulate(device, config, cfg, released, delay_periods,
                                      wall=(10.0**log_k, damping), calibration=calibration))

        measured = 10.0 ** bisect(stable, np.log10(2e3), np.log10(5e5))
        rows['zwidth'].append({'wall_damping_n_s_m': damping, 'predicted_n_m': predicted,
                               'simulated_n_m': measured})
        print(f'Z-width at B = {damping:g} N s/m: analysis {predicted * 1e-3:.1f} N/mm, '
              f'simulated {measured * 1e-3:.1f} N/mm', flush=True)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--delay', type=float, default=1e-3, help='command delay [s]')
    parser.add_argument('--plant', choices=('nominal', 'shipped', 'frictionless'),
                        default='nominal')
    parser.add_argument('--out', type=Path, default=None, help='write the rows as JSON')
    args = parser.parse_args()
    rows = validate(args.delay, args.plant)
    worst = max(abs(r['simulated'] / r['predicted'] - 1) for r in rows['scale'])
    worst = max(worst, *(abs(r['simulated_n_m'] / r['predicted_n_m'] - 1)
                         for r in rows['zwidth']))
    print(f'largest disagreement {worst:.0%}')
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
