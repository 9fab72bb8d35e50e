"""The simulated device plant: amplifier, motors, friction, sensors, gravity, hand, determinism."""

from dataclasses import replace
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip('mujoco')

from haptic_driver import _sim_kernels as kern  # noqa: E402
from haptic_driver.backend import (  # noqa: E402
    BackendConfigError,
    BackendStateError,
    InvalidSetpointError,
)
from haptic_driver.ground_truth import GroundTruth  # noqa: E402
from haptic_driver.sim_backend import SimBackend  # noqa: E402
from haptic_driver.sim_device import (  # noqa: E402
    PlantConfig,
    PlantParameters,
    SimConfig,
    SimConfigError,
    SimulatedDevice,
)
from haptic_model import default_config_path  # noqa: E402
from haptic_model.dynamics import inverse_dynamics  # noqa: E402
from haptic_model.user import (  # noqa: E402
    FollowedTarget,
    HandParameters,
    IntendedMotion,
    hand_wrench,
)

CONFIG_DIR = Path(__file__).resolve().parents[1] / 'config'
HAND_DIR = default_config_path('user.yaml').parent  # haptic_model ships the hand
PERIOD = 1e-3


@pytest.fixture(scope='module')
def plant(device):
    return PlantParameters.from_device(device, SimConfig())


@pytest.fixture(scope='module')
def leg(plant):
    """Leg 0's motor and amplifier as scalars (the nominal plant: all legs alike)."""
    return SimpleNamespace(
        amplifier_gain=float(plant.amplifier_gain[0]),
        winding_resistance=float(plant.winding_resistance[0]),
        winding_inductance=float(plant.winding_inductance[0]),
        supply_voltage=float(plant.supply_voltage[0]),
        back_emf_constant=float(plant.back_emf_constant[0]),
        pulley_radius=plant.pulley_radius,
        vector=lambda: plant.leg_vector(0),
    )


def gravity_currents(device, plant, pose=None):
    """Set-points whose steady current carries the mechanism's weight (static gain divided)."""
    pose = device.home_pose if pose is None else pose
    force = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6))
    return force / plant.force_constant / plant.static_current_gain


def ode_reference(i0, setpoint, omega, plant, h, steps=20000):
    """RK4 on L di/dt = clip(gain (i_set - i)) - R i - Ke w with a fine step."""
    p = plant

    def f(i):
        v = min(max(p.amplifier_gain * (setpoint - i), -p.supply_voltage), p.supply_voltage)
        return (v - p.winding_resistance * i - p.back_emf_constant * omega) / p.winding_inductance

    dt = h / steps
    i, integral = i0, 0.0
    for _ in range(steps):
        k1 = f(i)
        k2 = f(i + 0.5 * dt * k1)
        k3 = f(i + 0.5 * dt * k2)
        k4 = f(i + dt * k3)
        new = i + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        integral += 0.5 * (i + new) * dt
        i = new
    return i, integral / h


# -- amplifier and motor -------------------------------------------------------------------


def test_amplifier_step_response_and_bandwidth(leg):
    p = leg.vector()
    gain, res, ind = leg.amplifier_gain, leg.winding_resistance, leg.winding_inductance
    tau = ind / (gain + res)
    assert 1.0 / tau == pytest.approx(6.3e4, rel=0.01)  # 10 kHz closed-loop bandwidth
    final = gain / (gain + res)  # static gain 0.94: the current falls short of the set-point
    assert final == pytest.approx(0.94, abs=0.005)
    i_tau, _ = kern.amplifier_current(0.0, 1.0, 0.0, p, tau)
    assert i_tau == pytest.approx(final * (1.0 - math.exp(-1.0)), rel=1e-12)
    i_end, mean = kern.amplifier_current(0.0, 1.0, 0.0, p, 1e-4)
    assert i_end == pytest.approx(final * (1.0 - math.exp(-1e-4 / tau)), rel=1e-12)
    settled, _ = kern.amplifier_current(0.0, 1.0, 0.0, p, 1e-3)
    assert settled == pytest.approx(final, rel=1e-12)
    assert mean == pytest.approx(final * (1.0 - tau / 1e-4 * (1 - math.exp(-1e-4 / tau))))


