"""The simulated device is a different device: the plant, its physics, random plants."""

from dataclasses import replace

import numpy as np
import pytest
import yaml

from haptic_common.paths import package_file

pytest.importorskip('mujoco')

from haptic_driver import _sim_kernels as kern  # noqa: E402
from haptic_driver.plant import (  # noqa: E402
    PlantConfig,
    PlantConfigError,
    PlantParameters,
    PlantRanges,
    draw_plant,
    draw_sim_config,
    plant_device,
)
from haptic_driver.sim_device import SimConfig, SimConfigError, SimulatedDevice  # noqa: E402
from haptic_model import DeviceModel  # noqa: E402
from haptic_model.dynamics import inverse_dynamics  # noqa: E402

PERIOD = 1e-3


@pytest.fixture(scope='module')
def device():
    return DeviceModel.from_yaml(package_file('haptic_model', 'config', 'device.yaml'))


@pytest.fixture(scope='module')
def shipped():
    return SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))


@pytest.fixture(scope='module')
def ranges():
    return PlantRanges.from_yaml(package_file('haptic_driver', 'config', 'robustness.yaml'))


def test_default_plant_config_is_the_nominal_device(device):
    plant = PlantParameters.from_device(device, SimConfig())
    np.testing.assert_array_equal(plant.device.base_points, device.base_points)
    assert plant.device.slider_mass == device.slider_mass
    np.testing.assert_allclose(plant.force_constant, device.motor.force_constant)
    np.testing.assert_allclose(plant.coulomb_up, device.friction.coulomb)
    np.testing.assert_allclose(plant.coulomb_down, device.friction.coulomb)
    np.testing.assert_allclose(plant.coulomb_bias, 0.0)


def test_shipped_plant_is_a_different_device(device, shipped):
    """config/driver.yaml describes a device that differs as issue 10 asks."""
    plant = PlantParameters.from_device(device, shipped)
    true = plant.device
    # Masses and inertias off by several percent.
    for ours, theirs in ((true.platform_mass, device.platform_mass),
                         (true.link_mass, device.link_mass),
                         (true.slider_mass, device.slider_mass),
                         (true.reflected_inertia, device.reflected_inertia),
                         (true.platform_inertia[0, 0], device.platform_inertia[0, 0])):
        assert 0.03 <= abs(ours / theirs - 1.0) <= 0.10
    # Friction per leg, asymmetric, off by tens of percent.
    nominal = device.friction
    assert np.all(plant.coulomb_up > 1.1 * plant.coulomb_down)
    assert np.all(plant.viscous_up > 1.1 * plant.viscous_down)
    assert np.ptp(plant.coulomb_up) > 0.1 * nominal.coulomb  # legs differ
    assert np.max(np.abs(plant.coulomb_up / nominal.coulomb - 1.0)) >= 0.2
    assert np.max(np.abs(plant.viscous_up / nominal.viscous - 1.0)) >= 0.2
    # Motor constants +-5 % per leg; static gain not what device.yaml predicts.
    kt = plant.torque_constant / device.motor.torque_constant
    assert np.all(np.abs(kt - 1.0) <= 0.05) and np.ptp(kt) > 0.05
    np.testing.assert_allclose(plant.back_emf_constant / device.motor.back_emf_constant, kt)
    predicted = device.amplifier.gain / (device.amplifier.gain + device.motor.winding_resistance)
    assert np.all(plant.static_current_gain < predicted - 0.01)
    assert np.all(plant.static_current_gain < 1.0)
    # Attachment points off by a few tenths of a millimetre.
    for ours, theirs in ((true.base_points, device.base_points),
                         (true.platform_points, device.platform_points)):
        error = np.linalg.norm(ours - theirs, axis=1)
        assert np.all((0.5e-4 < error) & (error < 0.6e-3))
    # Current sensors: offsets of several mA, and noise.
    assert np.max(np.abs(shipped.current_offset_a)) >= 0.005
    assert shipped.current_noise_std_a > 0.0


