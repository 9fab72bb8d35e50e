"""Controller core against the model functions, a first-order current plant and edge cases."""

import math

import numpy as np
import pytest

from haptic_control import _kernels as k
from haptic_control.controller import Controller, ControllerConfig
from haptic_model import inverse_kinematics, singularity_measure
from haptic_model.dynamics import inverse_dynamics, velocity_compensation
from haptic_model.kinematics import leg_forces_for_wrench, shift_wrench
from haptic_model.trajectory import home_offset_pose as offset_pose

PERIOD = 1e-3
FE = np.array([1.5, -2.0, 3.0, 0.05, -0.02, 0.03])  # N, N m at the TCP


def make(device, calibration=None, **config):
    return Controller(device, ControllerConfig(**config), calibration)


def applied(ctrl):
    """Actuator forces [N] the command produces through the controller's calibration: the
    set-point times the amplifier's static gain is the current, times Kt/r the force."""
    cal = ctrl.calibration
    return ctrl.current_command * cal.current_gain * cal.force_constant


def flowing(ctrl):
    """The currents [A] the calibrated amplifiers make of the command (sensor zero added)."""
    cal = ctrl.calibration
    return ctrl.current_command * cal.current_gain + cal.current_offset


def run_static(ctrl, legs, cycles, currents=None, fe=FE, t0=0.0):
    currents = np.zeros(6) if currents is None else currents
    for n in range(cycles):
        t = t0 + n * PERIOD
        ctrl.set_reference(fe, t)
        ctrl.step(t, legs, currents)
    return t0 + cycles * PERIOD


@pytest.fixture
def posed(device):
    pose = offset_pose(device, [0.01, -0.005, 0.008], [0.1, -0.05, 0.2])
    return pose, inverse_kinematics(device, pose)


def platform_wrench(device, pose, fe_tcp):
    return shift_wrench(fe_tcp, -(pose[:3, :3] @ device.tcp_offset))


def test_open_loop_is_jacobian_transpose_inverse(device, posed):
    pose, legs = posed
    ctrl = make(device, strategy='open_loop')
    run_static(ctrl, legs, 200)
    expected = leg_forces_for_wrench(device, pose, platform_wrench(device, pose, FE))
    np.testing.assert_allclose(applied(ctrl), expected, atol=1e-9)
    np.testing.assert_allclose(ctrl.tcp_pose[:3], pose[:3, :3] @ device.tcp_offset + pose[:3, 3],
                               atol=1e-9)
    assert ctrl.stats.fk_residual <= 1e-9


def test_tcp_quaternion_matches_rotation(device, posed):
    from scipy.spatial.transform import Rotation

    pose, legs = posed
    ctrl = make(device, strategy='open_loop')
    run_static(ctrl, legs, 3)
    quat = Rotation.from_matrix(pose[:3, :3]).as_quat()
    assert abs(abs(np.dot(quat, ctrl.tcp_pose[3:])) - 1.0) < 1e-9


def test_measured_wrench_recovers_reference(device, posed):
    pose, legs = posed
    ctrl = make(device, strategy='open_loop')
    run_static(ctrl, legs, 100)
    run_static(ctrl, legs, 300, currents=flowing(ctrl), t0=0.1)
    np.testing.assert_allclose(ctrl.measured_wrench, FE, atol=1e-6)


def test_computed_torque_at_rest_adds_gravity(device, posed):
    pose, legs = posed
    ctrl = make(device, strategy='computed_torque')
    run_static(ctrl, legs, 200)
    expected = leg_forces_for_wrench(device, pose, platform_wrench(device, pose, FE))
    expected += inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    np.testing.assert_allclose(applied(ctrl), expected, atol=1e-6)


def test_computed_torque_adds_velocity_compensation(device):
    """Pure vertical translation at constant speed: the difference to open_loop is ff + G
    (friction at its calibrated value, no virtual damping)."""
    speed = 0.02
    ol = make(device, strategy='open_loop')
    ct = make(device, strategy='computed_torque', friction_compensation=1.0, virtual_damping=0.0,
              rotational_virtual_damping=0.0)
    for n in range(600):
        t = n * PERIOD
        legs = device.home_legs + speed * t - 0.005
        for ctrl in (ol, ct):
            ctrl.set_reference(np.zeros(6), t)
            ctrl.step(t, legs, np.zeros(6))
    pose = ct.pose
    gravity = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    ff = velocity_compensation(device, np.full(6, speed))
    diff = applied(ct) - applied(ol)
    np.testing.assert_allclose(diff, gravity + ff, rtol=5e-3, atol=5e-3)


