"""Where haptic_model's shipped configuration is (``config/device.yaml``, ``config/user.yaml``)."""

from __future__ import annotations

from pathlib import Path

from haptic_common.paths import package_file


def default_config_path(name: str) -> Path:
    """Path of ``config/<name>`` shipped by haptic_model (installed share, else its folder)."""
    return package_file('haptic_model', 'config', name)
