"""DeviceModel: geometry of section 2.1, Table I values, YAML validation."""

import math

import numpy as np
import pytest
import yaml

from haptic_model import ConfigError, DeviceModel

from .conftest import CONFIG


def test_table_one_values(device):
    assert device.link_length == pytest.approx(0.124)
    assert device.stroke == (0.0, 0.130)
    assert device.platform_mass == pytest.approx(0.1)
    assert device.link_mass == pytest.approx(0.035)
    # Table I's actuator mass "0.135 + 0.385 kg": slider (weight and inertia) plus the Maxon
    # RE 40 rotor (142 g cm^2) reflected through the 6.07 mm capstan (inertia only).
    assert device.slider_mass == pytest.approx(0.135)
    assert device.motor.rotor_inertia == pytest.approx(142e-7)
    assert device.reflected_inertia == pytest.approx(1.42e-5 / 0.00607**2)
    assert device.reflected_inertia == pytest.approx(0.385, abs=0.001)
    assert device.actuator_inertial_mass == pytest.approx(0.135 + 0.385, abs=0.001)
    # Only what rises has weight: (0.1 + 6 * 0.035 + 6 * 0.135) g = 10.99 N.
    assert device.weight == pytest.approx((0.1 + 6 * 0.035 + 6 * 0.135) * 9.81)
    assert device.gravity == pytest.approx(9.81)
    assert device.link_com_distance == pytest.approx(0.062)
    assert device.link_inertia_transverse == pytest.approx(0.035 * 0.124**2 / 12)
    np.testing.assert_allclose(np.linalg.norm(device.platform_points, axis=1), 0.055)
    np.testing.assert_allclose(np.linalg.norm(device.base_points, axis=1), 0.100)


def test_pairs_120_degrees_apart_and_platform_rotated_60(device):
    base_angles = np.degrees(np.arctan2(device.base_points[:, 1], device.base_points[:, 0]))
    platform_angles = np.degrees(
        np.arctan2(device.platform_points[:, 1], device.platform_points[:, 0])
    )
    np.testing.assert_allclose(np.sort(base_angles % 360), [10, 110, 130, 230, 250, 350])
    # Platform pairs centred on 60, 180, 300 deg, +-10 deg.
    np.testing.assert_allclose(np.sort(platform_angles % 360), [50, 70, 170, 190, 290, 310])


def test_each_leg_goes_to_nearest_platform_point_and_legs_are_alike(device):
    spans = []
    for i in range(6):
        horizontal = np.linalg.norm(
            device.platform_points[:, :2] - device.base_points[i, :2], axis=1
        )
        assert int(np.argmin(horizontal)) == i
        spans.append(horizontal[i])
    np.testing.assert_allclose(spans, spans[0])
    # The two legs of a base pair reach different platform pairs (sec. 2.1).
    for k in range(3):
        a, b = device.platform_points[2 * k], device.platform_points[2 * k + 1]
        assert np.linalg.norm(a - b) > 0.05


def test_home_pose_is_mid_stroke_and_level(device):
    np.testing.assert_allclose(device.home_legs, 0.065, atol=1e-12)
    np.testing.assert_allclose(device.home_pose[:3, :3], np.eye(3))
    span = math.hypot(
        0.1 * math.cos(math.radians(10)) - 0.055 * math.cos(math.radians(50)),
        0.1 * math.sin(math.radians(10)) - 0.055 * math.sin(math.radians(50)),
    )
    assert device.home_pose[2, 3] == pytest.approx(0.065 + math.sqrt(0.124**2 - span**2))


def test_model_is_immutable(device):
    with pytest.raises(ValueError):
        device.base_points[0, 0] = 1.0
    with pytest.raises(AttributeError):
        device.link_length = 1.0


def _load_with(tmp_path, mutate):
    data = yaml.safe_load(CONFIG.read_text())
    mutate(data)
    path = tmp_path / 'device.yaml'
    path.write_text(yaml.safe_dump(data))
    return DeviceModel.from_yaml(path)


def test_unknown_key_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r'unknown key\(s\) in geometry: link_lenght'):
        _load_with(tmp_path, lambda d: d['geometry'].update(link_lenght=0.1))


def test_missing_key_is_named(tmp_path):
    with pytest.raises(ConfigError, match='missing key inertia.platform_mass'):
        _load_with(tmp_path, lambda d: d['inertia'].pop('platform_mass'))


@pytest.mark.parametrize(
    ('section', 'key', 'value', 'message'),
    [
        ('inertia', 'platform_mass', -0.1, 'must be > 0'),
        ('geometry', 'link_length', 'long', 'must be a number'),
        ('geometry', 'stroke', [0.0], 'must be 2 finite numbers'),
        ('geometry', 'link_length', 0.01, 'links too short'),
        ('geometry', 'home_actuator_position', 0.2, 'inside geometry.stroke'),
        ('simplified_model', 'link_mass_fraction_to_actuator', 1.5, r'\[0, 1\]'),
    ],
)
def test_bad_values_are_rejected(tmp_path, section, key, value, message):
    with pytest.raises(ConfigError, match=message):
        _load_with(tmp_path, lambda d: d[section].update({key: value}))


def test_unreadable_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match='missing.yaml'):
        DeviceModel.from_yaml(tmp_path / 'missing.yaml')