class CurrentPlant:
    """Amplifier as the driver's sim sees it at standstill: one-sample delay, static gain."""

    def __init__(self, gain=0.94, noise=0.0, seed=0):
        self.gain, self.noise = gain, noise
        self.current = np.zeros(6)
        self.rng = np.random.default_rng(seed)

    def apply(self, command):
        self.current = self.gain * command + self.noise * self.rng.standard_normal(6)


def track(device, strategy, cycles=800, gain=0.94, noise=0.02, legs=None, fe=FE, **config):
    ctrl = make(device, strategy=strategy, **config)
    plant = CurrentPlant(gain, noise)
    legs = device.home_legs if legs is None else legs
    errors = []
    for n in range(cycles):
        t = n * PERIOD
        ctrl.set_reference(fe, t)
        ctrl.step(t, legs, plant.current)
        plant.apply(ctrl.current_command)
        errors.append(ctrl.measured_wrench.copy())
    return ctrl, np.array(errors)


def test_pi_removes_amplifier_gain_error(device, posed):
    """The amplifier's gain is 0.88, the calibration says 0.942 (an uncalibrated device)."""
    pose, legs = posed
    gravity = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    from haptic_model.kinematics import wrench_from_leg_forces

    target = FE + shift_wrench(wrench_from_leg_forces(device, pose, gravity),
                               pose[:3, :3] @ device.tcp_offset)
    ct, ct_w = track(device, 'computed_torque', legs=legs, gain=0.88)
    pi, pi_w = track(device, 'computed_torque_pi', legs=legs, gain=0.88)
    ct_err = np.abs(ct_w[-200:].mean(axis=0) - target).max()
    pi_err = np.abs(pi_w[-200:].mean(axis=0) - target).max()
    assert ct_err > 0.1  # 6.6 % of Fe + gravity compensation is lost without feedback
    assert pi_err < 0.1 * ct_err
    # The integrator supplies the missing 6.6 %: it does not cancel the feed-forward.
    assert np.all(np.abs(pi.integrator) < 0.2 * np.abs(pi.current_command).max())
    # With the amplifier as calibrated there is nothing to correct.
    ok, ok_w = track(device, 'computed_torque', legs=legs, gain=float(ct.calibration
                                                                       .current_gain[0]))
    assert np.abs(ok_w[-200:].mean(axis=0) - target).max() < 0.02 * ct_err / 0.066


def test_pi_is_stable_with_noise(device):
    _ctrl, pi = track(device, 'computed_torque_pi', cycles=3000, noise=0.05)
    _ctrl, ct = track(device, 'computed_torque', cycles=3000, noise=0.05)
    assert np.all(np.isfinite(pi))
    # Noise is amplified a little by the loop, but does not grow over time.
    assert np.std(pi[-1000:, 2]) < 1.5 * np.std(ct[-1000:, 2])
    assert np.std(pi[-1000:, 2]) < 1.2 * np.std(pi[1000:2000, 2])


def test_anti_windup_clamps_integrator(device):
    ctrl, _ = track(device, 'computed_torque_pi', cycles=1500, gain=0.0, noise=0.0,
                    integrator_limit=1.0)
    assert np.all(np.abs(ctrl.integrator) <= 1.0 + 1e-12)
    assert np.abs(ctrl.current_command).max() <= ctrl.config.max_current + 1e-12


def test_current_limit_scales_the_whole_vector(device, posed):
    _pose, legs = posed
    free = make(device, strategy='open_loop', max_force=1e3, max_torque=1e3)
    limited = make(device, strategy='open_loop', max_force=1e3, max_torque=1e3, max_current=0.5)
    for ctrl in (free, limited):
        run_static(ctrl, legs, 50, fe=FE * 8)
    ratio = limited.current_command / free.current_command
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-9)
    assert abs(np.abs(limited.current_command).max() - 0.5) < 1e-12
    assert limited.stats.current_limited > 40 and free.stats.current_limited == 0


def test_wrench_limit_keeps_direction(device):
    big = np.array([60.0, 0.0, 80.0, 0.0, 0.0, 0.0])  # 100 N
    ctrl = make(device, strategy='open_loop', max_force=25.0)
    ref = make(device, strategy='open_loop')
    run_static(ctrl, device.home_legs, 50, fe=big)
    run_static(ref, device.home_legs, 50, fe=big * 0.25)
    np.testing.assert_allclose(ctrl.current_command, ref.current_command, atol=1e-9)
    assert ctrl.stats.wrench_limited == 50


