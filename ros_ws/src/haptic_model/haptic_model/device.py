"""The constant description of the 6-PSU device, loaded once from ``config/device.yaml``.

Like pinocchio's ``Model``, a :class:`DeviceModel` never changes after construction (frozen
dataclass, read-only arrays); everything computed per call lives in the functions of
:mod:`haptic_model.kinematics` and :mod:`haptic_model.dynamics`, which the methods here forward
to.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

import numpy as np

from haptic_common.contract import LEG_COUNT
from haptic_model.errors import ConfigError
from haptic_model.yaml_files import read_yaml


def _frozen(array: Any, shape: tuple[int, ...]) -> np.ndarray:
    out = np.array(array, dtype=np.float64)
    if out.shape != shape:
        raise ConfigError(f'expected shape {shape}, got {out.shape}')
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class MotorParameters:
    """DC motor and cable transmission of one actuator (all six are alike)."""

    torque_constant: float  # N m / A
    back_emf_constant: float  # V s / rad
    winding_resistance: float  # ohm
    winding_inductance: float  # H
    pulley_radius: float  # m
    rotor_inertia: float  # kg m^2, moment of inertia of the rotor (and what turns with it)

    @property
    def force_constant(self) -> float:
        """Actuator force per motor current [N/A] through the capstan."""
        return self.torque_constant / self.pulley_radius

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen along the leg [kg]: J / r^2 (kinetic energy J w^2 / 2 with
        w = q_dot / r). Inertia only: the rotor turns in place on the base, it has no weight
        along the leg."""
        return self.rotor_inertia / self.pulley_radius**2


@dataclass(frozen=True)
class AmplifierParameters:
    """Proportional current amplifier: V = gain (i_set - i), clipped to the supply."""

    gain: float  # V / A
    supply_voltage: float  # V
    max_current: float  # A


@dataclass(frozen=True)
class FrictionParameters:
    """Coulomb + viscous friction of one actuator along its axis."""

    coulomb: float  # N
    viscous: float  # N s / m
    coulomb_velocity_scale: float  # m/s, tanh smoothing width


