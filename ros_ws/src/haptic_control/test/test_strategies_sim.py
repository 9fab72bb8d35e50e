"""The strategies in closed loop with the simulated plant (haptic_driver.SimulatedDevice).

No ROS: the controller core drives the MuJoCo device with motors, amplifiers, friction,
quantised encoders, noisy currents and the scripted hand, one period at a time. The plant is
the shipped config/driver.yaml's, a different device from the nominal device.yaml the
controller uses; the controller's calibration is device.yaml's (an uncalibrated device).
"""


import numpy as np
import pytest

from haptic_common.paths import package_file
from haptic_control.controller import Controller, ControllerConfig
from haptic_model.dynamics import inverse_dynamics
from haptic_model.kinematics import shift_wrench, wrench_from_leg_forces

sim_device = pytest.importorskip('haptic_driver.sim_device')
user = pytest.importorskip('haptic_model.user')
SHIPPED = sim_device.SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))

FREE_MOTION = {'intended_motion': {'reference': 'home', 'waypoints': [
    {'time': 0.3, 'position': [0.0, 0.0, 0.0]},
    {'time': 0.7, 'position': [0.015, 0.0, 0.010]},
    {'time': 1.1, 'position': [-0.010, 0.010, -0.010]},
    {'time': 1.5, 'position': [0.0, 0.0, 0.0]},
]}}


def closed_loop(device, strategy, fe, script=None, duration=1.5, schedule=None,
                calibration=None, **config):
    motion = user.IntendedMotion.from_dict(script, device.home_tcp_position,
                                           device.home_pose[:3, :3])
    sim = sim_device.SimulatedDevice(device, SHIPPED, hand=user.HandParameters(),
                                     motion=motion, seed=1)
    ctrl = Controller(device, ControllerConfig(strategy=strategy, **config), calibration)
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
            for s in ('open_loop', 'gravity_compensation', 'computed_torque',
                      'computed_torque_pi')}


def test_computed_torque_is_more_transparent_in_free_space(free_space):
    felt = {s: rms(v[0][300:, :3]) for s, v in free_space.items()}
    # Open loop: the user carries the device's weight and inertia (~11 N in z). What computed
    # torque leaves here is mostly the 0.4 of Coulomb friction and the 10 N s/m of damping it
    # keeps on purpose (a released device must come to rest, a light grip stay stable: README);
    # the apparent mass it leaves is checked in test_hands_sim and benchmarks.
    assert felt['computed_torque'] < 0.25 * felt['open_loop']  # observed 2.8 of 13.2 N
    assert felt['computed_torque_pi'] < 0.2 * felt['open_loop']  # observed 2.4 N
    # The dynamic part (mean removed) drops too: inertia and friction are compensated.
    dyn = {s: rms(v[0][300:, :3] - v[0][300:, :3].mean(axis=0)) for s, v in free_space.items()}
    assert dyn['computed_torque'] < 0.8 * dyn['open_loop']
    # Gravity compensation alone takes the weight off; the friction and inertia it leaves are
    # what computed torque compensates on top.
    assert felt['gravity_compensation'] < 0.5 * felt['open_loop']  # observed 4.7 of 13.2 N
    assert felt['computed_torque'] < felt['gravity_compensation']
    assert dyn['computed_torque'] < dyn['gravity_compensation']


def test_commands_stay_finite_and_limited(free_space):
    for _felt, commands, _measured in free_space.values():
        assert np.all(np.isfinite(commands))
        assert np.abs(commands).max() <= 6.0


def test_pi_makes_the_wanted_current_flow(device):
    """What the PI loop regulates: the actuator wrench from the measured currents goes to
    Fe + G (the feed-forward the controller wants). Without it the plant's amplifier gains
    (0.921-0.929, where device.yaml predicts 0.942) and the sensor offsets (<= 15 mA) leave
    an error. With the hand holding the tool still, the felt force is a different matter:
    the legs' stiction (up to 3.3 N along z) takes up any error the loop leaves or removes."""
    fe = np.array([2.0, -1.0, 5.0, 0.0, 0.0, 0.0])
    pose = device.home_pose
    gravity = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    target = fe + shift_wrench(wrench_from_leg_forces(device, pose, gravity),
                               pose[:3, :3] @ device.tcp_offset)
    errors = {}
    for strategy in ('computed_torque', 'computed_torque_pi'):
        # 5 N is contact: without the contact Coulomb term (its direction memory at rest) the
        # wanted current is Fe + G alone
        _felt, _c, measured = closed_loop(device, strategy, fe, duration=1.0,
                                          contact_friction_memory=False)
        assert np.all(np.isfinite(measured))
        errors[strategy] = np.abs(measured[500:].mean(axis=0) - target)[:3].max()
    assert errors['computed_torque'] > 0.1
    assert errors['computed_torque_pi'] < 0.2 * errors['computed_torque']
    # The identified calibration (config/calibration.yaml) removes the same errors without
    # feedback: computed torque alone then makes the wanted currents flow.
    from haptic_model.calibration import DeviceCalibration

    calibrated = DeviceCalibration.from_yaml(
        package_file('haptic_control', 'config', 'calibration.yaml'))
    _felt, _c, measured = closed_loop(device, 'computed_torque', fe, duration=1.0,
                                      calibration=calibrated, contact_friction_memory=False)
    # At rest its friction feed-forward is the middle of each leg's stiction band.
    mid, _half = calibrated.coulomb_levels()
    target = target + shift_wrench(wrench_from_leg_forces(device, pose, mid),
                                   pose[:3, :3] @ device.tcp_offset)
    error = np.abs(measured[500:].mean(axis=0) - target)[:3].max()
    assert error < 0.3 * errors['computed_torque']


def test_switching_strategies_in_closed_loop_is_smooth(device):
    # The quiet 40 Hz estimator: the shipped 150 Hz observer alone moves the command by up to
    # 0.16 A a period while the encoders count (its noise, README), which would hide a step.
    schedule = {400: 'computed_torque_pi', 800: 'open_loop', 1100: 'computed_torque'}
    felt, commands, _m = closed_loop(device, 'computed_torque', np.zeros(6), FREE_MOTION,
                                     duration=1.4, schedule=schedule,
                                     estimator='alpha_beta_gamma', estimator_bandwidth_hz=40.0,
                                     accel_cutoff_hz=30.0)
    steps = np.abs(np.diff(commands[50:], axis=0)).max(axis=1)
    assert steps.max() < 0.1  # A per period; a hard switch steps by the gravity share (0.4 A)
    assert np.all(np.isfinite(felt))
