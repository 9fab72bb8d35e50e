"""The stability analysis' limits against the simulated device: three points of each plot.

    python -m haptic_bringup.stability_validation [--plant nominal] [--delay 0.001] [--out f]

For each point the largest stable value is found twice: by :mod:`haptic_model.stability`
(linear, eigenvalues) and by bisection on the MuJoCo device (``haptic_driver.sim_device``:
Coulomb friction and stiction, quantised encoders, current noise, amplifier saturation), driven
in-process by the real controller core (``haptic_control.controller``). Both see the same
plant (``nominal``: PlantConfig's defaults; ``shipped``: haptic_driver's config/driver.yaml;
``frictionless``: that one without mechanical friction) and the same command delay (the
harness holds each command for the delay, as a board that applies it at the next tick). The
analysis leaves Coulomb friction out: on the device it damps small oscillations (its
describing function is 4 F_c / (pi A w) per leg), so near a limit the simulated device can
only be the more stable of the two.

* **inertia scale** (the scale map; computed_torque_pi as control_node ships it, every TCP
  direction scaled together): hands of the map's family (the light grip's mass and
  proportions, :func:`haptic_model.stability.grid_hand`) hold the tool at home and step the
  intended pose by 2 mm / 20 mrad at 0.2 s; unstable = the TCP speed still ringing or growing
  2 s later (:func:`grows`).
* **Z-width** (computed_torque_pi in contact: inertia, viscous and back-EMF compensation off,
  hand released): a spring-damper along z at the home TCP rendered from the controller's own
  pose and twist one period late (as virtual_env answers measured_cp), the device kicked
  down at 50 mm/s. Two predictions: the linear analysis as the design uses it (no Coulomb
  friction: the limit for an oscillation of any size), and the same with the plant's Coulomb
  friction linearised by its describing function at the kick's leg speeds
  (:func:`haptic_model.stability.coulomb_equivalent_damping`, less the fraction the
  controller's contact Coulomb feed-forward cancels): the oscillation this test starts. Both
  come from the plant's parameters and the test's kick, nothing from the simulated result.

:class:`Validation` checks single points (the package's test runs the simulated device just
inside and just outside each predicted limit); :func:`validate` bisects for the README table.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
import json
from pathlib import Path
import sys
from typing import Any

import numpy as np

PLANTS = ('nominal', 'shipped', 'frictionless')
SETTLE_S = 2.5  # s of device time per run
PERIOD_S = 1e-3
# The three points of each plot: hands (stiffness [N/m], damping [N s/m]) of the scale map and
# wall dampings [N s/m] of the Z-width.
SCALE_HANDS = ((500.0, 5.0), (3000.0, 10.0), (10000.0, 30.0))
WALL_DAMPINGS = (15.0, 30.0, 90.0)
KICK_TWIST = (0.0, 0.0, -0.05, 0.0, 0.0, 0.0)  # m/s, rad/s: onto the wall
ROTATION_LENGTH_M = 0.04  # a rotation counts as the speed of a point 40 mm away


RUNAWAY_SPEED = 0.5  # m/s: ten times what the nudge or the kick causes, far beyond a move


def grows(speeds: np.ndarray, period: float = PERIOD_S) -> bool:
    """True if the TCP speed (n,) [m/s] ran away or still rings or grows at the end of the
    run: it exceeded RUNAWAY_SPEED (a loop that saturates the amplifiers may then settle into a
    large limit cycle whose envelope wanders), or the RMS of its last 0.5 s is above 2 mm/s and
    above 0.7 of the RMS 1-1.5 s before the end."""
    if not np.all(np.isfinite(speeds)) or float(np.max(speeds)) > RUNAWAY_SPEED:
        return True
    n = len(speeds)
    late = speeds[n - int(0.5 / period):]
    early = speeds[n - int(1.5 / period):n - int(1.0 / period)]
    late_rms = float(np.sqrt(np.mean(late**2)))
    early_rms = float(np.sqrt(np.mean(early**2)))
    return late_rms > 2e-3 and late_rms > 0.7 * early_rms


def bisect(stable, low: float, high: float, steps: int = 7) -> float:
    """The boundary of ``stable`` in [low, high] (low if unstable there, high if stable)."""
    if not stable(low):
        return low
    if stable(high):
        return high
    for _ in range(steps):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if stable(mid) else (low, mid)
    return 0.5 * (low + high)


def _sim_hand(hand):
    from haptic_model.user import HandParameters

    if hand.released:
        return None
    return HandParameters(mass=hand.mass, damping=hand.damping, stiffness=hand.stiffness,
                          inertia=hand.inertia, rotational_damping=hand.rotational_damping,
                          rotational_stiffness=hand.rotational_stiffness)


@dataclass(frozen=True)
class Validation:
    """One plant and command delay, seen by the analysis and by the simulated device."""

    plant_name: str
    delay_periods: int
    device: Any  # haptic_model.DeviceModel
    sim_config: Any  # haptic_driver.sim_device.SimConfig
    loop: Any  # haptic_model.stability.LoopModel (the same plant, the controller's calibration)
    law: Any  # haptic_model.stability.ControlLaw: computed_torque_pi as shipped
    controller: Any  # haptic_control.controller.ControllerConfig: the same law
    calibration: Any  # haptic_model.calibration.DeviceCalibration
    coulomb: Any = None  # (6,) N, the plant's symmetric Coulomb friction per leg
    seed: int = 1

    @classmethod
    def build(cls, plant_name: str = 'nominal', delay_s: float = PERIOD_S) -> Validation:
        from haptic_common.paths import package_file
        from haptic_control.controller import ControllerConfig
        from haptic_driver.plant import PlantConfig, PlantParameters
        from haptic_driver.sim_device import SimConfig
        from haptic_model import DeviceModel, default_config_path
        from haptic_model.calibration import DeviceCalibration
        from haptic_model.stability import ControlLaw, LinearPlant, LoopModel, LoopTiming

        if plant_name not in PLANTS:
            raise ValueError(f'plant must be one of {PLANTS}, got {plant_name!r}')
        delay_periods = int(round(delay_s / PERIOD_S))
        if delay_periods < 0 or abs(delay_periods * PERIOD_S - delay_s) > 1e-9:
            raise ValueError(f'delay must be a whole number of {PERIOD_S} s periods, '
                             f'got {delay_s!r}')
        device = DeviceModel.from_yaml(default_config_path('device.yaml'))
        config = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
        if plant_name == 'nominal':
            config = replace(config, plant=PlantConfig())
        elif plant_name == 'frictionless':
            config = replace(config, plant=config.plant.frictionless())
        plant = LinearPlant.from_parameters(PlantParameters.from_device(device, config))
        law = ControlLaw.shipped(strategy='computed_torque_pi')
        controller = ControllerConfig(strategy='computed_torque_pi')
        if plant_name == 'frictionless':  # nothing to compensate, on both sides
            law = replace(law, friction_compensation=0.0)
            controller = replace(controller, friction_compensation=0.0)
        # The controller's calibration: as identified on the shipped plant (control_node's
        # default), exact for the nominal one, nominal without friction.
        if plant_name == 'shipped':
            calibration = DeviceCalibration.from_yaml(
                package_file('haptic_control', 'config', 'calibration.yaml'))
        else:
            calibration = DeviceCalibration.nominal(device)
        loop = LoopModel(device, plant, LoopTiming(PERIOD_S, delay_s), calibration)
        coulomb = PlantParameters.from_device(device, config).coulomb_symmetric
        return cls(plant_name, delay_periods, device, config, loop, law, controller,
                   calibration, np.asarray(coulomb, dtype=float))

    # -- the analysis ---------------------------------------------------------------------

    @staticmethod
    def hand(stiffness: float, damping: float):
        """A hand of the scale map's family (the light grip's mass and proportions)."""
        from haptic_model.stability import grid_hand, load_hands

        return grid_hand(load_hands()['light'], stiffness, damping)

    def predicted_scale(self, hand) -> float:
        return self.loop.max_stable_scale(hand, self.law, steps=10)

    def predicted_wall_stiffness(self, damping: float, coulomb: bool = False) -> float:
        """The analysis' largest stable wall stiffness [N/m]; ``coulomb``: with the plant's
        Coulomb friction as its describing function at the kick's leg speeds
        (:meth:`kick_loop`)."""
        from haptic_model.stability import LinearHand

        loop = self.kick_loop() if coulomb else self.loop
        return loop.max_wall_stiffness(LinearHand('released'), self.law.in_contact(),
                                       damping, steps=12)

    def kick_loop(self):
        """The analysis' loop with the plant's Coulomb friction linearised at the leg speeds
        of the wall test's kick (KICK_TWIST: the oscillation starts at that speed), less the
        fraction the controller cancels in contact (its play-operator Coulomb feed-forward,
        ``friction_compensation`` of the calibrated level; none with the speed law, which
        gives nothing at the small speeds of a push)."""
        from haptic_model.kinematics import jacobian
        from haptic_model.stability import LoopModel

        if self.coulomb is None or not np.any(self.coulomb > 0.0):
            return self.loop
        dev = self.loop.plant.device
        leg_speeds = np.abs(jacobian(dev, dev.home_pose) @ np.asarray(KICK_TWIST))
        leg_speeds = np.maximum(leg_speeds, 1e-3)  # a leg the kick leaves still: ~1 mm/s
        compensated = (self.controller.friction_compensation
                       if self.controller.contact_friction_memory else 0.0)
        plant = self.loop.plant.with_coulomb(self.coulomb, leg_speeds, min(compensated, 1.0))
        return LoopModel(self.loop.model, plant, self.loop.timing, self.calibration)

    # -- the simulated device -------------------------------------------------------------

    def simulate(self, controller, hand, wall: tuple[float, float] | None = None
                 ) -> np.ndarray:
        """TCP speeds (n,) [m/s] of one run (with a wall: along its normal, the other
        directions are free and a drift there is no ringing); ``wall`` = (K [N/m], B [N s/m])
        along z at the home TCP."""
        from haptic_control.controller import Controller
        from haptic_driver.sim_device import SimulatedDevice
        from haptic_model.user import IntendedMotion

        device = self.device
        hand_params = _sim_hand(hand)
        motion = None
        if hand_params is not None:
            motion = IntendedMotion.from_dict({'intended_motion': {
                'reference': 'home', 'waypoints': [
                    {'time': 0.2, 'position': [0.0, 0.0, 0.0]},
                    {'time': 0.25, 'position': [0.002, -0.001, 0.002],
                     'orientation': [0.02, 0.0, 0.01]},
                ]}}, device.home_tcp_position, device.home_pose[:3, :3])
        sim = SimulatedDevice(device, self.sim_config, hand=hand_params, motion=motion,
                              seed=self.seed)
        if wall is not None:
            sim.reset(twist=np.array(KICK_TWIST))
        ctrl = Controller(device, controller, self.calibration)
        z0 = device.home_tcp_position[2]
        sample = sim.step(np.zeros(6))
        pending = [np.zeros(6)] * self.delay_periods
        fe = np.zeros(6)
        speeds = np.empty(int(SETTLE_S / PERIOD_S))
        for k in range(len(speeds)):
            ctrl.set_reference(fe, sample.time_s)
            ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
            if wall is not None:  # rendered from this cycle's pose, used in the next one
                fe = np.zeros(6)
                fe[2] = -wall[0] * (ctrl.tcp_pose[2] - z0) - wall[1] * ctrl.tcp_twist[2]
            pending.append(ctrl.current_command.copy())
            sample = sim.step(pending.pop(0))
            tw = sample.platform_twist
            if wall is not None:
                speeds[k] = abs(float(tw[2]))
            else:
                speeds[k] = (float(np.linalg.norm(tw[:3]))
                             + ROTATION_LENGTH_M * float(np.linalg.norm(tw[3:])))
            if not np.isfinite(speeds[k]) or speeds[k] > 10.0 * RUNAWAY_SPEED:
                speeds[k:] = np.inf  # no need to simulate further
                break
        return speeds

    def stable_at_scale(self, hand, scale: float) -> bool:
        """Does the simulated device come to rest with this hand and inertia scale (every
        TCP direction)?"""
        cfg = replace(self.controller, inertia_compensation=scale,
                      rotational_inertia_compensation=scale)
        return not grows(self.simulate(cfg, hand))

    def stable_on_wall(self, stiffness: float, damping: float) -> bool:
        """Does the released device kicked onto the wall (K [N/m], B [N s/m]) come to rest?
        The controller is in contact throughout (any reference force counts)."""
        from haptic_model.stability import LinearHand

        cfg = replace(self.controller, contact_force_threshold=0.0,
                      contact_torque_threshold=0.0)
        return not grows(self.simulate(cfg, LinearHand('released'), wall=(stiffness, damping)))


def validate(plant_name: str = 'nominal', delay_s: float = PERIOD_S, log=print) -> dict:
    """Predicted and simulated limits at the three points of each plot (bisection)."""
    v = Validation.build(plant_name, delay_s)
    rows: dict[str, list] = {'scale': [], 'zwidth': []}
    for k, d in SCALE_HANDS:
        hand = v.hand(k, d)
        predicted = v.predicted_scale(hand)
        measured = bisect(lambda s, hand=hand: v.stable_at_scale(hand, s), 0.2, 1.6)
        rows['scale'].append({'hand_stiffness_n_m': k, 'hand_damping_n_s_m': d,
                              'predicted': predicted, 'simulated': measured})
        log(f'scale limit, hand {k:g} N/m {d:g} N s/m: analysis {predicted:.2f}, '
            f'simulated {measured:.2f}')
    for damping in WALL_DAMPINGS:
        linear = v.predicted_wall_stiffness(damping)
        predicted = v.predicted_wall_stiffness(damping, coulomb=True)
        measured = 10.0 ** bisect(lambda log_k, b=damping: v.stable_on_wall(10.0**log_k, b),
                                  np.log10(2e3), np.log10(5e5))
        rows['zwidth'].append({'wall_damping_n_s_m': damping, 'predicted_n_m': predicted,
                               'predicted_without_coulomb_n_m': linear,
                               'simulated_n_m': measured})
        log(f'Z-width at B = {damping:g} N s/m: analysis {predicted * 1e-3:.1f} N/mm '
            f'(without Coulomb friction {linear * 1e-3:.1f}), simulated {measured * 1e-3:.1f} '
            'N/mm')
    return rows


def largest_disagreement(rows: dict) -> float:
    """max |simulated / predicted - 1| over the points."""
    ratios = [r['simulated'] / r['predicted'] for r in rows['scale']]
    ratios += [r['simulated_n_m'] / r['predicted_n_m'] for r in rows['zwidth']]
    return max(abs(x - 1.0) for x in ratios)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--delay', type=float, default=PERIOD_S,
                        help='command delay [s], a whole number of periods')
    parser.add_argument('--plant', choices=PLANTS, default='nominal')
    parser.add_argument('--out', type=Path, default=None, help='write the rows as JSON')
    args = parser.parse_args(argv)
    rows = validate(args.plant, args.delay, log=lambda s: print(s, flush=True))
    print(f'largest disagreement {largest_disagreement(rows):.0%}')
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
