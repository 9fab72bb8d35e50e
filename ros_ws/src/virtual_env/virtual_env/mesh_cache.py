"""A cache of loaded and checked triangle meshes, keyed by the file's content (ROS-free).

Loading a mesh file with trimesh (``process=True``: vertices merged, faces cleaned) and checking
that it is watertight costs a virtual_env start ~0.6 s of CPU, most of it importing trimesh
(networkx, scipy.spatial, ...): a third of the 2 s in which a restarted node must answer
(issue 13). What comes out is a pure function of the file's bytes and of the trimesh version,
so the result of a successful load is kept: ``<cache dir>/<sha256 of the bytes, suffix,
trimesh version, cache format>.npz`` with the vertices and faces. A later load of the same
bytes reads the arrays back (the same values, bit for bit) without importing trimesh; any
other file, a changed file or another trimesh version misses and is loaded and checked again.
Only meshes that passed every check are stored (a bad file is reported each time), and only
self-contained formats (:data:`CACHED_SUFFIXES`: STL; an OBJ or PLY may name material or
texture files beside it that change how trimesh merges its vertices).

The cache directory is ``$XDG_CACHE_HOME/haptic6/meshes`` (``~/.cache/haptic6/meshes``);
``make setup`` fills it for the shipped scenes (``haptic_bringup.warmup``). A directory that
cannot be written only means no caching; an unreadable or inconsistent entry is a miss.
Entries are never removed (one per distinct mesh file, ~0.7 MB for the 20 480-triangle
molar): deleting the directory is always safe.
"""

from __future__ import annotations

from collections.abc import Callable
import hashlib
from importlib import metadata
import os
from pathlib import Path
import tempfile

import numpy as np

CACHE_FORMAT = 1
"""Bump when what is stored, or how a mesh is loaded and checked, changes."""

CACHED_SUFFIXES = ('.stl',)
"""Formats whose loaded mesh depends on the file's bytes alone."""

MeshArrays = tuple[np.ndarray, np.ndarray]
"""(vertices (n, 3) float64 m, faces (m, 3) int64)."""


def cache_directory() -> Path | None:
    """Where the meshes are kept (``$XDG_CACHE_HOME/haptic6/meshes``); None without a home."""
    base = os.environ.get('XDG_CACHE_HOME')
    if not base:
        try:
            base = str(Path.home() / '.cache')
        except (RuntimeError, KeyError):  # no HOME and no passwd entry: no cache
            return None
    return Path(base) / 'haptic6' / 'meshes'


def _loader_version() -> str:
    try:
        return metadata.version('trimesh')
    except metadata.PackageNotFoundError:
        return 'none'


def cache_key(data: bytes, suffix: str) -> str:
    """The entry's name: the content, the format it is read as and the loader's version."""
    digest = hashlib.sha256(data)
    digest.update(f'\0{suffix.lower()}\0{_loader_version()}\0{CACHE_FORMAT}'.encode())
    return digest.hexdigest()


def _read(entry: Path) -> MeshArrays | None:
    try:
        with np.load(entry, allow_pickle=False) as stored:
            vertices, faces = stored['vertices'], stored['faces']
    except (OSError, ValueError, KeyError, EOFError):
        return None
    # a consistent entry or none: a truncated or foreign file is a miss, never a wrong mesh
    if (vertices.dtype != np.float64 or faces.dtype != np.int64 or vertices.ndim != 2
            or faces.ndim != 2 or vertices.shape[1:] != (3,) or faces.shape[1:] != (3,)
            or len(faces) == 0 or faces.min() < 0 or faces.max() >= len(vertices)
            or not np.all(np.isfinite(vertices))):
        return None
    return vertices, faces


def _write(entry: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=entry.parent, suffix='.tmp')
    except OSError:
        return  # no cache here: loading works, only not faster next time
    try:
        with os.fdopen(fd, 'wb') as out:
            np.savez(out, vertices=vertices, faces=faces)
        os.replace(tmp, entry)  # atomic: a concurrent reader sees the whole entry or none
    except OSError:
        Path(tmp).unlink(missing_ok=True)


def load_cached(path: Path, load: Callable[[Path], MeshArrays],
                directory: Path | None = None) -> MeshArrays:
    """``load(path)`` (which loads and checks the mesh, raising on a bad one), or the arrays
    a previous successful ``load`` of the same bytes gave. OSError reading ``path`` propagates
    (the caller reports it)."""
    directory = directory or cache_directory()
    if path.suffix.lower() not in CACHED_SUFFIXES or directory is None:
        return load(path)
    key = cache_key(path.read_bytes(), path.suffix)
    entry = directory / f'{key}.npz'
    cached = _read(entry) if entry.is_file() else None
    if cached is not None:
        return cached
    vertices, faces = load(path)
    # stored only if the file did not change while it was loaded (else: the key of other bytes)
    if cache_key(path.read_bytes(), path.suffix) == key:
        _write(entry, vertices, faces)
    return vertices, faces
