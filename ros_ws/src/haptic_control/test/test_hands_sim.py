"""The shipped controller with each hand of config/hands.yaml, in closed loop with the shipped
(mismatched) simulated plant: fast free-space moves, touching down on a 50 N/mm wall, pushing,
letting go (issue 11). No ROS: controller core + SimulatedDevice + a half-space wall rendered
one period late from the controller's own pose and twist (as virtual_env answers
measured_cp), without virtual_env's passivity controller, so nothing but the controller keeps
the contact stable.
"""

import numpy as np
import pytest
import yaml

from haptic_common.paths import package_file
from haptic_control.controller import Controller, ControllerConfig
from haptic_model.calibration import DeviceCalibration

sim_device = pytest.importorskip('haptic_driver.sim_device')
user = pytest.importorskip('haptic_model.user')

SHIPPED = sim_device.SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
HANDS = yaml.safe_load(package_file('haptic_model', 'config', 'hands.yaml').read_text())['hands']
# What control_node uses by default: the calibration identified on the shipped plant.
IDENTIFIED = DeviceCalibration.from_yaml(package_file('haptic_control', 'config',
                                                      'calibration.yaml'))
WALL_STIFFNESS = 5e4  # N/m, the paper's wall
WALL_DAMPING = 30.0  # N s/m, virtual_env's scenes/wall.yaml
WALL_BELOW_HOME = 0.010  # m
MOVES_END = 2.1  # s, the last fast move ends (script below)
HOLD = (3.8, 4.8)  # s, pushing on the wall
RELEASE_END = 4.9  # s, the grip is gone


def script(push: float) -> dict:
    """0.3 s moves out and back (x, z, a roll), a hold, down onto the wall, push, let go."""
    return {'intended_motion': {'reference': 'home', 'waypoints': [
        {'time': 0.3, 'position': [0.0, 0.0, 0.0]},
        {'time': 0.6, 'position': [0.018, 0.0, 0.0]},
        {'time': 0.9, 'position': [0.0, 0.0, 0.0]},
        {'time': 1.2, 'position': [0.0, 0.0, 0.018]},
        {'time': 1.5, 'position': [0.0, 0.0, 0.0]},
        {'time': 1.8, 'orientation': [0.15, 0.0, 0.0]},
        {'time': MOVES_END, 'orientation': [0.0, 0.0, 0.0]},
        {'time': 2.4},
        {'time': 2.9, 'position': [0.0, 0.0, -0.008]},
        {'time': 3.4, 'position': [0.0, 0.0, -WALL_BELOW_HOME]},
        {'time': HOLD[0], 'active_force': [0.0, 0.0, -push]},
        {'time': HOLD[1], 'active_force': [0.0, 0.0, -push]},
        {'time': RELEASE_END, 'grip': 0.0, 'active_force': [0.0, 0.0, 0.0]},
        {'time': 6.3},
    ]}}


def run(device, strategy, hand_name, push=4.0, duration=6.3, kick=None, calibration=IDENTIFIED,
        **config):
    params = HANDS[hand_name]
    hand = None if params is None else user.HandParameters.from_dict(params)
    motion = None if hand is None else user.IntendedMotion.from_dict(
        script(push), device.home_tcp_position, device.home_pose[:3, :3])
    sim = sim_device.SimulatedDevice(device, SHIPPED, hand=hand, motion=motion, seed=3)
    if kick is not None:
        sim.reset(twist=np.asarray(kick, dtype=float))
    ctrl = Controller(device, ControllerConfig(strategy=strategy, **config), calibration)
    surface = device.home_tcp_position[2] - WALL_BELOW_HOME
    sample = sim.step(np.zeros(6))
    fe = np.zeros(6)
    n = int(duration * 1000)
    felt, speed, depth, commands, reference = (np.zeros((n, 6)), np.zeros(n), np.zeros(n),
                                               np.zeros((n, 6)), np.zeros((n, 6)))
    for k in range(n):
        ctrl.set_reference(fe, sample.time_s)
        ctrl.step(sample.time_s, sample.positions_m, sample.currents_a)
        # The wall from this cycle's pose and twist, answered for the next cycle.
        pen = surface - ctrl.tcp_pose[2]
        push_back = WALL_STIFFNESS * pen - WALL_DAMPING * ctrl.tcp_twist[2]
        fe = np.zeros(6)
        if pen > 0.0 and push_back > 0.0:
            fe[2] = push_back
        commands[k] = ctrl.current_command
        reference[k] = ctrl.reference
        sample = sim.step(ctrl.current_command)
        tw = sample.platform_twist
        felt[k] = sample.felt_wrench
        speed[k] = np.linalg.norm(tw[:3]) + 0.04 * np.linalg.norm(tw[3:])  # rad at 40 mm
        depth[k] = surface - sample.tcp_pose[2, 3]
    return felt, speed, depth, commands, reference


def rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


@pytest.fixture(scope='module')
def runs(device):
    out = {}
    for strategy in ('computed_torque', 'computed_torque_pi'):
        for hand, push in (('firm', 4.0), ('light', 2.0)):
            out[strategy, hand] = run(device, strategy, hand, push)
    return out


@pytest.mark.parametrize('strategy', ['computed_torque', 'computed_torque_pi'])
@pytest.mark.parametrize('hand', ['firm', 'light'])
def test_session_is_stable_with_the_hand(runs, strategy, hand):
    felt, speed, depth, commands, _reference = runs[strategy, hand]
    assert np.all(np.isfinite(commands)) and np.abs(commands).max() <= 6.0
    # Bounded felt force: the dynamics the hand feels in free space, the push on the wall.
    assert np.abs(felt[:, :3]).max() < (15.0 if hand == 'firm' else 8.0)
    # Pushing on the wall: in contact and holding, no growing oscillation.
    start, mid, end = (int(1000 * t) for t in (HOLD[0] + 0.1, sum(HOLD) / 2, HOLD[1]))
    # On the wall by the second half (the light grip needs a moment to overcome the legs'
    # stiction with its 2 N), and it stays there.
    assert np.all(depth[mid:end] > 0.0)
    first, second = speed[start:mid], speed[mid:end]
    assert rms(second) <= max(1.2 * rms(first), 2e-3)
    assert rms(second) < 5e-3  # m/s
    # Free space: no ringing once the moves end (the grip holds the home pose).
    settled = int(1000 * (MOVES_END + 0.15))
    assert rms(speed[settled:settled + 150]) < 5e-3


@pytest.mark.parametrize('strategy', ['computed_torque', 'computed_torque_pi'])
@pytest.mark.parametrize('hand', ['firm', 'light'])
def test_device_rests_within_a_second_of_the_release(runs, strategy, hand):
    _felt, speed, _depth, _commands, _reference = runs[strategy, hand]
    after = int((RELEASE_END + 1.0) * 1000)
    assert speed[after:].max() < 1e-3  # m/s: at rest (stiction holds it)


@pytest.mark.parametrize('strategy', ['computed_torque', 'computed_torque_pi'])
@pytest.mark.parametrize('calibrated', [True, False], ids=['identified', 'uncalibrated'])
def test_released_device_comes_to_rest(device, strategy, calibrated):
    """Nobody holds the tool and it moves at 50 mm/s and 0.5 rad/s: at rest within 1 s, also
    on an uncalibrated device (device.yaml's amplifier gain, 2 % high: the weight it misses
    with the plant's 4 % more mass is what the friction left uncompensated must hold)."""
    calibration = IDENTIFIED if calibrated else None
    _felt, speed, _depth, commands, _reference = run(device, strategy, 'released', duration=2.0,
                                         kick=[0.03, -0.02, -0.03, 0.3, -0.2, 0.3],
                                         calibration=calibration)
    assert np.all(np.isfinite(commands))
    assert speed[1000:].max() < 1e-3


def contact_error(felt, reference):
    """Felt force less the reference along the wall's normal while pushing (RMS, mean) [N]:
    what the hand feels of the device's friction on the wall."""
    start, end = (int(1000 * t) for t in (HOLD[0] + 0.2, HOLD[1]))
    error = felt[start:end, 2] - reference[start:end, 2]
    return rms(error), float(np.mean(error))


@pytest.mark.parametrize('strategy', ['computed_torque', 'computed_torque_pi'])
def test_push_on_the_wall_feels_the_wall_not_the_stiction(device, runs, strategy):
    """The firm grip pushes 4 N on the wall: in contact the Coulomb feed-forward keeps the
    direction the legs slid in (a play operator on their positions), so the legs' stiction
    holds less of the push than with the speed law out of contact, which gives no Coulomb
    term below its 3 mm/s dead band (contact_friction_memory false: that law in contact)."""
    felt, _speed, _depth, _commands, reference = runs[strategy, 'firm']
    error_rms, bias = contact_error(felt, reference)
    old = run(device, strategy, 'firm', 4.0, contact_friction_memory=False)
    old_rms, old_bias = contact_error(old[0], old[4])
    print(f'{strategy}: contact error RMS {error_rms:.2f} N (bias {bias:+.2f}), speed law '
          f'{old_rms:.2f} N ({old_bias:+.2f})')
    assert error_rms < 1.0 and error_rms < 0.6 * old_rms