@pytest.mark.parametrize('i0, setpoint, omega', [
    (0.0, 8.0, 0.0),  # saturated (+24 V) at first, then linear
    (7.5, -8.0, 0.0),  # saturated the other way
    (0.0, 6.0, 400.0),  # back-EMF at 2.4 m/s on the slider
    (-2.0, 8.0, -300.0),
    (1.0, 1.2, 50.0),  # linear throughout
])
def test_amplifier_solution_is_exact(leg, i0, setpoint, omega):
    h = 1e-4
    exact, mean = kern.amplifier_current(i0, setpoint, omega, leg.vector(), h)
    reference, reference_mean = ode_reference(i0, setpoint, omega, leg, h)
    assert exact == pytest.approx(reference, abs=1e-9)
    assert mean == pytest.approx(reference_mean, abs=1e-7)


def test_voltage_limit_bounds_the_current_slew(leg):
    p = leg.vector()
    dt = 1e-6
    i, _ = kern.amplifier_current(0.0, 8.0, 0.0, p, dt)
    # Unsaturated the amplifier would drive 4.85 * 8 = 38.8 V; the supply gives 24 V.
    assert i == pytest.approx(leg.supply_voltage / leg.winding_inductance * dt, rel=0.01)
    # Fast enough that the back-EMF keeps the amplifier saturated in the steady state: the
    # current settles on the supply limit (Vs - Ke w) / R instead of the linear equilibrium.
    omega = 800.0  # rad/s (4.9 m/s on the slider)
    i_fast, _ = kern.amplifier_current(0.0, 8.0, omega, p, 5e-3)
    limit = (leg.supply_voltage - leg.back_emf_constant * omega) / leg.winding_resistance
    linear = (leg.amplifier_gain * 8.0 - leg.back_emf_constant * omega) / (
        leg.amplifier_gain + leg.winding_resistance)
    assert i_fast == pytest.approx(limit, rel=1e-6)
    assert i_fast < linear - 1.0


def test_back_emf_reduces_current_at_speed(device, leg):
    p = leg.vector()
    still, _ = kern.amplifier_current(0.0, 2.0, 0.0, p, 1e-3)
    omega = 0.1 / leg.pulley_radius  # slider at 0.1 m/s
    moving, _ = kern.amplifier_current(0.0, 2.0, omega, p, 1e-3)
    drop = leg.back_emf_constant * omega / (leg.amplifier_gain + leg.winding_resistance)
    assert still - moving == pytest.approx(drop, rel=1e-9)
    # In the plant: legs moving up at speed carry less current for the same set-point.
    sim = SimulatedDevice(device, SimConfig(current_noise_std_a=0.0), None, None, seed=0)
    sim.reset(twist=np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]))
    fast = sim.step(np.full(6, 2.0), PERIOD).true_currents_a
    sim.reset()
    slow = sim.step(np.full(6, 2.0), PERIOD).true_currents_a
    assert np.all(fast < slow - 0.01)


def test_measured_current_has_offset_and_noise(device):
    config = SimConfig(current_noise_std_a=0.01)
    sim = SimulatedDevice(device, config, None, None, seed=3)
    errors = np.array([s.currents_a - s.true_currents_a
                       for s in (sim.step(np.full(6, 1.0), PERIOD) for _ in range(300))])
    np.testing.assert_allclose(errors.mean(axis=0), config.current_offset_a, atol=0.003)
    np.testing.assert_allclose(errors.std(axis=0), 0.01, rtol=0.2)


# -- mechanics ------------------------------------------------------------------------------


def test_zero_current_falls_and_gravity_currents_hold(device, plant):
    sim = SimulatedDevice(device, SimConfig(), None, None, seed=0)
    # 10.99 N of weight less 2.4 N of Coulomb friction on 3.43 kg of inertia: ~2.5 m/s^2.
    for _ in range(100):
        sample = sim.step(np.zeros(6), PERIOD)
    assert np.all(sample.true_positions_m < device.home_legs - 0.004)
    sim = SimulatedDevice(device, SimConfig(), None, None, seed=0)
    currents = gravity_currents(device, plant)
    for _ in range(500):
        sample = sim.step(currents, PERIOD)
    np.testing.assert_allclose(sample.true_positions_m, device.home_legs, atol=1e-5)
    np.testing.assert_allclose(sample.tcp_pose[:3, 3], device.home_tcp_position, atol=1e-5)
    assert sample.closure_error_m < 1e-6