def test_stroke_wall_pushes_out_and_never_pulls(device):
    legs = device.home_legs.copy()
    ctrl = make(device, strategy='open_loop', workspace_radius=1.0)
    run_static(ctrl, legs, 10, fe=np.zeros(6))
    np.testing.assert_allclose(ctrl.current_command, 0.0, atol=1e-12)
    # Move the platform down until the legs are inside the low margin (2 mm deep).
    deep = np.full(6, device.stroke[0] + 0.003)
    run_static(ctrl, deep, 200, fe=np.zeros(6), t0=0.02)
    np.testing.assert_allclose(applied(ctrl), 4000.0 * 0.002, rtol=1e-3)
    assert ctrl.stats.stroke_wall > 0
    # Leaving fast: the damper alone would pull; the wall clamps at zero instead.
    fast = make(device, strategy='open_loop', workspace_radius=1.0)
    clamped = 0
    for n in range(40):
        t = n * PERIOD
        fast.set_reference(np.zeros(6), t)
        fast.step(t, np.full(6, device.stroke[0] + 0.001 + 0.2 * t), np.zeros(6))
        assert np.all(fast.current_command >= -1e-12)
        wall_zone = device.stroke[0] + 0.001 + 0.2 * t < device.stroke[0] + 0.005
        clamped += wall_zone and np.all(fast.current_command == 0.0)
    assert clamped > 0


def test_workspace_wall_pushes_towards_centre(device):
    legs = inverse_kinematics(device, offset_pose(device, [0.03, 0.0, 0.0], [0, 0, 0]))
    ctrl = make(device, strategy='open_loop', workspace_radius=0.025)
    run_static(ctrl, legs, 100, fe=np.zeros(6))
    assert ctrl.stats.workspace_wall > 0
    # Wrench at the TCP from the commanded forces = -k depth along x.
    ctrl.step(0.2, legs, flowing(ctrl))
    run_static(ctrl, legs, 400, currents=flowing(ctrl), fe=np.zeros(6), t0=0.2)
    assert ctrl.measured_wrench[0] == pytest.approx(-2000.0 * 0.005, rel=2e-2)


def test_singularity_derating(device, posed):
    _pose, legs = posed
    ctrl = make(device, strategy='open_loop', singularity_low=0.3, singularity_high=0.9)
    ref = make(device, strategy='open_loop')
    run_static(ctrl, legs, 20)
    run_static(ref, legs, 20)
    measure = ctrl.stats.singularity_measure
    factor = (measure - 0.3) / 0.6
    assert 0 < factor < 1
    np.testing.assert_allclose(ctrl.current_command, factor * ref.current_command, atol=1e-12)
    assert ctrl.stats.derated == 20


def test_singularity_kernel_matches_svd(device):
    rng = np.random.default_rng(3)
    work_a, work_b = np.zeros((6, 6)), np.zeros((6, 6))
    from haptic_model import jacobian
    from haptic_model.kinematics import characteristic_length

    for _ in range(50):
        pose = offset_pose(device, rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.3, 0.3, 3))
        jac = jacobian(device, pose)
        got = k.singularity_measure(jac, characteristic_length(device), work_a, work_b)
        assert got == pytest.approx(singularity_measure(device, pose), rel=1e-9)


def test_stale_reference_fades_to_zero(device):
    ctrl = make(device, strategy='open_loop')
    run_static(ctrl, device.home_legs, 100)
    full = ctrl.current_command.copy()
    t0 = 0.1
    history = []
    for n in range(120):
        ctrl.step(t0 + n * PERIOD, device.home_legs, np.zeros(6))
        history.append(np.abs(ctrl.current_command).max())
    history = np.array(history)
    assert history[15] == pytest.approx(np.abs(full).max())  # within the 20 ms timeout
    assert 0 < history[45] < np.abs(full).max()  # fading (50 ms ramp)
    assert history[-1] == 0.0
    assert np.all(np.abs(np.diff(history)) <= np.abs(full).max() * 0.021)  # no jump


def test_strategy_switch_is_bumpless(device, posed):
    _pose, legs = posed
    ctrl = make(device, strategy='open_loop')
    plant = CurrentPlant(0.94, 0.0)
    commands = []
    schedule = {300: 'computed_torque_pi', 700: 'computed_torque', 1000: 'open_loop',
                1300: 'computed_torque_pi', 1600: 'gravity_compensation', 1900: 'open_loop',
                2100: 'gravity_compensation', 2400: 'computed_torque_pi'}
    for n in range(2700):
        t = n * PERIOD
        if n in schedule:
            ctrl.set_strategy(schedule[n])
        ctrl.set_reference(FE, t)
        ctrl.step(t, legs, plant.current)
        plant.apply(ctrl.current_command)
        commands.append(ctrl.current_command.copy())
    steps = np.abs(np.diff(np.array(commands)[20:], axis=0)).max(axis=1)
    gravity = inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6))
    gravity_current = np.max(gravity) / device.motor.force_constant
    # A hard switch would step by ~ the gravity current (0.37 A); the ramp spreads it over
    # 50 ms (50 steps).
    assert steps.max() < 0.06 * gravity_current