@dataclass(frozen=True)
class DeviceModel:
    """Geometry, masses, motors and friction of the device. SI units, base frame z up."""

    base_points: np.ndarray  # (6, 3) m, spherical joint of leg i at actuator coordinate 0
    platform_points: np.ndarray  # (6, 3) m, universal joint of leg i in the platform frame
    link_length: float  # m
    stroke: tuple[float, float]  # m, (min, max) actuator coordinate
    home_pose: np.ndarray  # (4, 4) platform frame in the base frame at mid-stroke
    tcp_offset: np.ndarray  # (3,) m, tool centre point in the platform frame
    platform_mass: float  # kg
    platform_inertia: np.ndarray  # (3, 3) kg m^2 about the CoM, platform frame
    platform_com: np.ndarray  # (3,) m, platform frame
    slider_mass: float  # kg per leg: the part of the actuator that rises (weight and inertia)
    link_mass: float  # kg
    link_com_distance: float  # m from the platform joint towards the slider
    link_inertia_transverse: float  # kg m^2 about the CoM, perpendicular to the link
    gravity: float  # m/s^2, acting along -z
    link_mass_fraction_to_actuator: float  # simplified model, eq. (15)
    motor: MotorParameters
    amplifier: AmplifierParameters
    friction: FrictionParameters
    home_legs: np.ndarray = field(init=False)  # (6,) m, actuator coordinates at home

    def __post_init__(self) -> None:
        from haptic_model.kinematics import inverse_kinematics

        legs = inverse_kinematics(self, self.home_pose)
        legs.setflags(write=False)
        object.__setattr__(self, 'home_legs', legs)

    @property
    def reflected_inertia(self) -> float:
        """Motor rotor inertia reflected to each leg [kg], inertia only (no weight)."""
        return self.motor.reflected_inertia

    @property
    def actuator_inertial_mass(self) -> float:
        """Inertial mass of one actuator along its axis [kg]: slider + reflected rotor
        inertia (Table I's "0.135 + 0.385 kg"). Its weight is ``slider_mass`` g only."""
        return self.slider_mass + self.motor.reflected_inertia

    @property
    def weight(self) -> float:
        """Weight [N] of everything that moves: (platform + 6 links + 6 sliders) g."""
        return self.gravity * (self.platform_mass + 6 * (self.link_mass + self.slider_mass))

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def from_yaml(cls, path: str | Path) -> DeviceModel:
        """Load ``config/device.yaml`` (or a file of the same layout)."""
        path = Path(path)
        data = read_yaml(path, 'device description')
        try:
            return cls.from_dict(data)
        except ConfigError as err:
            raise ConfigError(f'{path}: {err}') from err

    @classmethod
    def from_dict(cls, data: Any) -> DeviceModel:
        """Build from the nested mapping of ``device.yaml``; unknown keys are errors."""
        reader = _Reader(data)
        geo = reader.section('geometry')
        base_radius = geo.positive('base_radius')
        base_half = geo.number('base_pair_half_angle')
        centres = geo.vector('base_pair_centres', 3)
        platform_radius = geo.positive('platform_radius')
        platform_half = geo.number('platform_pair_half_angle')
        platform_rotation = geo.number('platform_pair_rotation')
        link_length = geo.positive('link_length')
        stroke = geo.vector('stroke', 2)
        home_leg = geo.number('home_actuator_position')
        tcp_offset = geo.vector('tcp_offset', 3)
        geo.done()
        if not stroke[0] < home_leg < stroke[1]:
            raise ConfigError('geometry.home_actuator_position must lie inside geometry.stroke')

        base, platform = leg_attachment_points(
            base_radius, base_half, centres, platform_radius, platform_half, platform_rotation
        )
        home_pose = _home_pose(base, platform, link_length, home_leg)

        ine = reader.section('inertia')
        platform_mass = ine.positive('platform_mass')
        platform_com = ine.vector('platform_com', 3)
        platform_inertia = np.diag(ine.vector('platform_inertia_diagonal', 3))
        slider_mass = ine.positive('slider_mass')
        link_mass = ine.non_negative('link_mass')
        link_com_distance = ine.non_negative('link_com_distance')
        link_inertia = ine.non_negative('link_inertia_transverse')
        gravity = ine.non_negative('gravity')
        ine.done()
        if link_com_distance > link_length:
            raise ConfigError('inertia.link_com_distance must not exceed geometry.link_length')

        simp = reader.section('simplified_model')
        fraction = simp.number('link_mass_fraction_to_actuator')
        simp.done()
        if not 0.0 <= fraction <= 1.0:
            raise ConfigError('simplified_model.link_mass_fraction_to_actuator must be in [0, 1]')

        mot = reader.section('motor')
        motor = MotorParameters(
            torque_constant=mot.positive('torque_constant'),
            back_emf_constant=mot.positive('back_emf_constant'),
            winding_resistance=mot.positive('winding_resistance'),
            winding_inductance=mot.positive('winding_inductance'),
            pulley_radius=mot.positive('pulley_radius'),
            rotor_inertia=mot.non_negative('rotor_inertia'),
        )
        mot.done()
        amp = reader.section('amplifier')
        amplifier = AmplifierParameters(
            gain=amp.positive('gain'),
            supply_voltage=amp.positive('supply_voltage'),
            max_current=amp.positive('max_current'),
        )
        amp.done()
        fri = reader.section('friction')
        friction = FrictionParameters(
            coulomb=fri.non_negative('coulomb'),
            viscous=fri.non_negative('viscous'),
            coulomb_velocity_scale=fri.positive('coulomb_velocity_scale'),
        )
        fri.done()
        reader.done()

        return cls(
            base_points=_frozen(base, (6, 3)),
            platform_points=_frozen(platform, (6, 3)),
            link_length=link_length,
            stroke=(float(stroke[0]), float(stroke[1])),
            home_pose=_frozen(home_pose, (4, 4)),
            tcp_offset=_frozen(tcp_offset, (3,)),
            platform_mass=platform_mass,
            platform_inertia=_frozen(platform_inertia, (3, 3)),
            platform_com=_frozen(platform_com, (3,)),
            slider_mass=slider_mass,
            link_mass=link_mass,
            link_com_distance=link_com_distance,
            link_inertia_transverse=link_inertia,
            gravity=gravity,
            link_mass_fraction_to_actuator=fraction,
            motor=motor,
            amplifier=amplifier,
            friction=friction,
        )

    # -- forwards to the per-call functions ---------------------------------------------------

    def inverse_kinematics(self, pose: np.ndarray) -> np.ndarray:
        """Actuator coordinates [m] (6,) for a platform pose (4x4); see kinematics."""
        from haptic_model.kinematics import inverse_kinematics

        return inverse_kinematics(self, pose)

    def forward_kinematics(self, legs: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """Platform pose (4x4) for actuator coordinates [m]; see kinematics."""
        from haptic_model.kinematics import forward_kinematics

        return forward_kinematics(self, legs, guess)

    def jacobian(self, pose: np.ndarray) -> np.ndarray:
        """(6, 6) map from the platform twist [v, w] to leg rates [m/s]."""
        from haptic_model.kinematics import jacobian

        return jacobian(self, pose)

    def inverse_dynamics(
        self,
        pose: np.ndarray,
        twist: np.ndarray,
        twist_dot: np.ndarray,
        model: str = 'full',
        gravity: bool = True,
    ) -> np.ndarray:
        """Actuator forces [N] along +z in free space; see dynamics."""
        from haptic_model.dynamics import inverse_dynamics

        return inverse_dynamics(self, pose, twist, twist_dot, model=model, gravity=gravity)

    @property
    def home_tcp_position(self) -> np.ndarray:
        """Tool centre point [m] in the base frame at the home pose."""
        return self.home_pose[:3, :3] @ self.tcp_offset + self.home_pose[:3, 3]


def leg_attachment_points(
    base_radius: float,
    base_pair_half_angle: float,
    base_pair_centres: np.ndarray,
    platform_radius: float,
    platform_pair_half_angle: float,
    platform_pair_rotation: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Base and platform attachment points, leg i joining base point i to platform point i.

    Leg 2k and 2k+1 sit at -/+ the half angle about base pair centre k. The platform pairs are
    rotated by ``platform_pair_rotation`` from the base pairs; each leg goes to the nearest
    platform point, so the two legs of a base pair reach different platform pairs (section 2.1).
    """
    base = np.zeros((LEG_COUNT, 3))
    platform = np.zeros((LEG_COUNT, 3))
    for k, centre in enumerate(base_pair_centres):
        for side, sign in enumerate((-1.0, 1.0)):
            i = 2 * k + side
            base_angle = centre + sign * base_pair_half_angle
            # The nearest platform point lies in the neighbouring platform pair on the same side,
            # at the inner end of that pair.
            platform_angle = centre + sign * (platform_pair_rotation - platform_pair_half_angle)
            base[i] = (base_radius * math.cos(base_angle), base_radius * math.sin(base_angle), 0)
            platform[i] = (
                platform_radius * math.cos(platform_angle),
                platform_radius * math.sin(platform_angle),
                0.0,
            )
    return base, platform


def _home_pose(
    base: np.ndarray, platform: np.ndarray, link_length: float, home_leg: float
) -> np.ndarray:
    """Level platform above the base centre with every actuator at ``home_leg``.

    By the three-fold symmetry every leg has the same horizontal span, so one height fits all.
    """
    span = np.hypot(*(platform[0, :2] - base[0, :2]))
    if span >= link_length:
        raise ConfigError('links too short to reach the platform at any height')
    pose = np.eye(4)
    pose[2, 3] = base[0, 2] + home_leg + math.sqrt(link_length**2 - span**2)
    return pose


class _Reader:
    """Reads one mapping of the YAML, remembering which keys were used, to reject the rest."""

    def __init__(self, data: Any, where: str = '') -> None:
        if not isinstance(data, dict):
            kind = type(data).__name__
            raise ConfigError(f'{where or "document"}: expected a mapping, got {kind}')
        self._data = data
        self._where = where
        self._used: set[str] = set()

    def _name(self, key: str) -> str:
        return f'{self._where}.{key}' if self._where else key

    def _get(self, key: str) -> Any:
        if key not in self._data:
            raise ConfigError(f'missing key {self._name(key)}')
        self._used.add(key)
        return self._data[key]

    def section(self, key: str) -> _Reader:
        return _Reader(self._get(key), self._name(key))

    def number(self, key: str) -> float:
        value = self._get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{self._name(key)} must be a number, got {value!r}')
        if not math.isfinite(value):
            raise ConfigError(f'{self._name(key)} must be finite, got {value!r}')
        return float(value)

    def positive(self, key: str) -> float:
        value = self.number(key)
        if value <= 0.0:
            raise ConfigError(f'{self._name(key)} must be > 0, got {value!r}')
        return value

    def non_negative(self, key: str) -> float:
        value = self.number(key)
        if value < 0.0:
            raise ConfigError(f'{self._name(key)} must be >= 0, got {value!r}')
        return value

    def vector(self, key: str, length: int) -> np.ndarray:
        value = self._get(key)
        try:
            out = np.array(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ConfigError(f'{self._name(key)} must be a list of numbers: {err}') from err
        if out.shape != (length,) or not np.all(np.isfinite(out)):
            raise ConfigError(f'{self._name(key)} must be {length} finite numbers, got {value!r}')
        return out

    def done(self) -> None:
        unknown = sorted(set(self._data) - self._used)
        if unknown:
            raise ConfigError(
                f'unknown key(s) in {self._where or "document"}: {", ".join(map(str, unknown))}'
            )