def test_stroke_end_stops_the_fall(device):
    sim = SimulatedDevice(device, SimConfig(), None, None, seed=0)
    for _ in range(400):
        sample = sim.step(np.zeros(6), PERIOD)
    assert np.all(sample.true_positions_m > device.stroke[0] - 2e-5)
    assert np.all(np.abs(sample.true_velocities_m_s) < 1e-3)


def coast(device, plant, config, periods=150):
    sim = SimulatedDevice(device, config, None, None, seed=0)
    sim.reset(twist=np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    currents = gravity_currents(device, plant)
    return [sim.step(currents, PERIOD) for _ in range(periods)]


def test_friction_opposes_motion(device, plant):
    rubbing = coast(device, plant, SimConfig())
    free = coast(device, plant, SimConfig(plant=PlantConfig().frictionless()))
    # With friction the upward coast decelerates and stops for good (stiction) ...
    v = np.array([s.true_velocities_m_s.mean() for s in rubbing])
    assert v[0] > 0.0 and np.all(np.diff(v) <= 1e-9) and abs(v[-1]) < 1e-6
    # ... much sooner than with the back-EMF braking alone.
    rise = rubbing[-1].true_positions_m.mean() - device.home_legs.mean()
    rise_free = free[-1].true_positions_m.mean() - device.home_legs.mean()
    assert 0.0 < rise < 0.6 * rise_free


def test_coulomb_friction_holds_below_breakaway(device, plant):
    gravity = gravity_currents(device, plant)
    per_newton = 1.0 / plant.force_constant / plant.static_current_gain
    moved = []
    for extra in (0.6 * plant.coulomb_up, 3.0 * plant.coulomb_up):
        sim = SimulatedDevice(device, SimConfig(), None, None, seed=0)
        for _ in range(200):
            sample = sim.step(gravity + extra * per_newton, PERIOD)
        moved.append(float(np.max(np.abs(sample.true_positions_m - device.home_legs))))
    assert moved[0] < 2e-6  # stiction: 60 % of the Coulomb force does not move it
    assert moved[1] > 1e-3


def test_encoder_quantisation(device, plant):
    sim = SimulatedDevice(device, SimConfig(), None, None, seed=0)
    # 30 % less than the weight (3.3 N) overcomes the legs' 2.4 N of Coulomb friction.
    samples = [sim.step(gravity_currents(device, plant) * 0.7, PERIOD) for _ in range(60)]
    previous = None
    for s in samples:
        counts = s.positions_m / 1e-5
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
        assert np.all(np.abs(s.positions_m - s.true_positions_m) <= 0.5e-5 + 1e-12)
        if previous is not None:
            np.testing.assert_allclose(s.velocities_m_s, (s.positions_m - previous) / PERIOD,
                                       atol=1e-9)
        previous = s.positions_m
    assert len({float(s.positions_m[0]) for s in samples}) > 10  # it moved over many counts
    truth = SimulatedDevice(device, SimConfig(velocity_source='true'), None, None, seed=0)
    sample = truth.step(np.zeros(6), PERIOD)
    np.testing.assert_array_equal(sample.velocities_m_s, sample.true_velocities_m_s)


# -- hand -----------------------------------------------------------------------------------


def test_hand_holds_the_tool_at_home(device, plant):
    hand = HandParameters()
    sim = SimulatedDevice(device, SimConfig(), hand, None, seed=0)
    for _ in range(300):
        sample = sim.step(gravity_currents(device, plant), PERIOD)
    np.testing.assert_allclose(sample.tcp_pose[:3, 3], device.home_tcp_position, atol=2e-6)
    np.testing.assert_allclose(sample.tcp_pose[:3, :3], np.eye(3), atol=1e-4)
    assert np.max(np.abs(sample.felt_wrench)) < 0.05
    # Unpowered, the hand carries the weight: it sags by (weight - friction share) / kh.
    sim = SimulatedDevice(device, SimConfig(), hand, None, seed=0)
    for _ in range(1000):  # 9 time constants dh / kh
        sample = sim.step(np.zeros(6), PERIOD)
    sag = device.home_tcp_position[2] - sample.tcp_pose[2, 3]
    weight = device.weight
    friction = float(np.sum(plant.coulomb_down))
    assert (weight - friction) / hand.stiffness * 0.98 < sag < weight / hand.stiffness * 1.02
    # The tool pushes the hand down with the force the hand's spring holds.
    assert sample.felt_wrench[2] == pytest.approx(-hand.stiffness * sag, rel=0.01)
    assert abs(sample.felt_wrench[0]) < 1e-3 and abs(sample.felt_wrench[1]) < 1e-3


def test_hand_follows_a_live_target(device, plant):
    """A FollowedTarget as the hand's intended motion: moved mid-run (as sim/hand_target
    does), the gravity-compensated tool follows it to the new pose."""
    target = FollowedTarget(device.home_tcp_position, device.home_pose[:3, :3])
    sim = SimulatedDevice(device, SimConfig(), HandParameters(), target, seed=0)
    currents = gravity_currents(device, plant)
    for _ in range(50):
        sample = sim.step(currents, PERIOD)
    np.testing.assert_allclose(sample.tcp_pose[:3, 3], device.home_tcp_position, atol=2e-6)
    goal = device.home_tcp_position + [0.004, -0.003, 0.002]
    target.set_target(goal)
    for _ in range(400):
        sample = sim.step(currents, PERIOD)
    # the hand spring (14 N/mm) against the device's friction: within a few tenths of a mm
    np.testing.assert_allclose(sample.tcp_pose[:3, 3], goal, atol=3e-4)


def scripted_motion(device):
    return IntendedMotion.from_dict(
        {'reference': 'home', 'waypoints': [
            {'time': 0.02, 'position': [0.0, 0.0, 0.0]},
            {'time': 0.12, 'position': [0.010, -0.005, 0.004], 'rpy': [0.1, 0.0, -0.1]},
            {'time': 0.15, 'active_force': [0.0, 0.0, -2.0]},
        ]},
        device.home_tcp_position, device.home_pose[:3, :3])


def run_hand(device, plant, timestep, periods=200):
    config = SimConfig(timestep_s=timestep, current_noise_std_a=0.0)
    sim = SimulatedDevice(device, config, HandParameters(), scripted_motion(device), seed=0)
    currents = gravity_currents(device, plant)
    return [sim.step(currents, PERIOD) for _ in range(periods)]


def test_hand_coupling_matches_a_ten_times_finer_step(device, plant):
    coarse = run_hand(device, plant, 1e-4)
    fine = run_hand(device, plant, 1e-5)
    p_c = np.array([s.tcp_pose[:3, 3] for s in coarse])
    p_f = np.array([s.tcp_pose[:3, 3] for s in fine])
    travel = np.max(np.abs(p_f - p_f[0]))
    assert travel > 0.008  # the hand moved the tool ~11 mm
    assert np.max(np.abs(p_c - p_f)) < 1e-3 * travel
    w_c = np.array([s.felt_wrench for s in coarse])
    w_f = np.array([s.felt_wrench for s in fine])
    scale = np.max(np.abs(w_f[:, :3]))
    assert scale > 1.0
    assert np.max(np.abs(w_c[:, :3] - w_f[:, :3])) < 0.01 * scale
    torque = np.max(np.abs(w_f[:, 3:]))
    assert np.max(np.abs(w_c[:, 3:] - w_f[:, 3:])) < 0.02 * torque


def test_hand_coupling_is_passive(device):
    """Gravity off, amplifiers off, frictionless: only the hand's damper acts on the energy."""
    config = SimConfig(plant=PlantConfig().frictionless())
    sim = SimulatedDevice(device, config, HandParameters(), None, seed=0)
    sim.model.opt.gravity[:] = 0.0
    start = device.home_pose.copy()
    start[:3, 3] += [0.002, -0.001, 0.003]  # tool 3.7 mm off the held pose, spring loaded
    sim.reset(start, np.array([0.05, 0.0, -0.05, 0.5, 0.0, 0.0]))
    energies = [sim.mechanical_energy()]
    for _ in range(100):
        sim.step(np.zeros(6), PERIOD, enabled=False)
        energies.append(sim.mechanical_energy())
    energies = np.array(energies)
    assert energies[0] > 0.05
    assert np.all(np.diff(energies) <= 1e-9 * energies[0])
    assert energies[-1] < 0.3 * energies[0]  # the slow mode decays with kh / dh = 9.3 /s


def test_hand_wrench_acts_at_the_tcp(device):
    """xfrc_applied (force at the body CoM + torque) equals the hand wrench at the TCP."""
    import mujoco

    sim = SimulatedDevice(device, replace(SimConfig(), native_loop=False), HandParameters(),
                          None, seed=0)
    pose = device.home_pose.copy()
    pose[:3, 3] += [0.003, -0.002, 0.001]
    pose[:3, :3] = Rotation.from_rotvec([0.1, -0.05, 0.2]).as_matrix()
    sim.reset(pose, np.array([0.01, 0.02, -0.01, 0.3, -0.2, 0.1]))
    sim.step(np.zeros(6), PERIOD)  # sets up the intended state; now one substep by hand
    model, data = sim.model, sim.data
    sim._work[kern.W_WRENCH_SUM:kern.W_WRENCH_SUM + 6] = 0.0
    sim._work[kern.W_FRACTION] = 0.0
    kern.substep(data.qpos, data.qvel, data.ctrl, data.xfrc_applied, sim._work, sim._ints)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    wrench = sim._work[kern.W_WRENCH_SUM:kern.W_WRENCH_SUM + 6].copy()
    assert np.linalg.norm(wrench[:3]) > 1.0 and np.linalg.norm(wrench[3:]) > 1e-3
    # The compiled hand law is haptic_model.user.hand_wrench.
    tcp = np.empty(18)
    kern.tcp_state(data.qpos, data.qvel, sim.index.free_qpos, sim.index.free_dof,
                   np.array(device.tcp_offset), tcp)
    expected = hand_wrench(HandParameters(), sim.motion.intended_state(0.0), tcp[:3],
                           tcp[9:].reshape(3, 3), tcp[3:6], tcp[6:9])
    np.testing.assert_allclose(wrench, expected, rtol=1e-12, atol=1e-12)
    body = sim.index.platform_body
    ours, reference = np.zeros(model.nv), np.zeros(model.nv)
    xfrc = data.xfrc_applied[body]
    mujoco.mj_applyFT(model, data, xfrc[:3].copy(), xfrc[3:].copy(), data.xipos[body].copy(),
                      body, ours)
    mujoco.mj_applyFT(model, data, wrench[:3], wrench[3:],
                      data.site_xpos[sim.index.tcp_site].copy(), body, reference)
    np.testing.assert_allclose(ours, reference, rtol=1e-12, atol=1e-12)


def test_intended_state_interpolation_within_a_period(device):
    """Within a period the hand's target follows the script (cubic Hermite in position)."""
    motion = scripted_motion(device)
    sim = SimulatedDevice(device, SimConfig(native_loop=False), HandParameters(), motion,
                          seed=0)
    for _ in range(70):  # mid-move: 70 ms into the 20..120 ms segment
        sim.step(np.zeros(6), PERIOD)
    t0 = sim.time_s
    sim._intent[:] = 0.0
    start, end = motion.intended_state(t0), motion.intended_state(t0 + PERIOD)
    from haptic_driver.sim_device import _intent_vector

    _intent_vector(start, end, sim._intent)
    data = sim.data
    tcp = np.empty(18)
    kern.tcp_state(data.qpos, data.qvel, sim.index.free_qpos, sim.index.free_dof,
                   np.array(device.tcp_offset), tcp)
    for fraction in (0.0, 0.3, 0.7):
        sim._work[kern.W_WRENCH_SUM:kern.W_WRENCH_SUM + 6] = 0.0
        sim._work[kern.W_FRACTION] = fraction
        kern.substep(data.qpos, data.qvel, data.ctrl, data.xfrc_applied, sim._work, sim._ints)
        ours = sim._work[kern.W_WRENCH_SUM:kern.W_WRENCH_SUM + 6]
        exact = hand_wrench(HandParameters(), motion.intended_state(t0 + fraction * PERIOD),
                            tcp[:3], tcp[9:].reshape(3, 3), tcp[3:6], tcp[6:9])
        # Observed ~1e-6 N of ~40 N (linear interpolation would be off by 0.05 N) and
        # ~7e-6 N m (orientation along the geodesic, angular velocity linear).
        np.testing.assert_allclose(ours[:3], exact[:3], atol=1e-4)
        np.testing.assert_allclose(ours[3:], exact[3:], atol=2e-5)
    assert np.linalg.norm(start.velocity) > 0.05  # it is a moving segment


def test_releasing_the_tool_removes_the_hand(device, plant):
    motion = IntendedMotion.from_dict(
        {'reference': 'home', 'waypoints': [{'time': 0.01, 'grip': 1.0},
                                            {'time': 0.05, 'grip': 0.0}]},
        device.home_tcp_position, device.home_pose[:3, :3])
    sim = SimulatedDevice(device, SimConfig(), HandParameters(), motion, seed=0)
    samples = [sim.step(np.zeros(6), PERIOD) for _ in range(250)]
    assert abs(samples[5].felt_wrench[2]) > 1.0  # holding: the tool rests on the hand
    np.testing.assert_array_equal(samples[-1].felt_wrench, np.zeros(6))
    np.testing.assert_array_equal(samples[-1].hand_wrench, np.zeros(6))
    assert sim.model.body_mass[sim.index.tool_load_body] == 0.0
    # Released and unpowered, the device falls to its stroke end.
    assert np.all(samples[-1].true_positions_m < device.home_legs - 0.02)


# -- determinism and configuration ------------------------------------------------------------


def test_same_seed_same_commands_bit_identical(device, plant):
    """Also across the compiled (native) and the Python substep loop."""
    rng = np.random.default_rng(7)
    commands = gravity_currents(device, plant) + rng.normal(0.0, 0.3, (150, 6))

    def run(seed, native=True):
        sim = SimulatedDevice(device, SimConfig(native_loop=native), HandParameters(),
                              scripted_motion(device), seed=seed)
        return [sim.step(c, PERIOD) for c in commands]

    a, b, other = run(11), run(11, native=False), run(12)
    for x, y in zip(a, b, strict=True):
        for name in ('positions_m', 'velocities_m_s', 'currents_a', 'tcp_pose', 'felt_wrench'):
            assert np.array_equal(getattr(x, name), getattr(y, name))
        assert x.time_s == y.time_s
    assert not np.array_equal(a[-1].currents_a, other[-1].currents_a)
    np.testing.assert_array_equal(a[-1].true_positions_m, other[-1].true_positions_m)


_NATIVE_LOOP_PROCESS = """
import json
import numpy as np
from haptic_driver import _sim_kernels as kern
from haptic_driver.sim_device import SimConfig, SimulatedDevice
from haptic_model import DeviceModel, default_config_path
from haptic_model.user import HandParameters

device = DeviceModel.from_yaml(default_config_path('device.yaml'))
sim = SimulatedDevice(device, SimConfig(native_loop=True), HandParameters())
sample = sim.step(np.zeros(6), 1e-3)
stats = kern.period_loop.stats
print(json.dumps({'native': kern.native_period_loop() is not None,
                  'hits': sum(stats.cache_hits.values()),
                  'misses': sum(stats.cache_misses.values()),
                  'time_s': sample.time_s}))
"""


def test_the_native_period_loop_is_loaded_from_disk_by_a_later_process():
    # it calls mj_step by name, not at an address of one process: cached like every kernel,
    # so a (re)started driver does not compile it (~0.4 s of CPU before its first sample)
    import json
    import subprocess
    import sys

    def process():
        out = subprocess.run([sys.executable, '-c', _NATIVE_LOOP_PROCESS], check=True,
                             capture_output=True, text=True, timeout=600)
        return json.loads(out.stdout.strip().splitlines()[-1])

    process()  # compiles it if no earlier process did (a fresh build without the warm-up)
    later = process()
    assert later['native'] is True
    assert later['time_s'] > 0.0
    assert later['hits'] >= 1 and later['misses'] == 0


def test_config_file_and_validation(device):
    config = SimConfig.from_yaml(CONFIG_DIR / 'driver.yaml')
    assert config.timestep_s == 1e-4 and config.encoder_resolution_m == 1e-5
    with pytest.raises(SimConfigError):
        SimConfig.from_dict({'timestep': 1e-4})
    with pytest.raises(SimConfigError):
        SimConfig(plant={'coulomb_up_scale': [-1.0] * 6})
    with pytest.raises(SimConfigError):
        SimConfig(current_offset_a=(0.0, 0.0))
    with pytest.raises(SimConfigError):
        SimConfig(velocity_source='filtered')
    hot = replace(config.plant, winding_resistance_scale=(1.3,) * 6)
    scaled = PlantParameters.from_device(device, replace(config, plant=hot))
    np.testing.assert_allclose(scaled.winding_resistance, 1.3 * device.motor.winding_resistance)


def test_set_points_are_clipped_and_checked(device, plant):
    sim = SimulatedDevice(device, SimConfig(current_noise_std_a=0.0), None, None, seed=0)
    sample = sim.step(np.full(6, 50.0), PERIOD)
    assert np.all(sample.true_currents_a <= plant.max_current * plant.static_current_gain + 1e-9)
    with pytest.raises(ValueError):
        sim.step(np.array([0.0, 0.0, np.nan, 0.0, 0.0, 0.0]), PERIOD)
    with pytest.raises(ValueError):
        sim.step(np.zeros(6), 1.5e-4)


def test_sim_backend_lifecycle(device, plant):
    backend = SimBackend.from_config_files(device, CONFIG_DIR / 'driver.yaml',
                                           HAND_DIR)
    with pytest.raises(BackendStateError):
        backend.exchange(np.zeros(6), True)
    with backend:
        first = backend.exchange(gravity_currents(device, plant), True)
        second = backend.exchange(gravity_currents(device, plant), True)
        assert second.stamp_s - first.stamp_s == pytest.approx(backend.period_s)
        assert second.sequence == first.sequence + 1
        truth = backend.last_truth
        assert truth.stamp_s == second.stamp_s and truth.tcp_pose.shape == (4, 4)
        assert truth.felt_wrench.shape == (6,)
        # sim/true_pose's values, computed in the kernel: the pose's own position and its
        # quaternion by scipy (up to the quaternion's sign)
        xyzq = truth.tcp_position_quaternion
        np.testing.assert_array_equal(xyzq[:3], truth.tcp_pose[:3, 3])
        expected = Rotation.from_matrix(truth.tcp_pose[:3, :3]).as_quat()
        np.testing.assert_allclose(xyzq[3:] * np.sign(xyzq[6] * expected[3]), expected,
                                   atol=1e-12)
        pose, wrench = GroundTruth(backend).message_values()
        assert pose == xyzq.tolist() and wrench == truth.felt_wrench.tolist()
        # the sample shares the simulator's read-only arrays; nobody can write them
        assert not second.positions_m.flags.writeable
        with pytest.raises(ValueError):
            second.positions_m[0] = 1.0
        with pytest.raises(InvalidSetpointError):
            backend.exchange(np.full(6, np.inf), True)
        disabled = backend.exchange(np.full(6, 3.0), False)
        assert np.all(backend.last_truth.true_currents_a == 0.0)
        assert disabled.sequence == second.sequence + 2
        stats = backend.statistics()
        assert stats['periods'] == 4 and stats['invalid_setpoints'] == 1
    with pytest.raises(BackendStateError):
        backend.exchange(np.zeros(6), True)
    with pytest.raises(BackendConfigError):
        SimBackend(device, SimConfig(), period_s=1.5e-4)


def test_mid_period_update_equals_two_half_periods(device, plant):
    """Set-points that change 0.5 ms into a 1 ms period act as two 0.5 ms periods would."""
    hold = gravity_currents(device, plant)
    change = hold + np.array([0.8, -0.8, 0.5, -0.5, 0.3, -0.3])
    config = SimConfig(current_noise_std_a=0.0)
    split = SimulatedDevice(device, config, None, None, seed=0)
    halves = SimulatedDevice(device, config, None, None, seed=0)
    for _ in range(5):
        a = split.step(hold, PERIOD, then_setpoints_a=change, then_after_s=0.5 * PERIOD)
        halves.step(hold, 0.5 * PERIOD)
        b = halves.step(change, 0.5 * PERIOD)
    np.testing.assert_array_equal(a.true_positions_m, b.true_positions_m)
    np.testing.assert_array_equal(a.true_currents_a, b.true_currents_a)
    # the switch rounds up to the next timestep; 0 applies from the start, >= period never
    start = SimulatedDevice(device, config, None, None, seed=0)
    whole = SimulatedDevice(device, config, None, None, seed=0)
    never = SimulatedDevice(device, config, None, None, seed=0)
    np.testing.assert_array_equal(
        start.step(hold, PERIOD, then_setpoints_a=change, then_after_s=0.0).true_currents_a,
        whole.step(change, PERIOD).true_currents_a)
    assert np.array_equal(
        never.step(hold, PERIOD, then_setpoints_a=change, then_after_s=2 * PERIOD)
        .true_currents_a, SimulatedDevice(device, config, None, None, seed=0)
        .step(hold, PERIOD).true_currents_a)
    with pytest.raises(ValueError, match='finite'):
        split.step(hold, PERIOD, then_setpoints_a=np.full(6, np.nan), then_after_s=0.0)


def test_sim_backend_exchange_with_update(device, plant):
    with SimBackend.from_config_files(device, CONFIG_DIR / 'driver.yaml',
                                           HAND_DIR) as backend:
        hold = gravity_currents(device, plant)
        sample = backend.exchange_with_update(hold, True, hold + 0.5, 0.0004)
        assert sample.sequence == 1
        with pytest.raises(InvalidSetpointError, match='update after'):
            backend.exchange_with_update(hold, True, np.full(6, np.inf), 0.0004)
        assert np.all(backend.last_truth.true_currents_a == 0.0)  # that period ran disabled


def test_amplifier_limits_the_applied_current_under_a_square_wave(device):
    """A valid +-8 A square wave (the set-point range) once made 10.4 A flow: back-EMF of a
    leg driven against the new command pushed the current past the set-point. The simulated
    amplifier limits its output at amplifier.max_current (issue 13)."""
    from haptic_driver.sim_device import SimulatedDevice
    from haptic_model.user import HandParameters

    sim = SimulatedDevice(device, hand=HandParameters())
    limit = device.amplifier.max_current
    peak = 0.0
    for k in range(400):
        sign = 1.0 if (k // 20) % 2 == 0 else -1.0
        pattern = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0]) * sign * limit
        sample = sim.step(pattern)
        peak = max(peak, float(np.abs(sample.true_currents_a).max()))
    assert peak <= limit + 1e-9
    assert peak > 0.9 * limit  # and the wave did reach the limit