def test_nonfinite_inputs_give_zero_current(device):
    ctrl = make(device, strategy='computed_torque_pi')
    run_static(ctrl, device.home_legs, 20)
    legs = device.home_legs.copy()
    legs[2] = math.nan
    assert not ctrl.step(0.05, legs, np.zeros(6))
    np.testing.assert_array_equal(ctrl.current_command, 0.0)
    currents = np.zeros(6)
    currents[0] = math.inf
    assert not ctrl.step(0.051, device.home_legs, currents)
    np.testing.assert_array_equal(ctrl.current_command, 0.0)
    assert not ctrl.set_reference([0, 0, math.nan, 0, 0, 0], 0.052)
    assert ctrl.stats.rejected == {'legs_nonfinite': 1, 'current_nonfinite': 1,
                                   'reference_nonfinite': 1}
    # Back to normal on the next good sample.
    assert ctrl.step(0.053, device.home_legs, np.zeros(6))
    assert np.all(np.isfinite(ctrl.current_command))


def test_unreachable_legs_give_zero_current(device):
    ctrl = make(device, strategy='computed_torque')
    run_static(ctrl, device.home_legs, 5)
    legs = device.home_legs.copy()
    legs[0] += 0.2  # no pose has this leg configuration
    assert not ctrl.step(0.01, legs, np.zeros(6))
    np.testing.assert_array_equal(ctrl.current_command, 0.0)
    assert ctrl.stats.fk_failures == 1
    assert ctrl.step(0.011, device.home_legs, np.zeros(6))


def test_bad_config_rejected(device):
    ctrl = make(device)
    with pytest.raises(ValueError, match='strategy'):
        ctrl.update_config(strategy='magic')
    with pytest.raises(ValueError, match='singularity'):
        ctrl.update_config(singularity_low=0.5, singularity_high=0.1)
    assert ctrl.config.strategy == 'computed_torque_pi'


def test_filter_gains_follow_the_period_only_when_it_really_changes(device, posed):
    """Wall-clock stamps (~1.8e9 s) jitter: the integration step follows the measured period,
    the period-dependent gains are recomputed only beyond GAIN_PERIOD_TOLERANCE."""
    from haptic_control.controller import GAIN_PERIOD_TOLERANCE

    _, legs = posed
    ctrl = make(device, strategy='computed_torque_pi')
    t = 1.8e9
    gains = None
    for n in range(50):
        t += PERIOD * (1.0 + 0.02 * math.sin(n))  # +-2 % jitter
        ctrl.step(t, legs, np.zeros(6))
        if gains is None:
            gains = ctrl._params[k.P_EST_G]
        assert ctrl._params[k.P_EST_G] == gains  # not recomputed
        assert ctrl._params[k.P_DT] == pytest.approx(PERIOD, rel=0.03)  # measured step
    t += 2 * PERIOD * (1.0 + GAIN_PERIOD_TOLERANCE)  # a real change: 2 ms samples
    ctrl.step(t, legs, np.zeros(6))
    assert ctrl._params[k.P_EST_G] != gains
    assert ctrl._gain_dt == pytest.approx(2 * PERIOD * (1.0 + GAIN_PERIOD_TOLERANCE), rel=1e-4)


def test_gravity_compensation_adds_gravity_only(device, posed):
    """The commercial baseline: open loop plus G(X); no inertia, friction or back-EMF."""
    pose, legs = posed
    ctrl = make(device, strategy='gravity_compensation')
    run_static(ctrl, legs, 200)
    expected = leg_forces_for_wrench(device, pose, platform_wrench(device, pose, FE))
    expected += inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    np.testing.assert_allclose(applied(ctrl), expected, atol=1e-6)
    # Moving: unlike computed_torque, nothing but gravity is added to open loop.
    speed = 0.02
    ol, gc = make(device, strategy='open_loop'), make(device, strategy='gravity_compensation')
    for n in range(600):
        t = n * PERIOD
        moving = device.home_legs + speed * t - 0.005
        for c in (ol, gc):
            c.set_reference(np.zeros(6), t)
            c.step(t, moving, np.zeros(6))
    gravity = inverse_dynamics(device, gc.pose, np.zeros(6), np.zeros(6), model='simplified')
    np.testing.assert_allclose(applied(gc) - applied(ol), gravity, rtol=1e-6, atol=1e-9)
    assert ctrl.weights[k.W_GRAVITY] == 1.0 and ctrl.weights[k.W_DYNAMICS] == 0.0


