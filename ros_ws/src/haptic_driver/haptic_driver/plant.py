"""The simulated device as a device of its own: how it differs from the nominal device.yaml.

A real device never matches its model: masses are off by the parts the CAD model leaves out,
each motor's torque constant and each amplifier's gain differ from the datasheet, friction
differs from carriage to carriage and between lifting and lowering, attachment points sit a
few tenths of a millimetre from the drawing. :class:`PlantConfig` states those differences
(``config/driver.yaml``, section ``sim.plant``; every value there has its source or argument);
:func:`plant_device` applies the geometric and mass part to the nominal
:class:`~haptic_model.device.DeviceModel` (the MuJoCo plant is built from it) and
:class:`PlantParameters` holds the resulting per-leg motor, amplifier and friction values. The
controller never sees any of this: it keeps the nominal device.yaml and a calibration
identified on the device (haptic_driver.device_identification).

Friction per leg and direction: ``coulomb_up``/``coulomb_down`` [N] oppose motion with the leg
rising/lowering (with stiction: at rest any force between ``-coulomb_down`` and
``coulomb_up`` is held), ``viscous_up``/``viscous_down`` [N s/m] times the speed.

:class:`PlantRanges` and :func:`draw_sim_config` give the random plants of the robustness
study: ranges in ``config/robustness.yaml``, drawn from a ``numpy.random.Generator`` in a fixed
order, so a seed reproduces a plant. ROS-free.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from haptic_common import yaml_text
from haptic_model.device import LEG_COUNT, DeviceModel

if TYPE_CHECKING:  # pragma: no cover
    from haptic_driver.sim_device import SimConfig


class PlantConfigError(ValueError):
    """An invalid plant description or range (the message names the key)."""


# Scalar scales of the nominal masses (x device.yaml).
_MASS_SCALES = ('platform_mass_scale', 'platform_inertia_scale', 'link_mass_scale',
                'slider_mass_scale', 'rotor_inertia_scale')
# Scalar scales of the nominal motor/amplifier values shared by all legs.
_SHARED_SCALES = ('winding_inductance_scale', 'supply_voltage_scale')
# Per-leg scales (six values each).
_LEG_SCALES = ('torque_constant_scale', 'winding_resistance_scale', 'amplifier_gain_scale',
               'coulomb_up_scale', 'coulomb_down_scale', 'viscous_up_scale',
               'viscous_down_scale')
# Per-leg attachment point offsets [m], (6, 3).
_OFFSETS = ('base_point_offsets_m', 'platform_point_offsets_m')
_FRICTION_SCALES = ('coulomb_up_scale', 'coulomb_down_scale', 'viscous_up_scale',
                    'viscous_down_scale')


def _ones() -> tuple[float, ...]:
    return (1.0,) * LEG_COUNT


def _zeros3() -> tuple[tuple[float, float, float], ...]:
    return ((0.0, 0.0, 0.0),) * LEG_COUNT


@dataclass(frozen=True)
class PlantConfig:
    """How the simulated device differs from the nominal one. Defaults: exactly nominal.

    Scales multiply device.yaml's values; offsets are added to its attachment points (base
    frame for the base points, platform frame for the platform points). The back-EMF
    constant follows the torque constant of the same motor (Ke = Kt in SI units).
    """

    platform_mass_scale: float = 1.0
    platform_inertia_scale: float = 1.0
    link_mass_scale: float = 1.0  # mass and transverse inertia of the links (same rods)
    slider_mass_scale: float = 1.0
    rotor_inertia_scale: float = 1.0
    winding_inductance_scale: float = 1.0
    supply_voltage_scale: float = 1.0
    torque_constant_scale: tuple[float, ...] = _ones()
    winding_resistance_scale: tuple[float, ...] = _ones()
    amplifier_gain_scale: tuple[float, ...] = _ones()
    coulomb_up_scale: tuple[float, ...] = _ones()
    coulomb_down_scale: tuple[float, ...] = _ones()
    viscous_up_scale: tuple[float, ...] = _ones()
    viscous_down_scale: tuple[float, ...] = _ones()
    base_point_offsets_m: tuple[tuple[float, float, float], ...] = _zeros3()
    platform_point_offsets_m: tuple[tuple[float, float, float], ...] = _zeros3()

    def __post_init__(self) -> None:
        for name in _MASS_SCALES + _SHARED_SCALES:
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for name in _LEG_SCALES:
            allow_zero = name in _FRICTION_SCALES  # a frictionless plant is a valid test plant
            values = _per_leg(name, getattr(self, name))
            if any(not (v >= 0.0 if allow_zero else v > 0.0) for v in values):
                bound = '>= 0' if allow_zero else '> 0'
                raise PlantConfigError(f'sim.plant.{name} must be {bound}, got '
                                       f'{getattr(self, name)!r}')
            object.__setattr__(self, name, values)
        for name in _OFFSETS:
            object.__setattr__(self, name, _points(name, getattr(self, name)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> PlantConfig:
        """From the mapping under ``sim.plant``; unknown keys are errors."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise PlantConfigError(f'sim.plant must be a mapping, got {type(data).__name__}')
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise PlantConfigError(f'unknown sim.plant key(s): {", ".join(map(str, unknown))}')
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        """Plain YAML-ready mapping (lists, floats), the inverse of :meth:`from_dict`."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _OFFSETS:
                out[f.name] = [list(p) for p in value]
            elif f.name in _LEG_SCALES:
                out[f.name] = list(value)
            else:
                out[f.name] = value
        return out

    def frictionless(self) -> PlantConfig:
        """The same plant without mechanical friction (for energy and coasting checks)."""
        zero = (0.0,) * LEG_COUNT
        return replace(self, coulomb_up_scale=zero, coulomb_down_scale=zero,
                       viscous_up_scale=zero, viscous_down_scale=zero)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
        math.isfinite(value) and value > 0.0
    ):
        raise PlantConfigError(f'sim.plant.{name} must be a positive number, got {value!r}')
    return float(value)


def _per_leg(name: str, value: Any) -> tuple[float, ...]:
    try:
        values = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise PlantConfigError(f'sim.plant.{name} must be {LEG_COUNT} numbers: {err}') from err
    if values.shape != (LEG_COUNT,) or not np.all(np.isfinite(values)):
        raise PlantConfigError(f'sim.plant.{name} must be {LEG_COUNT} finite numbers, got '
                               f'{value!r}')
    return tuple(float(v) for v in values)


def _points(name: str, value: Any) -> tuple[tuple[float, float, float], ...]:
    try:
        values = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise PlantConfigError(f'sim.plant.{name} must be {LEG_COUNT} x 3 numbers: {err}') \
            from err
    if values.shape != (LEG_COUNT, 3) or not np.all(np.isfinite(values)):
        raise PlantConfigError(f'sim.plant.{name} must be {LEG_COUNT} points [x, y, z], got '
                               f'{value!r}')
    if np.max(np.abs(values)) > 0.005:
        raise PlantConfigError(f'sim.plant.{name}: offsets above 5 mm are not a tolerance, got '
                               f'{np.max(np.abs(values))} m')
    return tuple((float(x), float(y), float(z)) for x, y, z in values)


def _frozen(array: np.ndarray) -> np.ndarray:
    out = np.array(array, dtype=np.float64)
    out.setflags(write=False)
    return out


def plant_device(nominal: DeviceModel, plant: PlantConfig) -> DeviceModel:
    """The plant's geometry and masses: the nominal model with ``plant``'s deviations.

    The home pose stays the nominal one (a pose in the base frame); the plant reaches it with
    slightly different leg coordinates. Friction, motor and amplifier values of the returned
    model are the nominal ones: the plant's are in :class:`PlantParameters`.
    """
    return replace(
        nominal,
        base_points=_frozen(nominal.base_points + np.asarray(plant.base_point_offsets_m)),
        platform_points=_frozen(nominal.platform_points
                                + np.asarray(plant.platform_point_offsets_m)),
        platform_mass=nominal.platform_mass * plant.platform_mass_scale,
        platform_inertia=_frozen(nominal.platform_inertia * plant.platform_inertia_scale),
        link_mass=nominal.link_mass * plant.link_mass_scale,
        link_inertia_transverse=nominal.link_inertia_transverse * plant.link_mass_scale,
        slider_mass=nominal.slider_mass * plant.slider_mass_scale,
        motor=replace(nominal.motor,
                      rotor_inertia=nominal.motor.rotor_inertia * plant.rotor_inertia_scale),
    )


def _leg_array(values) -> np.ndarray:
    return _frozen(np.broadcast_to(np.asarray(values, dtype=np.float64), (LEG_COUNT,)))


@dataclass(frozen=True, eq=False)
class PlantParameters:
    """The simulated device's true per-leg values (arrays of shape (6,)) and its model."""

    device: DeviceModel  # the plant's geometry and masses (plant_device)
    torque_constant: np.ndarray  # N m/A
    back_emf_constant: np.ndarray  # V s/rad
    winding_resistance: np.ndarray  # ohm
    winding_inductance: np.ndarray  # H
    amplifier_gain: np.ndarray  # V/A
    supply_voltage: np.ndarray  # V
    pulley_radius: float  # m
    max_current: float  # A, set-point range of the amplifiers
    coulomb_up: np.ndarray  # N, against rising legs
    coulomb_down: np.ndarray  # N, against lowering legs
    viscous_up: np.ndarray  # N s/m, rising
    viscous_down: np.ndarray  # N s/m, lowering

    @classmethod
    def from_device(cls, device: DeviceModel, config: SimConfig | PlantConfig | None = None,
                    ) -> PlantParameters:
        """The plant of ``config`` (a SimConfig, its PlantConfig, or None = nominal) around
        the nominal ``device``."""
        plant = getattr(config, 'plant', config)
        plant = PlantConfig() if plant is None else plant
        m, a, f = device.motor, device.amplifier, device.friction
        kt = np.asarray(plant.torque_constant_scale)
        return cls(
            device=plant_device(device, plant),
            torque_constant=_leg_array(m.torque_constant * kt),
            back_emf_constant=_leg_array(m.back_emf_constant * kt),
            winding_resistance=_leg_array(
                m.winding_resistance * np.asarray(plant.winding_resistance_scale)),
            winding_inductance=_leg_array(m.winding_inductance * plant.winding_inductance_scale),
            amplifier_gain=_leg_array(a.gain * np.asarray(plant.amplifier_gain_scale)),
            supply_voltage=_leg_array(a.supply_voltage * plant.supply_voltage_scale),
            pulley_radius=m.pulley_radius,
            max_current=a.max_current,
            coulomb_up=_leg_array(f.coulomb * np.asarray(plant.coulomb_up_scale)),
            coulomb_down=_leg_array(f.coulomb * np.asarray(plant.coulomb_down_scale)),
            viscous_up=_leg_array(f.viscous * np.asarray(plant.viscous_up_scale)),
            viscous_down=_leg_array(f.viscous * np.asarray(plant.viscous_down_scale)),
        )

    @property
    def force_constant(self) -> np.ndarray:
        """N/A along each leg: Kt / r."""
        return self.torque_constant / self.pulley_radius

    @property
    def static_current_gain(self) -> np.ndarray:
        """i / i_set at standstill without saturation, per leg: gain / (gain + R)."""
        return self.amplifier_gain / (self.amplifier_gain + self.winding_resistance)

    @property
    def back_emf_current_per_speed(self) -> np.ndarray:
        """A per m/s: the steady current lost to back-EMF, Ke / (r (gain + R))."""
        return self.back_emf_constant / (
            self.pulley_radius * (self.amplifier_gain + self.winding_resistance))

    @property
    def back_emf_damping(self) -> np.ndarray:
        """N s/m: the force that back-EMF current loss costs per leg speed."""
        return self.force_constant * self.back_emf_current_per_speed

    @property
    def coulomb_symmetric(self) -> np.ndarray:
        """N: the symmetric Coulomb level (MuJoCo frictionloss), (up + down) / 2."""
        return 0.5 * (self.coulomb_up + self.coulomb_down)

    @property
    def coulomb_bias(self) -> np.ndarray:
        """N: the constant part of asymmetric Coulomb friction, (up - down) / 2, acting
        downwards; with the symmetric level it gives exactly -up rising, +down lowering, and
        stiction between them at rest."""
        return 0.5 * (self.coulomb_up - self.coulomb_down)

    @property
    def viscous_symmetric(self) -> np.ndarray:
        """N s/m: (up + down) / 2, MuJoCo's implicit joint damping."""
        return 0.5 * (self.viscous_up + self.viscous_down)

    @property
    def viscous_asymmetry(self) -> np.ndarray:
        """N s/m: (up - down) / 2; the force -(up - down) / 2 |v| added explicitly."""
        return 0.5 * (self.viscous_up - self.viscous_down)

    def motor_block(self) -> np.ndarray:
        """(6, MOTOR_PARAMETERS) rows of the simulator kernels' motor layout, one per leg."""
        from haptic_driver import _sim_kernels as kern

        out = np.empty((LEG_COUNT, kern.MOTOR_PARAMETERS))
        out[:, kern.M_FORCE_CONSTANT] = self.force_constant
        out[:, kern.M_BACK_EMF] = self.back_emf_constant
        out[:, kern.M_RESISTANCE] = self.winding_resistance
        out[:, kern.M_INDUCTANCE] = self.winding_inductance
        out[:, kern.M_GAIN] = self.amplifier_gain
        out[:, kern.M_SUPPLY] = self.supply_voltage
        out[:, kern.M_PULLEY] = self.pulley_radius
        out[:, kern.M_CURRENT_LIMIT] = self.max_current
        return out

    def leg_vector(self, leg: int) -> np.ndarray:
        """Motor parameter vector of one leg (what ``_sim_kernels.amplifier_current`` takes)."""
        return self.motor_block()[leg].copy()

    def friction_force(self, leg_velocities: np.ndarray) -> np.ndarray:
        """Friction force [N] on sliding legs (v != 0), along +z: what opposes the motion."""
        v = np.asarray(leg_velocities, dtype=np.float64)
        return np.where(v > 0.0, -self.coulomb_up - self.viscous_up * v,
                        np.where(v < 0.0, self.coulomb_down - self.viscous_down * v, 0.0))


