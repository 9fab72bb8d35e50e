"""What the controller knows of one device's actuators: a calibration, per leg.

The nominal device.yaml describes the device as designed (datasheet motor, amplifier design,
estimated friction). A real device differs leg by leg, and a user learns its actuators only by
measuring them: the device's own identification (``python -m haptic_driver.identification``,
the hand absent) writes a calibration file, and the controller reads it
(``control_node`` parameter ``calibration_file``). :meth:`DeviceCalibration.nominal` is what a
user has before any measurement: device.yaml's values for every leg.

Per leg (arrays of shape (6,)), SI units:

* ``force_constant`` [N/A]: actuator force per motor current, Kt / r (a known calibration mass
  at the TCP gives it);
* ``current_gain``: the amplifier's static gain, measured current / set-point at standstill;
* ``current_offset`` [A]: the current sensor's zero (amplifiers disabled);
* ``back_emf_damping`` [N s/m]: force lost to the back-EMF current drop per leg speed;
* ``coulomb_up`` / ``coulomb_down`` [N], ``viscous_up`` / ``viscous_down`` [N s/m]: friction
  against rising / lowering legs.

ROS-free, immutable (read-only arrays), like :class:`~haptic_model.device.DeviceModel`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from haptic_model.device import LEG_COUNT, DeviceModel
from haptic_model.errors import ConfigError
from haptic_model.yaml_files import read_yaml

# YAML key -> attribute, in file order.
_KEYS = {
    'force_constant_n_per_a': 'force_constant',
    'current_gain': 'current_gain',
    'current_offset_a': 'current_offset',
    'back_emf_damping_n_s_per_m': 'back_emf_damping',
    'coulomb_up_n': 'coulomb_up',
    'coulomb_down_n': 'coulomb_down',
    'viscous_up_n_s_per_m': 'viscous_up',
    'viscous_down_n_s_per_m': 'viscous_down',
}
_POSITIVE = ('force_constant', 'current_gain')
_NON_NEGATIVE = ('back_emf_damping', 'coulomb_up', 'coulomb_down', 'viscous_up',
                 'viscous_down')
NOMINAL = 'nominal'
"""The ``calibration_file`` value that means :meth:`DeviceCalibration.nominal`."""


def _legs(name: str, value: Any) -> np.ndarray:
    try:
        out = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f'calibration.{name} must be {LEG_COUNT} numbers: {err}') from err
    if out.shape != (LEG_COUNT,) or not np.all(np.isfinite(out)):
        raise ConfigError(f'calibration.{name} must be {LEG_COUNT} finite numbers, got {value!r}')
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class DeviceCalibration:
    """Identified per-leg actuator constants (see the module docstring)."""

    force_constant: np.ndarray
    current_gain: np.ndarray
    current_offset: np.ndarray
    back_emf_damping: np.ndarray
    coulomb_up: np.ndarray
    coulomb_down: np.ndarray
    viscous_up: np.ndarray
    viscous_down: np.ndarray
    source: str = ''  # where the numbers come from (procedure, device, date)

    def __post_init__(self) -> None:
        for attribute in _KEYS.values():
            object.__setattr__(self, attribute, _legs(attribute, getattr(self, attribute)))
        for name in _POSITIVE:
            if np.any(getattr(self, name) <= 0.0):
                raise ConfigError(f'calibration.{name} must be > 0, got {getattr(self, name)}')
        for name in _NON_NEGATIVE:
            if np.any(getattr(self, name) < 0.0):
                raise ConfigError(f'calibration.{name} must be >= 0, got {getattr(self, name)}')
        if not isinstance(self.source, str):
            raise ConfigError('calibration.source must be a string')

    @classmethod
    def nominal(cls, device: DeviceModel) -> DeviceCalibration:
        """device.yaml's values for every leg: what is known before measuring the device."""
        from haptic_model.dynamics import back_emf_damping

        motor, amp, friction = device.motor, device.amplifier, device.friction
        ones = np.ones(LEG_COUNT)
        return cls(
            force_constant=motor.force_constant * ones,
            current_gain=amp.gain / (amp.gain + motor.winding_resistance) * ones,
            current_offset=np.zeros(LEG_COUNT),
            back_emf_damping=back_emf_damping(device) * ones,
            coulomb_up=friction.coulomb * ones,
            coulomb_down=friction.coulomb * ones,
            viscous_up=friction.viscous * ones,
            viscous_down=friction.viscous * ones,
            source='nominal: device.yaml datasheet and design values, no measurement',
        )

    @classmethod
    def from_dict(cls, data: Any) -> DeviceCalibration:
        """From ``{'calibration': {...}}`` or the inner mapping; unknown keys are errors."""
        if isinstance(data, dict) and 'calibration' in data:
            data = data['calibration']
        if not isinstance(data, dict):
            raise ConfigError(f'calibration must be a mapping, got {type(data).__name__}')
        unknown = sorted(set(data) - set(_KEYS) - {'source'})
        if unknown:
            raise ConfigError(f'unknown calibration key(s): {", ".join(map(str, unknown))}')
        missing = [key for key in _KEYS if key not in data]
        if missing:
            raise ConfigError(f'missing calibration key(s): {", ".join(missing)}')
        values = {attribute: _legs(key, data[key]) for key, attribute in _KEYS.items()}
        return cls(**values, source=str(data.get('source', '')))

    @classmethod
    def from_yaml(cls, path: str | Path) -> DeviceCalibration:
        path = Path(path)
        data = read_yaml(path, 'calibration')
        try:
            return cls.from_dict(data)
        except ConfigError as err:
            raise ConfigError(f'{path}: {err}') from err

    @classmethod
    def load(cls, name: str, device: DeviceModel) -> DeviceCalibration:
        """``'nominal'`` -> :meth:`nominal`, ``''`` -> the shipped config/calibration.yaml,
        anything else a path."""
        if name == NOMINAL:
            return cls.nominal(device)
        if not name:
            # Shipped by the controller's package, found by name through the ament index (no
            # import of haptic_control).
            from haptic_common.paths import package_file

            name = str(package_file('haptic_control', 'config', 'calibration.yaml'))
        return cls.from_yaml(name)

    def to_dict(self) -> dict[str, Any]:
        """``{'calibration': {...}}`` with plain lists, the inverse of :meth:`from_dict`."""
        inner: dict[str, Any] = {'source': self.source}
        for key, attribute in _KEYS.items():
            inner[key] = [float(v) for v in getattr(self, attribute)]
        return {'calibration': inner}

    def to_yaml(self, path: str | Path, header: str = '') -> None:
        """Write the calibration file (``header``: comment lines on top)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        lines = [f'# {line}' if line else '#' for line in header.splitlines()]
        data = self.to_dict()
        inner = data['calibration']
        for key in _KEYS:  # six significant digits: far below what identification resolves
            inner[key] = [float(f'{v:.6g}') for v in inner[key]]
        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=99)
        path.write_text('\n'.join(lines) + ('\n' if lines else '') + text)

    def coulomb_levels(self) -> tuple[np.ndarray, np.ndarray]:
        """(mid, half) of the Coulomb friction per leg: friction ~ mid + half sign(v), with
        mid = (up - down) / 2 (the part that looks like a constant load) and half = (up +
        down) / 2; at rest mid is the middle of the stiction band."""
        return 0.5 * (self.coulomb_up - self.coulomb_down), 0.5 * (self.coulomb_up
                                                                   + self.coulomb_down)

    def relative_error(self, other: DeviceCalibration) -> dict[str, float]:
        """Largest |self / other - 1| per quantity over the legs (offset: absolute, in A)."""
        out = {}
        for attribute in _KEYS.values():
            ours, theirs = getattr(self, attribute), getattr(other, attribute)
            if attribute == 'current_offset':
                out[attribute] = float(np.max(np.abs(ours - theirs)))
            else:
                out[attribute] = float(np.max(np.abs(ours / theirs - 1.0)))
        return out


__all__ = ['NOMINAL', 'DeviceCalibration']