def _calibration(device, **changes):
    from dataclasses import replace

    from haptic_model.calibration import DeviceCalibration

    return replace(DeviceCalibration.nominal(device), **changes)


def test_calibration_converts_forces_per_leg(device, posed):
    """Each leg's force constant and amplifier gain from the calibration, not device.yaml."""
    pose, legs = posed
    kf = device.motor.force_constant * np.array([1.03, 0.96, 1.05, 0.97, 1.01, 0.95])
    gain = np.array([0.92, 0.93, 0.91, 0.925, 0.935, 0.915])
    cal = _calibration(device, force_constant=kf, current_gain=gain)
    ctrl = make(device, cal, strategy='open_loop')
    run_static(ctrl, legs, 50)
    expected = leg_forces_for_wrench(device, pose, platform_wrench(device, pose, FE))
    np.testing.assert_allclose(ctrl.current_command, expected / (kf * gain), rtol=1e-9)
    # The measured wrench uses the same constants, and the sensor zero comes off first.
    offset = np.array([0.01, -0.02, 0.005, 0.0, -0.01, 0.015])
    cal = _calibration(device, force_constant=kf, current_gain=gain, current_offset=offset)
    ctrl = make(device, cal, strategy='open_loop')
    run_static(ctrl, legs, 50)
    run_static(ctrl, legs, 400, currents=flowing(ctrl), t0=0.05)
    np.testing.assert_allclose(ctrl.measured_wrench, FE, atol=1e-6)


def test_friction_feed_forward_per_leg_and_direction(device):
    """ff uses the calibration's lifting friction on rising legs, lowering on falling ones."""
    up = np.array([0.5, 0.55, 0.45, 0.6, 0.52, 0.48])
    down = np.array([0.35, 0.4, 0.3, 0.42, 0.38, 0.33])
    b_up, b_down = np.full(6, 2.0), np.full(6, 1.6)
    cal = _calibration(device, coulomb_up=up, coulomb_down=down, viscous_up=b_up,
                       viscous_down=b_down, back_emf_damping=np.zeros(6))
    for speed, coulomb, viscous in ((0.02, up, b_up), (-0.02, -down, b_down)):
        ol = make(device, cal, strategy='open_loop')
        gc = make(device, cal, strategy='gravity_compensation')
        ct = make(device, cal, strategy='computed_torque', inertia_compensation=0.0,
                  friction_compensation=1.0, virtual_damping=0.0)
        for n in range(600):
            t = n * PERIOD
            legs = device.home_legs + speed * t - np.sign(speed) * 0.005
            for c in (ol, gc, ct):
                c.set_reference(np.zeros(6), t)
                c.step(t, legs, np.zeros(6))
        fric = applied(ct) - applied(gc)
        # tanh((20 - 3) / 2) = 1 to 1e-7 at 20 mm/s (3 mm/s dead band); the estimator's
        # velocity is within 1e-4 m/s.
        np.testing.assert_allclose(fric, coulomb + viscous * speed, atol=2e-3)
    # At rest: the middle of the stiction band, (up - down) / 2.
    rest = make(device, cal, strategy='computed_torque', friction_compensation=1.0)
    gc = make(device, cal, strategy='gravity_compensation')
    for c in (rest, gc):
        run_static(c, device.home_legs, 50, fe=np.zeros(6))
    np.testing.assert_allclose(applied(rest) - applied(gc), 0.5 * (up - down), atol=1e-9)


def _tcp_motion(device, acceleration_tcp, cycles, velocity_tcp=None):
    """Leg samples of a TCP motion from home with constant TCP acceleration (6,) [m/s^2,
    rad/s^2] (linear part at the TCP) or constant TCP twist, and the final pose."""
    from scipy.spatial.transform import Rotation

    acc = np.zeros(6) if acceleration_tcp is None else np.asarray(acceleration_tcp, float)
    vel = np.zeros(6) if velocity_tcp is None else np.asarray(velocity_tcp, float)
    home_tcp = device.home_tcp_position
    out = []
    for n in range(cycles):
        t = n * PERIOD
        disp = vel * t + 0.5 * acc * t * t
        pose = device.home_pose.copy()
        pose[:3, :3] = Rotation.from_rotvec(disp[3:]).as_matrix() @ device.home_pose[:3, :3]
        pose[:3, 3] = home_tcp + disp[:3] - pose[:3, :3] @ device.tcp_offset
        out.append(inverse_kinematics(device, pose))
    return out, pose


