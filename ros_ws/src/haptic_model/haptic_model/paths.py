"""Where the shipped configuration lives: the installed share directory, else the repository."""

from __future__ import annotations

from pathlib import Path


def default_config_path(name: str, package: str = 'haptic_model') -> Path:
    """Path of ``config/<name>`` as installed by ``package``, or in the source tree.

    Installed packages find it through the ament index (``share/<package>/config``); running
    from a source checkout falls back to the repository's top-level ``config/``.
    """
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            candidate = Path(get_package_share_directory(package)) / 'config' / name
            if candidate.is_file():
                return candidate
        except (PackageNotFoundError, OSError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    except ImportError:  # plain Python without ament: the source tree is all there is
        pass
    for parent in Path(__file__).resolve().parents:
        candidate = parent / 'config' / name
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'config/{name} not found (installed share or source tree)')
