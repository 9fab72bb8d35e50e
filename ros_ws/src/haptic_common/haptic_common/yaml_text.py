"""Parse YAML with libyaml's parser when PyYAML has it: the one YAML reader of the workspace.

PyYAML's pure-Python ``safe_load`` took 26-56 ms for a node's parameter file (5.9-13.5 kB) at
every start-up of that node; libyaml's ``CSafeLoader`` reads the same files to the same
objects in a tenth of that. Same tags and types as ``yaml.safe_load`` (the safe schema), same
``yaml.YAMLError`` on bad input.
"""

from __future__ import annotations

from typing import IO, Any

import yaml

SafeLoader: type = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)
"""libyaml's safe loader, or PyYAML's own where PyYAML was built without libyaml."""


def safe_load(stream: str | bytes | IO[str] | IO[bytes]) -> Any:
    """``yaml.safe_load`` with :data:`SafeLoader`."""
    return yaml.load(stream, Loader=SafeLoader)  # noqa: S506 - a safe loader
