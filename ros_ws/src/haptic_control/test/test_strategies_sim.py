"""The three strategies in closed loop with the simulated plant (haptic_driver.SimulatedDevice).

No ROS: the controller core drives the MuJoCo device with motors, amplifiers, friction,
quantised encoders, noisy currents and the scripted hand, one period at a time.
"""

import numpy as np
import pytest

from haptic_control.controller import Controller, ControllerConfig

sim_device = pytest.importorskip('haptic_driver.sim_device')
user = pytest.importorskip('haptic_model.user')

FREE_MOTION = {'intended_motion': {'reference': 'home', 'waypoints': [
    {'time': 0.3, 'position': [0.0, 0.0, 0.0]},
    {'time': 0.7, 'position': [0.015, 0.0, 0.010]},
    {'time': 1.1, 'position': [-0.010, 0.010, -0.010]},
    {'time': 1.5, 'position': [0.0, 0.0, 0.0]},
]}}


def closed_loop(device, strategy, fe, script=None, duration=1.5, schedule=None):
    motion = user.IntendedMotion.from_dict(script, device.home_tcp_position,
                                           device.home_pose[:3, :3])
    sim = sim_device.SimulatedDevice(device, hand=user.HandParameters(), motion=motion, seed=1)
    ctrl = Controller(device, ControllerConfig(strategy=strategy))
    sample = sim.step(np.zeros(6))
    felt, commands, measured = [], [], []
    for n in range(int(round(duration * 1000))):
        if schedule and n in schedule:
            ctrl.set_strategy(schedule[n])
        ctrl.set_reference(fe, sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        commands.append(ctrl.current_command.copy())
        measured.append(ctrl.measured_wrench.copy())
        sample = sim.step(ctrl.current_command)
        felt.append(sample.felt_wrench.copy())
    return np.array(felt), np.array(commands), np.array(measured)


def rms(x):
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1))))


@pytest.fixture(scope='module')
def free_space(device):
    return {s: closed_loop(device, s, np.zeros(6), FREE_MOTION)
            for s in ('open_loop', 'computed_torque', 'computed_torque_pi')}


def test_computed_torque_is_more_transparent_in_free_space(free_space):
    felt = {s: rms(v[0][300:, :3]) for s, v in free_space.items()}
    # Open loop: the user carries the device's weight and inertia (~34 N in z).
    assert felt['computed_torque'] < 0.2 * felt['open_loop']
    assert felt['computed_torque_pi'] < 0.2 * felt['open_loop']
    # The dynamic part (mean removed) drops too: inertia and friction are compensated.
    dyn = {s: rms(v[0][300:, :3] - v[0][300:, :3].mean(axis=0)) for s, v in free_space.items()}
    assert dyn['computed_torque'] < 0.8 * dyn['open_loop']


def test_commands_stay_finite_and_limited(free_space):
    for _felt, commands, _measured in free_space.values():
        assert np.all(np.isfinite(commands))
        assert np.abs(commands).max() <= 6.0


def test_pi_tracks_a_constant_reference_better(device):
    fe = np.array([2.0, -1.0, 5.0, 0.0, 0.0, 0.0])
    errors = {}
    for strategy in ('computed_torque', 'computed_torque_pi'):
        felt, _c, measured = closed_loop(device, strategy, fe, duration=1.0)
        errors[strategy] = np.abs(felt[500:].mean(axis=0) - fe)[:3].max()
        if strategy == 'computed_torque_pi':
            # What the loop regulates, the measured actuator wrench, settles on Fe + G.
            assert np.all(np.isfinite(measured))
    # Without feedback the amplifier's static gain (0.94) loses ~6 % of Fe + gravity
    # compensation; static friction holds part of what remains in both cases.
    assert errors['computed_torque_pi'] < 0.6 * errors['computed_torque']


def test_switching_strategies_in_closed_loop_is_smooth(device):
    schedule = {400: 'computed_torque_pi', 800: 'open_loop', 1100: 'computed_torque'}
    felt, commands, _m = closed_loop(device, 'computed_torque', np.zeros(6), FREE_MOTION,
                                     duration=1.4, schedule=schedule)
    steps = np.abs(np.diff(commands[50:], axis=0)).max(axis=1)
    assert steps.max() < 0.1  # A per period; the gravity share alone is 1.1 A per leg
    assert np.all(np.isfinite(felt))