# -- random plants for the robustness study ------------------------------------------------


_SENSOR_RANGES = ('current_noise_std_a',)
_SENSOR_BOUNDS = ('current_offset_a',)
_BOUND_KEYS = ('base_point_offset_m', 'platform_point_offset_m')


@dataclass(frozen=True)
class PlantRanges:
    """Uniform ranges around the nominal device for random plants (config/robustness.yaml).

    ``scales``: name -> (low, high) for every :class:`PlantConfig` scale (per-leg scales are
    drawn independently for each leg); ``base_point_offset_m`` and ``platform_point_offset_m``:
    the largest |offset| per coordinate [m]; ``current_offset_a``: the largest |sensor
    offset| per leg [A]; ``current_noise_std_a``: (low, high) [A].
    """

    scales: Mapping[str, tuple[float, float]]
    base_point_offset_m: float
    platform_point_offset_m: float
    current_offset_a: float
    current_noise_std_a: tuple[float, float]

    @classmethod
    def from_dict(cls, data: Any) -> PlantRanges:
        if isinstance(data, Mapping) and 'plant_ranges' in data:
            data = data['plant_ranges']
        if not isinstance(data, Mapping):
            raise PlantConfigError('plant_ranges must be a mapping')
        scale_names = _MASS_SCALES + _SHARED_SCALES + _LEG_SCALES
        known = set(scale_names) | set(_BOUND_KEYS) | set(_SENSOR_BOUNDS) | set(_SENSOR_RANGES)
        unknown = sorted(set(data) - known)
        if unknown:
            raise PlantConfigError(f'unknown plant_ranges key(s): {", ".join(unknown)}')
        missing = sorted(known - set(data))
        if missing:
            raise PlantConfigError(f'missing plant_ranges key(s): {", ".join(missing)}')
        scales = {}
        for name in scale_names:
            low, high = _interval(name, data[name])
            if low <= 0.0 and name not in _FRICTION_SCALES:
                raise PlantConfigError(f'plant_ranges.{name} must stay > 0, got {data[name]!r}')
            scales[name] = (low, high)
        bounds = {}
        for name in _BOUND_KEYS + _SENSOR_BOUNDS:
            value = data[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= 0.0
            ):
                raise PlantConfigError(f'plant_ranges.{name} must be a number >= 0, got '
                                       f'{value!r}')
            bounds[name] = float(value)
        noise = _interval('current_noise_std_a', data['current_noise_std_a'])
        if noise[0] < 0.0:
            raise PlantConfigError('plant_ranges.current_noise_std_a must be >= 0')
        return cls(scales=scales, current_noise_std_a=noise, **bounds)

    @classmethod
    def from_yaml(cls, path: str | Path) -> PlantRanges:
        try:
            data = yaml_text.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as err:
            raise PlantConfigError(f'{path}: {err}') from err
        try:
            return cls.from_dict(data)
        except PlantConfigError as err:
            raise PlantConfigError(f'{path}: {err}') from err