def _ct_minus_gravity(device, legs_seq, **config):
    """Actuator forces of computed_torque (friction, back-EMF, damping off unless asked) less
    those of gravity compensation, after following ``legs_seq``."""
    base = {'friction_compensation': 0.0, 'back_emf_compensation': 0.0, 'virtual_damping': 0.0,
            'rotational_virtual_damping': 0.0}
    ct = make(device, strategy='computed_torque', **{**base, **config})
    gc = make(device, strategy='gravity_compensation')
    for n, legs in enumerate(legs_seq):
        for c in (ct, gc):
            c.set_reference(np.zeros(6), n * PERIOD)
            c.step(n * PERIOD, legs, np.zeros(6))
    return applied(ct) - applied(gc)


@pytest.mark.parametrize('estimator', ['alpha_beta_gamma', 'force_observer'])
def test_inertia_compensation_scales_per_tcp_direction(device, estimator):
    """Constant TCP acceleration: the inertia term is M_s of the platform acceleration whose
    TCP part is scaled, translations by inertia_compensation, rotations by
    rotational_inertia_compensation (eq. 15 without J_dot: the twist rate is J^-1 q_dd)."""
    from haptic_model.dynamics import cartesian_terms
    from haptic_model.kinematics import jacobian

    acc_tcp = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.6])  # m/s^2, rad/s^2 at the TCP
    legs_seq, pose = _tcp_motion(device, acc_tcp, 300)
    forces = _ct_minus_gravity(device, legs_seq, inertia_compensation=0.5,
                               rotational_inertia_compensation=0.25, estimator=estimator)
    legs = np.array(legs_seq[-3:])
    leg_acc = (legs[2] - 2 * legs[1] + legs[0]) / PERIOD**2
    twist_dot = np.linalg.solve(jacobian(device, pose), leg_acc)
    d = pose[:3, :3] @ device.tcp_offset
    lin_tcp = twist_dot[:3] + np.cross(twist_dot[3:], d)
    ang = 0.25 * twist_dot[3:]
    scaled = np.r_[0.5 * lin_tcp - np.cross(ang, d), ang]
    mass = cartesian_terms(device, pose, np.zeros(6), 'simplified').inertia
    expected = leg_forces_for_wrench(device, pose, mass @ scaled)
    # The estimators follow the slowly changing leg accelerations with a few ms of lag.
    np.testing.assert_allclose(forces, expected, atol=0.03 * np.abs(expected).max())


def test_virtual_damping_opposes_the_tcp_twist(device):
    twist_tcp = np.array([0.03, -0.02, 0.04, 0.1, -0.05, 0.1])  # m/s, rad/s
    legs_seq, pose = _tcp_motion(device, None, 300, velocity_tcp=twist_tcp)
    forces = _ct_minus_gravity(device, legs_seq, inertia_compensation=0.0,
                               rotational_inertia_compensation=0.0, virtual_damping=20.0,
                               rotational_virtual_damping=0.1)
    wrench_tcp = -np.r_[20.0 * twist_tcp[:3], 0.1 * twist_tcp[3:]]
    expected = leg_forces_for_wrench(device, pose, platform_wrench(device, pose, wrench_tcp))
    np.testing.assert_allclose(forces, expected, atol=2e-3)


def test_contact_switches_inertia_compensation_off_and_back(device):
    """A reference force above the threshold zeroes the inertia term at once; it returns
    linearly over contact_return_time once the reference falls below it."""
    acc_tcp = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    legs_seq, _pose = _tcp_motion(device, acc_tcp, 600)
    ctrl = make(device, strategy='computed_torque', contact_return_time=0.1)
    weights = []
    for n, legs in enumerate(legs_seq):
        t = n * PERIOD
        touching = 200 <= n < 300
        ctrl.set_reference(np.array([0.0, 0.0, 0.5 if touching else 0.05, 0, 0, 0]), t)
        ctrl.step(t, legs, np.zeros(6))
        weights.append(ctrl.weights[k.W_FREE])
    weights = np.array(weights)
    assert np.all(weights[:200] == 1.0)  # 0.05 N is below the 0.1 N threshold
    assert np.all(weights[200:300] == 0.0)
    np.testing.assert_allclose(weights[349], 0.5, atol=0.011)  # half way after 50 ms
    assert np.all(weights[400:] == 1.0)


