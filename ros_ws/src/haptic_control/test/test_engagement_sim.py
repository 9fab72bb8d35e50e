"""A fresh controller starts (or restarts) in closed loop with the shipped simulated plant, the
hand holding the tool still at home, behind the driver's command gate (its engagement ramp,
haptic_driver.safety), as control_node does after a start or a restart (issue 13). No ROS: the
driver's lockstep order (the engagement state published with each sample, the command applied
for the next period).

While the driver ramps its output in (1 s, its default), the device's weight moves from the
hand to the motors and the tool creeps (~0.5 mm/s against the hand's damper, for ~0.5 s after
the ramp). With the estimate-driven dynamics terms on during that creep each 0.01 mm encoder
count kicked one leg by ~0.15 A: the hand felt a chatter of 0.63-0.74 N a cycle (p99 0.38-0.45
N) for the whole ramp and after it. They now come in after the device settled: the largest step
is 0.03-0.10 N, p99 <= 0.014 N (the ramp itself moves ~0.01 N a cycle).
"""

import numpy as np
import pytest

from haptic_common.contract import LEG_NAMES
from haptic_common.paths import package_file
from haptic_control import _kernels as k
from haptic_control.controller import Controller, ControllerConfig
from haptic_model import default_config_path
from haptic_model.calibration import DeviceCalibration

safety = pytest.importorskip('haptic_driver.safety')
driver_config = pytest.importorskip('haptic_driver.driver_config')
sim_device = pytest.importorskip('haptic_driver.sim_device')
user = pytest.importorskip('haptic_model.user')

SHIPPED = sim_device.SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
IDENTIFIED = DeviceCalibration.from_yaml(package_file('haptic_control', 'config',
                                                      'calibration.yaml'))
DRIVER = driver_config.DRIVER_NODE_PARAMETERS
RAMP_S = DRIVER['engagement_ramp_time'].default  # the driver's default: 1 s
SETTLE_S = 0.3  # before the controller starts: the device has come to rest on the hand
MAX_STEP_N = 0.25  # largest felt step per cycle (the chatter was 0.63-0.74 N)
P99_STEP_N = 0.05  # (was 0.38-0.45 N)


def hand(name):
    if name == 'user.yaml':  # what the driver's simulated hand is by default
        return user.HandParameters.from_yaml(default_config_path('user.yaml'))
    import yaml

    hands = yaml.safe_load(default_config_path('hands.yaml').read_text())['hands']
    return user.HandParameters.from_dict(hands[name])


def start_in_closed_loop(device, strategy, hand_name, duration_s):
    """The felt force (n, 3) [N] each cycle from the start of a fresh controller."""
    motion = user.IntendedMotion.hold(device.home_tcp_position, device.home_pose[:3, :3])
    sim = sim_device.SimulatedDevice(device, SHIPPED, hand=hand(hand_name), motion=motion,
                                     seed=0)
    sample = sim.step(np.zeros(6), enabled=False)
    for _ in range(round(SETTLE_S / 1e-3)):  # active, no command yet: zero current
        sample = sim.step(np.zeros(6))
    gate = safety.CommandGate(LEG_NAMES, DRIVER['command_timeout'].default,
                              DRIVER['fade_time'].default, DRIVER['max_current'].default,
                              ramp_time_s=RAMP_S)
    ctrl = Controller(device, ControllerConfig(strategy=strategy), IDENTIFIED,
                      engagement='disengaged')  # as control_node starts
    felt = np.zeros((round(duration_s / 1e-3), 3))
    for n in range(felt.shape[0]):
        t = sample.time_s
        gate.set_sample_stamp(t)
        ctrl.set_engagement(gate.engagement)  # published with the sample
        ctrl.set_reference(np.zeros(6), t)
        ctrl.step(t, sample.positions_m, sample.currents_a)
        assert gate.submit(LEG_NAMES, ctrl.current_command.tolist(), t).accepted
        sample = sim.step(gate.setpoints(t))
        felt[n] = sample.felt_wrench[:3]
    assert gate.engagement == 'engaged'
    return felt, ctrl


@pytest.mark.parametrize(('strategy', 'hand_name'), [
    ('computed_torque_pi', 'user.yaml'),  # the default strategy and the driver's default hand
    ('computed_torque', 'firm'),  # no PI; the hand that settles slowest
])
def test_a_fresh_controller_ramps_in_without_chatter(device, strategy, hand_name):
    # through the driver's ramp, the settling after it and the estimate-driven terms' ramp
    duration_s = RAMP_S * (1.0 + ControllerConfig().motion_settle_ratio
                           + ControllerConfig().motion_ramp_ratio) + 0.1
    felt, ctrl = start_in_closed_loop(device, strategy, hand_name, duration_s)
    steps = np.linalg.norm(np.diff(felt, axis=0), axis=1)
    assert ctrl.weights[k.W_MOTION] == 1.0  # at full strength by the end
    print(f'{strategy} {hand_name}: largest felt step {steps.max():.3f} N, p99 '
          f'{np.percentile(steps, 99):.3f} N')
    assert steps.max() <= MAX_STEP_N
    assert np.percentile(steps, 99) <= P99_STEP_N
    # the device's weight moved from the hand to the motors (the ramp did its job)
    assert felt[0, 2] < -7.0 and abs(felt[-1, 2]) < 4.0