def _interval(name: str, value: Any) -> tuple[float, float]:
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise PlantConfigError(f'plant_ranges.{name} must be [low, high]: {err}') from err
    if not (math.isfinite(low) and math.isfinite(high) and low <= high):
        raise PlantConfigError(f'plant_ranges.{name} must be finite with low <= high, got '
                               f'{value!r}')
    return low, high


def draw_plant(rng: np.random.Generator, ranges: PlantRanges) -> PlantConfig:
    """One random plant: every scale uniform in its range, offsets uniform in +-bound.

    Draws in the fixed order of the PlantConfig fields, so the same generator state gives the
    same plant.
    """
    values: dict[str, Any] = {}
    for f in fields(PlantConfig):
        name = f.name
        if name in _OFFSETS:
            bound = (ranges.base_point_offset_m if name == 'base_point_offsets_m'
                     else ranges.platform_point_offset_m)
            values[name] = rng.uniform(-bound, bound, (LEG_COUNT, 3))
        elif name in _LEG_SCALES:
            low, high = ranges.scales[name]
            values[name] = rng.uniform(low, high, LEG_COUNT)
        else:
            low, high = ranges.scales[name]
            values[name] = float(rng.uniform(low, high))
    return PlantConfig(**values)


def draw_sim_config(rng: np.random.Generator, ranges: PlantRanges, base: SimConfig | None = None,
                    ) -> SimConfig:
    """``base`` (default: SimConfig()) with a random plant and random current-sensor errors.

    The sensor noise seed is drawn too, so one generator reproduces the whole device.
    """
    from haptic_driver.sim_device import SimConfig

    base = SimConfig() if base is None else base
    plant = draw_plant(rng, ranges)
    bound = ranges.current_offset_a
    offsets = tuple(float(v) for v in rng.uniform(-bound, bound, LEG_COUNT))
    noise = float(rng.uniform(*ranges.current_noise_std_a))
    seed = int(rng.integers(0, 2**31 - 1))
    return replace(base, plant=plant, current_offset_a=offsets, current_noise_std_a=noise,
                   seed=seed)


def default_ranges_path() -> Path:
    """The shipped config/robustness.yaml (installed share of haptic_driver, or the source)."""
    from haptic_common.paths import package_file

    return package_file('haptic_driver', 'config', 'robustness.yaml')


__all__ = [
    'PlantConfig',
    'PlantConfigError',
    'PlantParameters',
    'PlantRanges',
    'default_ranges_path',
    'draw_plant',
    'draw_sim_config',
    'plant_device',
]
