"""DeviceCalibration: nominal values, the file round trip, validation."""

from dataclasses import replace

import numpy as np
import pytest

from haptic_model import ConfigError
from haptic_model.calibration import NOMINAL, DeviceCalibration
from haptic_model.dynamics import back_emf_damping


def test_nominal_is_device_yaml_for_every_leg(device):
    cal = DeviceCalibration.nominal(device)
    np.testing.assert_allclose(cal.force_constant, device.motor.force_constant)
    gain = device.amplifier.gain / (device.amplifier.gain + device.motor.winding_resistance)
    np.testing.assert_allclose(cal.current_gain, gain)
    assert cal.current_gain[0] == pytest.approx(0.942, abs=1e-3)
    np.testing.assert_allclose(cal.back_emf_damping, back_emf_damping(device))
    np.testing.assert_array_equal(cal.current_offset, 0.0)
    np.testing.assert_allclose(cal.coulomb_up, device.friction.coulomb)
    mid, half = cal.coulomb_levels()
    np.testing.assert_allclose(mid, 0.0)
    np.testing.assert_allclose(half, device.friction.coulomb)
    assert DeviceCalibration.load(NOMINAL, device).source == cal.source
    with pytest.raises(ValueError):
        cal.force_constant[0] = 1.0  # immutable


def test_file_round_trip(device, tmp_path):
    cal = replace(DeviceCalibration.nominal(device),
                  coulomb_up=np.array([0.5, 0.6, 0.55, 0.45, 0.52, 0.58]),
                  current_offset=np.array([0.01, -0.02, 0.0, 0.003, 0.0, -0.004]),
                  source='test')
    path = tmp_path / 'calibration.yaml'
    cal.to_yaml(path, header='a test calibration\nsecond line')
    assert path.read_text().startswith('# a test calibration\n# second line\n')
    back = DeviceCalibration.from_yaml(path)
    assert back.source == 'test'
    for name, error in back.relative_error(cal).items():
        assert error < 1e-5, name  # the file keeps six significant digits
    assert DeviceCalibration.load(str(path), device).coulomb_up[1] == 0.6


def test_validation_names_the_problem(device, tmp_path):
    good = DeviceCalibration.nominal(device).to_dict()['calibration']
    with pytest.raises(ConfigError, match='unknown calibration key'):
        DeviceCalibration.from_dict({**good, 'force_constant': [1.0] * 6})
    missing = dict(good)
    missing.pop('current_gain')
    with pytest.raises(ConfigError, match='missing calibration key'):
        DeviceCalibration.from_dict(missing)
    with pytest.raises(ConfigError, match='6 finite numbers'):
        DeviceCalibration.from_dict({**good, 'coulomb_up_n': [0.4] * 5})
    with pytest.raises(ConfigError, match='must be > 0'):
        DeviceCalibration.from_dict({**good, 'current_gain': [0.9, 0.9, 0.0, 0.9, 0.9, 0.9]})
    with pytest.raises(ConfigError, match='must be >= 0'):
        DeviceCalibration.from_dict({**good, 'viscous_down_n_s_per_m': [-1.0] * 6})
    with pytest.raises(ConfigError, match='missing.yaml'):
        DeviceCalibration.from_yaml(tmp_path / 'missing.yaml')