def test_a_held_device_settles_in_the_hand_before_time_zero(device):
    """Unpowered, a device put at home drops into the hand's grip over ~20 periods (a
    2.6 N felt step first); settled, its first sample is at rest in the hand, the clock at 0
    and the noise stream where it was."""
    hand = HandParameters()
    fresh = SimulatedDevice(device, SimConfig(), hand, None, seed=0)
    first = [fresh.step(np.zeros(6), PERIOD, enabled=False).felt_wrench[:3] for _ in range(30)]
    dropping = np.linalg.norm(np.diff([np.zeros(3)] + first, axis=0), axis=1)
    assert dropping.max() > 1.0  # what settling removes

    sim = SimulatedDevice(device, SimConfig(), hand, None, seed=0)
    noise_before = sim._rng.bit_generator.state
    sim.settle(0.05, PERIOD)
    assert sim.time_s == 0.0 and sim.steps == 0
    assert sim._rng.bit_generator.state == noise_before
    held = [sim.step(np.zeros(6), PERIOD, enabled=False).felt_wrench[:3] for _ in range(30)]
    assert np.max(np.linalg.norm(np.diff(held, axis=0), axis=1)) < 0.01
    # at rest in the hand: it carries what the fresh device ends up carrying
    np.testing.assert_allclose(held[0], first[-1], atol=0.05)
    assert sim.time_s == pytest.approx(30 * PERIOD)
    with pytest.raises(ValueError, match='duration_s'):
        sim.settle(-1.0)


def test_ground_truth_values_of_a_truth_without_the_pose_vector():
    """Another backend's truth (a 4x4 pose only): the same values, through the conversion."""
    R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, (0.01, -0.02, 0.2)
    backend = SimpleNamespace(last_truth=SimpleNamespace(tcp_pose=pose,
                                                         felt_wrench=np.arange(6.0)))
    truth = GroundTruth(backend)
    values, wrench = truth.message_values()
    position, quat = truth.pose()
    assert values == [*position.tolist(), *quat.tolist()]
    assert wrench == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert GroundTruth(SimpleNamespace(last_truth=None)).message_values() == (None, None)