def test_coulomb_feed_forward_waits_for_the_dead_band(device):
    """No Coulomb force below friction_dead_band of leg speed (the plant's stiction holds the
    rest), tanh((|v| - dead band) / scale) above it."""
    for speed, expected_share in ((0.002, 0.0), (0.006, math.tanh(0.003 / 0.002))):
        legs_seq = [device.home_legs + speed * n * PERIOD for n in range(400)]
        forces = _ct_minus_gravity(device, legs_seq, inertia_compensation=0.0,
                                   friction_compensation=1.0, friction_dead_band=0.003)
        cal = make(device).calibration
        viscous = cal.viscous_up * speed
        np.testing.assert_allclose(forces, cal.coulomb_up * expected_share + viscous,
                                   atol=2e-3)


def test_unknown_estimator_is_rejected(device):
    with pytest.raises(ValueError, match='estimator'):
        make(device, estimator='kalman')


def test_contact_coulomb_keeps_the_direction_the_legs_last_moved(device):
    """In contact (reference above contact_force_threshold) the Coulomb term takes the
    direction the legs last travelled (a play operator on the leg positions), keeps it when
    they stop -- a push held on a wall, where the speed is only noise -- at
    friction_compensation of the calibrated level, and reverses linearly over
    friction_play of travel the other way. Out of contact at rest: none (the speed law)."""
    play = 3e-5
    down = [device.home_legs - 0.01 * n * PERIOD for n in range(100)]  # 1 mm down at 10 mm/s
    still = [down[-1]] * 200
    mid, half = make(device).calibration.coulomb_levels()

    def forces_after(seq, contact):
        config = {'back_emf_compensation': 0.0,
                  'virtual_damping': 0.0, 'rotational_virtual_damping': 0.0,
                  'inertia_compensation': 0.0, 'friction_play': play,
                  'friction_compensation': 0.8}
        ct = make(device, strategy='computed_torque', **config)
        gc = make(device, strategy='gravity_compensation')
        fe = np.array([0.0, 0.0, 1.0 if contact else 0.0, 0.0, 0.0, 0.0])
        for n, legs in enumerate(seq):
            for c in (ct, gc):
                c.set_reference(fe, n * PERIOD)
                c.step(n * PERIOD, legs, np.zeros(6))
        return applied(ct) - applied(gc)

    for travel_back, share in ((0.0, -1.0), (0.5 * play, -0.5), (play, 0.0), (3 * play, 1.0)):
        back = [down[-1] + travel_back * m / 20 for m in range(1, 21)]
        seq = down + still + back + [back[-1]] * 200
        np.testing.assert_allclose(forces_after(seq, True), mid + 0.8 * share * half,
                                   atol=3e-3)
    np.testing.assert_allclose(forces_after(down + still, False), mid, atol=3e-3)


def test_integrator_holds_while_the_driver_does_not_apply(device, posed):
    """The measured currents stay zero (the driver applies nothing: disengaged or tripped):
    with the integrator held it keeps its value instead of winding up to its limit (the jolt
    of issue 13), and it integrates again once released."""
    _pose, legs = posed
    ctrl = make(device, strategy='computed_torque_pi')
    ctrl.hold_integrator(True)
    assert ctrl.integrator_held
    t = run_static(ctrl, legs, 300)
    np.testing.assert_array_equal(ctrl.integrator, np.zeros(6))
    held = ctrl.current_command.copy()
    ctrl.hold_integrator(False)
    run_static(ctrl, legs, 300, t0=t)
    assert np.abs(ctrl.integrator).max() > 0.1  # winds up against the zero currents now
    assert np.abs(ctrl.current_command).max() > np.abs(held).max()


def test_a_zero_current_answer_names_its_cause_and_the_next_good_sample_recovers(device):
    """Legs no pose of the device can have (within the node's plausibility range): FK fails,
    the cycle answers zero current and counts why (zero_current_by_cause), not as a
    rejected input; the next good sample is answered as usual."""
    ctrl = make(device, strategy='gravity_compensation')
    t = 0.0
    for _ in range(5):
        t += 1e-3
        assert ctrl.step(t, device.home_legs, np.zeros(6))
    good = ctrl.current_command.copy()
    t += 1e-3
    assert not ctrl.step(t, np.array([0.0, 0.13] * 3), np.zeros(6))
    np.testing.assert_array_equal(ctrl.current_command, 0.0)
    assert ctrl.stats.zero_causes == {'fk_failed': 1} and ctrl.stats.zero_current == 1
    assert not any(k.startswith('leg') for k in ctrl.stats.rejected)
    for _ in range(3):
        t += 1e-3
        assert ctrl.step(t, device.home_legs, np.zeros(6))
    np.testing.assert_allclose(ctrl.current_command, good, atol=1e-9)


