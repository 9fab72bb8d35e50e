"""The identification experiment on the simulated device recovers the hand it simulated."""

from pathlib import Path

import numpy as np
import pytest

from haptic_driver.identification import device_mass_along_x, main, run_experiment, write_csv
from haptic_model import DeviceModel
from haptic_model.identify_user import fit_user_model, read_csv
from haptic_model.user import HandParameters

CONFIG = Path(__file__).resolve().parents[4] / 'config'


@pytest.fixture(scope='module')
def record():
    device = DeviceModel.from_yaml(CONFIG / 'device.yaml')
    hand = HandParameters.from_yaml(CONFIG / 'user.yaml')
    return run_experiment(device, hand, duration_s=4.0, amplitude_n=20.0, seed=3)


def test_fit_recovers_stiffness_and_bounds_damping(record):
    fit = fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                         device_mass=record.device_mass_kg, lowpass_hz=80.0)
    assert fit.stiffness == pytest.approx(record.hand.stiffness, rel=0.05)
    # The device's own friction and back-EMF add to the hand's damping: never less.
    assert record.hand.damping <= fit.damping <= 1.3 * record.hand.damping
    assert fit.identifiable['stiffness'] and fit.identifiable['damping']
    # Mh / dh = 33 us: the hand mass is far below what 1 kHz data can resolve.
    assert not fit.identifiable['mass']
    assert fit.total_mass == pytest.approx(record.device_mass_kg + record.hand.mass, rel=0.25)


def test_unfiltered_encoder_velocity_biases_the_fit(record):
    """Errors in the differenced velocity attenuate M and k; the low-pass is what fixes it."""
    raw = fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                         device_mass=record.device_mass_kg)
    filtered = fit_user_model(record.time_s, record.force_n, record.velocity_m_s,
                              device_mass=record.device_mass_kg, lowpass_hz=80.0)
    truth = record.device_mass_kg + record.hand.mass
    assert abs(filtered.total_mass - truth) < 0.5 * abs(raw.total_mass - truth)


def test_device_mass_is_the_mechanism_seen_along_x():
    device = DeviceModel.from_yaml(CONFIG / 'device.yaml')
    mass = device_mass_along_x(device)
    # More than the platform and links, less than everything that moves.
    assert device.platform_mass + 6 * device.link_mass < mass
    assert mass < device.platform_mass + 6 * (device.link_mass + device.actuator_inertial_mass)


def test_csv_round_trip(record, tmp_path):
    path = tmp_path / 'id.csv'
    write_csv(record, path)
    t, force, velocity = read_csv(path)
    np.testing.assert_allclose(force, record.force_n, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(t, record.time_s, rtol=1e-8)
    assert velocity.shape == record.velocity_m_s.shape


def test_command_writes_json(tmp_path, capsys):
    assert main(['--out', str(tmp_path), '--duration', '2.0']) == 0
    assert (tmp_path / 'identification.json').is_file()
    assert '"stiffness"' in capsys.readouterr().out