def test_simulator_uses_the_plant_not_the_nominal_device(device, shipped):
    sim = SimulatedDevice(device, shipped, None, None, seed=0)
    plant = sim.plant
    index = sim.index
    # The MuJoCo mechanism is built from the perturbed geometry and masses: closed at the
    # nominal home pose with the plant's own leg coordinates.
    legs = plant.device.inverse_kinematics(device.home_pose)
    np.testing.assert_allclose(sim.data.qpos[index.slide_qpos], legs, atol=1e-12)
    assert np.max(np.abs(legs - device.home_legs)) > 1e-4
    from haptic_model import mujoco_model as mm

    assert mm.closure_error(sim.data, index) < 1e-9
    assert sim.model.body_mass[index.platform_body] == pytest.approx(plant.device.platform_mass)
    np.testing.assert_allclose(sim.model.dof_armature[index.slide_dof],
                               plant.device.reflected_inertia)
    np.testing.assert_allclose(sim.model.dof_frictionloss[index.slide_dof],
                               plant.coulomb_symmetric)
    np.testing.assert_allclose(sim.model.dof_damping[index.slide_dof], plant.viscous_symmetric)
    # The substep applies each leg's force constant and the asymmetric friction parts.
    data = sim.data
    data.qvel[index.slide_dof] = [0.02, -0.03, 0.01, -0.01, 0.04, -0.02]
    sim._work[kern.W_SETPOINTS:kern.W_SETPOINTS + 6] = 1.0
    sim._work[kern.W_CURRENTS:kern.W_CURRENTS + 6] = 0.0
    sim._work[kern.W_ENABLED] = 1.0
    kern.substep(data.qpos, data.qvel, data.ctrl, data.xfrc_applied, sim._work, sim._ints)
    speed = np.abs(data.qvel[index.slide_dof])
    means = np.array([kern.amplifier_current(0.0, 1.0, data.qvel[index.slide_dof[k]]
                                             / plant.pulley_radius, plant.leg_vector(k),
                                             sim.model.opt.timestep)[1] for k in range(6)])
    expected = (plant.force_constant * means - plant.coulomb_bias
                - plant.viscous_asymmetry * speed)
    np.testing.assert_allclose(data.ctrl[index.actuators], expected, rtol=1e-12)


def test_coulomb_friction_differs_by_direction(device, shipped):
    """Each leg holds a push below its lifting friction and gives way above it; a pull as
    large as 90 % of the lifting friction already lowers it (lowering friction is smaller)."""
    config = replace(shipped, current_noise_std_a=0.0)
    plant = PlantParameters.from_device(device, config)
    true = plant.device
    load = inverse_dynamics(true, device.home_pose, np.zeros(6), np.zeros(6))
    per_newton = 1.0 / (plant.force_constant * plant.static_current_gain)

    def moved(extra):
        sim = SimulatedDevice(device, config, None, None, seed=0)
        start = sim.data.qpos[sim.index.slide_qpos].copy()
        for _ in range(150):
            sample = sim.step((load + extra) * per_newton, PERIOD)
        return sample.true_positions_m - start

    np.testing.assert_array_less(np.abs(moved(0.9 * plant.coulomb_up)), 2e-6)
    assert np.all(moved(1.2 * plant.coulomb_up) > 1e-4)
    np.testing.assert_array_less(np.abs(moved(-0.9 * plant.coulomb_down)), 2e-6)
    assert np.all(moved(-0.9 * plant.coulomb_up) < -1e-4)


def test_plant_device_keeps_the_model_immutable(device, shipped):
    true = plant_device(device, shipped.plant)
    with pytest.raises(ValueError):
        true.base_points[0, 0] = 0.0
    assert true.home_pose is device.home_pose or np.array_equal(true.home_pose, device.home_pose)


def test_plant_config_validation():
    with pytest.raises(PlantConfigError, match='torque_constant_scale'):
        PlantConfig(torque_constant_scale=(1.0,) * 5)
    with pytest.raises(PlantConfigError, match='amplifier_gain_scale'):
        PlantConfig(amplifier_gain_scale=(1.0, 1.0, 0.0, 1.0, 1.0, 1.0))
    with pytest.raises(PlantConfigError, match='5 mm'):
        PlantConfig(base_point_offsets_m=((0.01, 0.0, 0.0),) * 6)
    with pytest.raises(PlantConfigError, match='platform_mass_scale'):
        PlantConfig(platform_mass_scale=-1.0)
    with pytest.raises(SimConfigError, match='unknown sim.plant key'):
        SimConfig.from_dict({'plant': {'motor_mass_scale': 1.0}})
    assert PlantConfig().frictionless().coulomb_up_scale == (0.0,) * 6


