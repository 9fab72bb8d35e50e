"""The device's own identification: on the simulated (different) plant, and on synthetic data."""


import numpy as np
import pytest

from haptic_common.paths import package_file

pytest.importorskip('mujoco')

from haptic_driver.device_identification import (  # noqa: E402
    DISABLED,
    PERIOD_S,
    PLATEAU,
    DeviceIdentificationError,
    IdentificationSettings,
    SessionRecord,
    _payload_forces,
    identify,
    plant_truth,
    run_procedure,
    session_reference,
)
from haptic_driver.sim_device import SimConfig  # noqa: E402
from haptic_model import DeviceModel  # noqa: E402
from haptic_model.calibration import DeviceCalibration  # noqa: E402

# A shorter procedure than the default (~20 s of device time instead of ~40 s).
FAST = IdentificationSettings(offset_time_s=0.2, lift_time_s=0.7, sweep_half_range_m=0.008,
                              sweep_speeds_m_s=(0.015, 0.04), payload_speeds_m_s=(0.015,),
                              sine_frequencies_hz=(4.0,), sine_time_s=1.2, dwell_s=0.1)


@pytest.fixture(scope='module')
def device():
    return DeviceModel.from_yaml(package_file('haptic_model', 'config', 'device.yaml'))


@pytest.fixture(scope='module')
def shipped():
    return SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))


@pytest.fixture(scope='module')
def identified(device, shipped):
    records = run_procedure(device, shipped, FAST, seed=0)
    return records, identify(records, device, FAST), plant_truth(device, shipped)


def _errors(result, truth, name):
    return np.abs(getattr(result.calibration, name) / truth[name] - 1.0)


def test_recovers_the_plant_from_measured_signals(device, identified):
    """Issue 10's acceptance: friction and gain within 10 % (observed: within 4 % and 0.05 %),
    from set-points, encoder positions and measured currents only."""
    _records, result, truth = identified
    cal = result.calibration
    assert np.max(_errors(result, truth, 'current_gain')) < 0.005
    np.testing.assert_allclose(cal.current_offset, truth['current_offset'], atol=5e-4)
    assert np.max(_errors(result, truth, 'force_constant')) < 0.03
    assert np.max(_errors(result, truth, 'back_emf_damping')) < 0.03
    for name in ('coulomb_up', 'coulomb_down', 'viscous_up', 'viscous_down'):
        assert np.max(_errors(result, truth, name)) < 0.10, name
    assert np.max(np.abs(result.moving_mass_kg / truth['moving_mass'] - 1.0)) < 0.05
    assert np.max(np.abs(result.static_load_n / truth['static_load'] - 1.0)) < 0.03
    # Inertia minus weight: the rotors' J / r^2, measured (0.401 kg in this plant).
    assert result.reflected_inertia_kg(device.gravity) == pytest.approx(
        truth['reflected_inertia'], rel=0.05)


def test_calibration_is_closer_to_the_plant_than_device_yaml(device, identified):
    _records, result, truth = identified
    nominal = DeviceCalibration.nominal(device)
    for name in ('force_constant', 'current_gain', 'coulomb_up', 'coulomb_down',
                 'viscous_up', 'viscous_down'):
        ours = np.max(np.abs(getattr(result.calibration, name) / truth[name] - 1.0))
        theirs = np.max(np.abs(getattr(nominal, name) / truth[name] - 1.0))
        assert ours < 0.5 * theirs, name
    # The asymmetry is found: lifting friction above lowering friction on every leg.
    assert np.all(result.calibration.coulomb_up > 1.1 * result.calibration.coulomb_down)


def test_records_hold_only_what_a_device_measures(identified):
    records, _result, _truth = identified
    for record in records:
        assert set(vars(record)) == {'name', 'gravity_sign', 'payload_mass_kg', 'reference',
                                     'setpoints_a', 'enabled', 'positions_m', 'currents_a'}
        counts = record.positions_m / 1e-5
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # encoder counts
        assert np.all(record.setpoints_a[~record.enabled] == 0.0)
    assert [r.gravity_sign for r in records] == [1.0, 1.0, -1.0]


def test_identify_needs_all_three_sessions(device, identified):
    records, _result, _truth = identified
    with pytest.raises(DeviceIdentificationError, match='inverted'):
        identify(records[:2], device, FAST)


