"""Where a package's shipped files are: its installed share directory, else its own folder.

Every package owns its data (``ros_ws/src/<package>/config``, ``scenes``, ...), installed to
``share/<package>/``. Installed, the ament index finds it; run from a source checkout without
an install (plain ``PYTHONPATH``), the file is looked up in the package's own folder, next to
its Python package -- never in other folders of the tree.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path


class PackageFileNotFoundError(FileNotFoundError):
    """A package does not ship the file asked for (the message names both places looked in)."""


def share_directory(package: str) -> Path | None:
    """``share/<package>`` of the installed package, None when it is not installed."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:  # plain Python without ament
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH unset
        return None


def source_directory(package: str) -> Path | None:
    """The package's folder in the source tree (``ros_ws/src/<package>``), when the Python
    package is imported from there; None otherwise."""
    spec = importlib.util.find_spec(package)
    if spec is None or spec.origin is None:
        return None
    folder = Path(spec.origin).resolve().parent.parent
    return folder if (folder / 'package.xml').is_file() else None


def package_file(package: str, *parts: str) -> Path:
    """The file ``parts`` (e.g. ``'config', 'device.yaml'``) that ``package`` ships."""
    looked = []
    for root in (share_directory(package), source_directory(package)):
        if root is None:
            continue
        candidate = root.joinpath(*parts)
        if candidate.is_file():
            return candidate
        looked.append(str(candidate))
    where = ', '.join(looked) or f'{package} is neither installed nor importable from source'
    raise PackageFileNotFoundError(f"{package} ships no {'/'.join(parts)} (looked in {where})")