def test_sim_config_round_trips_through_yaml(shipped, tmp_path):
    path = tmp_path / 'driver.yaml'
    path.write_text(yaml.safe_dump({'sim': shipped.to_dict()}))
    assert SimConfig.from_yaml(path) == shipped


def test_shipped_plant_lies_inside_the_robustness_ranges(shipped, ranges):
    plant = shipped.plant.to_dict()
    for name, (low, high) in ranges.scales.items():
        values = np.atleast_1d(plant[name])
        assert np.all((low <= values) & (values <= high)), name
    assert np.max(np.abs(plant['base_point_offsets_m'])) <= ranges.base_point_offset_m
    assert np.max(np.abs(plant['platform_point_offsets_m'])) <= ranges.platform_point_offset_m
    assert np.max(np.abs(shipped.current_offset_a)) <= ranges.current_offset_a
    low, high = ranges.current_noise_std_a
    assert low <= shipped.current_noise_std_a <= high


def test_draws_are_reproducible_and_inside_the_ranges(ranges, shipped):
    a = draw_sim_config(np.random.default_rng(42), ranges, shipped)
    b = draw_sim_config(np.random.default_rng(42), ranges, shipped)
    c = draw_sim_config(np.random.default_rng(43), ranges, shipped)
    assert a == b and a != c
    assert a.motion_script_file == shipped.motion_script_file  # only the device is drawn
    rng = np.random.default_rng(7)
    draws = [draw_plant(rng, ranges) for _ in range(50)]
    for name, (low, high) in ranges.scales.items():
        values = np.array([np.atleast_1d(getattr(d, name)) for d in draws])
        assert np.all((low <= values) & (values <= high)), name
        assert np.ptp(values) > 0.5 * (high - low), name  # the draws span the range
    per_leg = np.array([d.coulomb_up_scale for d in draws])
    assert np.ptp(per_leg, axis=1).min() > 0.0  # legs are drawn independently
    offsets = np.array([d.base_point_offsets_m for d in draws])
    assert np.max(np.abs(offsets)) <= ranges.base_point_offset_m


@pytest.mark.parametrize('seed', [0, 1])
def test_a_drawn_plant_simulates_and_holds_its_load(device, ranges, seed):
    config = draw_sim_config(np.random.default_rng(seed), ranges)
    sim = SimulatedDevice(device, config, None, None)
    plant = sim.plant
    load = inverse_dynamics(plant.device, device.home_pose, np.zeros(6), np.zeros(6))
    start = sim.data.qpos[sim.index.slide_qpos].copy()
    for _ in range(100):
        sample = sim.step(load / (plant.force_constant * plant.static_current_gain), PERIOD)
    np.testing.assert_allclose(sample.true_positions_m, start, atol=1e-6)
    assert sample.closure_error_m < 1e-6


def test_ranges_validation(tmp_path):
    data = yaml.safe_load((package_file('haptic_driver', 'config', 'robustness.yaml')).read_text())
    bad = {**data['plant_ranges'], 'slider_mass_scale': [1.1, 0.9]}
    with pytest.raises(PlantConfigError, match='low <= high'):
        PlantRanges.from_dict({'plant_ranges': bad})
    missing = dict(data['plant_ranges'])
    missing.pop('torque_constant_scale')
    with pytest.raises(PlantConfigError, match='missing plant_ranges key'):
        PlantRanges.from_dict(missing)
    with pytest.raises(PlantConfigError, match='unknown plant_ranges key'):
        PlantRanges.from_dict({**data['plant_ranges'], 'hand_mass_scale': [1, 2]})


def test_a_drawn_plant_written_as_driver_yaml_runs_the_sim_backend(device, ranges, tmp_path):
    """What the robustness runner does for a driver process: draw, write, load."""
    from haptic_driver.sim_backend import SimBackend

    shipped = SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))
    config = draw_sim_config(np.random.default_rng(5), ranges, shipped)
    path = tmp_path / 'driver.yaml'
    path.write_text(yaml.safe_dump({'sim': config.to_dict()}))
    hand_dir = package_file('haptic_model', 'config', 'user.yaml').parent
    backend = SimBackend.from_config_files(device, path, config_dir=hand_dir)
    with backend:
        backend.exchange(np.zeros(6), True)
        assert backend.sim.plant.device.slider_mass == pytest.approx(
            device.slider_mass * config.plant.slider_mass_scale)
        assert backend.sim.config == config
