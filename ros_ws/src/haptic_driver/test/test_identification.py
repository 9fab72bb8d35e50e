"""The hand identification on the simulated device, from measured currents and encoders."""


import numpy as np
import pytest

from haptic_common.paths import package_file
from haptic_driver.device_identification import plant_truth
from haptic_driver.identification import (
    device_mass_along_x,
    fit_hand,
    main,
    run_experiment,
    write_csv,
)
from haptic_driver.sim_device import SimConfig
from haptic_model import default_config_path
from haptic_model.calibration import DeviceCalibration
from haptic_model.identify_user import fit_user_model, read_csv
from haptic_model.user import HandParameters


@pytest.fixture(scope='module')
def shipped():
    return SimConfig.from_yaml(package_file('haptic_driver', 'config', 'driver.yaml'))


@pytest.fixture(scope='module')
def calibration():
    return DeviceCalibration.from_yaml(
        package_file('haptic_control', 'config', 'calibration.yaml'))


@pytest.fixture(scope='module')
def record(device, shipped, calibration):
    hand = HandParameters.from_yaml(default_config_path('user.yaml'))
    return run_experiment(device, hand, duration_s=4.0, amplitude_n=20.0, seed=3,
                          sim_config=shipped, calibration=calibration)


def test_fit_recovers_stiffness_and_damping(record):
    """Issue 10's acceptance: k and d within 10 % from measured signals (the different plant,
    the identified calibration). Observed with 4 s: k +2 %, d within 1 %."""
    fit = fit_hand(record)
    assert fit.stiffness == pytest.approx(record.hand.stiffness, rel=0.10)
    assert fit.damping == pytest.approx(record.hand.damping, rel=0.10)
    assert fit.identifiable['stiffness'] and fit.identifiable['damping']
    # Mh / dh = 33 us: the hand mass is far below what 1 kHz data can resolve.
    assert not fit.identifiable['mass']
    # The Coulomb term is the device's own friction along x (~1.15 N in this plant).
    assert 0.6 < fit.coulomb_force < 1.6


def test_without_the_coulomb_term_friction_counts_as_damping(record):
    linear = fit_hand(record, coulomb=False)
    assert linear.damping > 1.1 * record.hand.damping
    assert linear.coulomb_force == 0.0


def test_force_comes_from_the_measured_currents(record):
    """The recorded force is what the measured currents make: with the identified calibration
    it follows the commanded one to ~1 % (friction acts downstream of the currents), with the
    current sensors' noise on it (2 mA x Kt/r through the Jacobian: ~20 mN)."""
    difference = record.force_n - record.commanded_force_n
    assert np.max(np.abs(record.commanded_force_n)) == pytest.approx(20.0, rel=0.01)
    assert 0.005 < np.std(difference) < 0.02 * np.std(record.commanded_force_n)


def test_unfiltered_encoder_velocity_biases_the_fit(record):
    """Quantisation errors in the differenced velocity (errors in variables) attenuate M and
    d; the low-pass is what fixes it (observed: d -23 % raw, -0.5 % filtered)."""
    raw = fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                         device_mass=record.device_mass_kg, coulomb_velocity=0.0005)
    filtered = fit_hand(record)
    damping = record.hand.damping
    assert abs(filtered.damping - damping) < 0.25 * abs(raw.damping - damping)
    mass = record.device_mass_kg + record.hand.mass
    assert abs(filtered.total_mass - mass) < abs(raw.total_mass - mass)


def test_device_mass_is_the_mechanism_seen_along_x(device):
    mass = device_mass_along_x(device)
    # More than the platform and links, less than everything that moves.
    assert device.platform_mass + 6 * device.link_mass < mass
    assert mass < device.platform_mass + 6 * (device.link_mass + device.actuator_inertial_mass)


def test_shipped_calibration_is_this_plant_identified(device, shipped, calibration):
    """config/calibration.yaml came out of the procedure on the shipped plant: within the
    identification's accuracy of the plant's values, and not device.yaml's."""
    truth = plant_truth(device, shipped)
    nominal = DeviceCalibration.nominal(device)
    for name, tolerance in (('force_constant', 0.03), ('current_gain', 0.005),
                            ('coulomb_up', 0.1), ('coulomb_down', 0.1), ('viscous_up', 0.1),
                            ('viscous_down', 0.1), ('back_emf_damping', 0.03)):
        ours = np.max(np.abs(getattr(calibration, name) / truth[name] - 1.0))
        theirs = np.max(np.abs(getattr(nominal, name) / truth[name] - 1.0))
        assert ours < tolerance and ours < theirs, name
    np.testing.assert_allclose(calibration.current_offset, truth['current_offset'], atol=5e-4)
    assert 'device_identification' in calibration.source


def test_csv_round_trip(record, tmp_path):
    path = tmp_path / 'id.csv'
    write_csv(record, path)
    t, force, velocity = read_csv(path)
    np.testing.assert_allclose(force, record.force_n, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(t, record.time_s, rtol=1e-8)
    assert velocity.shape == record.velocity_m_s.shape


def test_command_writes_calibration_and_json(tmp_path, monkeypatch, capsys):
    """The command end to end, with a short procedure (the default one takes ~40 s)."""
    from haptic_driver import device_identification as di

    fast = di.IdentificationSettings(offset_time_s=0.2, lift_time_s=0.7,
                                     sweep_half_range_m=0.008, sweep_speeds_m_s=(0.02, 0.05),
                                     payload_speeds_m_s=(0.02,), sine_frequencies_hz=(4.0,),
                                     sine_time_s=1.0, dwell_s=0.1)
    monkeypatch.setattr(di, 'IdentificationSettings', lambda: fast)
    written = tmp_path / 'copy' / 'calibration.yaml'
    assert main(['--out', str(tmp_path), '--duration', '2.0', '--no-plots',
                 '--write-calibration', str(written)]) == 0
    for name in ('identification.json', 'device_identification.json', 'calibration.yaml'):
        assert (tmp_path / name).is_file(), name
    cal = DeviceCalibration.from_yaml(written)
    assert cal.current_gain[0] == pytest.approx(
        DeviceCalibration.from_yaml(tmp_path / 'calibration.yaml').current_gain[0])
    assert '"stiffness"' in capsys.readouterr().out
