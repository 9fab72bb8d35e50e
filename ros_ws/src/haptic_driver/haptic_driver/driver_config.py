"""The driver's configuration: its parameters as one frozen, typed value (ROS-free).

Every parameter is declared in ``driver_node_parameters.yaml`` next to this module (type,
default, description, range, choices); :class:`DriverConfig` mirrors it field for field and
takes its defaults from there, so a test or a script builds a driver configuration without
rclpy, and the node builds one from its parameter values on *configure*.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import yaml

from haptic_common import yaml_text
from haptic_common.parameter_spec import NodeParameters, spec_defaults
from haptic_common.paths import package_file

DRIVER_NODE_PARAMETERS = NodeParameters.from_package('haptic_driver',
                                                    'driver_node_parameters.yaml')
"""Every parameter of driver_node (the one declaration)."""
BACKENDS = DRIVER_NODE_PARAMETERS['backend'].choices
MODES = DRIVER_NODE_PARAMETERS['mode'].choices
NS_PER_S = 1_000_000_000


class DriverConfigError(RuntimeError):
    """A parameter or configuration file is unusable (the message names it)."""


@dataclass(frozen=True)
@spec_defaults(DRIVER_NODE_PARAMETERS, prefix='udp.')
class UdpParameters:
    """The ``udp.*`` parameters: the link to the real-time board (docs/udp_protocol.md)."""

    board_host: str
    board_port: int
    local_host: str
    local_port: int
    timeout: float
    connect_timeout: float
    velocity_filter_hz: float


@dataclass(frozen=True)
@spec_defaults(DRIVER_NODE_PARAMETERS)
class DriverConfig:
    """The parameters of driver_node of the same names (units and meaning: the spec)."""

    autostart: bool
    backend: str
    mode: str
    rate_hz: float
    command_timeout: float
    clock_skew_tolerance: float
    engagement_ramp_time: float
    fade_time: float
    max_current: float
    max_tcp_force: float
    max_tcp_torque: float
    max_tcp_speed: float
    device_config: str
    sim_config: str
    user_script: str
    seed: int
    publish_ground_truth: bool
    hand_follows_target: bool
    frame_id: str
    max_steps: int
    duration: float
    lockstep_republish_period: float
    lockstep_wait_for_subscribers: int
    diagnostics_period: float
    answer_wait: float
    busy_wait: float
    busy_wait_adaptive: bool
    max_catch_up: float
    realtime_priority: int
    communication_priority: int
    cpu_affinity: str
    executor: str
    udp: UdpParameters

    @property
    def lockstep(self) -> bool:
        return self.mode == 'lockstep'

    @property
    def period_ns(self) -> int:
        return max(1, round(NS_PER_S / self.rate_hz))

    @property
    def period_s(self) -> float:
        return self.period_ns / NS_PER_S

    @property
    def duration_ns(self) -> int:
        return round(self.duration * NS_PER_S)

    @property
    def device_config_path(self) -> str:
        """device_config, or the device.yaml haptic_model ships ('' when there is none)."""
        return self.device_config or shipped_config('device.yaml', 'haptic_model')


def shipped_config(name: str, package: str) -> str:
    """``config/<name>`` shipped by ``package``; '' when it ships none."""
    try:
        return str(package_file(package, 'config', name))
    except FileNotFoundError:
        return ''


def device_max_current(path: str) -> float:
    """amplifier.max_current of a device.yaml; the declared default when it cannot be read."""
    fallback = DRIVER_NODE_PARAMETERS['max_current'].default
    try:
        with open(path, encoding='utf-8') as stream:
            value = float(yaml_text.safe_load(stream)['amplifier']['max_current'])
    except (OSError, TypeError, KeyError, ValueError, yaml.YAMLError):
        return fallback
    return value if math.isfinite(value) and value > 0 else fallback
