"""The device backend a driver configuration names (ROS-free): ``sim`` or ``udp``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from .backend import BackendError, DeviceBackend
from .driver_config import BACKENDS, DriverConfig, DriverConfigError, shipped_config

BackendFactory = Callable[[DriverConfig], DeviceBackend]
"""Makes the backend of a configuration (tests inject their own)."""


class Logger(Protocol):
    def warning(self, message: str) -> object: ...


def make_backend(config: DriverConfig, logger: Logger | None = None) -> DeviceBackend:
    """The backend named by ``config.backend`` (raises DriverConfigError naming the problem)."""
    if config.backend == 'udp':
        return _make_udp_backend(config)
    if config.backend == 'sim':
        return _make_sim_backend(config, logger)
    raise DriverConfigError(
        f"unknown backend '{config.backend}' (expected one of {', '.join(BACKENDS)})")


def _make_udp_backend(config: DriverConfig) -> DeviceBackend:
    from .udp_backend import UdpBackend, UdpBackendConfig

    udp = config.udp
    try:
        backend_config = UdpBackendConfig(
            board_host=udp.board_host,
            board_port=udp.board_port,
            local_host=udp.local_host,
            local_port=udp.local_port,
            period_s=config.period_s,
            timeout_s=udp.timeout,
            connect_timeout_s=udp.connect_timeout,
            max_current_a=config.max_current or 1e-9,
            velocity_filter_hz=udp.velocity_filter_hz,
        )
    except (BackendError, ValueError) as exc:
        raise DriverConfigError(f'udp backend: {exc}') from exc
    return UdpBackend(backend_config)


def _make_sim_backend(config: DriverConfig, logger: Logger | None) -> DeviceBackend:
    """SimBackend from device_config, sim_config (section ``sim:``), user_script and seed."""
    sim_config = config.sim_config or shipped_config('driver.yaml', 'haptic_driver')
    if not sim_config:
        raise DriverConfigError('sim_config is empty and no installed config/driver.yaml found')
    if not Path(sim_config).is_file():
        raise DriverConfigError(f'sim_config file not found: {sim_config}')
    user_script = config.user_script
    if user_script and not Path(user_script).is_file():
        raise DriverConfigError(f'user_script file not found: {user_script}')
    try:
        from haptic_model.device import DeviceModel
        from haptic_model.errors import ConfigError
        from haptic_model.user import IntendedMotion, UserModelError

        from .sim_backend import SimBackend
        from .sim_device import SimConfig, SimConfigError, load_hand_and_motion
    except ImportError as exc:
        raise DriverConfigError(f'sim backend unavailable: {exc}') from exc
    try:
        device = DeviceModel.from_yaml(config.device_config_path)
        sim = SimConfig.from_yaml(sim_config)
        # A relative hand file is next to driver.yaml, else in haptic_model's config (the
        # hand model's owner; that is where the shipped user.yaml is).
        config_dir = Path(sim_config).parent
        hand_file = sim.hand_parameters_file
        if sim.hand_enabled and hand_file and not (config_dir / hand_file).is_file():
            fallback = shipped_config(hand_file, 'haptic_model')
            if fallback:
                config_dir = Path(fallback).parent
        hand, motion = load_hand_and_motion(device, sim, config_dir)
        if user_script:
            if hand is None:
                if logger is not None:
                    logger.warning(f'user_script {user_script} ignored: sim.hand_enabled is '
                                   'false')
            else:
                motion = IntendedMotion.from_yaml(user_script, device.home_tcp_position,
                                                  device.home_pose[:3, :3])
    except (ConfigError, SimConfigError, UserModelError, OSError) as exc:
        raise DriverConfigError(f'sim backend configuration: {exc}') from exc
    seed = None if config.seed < 0 else config.seed
    return SimBackend(device, sim, hand, motion, seed=seed, period_s=config.period_s)