def test_estimate_driven_terms_wait_for_the_driver(device):
    """Issue 13: while the driver is not engaged the command of computed torque does not depend
    on the velocity and acceleration estimates (only gravity and the constant friction, which
    the driver's ramp brings in); once engaged they wait motion_settle_ratio times the time the
    driver ramped and come in over motion_ramp_ratio times it; out again over
    transition_time when the driver fades."""
    acc_tcp = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.6])
    moving, _pose = _tcp_motion(device, acc_tcp, 200)
    still = [moving[-1]] * 200

    def command_after(legs_seq, engagement):
        ctrl = Controller(device, ControllerConfig(strategy='computed_torque'),
                          engagement=engagement)
        run_static(ctrl, moving[0], 50, fe=np.zeros(6))
        for n, legs in enumerate(legs_seq):
            ctrl.set_reference(np.zeros(6), 0.05 + n * PERIOD)
            ctrl.step(0.05 + n * PERIOD, legs, np.zeros(6))
        return ctrl.current_command.copy()

    for state in ('disengaged', 'engaging', 'fading'):
        np.testing.assert_allclose(command_after(moving, state), command_after(still, state),
                                   atol=1e-12)
    assert np.abs(command_after(moving, 'engaged') - command_after(still, 'engaged')).max() > 0.05

    ctrl = make(device, strategy='computed_torque_pi', transition_time=0.05)
    with pytest.raises(ValueError, match='engagement'):
        ctrl.set_engagement('sleepy')
    ctrl = Controller(device, ControllerConfig(), engagement='disengaged')
    assert ctrl.integrator_held and ctrl.weights[k.W_MOTION] == 0.0
    legs = device.home_legs
    t = run_static(ctrl, legs, 100)  # disengaged: nothing ramped, nothing counted
    ctrl.set_engagement('engaging')
    t = run_static(ctrl, legs, 200, t0=t)  # the driver ramps 0.2 s
    assert ctrl.integrator_held and ctrl.weights[k.W_MOTION] == 0.0
    ctrl.set_engagement('engaged')
    assert not ctrl.integrator_held
    weights = []
    for _ in range(400):
        t = run_static(ctrl, legs, 1, t0=t)
        weights.append(ctrl.weights[k.W_MOTION])
    weights = np.array(weights)
    # waits 0.3 x 0.2 s, then 0.2 s (1.0 x 0.2 s) up
    assert np.all(weights[:59] == 0.0) and weights[61] > 0.0
    np.testing.assert_allclose(weights[60 + 100], 0.5, atol=0.011)
    assert np.all(weights[262:] == 1.0)
    ctrl.set_engagement('fading')
    assert ctrl.integrator_held
    t = run_static(ctrl, legs, 25, t0=t)
    np.testing.assert_allclose(ctrl.weights[k.W_MOTION], 0.5, atol=0.021)
    t = run_static(ctrl, legs, 30, t0=t)
    assert ctrl.weights[k.W_MOTION] == 0.0
    # a short fade and re-engagement: back after 0.3 x and over 1.0 x its 55 ms, but never
    # faster than transition_time (bumpless)
    ctrl.set_engagement('engaged')
    t = run_static(ctrl, legs, 16, t0=t)
    assert ctrl.weights[k.W_MOTION] == 0.0
    t = run_static(ctrl, legs, 56, t0=t)
    assert 0.9 < ctrl.weights[k.W_MOTION] <= 1.0


def test_a_wound_up_integrator_fades_out_while_not_engaged(device, posed):
    """Issue 13: a controller that hears late that the driver stopped applying its commands (a
    stall, a loaded machine) has wound its integrator up against the zero currents meanwhile;
    held, that value came back with the driver's ramp (+44 N at the hand in a loaded system
    test, then a release of 3.4 N a cycle). It fades out instead, over transition_time."""
    _pose, legs = posed
    ctrl = make(device, strategy='computed_torque_pi', transition_time=0.05)
    t = run_static(ctrl, legs, 60)  # the driver applies nothing, the node does not know yet
    wound = np.abs(ctrl.integrator).max()
    assert wound > 0.5
    ctrl.set_engagement('fading')
    steps = []
    for _ in range(250):
        before = ctrl.current_command.copy()
        t = run_static(ctrl, legs, 1, t0=t)
        steps.append(np.abs(ctrl.current_command - before).max())
    assert np.abs(ctrl.integrator).max() < 0.01 * wound  # e^-5 after 5 time constants
    assert max(steps) <= 0.021 * wound + 1e-3  # a fade, no step: 2 % of it a cycle at most
