"""Reading the model's YAML files with one error format (ROS-free)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from haptic_common import yaml_text
from haptic_model.errors import ConfigError


def read_yaml(path: str | Path, what: str) -> Any:
    """The parsed content of ``path``; ConfigError names the file and ``what`` it should hold."""
    path = Path(path)
    try:
        return yaml_text.safe_load(path.read_text())
    except OSError as err:
        raise ConfigError(f'{path}: cannot read {what}: {err}') from err
    except yaml.YAMLError as err:
        raise ConfigError(f'{path}: not valid YAML: {err}') from err