def test_reference_has_the_requested_plateaus():
    ref = session_reference(FAST, -0.06)
    assert ref.plateau_speeds == (0.015, -0.015, 0.04, -0.04)
    for index, speed in enumerate(ref.plateau_speeds):
        rows = ref.plateau == index
        assert rows.sum() > 100
        np.testing.assert_allclose(ref.velocity[rows], speed, atol=1e-12)
        assert np.all(ref.kind[rows] == PLATEAU)
    assert ref.position[0] == -0.06 and np.all(ref.kind[:200] == DISABLED)
    assert abs(ref.position[-1]) < 1e-9 and abs(ref.velocity[-1]) < 1e-9  # ends at home, still
    np.testing.assert_allclose(np.gradient(ref.position, PERIOD_S), ref.velocity, atol=2e-3)


def _synthetic(device, truth, settings):
    """Records of an ideal device (no MuJoCo): each leg a mass with the given friction."""
    rng = np.random.default_rng(0)
    records = []
    for name, sign, payload in (('installed', 1.0, 0.0), ('payload', 1.0, 0.5),
                                ('inverted', -1.0, 0.0)):
        speeds = settings.payload_speeds_m_s if payload else None
        ref = session_reference(settings, 0.0, speeds=speeds, sines=not payload)
        v, a = ref.velocity[:, None], ref.acceleration[:, None]
        force = (truth['mass'] * a + sign * truth['load']
                 + (_payload_forces(device, payload) if payload else 0.0)
                 + np.where(v > 0, truth['up'] + truth['b_up'] * v, 0.0)
                 + np.where(v < 0, -truth['down'] + truth['b_down'] * v, 0.0))
        enabled = ref.kind != DISABLED
        current = np.where(enabled[:, None], force / truth['kf'], 0.0)
        setpoint = (current + truth['beta'] * v) / truth['gain']
        measured = current + truth['zero'] + 1e-3 * rng.standard_normal(current.shape)
        positions = device.home_legs + ref.position[:, None] + np.zeros((1, 6))
        # The current of period k acts over it: its kinematics are the period's middle, i.e.
        # the sampled positions lead it by half a period.
        positions = np.round((positions + 0.5 * PERIOD_S * v) / 1e-5) * 1e-5
        records.append(SessionRecord(name, sign, payload, ref, setpoint, enabled, positions,
                                     measured))
    return records


def test_analysis_recovers_a_synthetic_device(device):
    """The analysis alone, against an analytic leg model it is independent of."""
    truth = {
        'mass': np.array([0.58, 0.6, 0.59, 0.61, 0.57, 0.6]),
        'load': np.array([1.9, 1.85, 1.95, 1.88, 1.92, 1.87]),
        'up': np.array([0.5, 0.55, 0.45, 0.6, 0.52, 0.48]),
        'down': np.array([0.35, 0.4, 0.3, 0.42, 0.38, 0.33]),
        'b_up': np.full(6, 2.0), 'b_down': np.full(6, 1.6),
        'kf': device.motor.force_constant * np.array([1.03, 0.96, 1.05, 0.97, 1.01, 0.95]),
        'gain': np.array([0.92, 0.93, 0.91, 0.925, 0.935, 0.915]),
        'beta': np.full(6, 1.1), 'zero': np.array([0.01, -0.02, 0.005, 0.0, -0.01, 0.015]),
    }
    result = identify(_synthetic(device, truth, FAST), device, FAST)
    cal = result.calibration
    np.testing.assert_allclose(cal.current_offset, truth['zero'], atol=2e-4)
    np.testing.assert_allclose(cal.current_gain, truth['gain'], rtol=1e-3)
    np.testing.assert_allclose(cal.force_constant, truth['kf'], rtol=5e-3)
    np.testing.assert_allclose(cal.back_emf_damping, truth['kf'] * truth['beta'], rtol=1e-2)
    np.testing.assert_allclose(cal.coulomb_up, truth['up'], rtol=0.03)
    np.testing.assert_allclose(cal.coulomb_down, truth['down'], rtol=0.03)
    np.testing.assert_allclose(cal.viscous_up, truth['b_up'], rtol=0.05)
    np.testing.assert_allclose(cal.viscous_down, truth['b_down'], rtol=0.05)
    np.testing.assert_allclose(result.moving_mass_kg, truth['mass'], rtol=0.03)
    np.testing.assert_allclose(result.static_load_n, truth['load'], rtol=0.01)
