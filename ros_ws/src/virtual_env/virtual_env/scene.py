"""Scenes of the virtual environment: YAML loading, immutable object models and their errors.

A scene file (YAML, SI units) looks like::

    name: wall                       # optional, defaults to the file stem
    objects:
      - name: wall
        type: halfspace              # halfspace | plane (alias) | box | sphere | mesh
        normal: [0.0, 0.0, 1.0]      # halfspace/plane: outward unit normal (free side)
        offset: 0.19881468525362276  # halfspace/plane: surface is normal . p = offset [m]
        stiffness: 5.0e4             # N/m
        damping: 20.0                # N s/m
      - name: tooth
        type: mesh
        file: ../meshes/molar.stl    # STL/OBJ/PLY, relative to this YAML file
        scale: 1.0                   # number or [sx, sy, sz]; vertices are scaled, then posed
        pose: {position: [0, 0, 0.2], rpy: [0, 0, 0]}  # or quaternion: [x, y, z, w]
        stiffness: 4.0e4
        damping: 15.0
      - {name: block, type: box, size: [0.03, 0.014, 0.01], pose: {position: [0, 0, 0.19]},
         stiffness: 1.0e4, damping: 5.0}
      - {name: ball, type: sphere, radius: 0.005, pose: {position: [0, 0, 0.1]},
         stiffness: 1.0e4, damping: 5.0}

Every object may also carry ``color: [r, g, b, a]`` (0..1) for the markers and
``forbidden: true`` (a contact the drilling score counts as an error, e.g. the gingiva).

A removable, labelled voxel tooth (:mod:`virtual_env.tissue`, at most one per scene)::

      - name: tooth
        type: volume
        procedural: molar            # the shipped molar's layered volume, or:
        # file: scan.npz             # .npz (labels, spacing, origin) / .npy / .nrrd
        # spacing: 1.0e-4            # m: .npy (required) or override; procedural voxel edge
        # origin: [0, 0, 0]          # m, centre of voxel (0, 0, 0): .npy (required) or override
        pose: {position: [0, 0, 0.2018528]}   # translation only (the grid stays axis-aligned)
        tissues:                     # optional, per tissue: stiffness, damping, hardness,
          caries: {hardness: 1.0e8}  # threshold_force (defaults: tissue.DEFAULT_TISSUES)
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path

import numpy as np
import yaml

from haptic_common import yaml_text
from haptic_common.rotations import matrix_from_quaternion, matrix_from_rpy

from .mesh_cache import load_cached


class SceneError(ValueError):
    """Base class of every scene problem; the message names the file and the problem."""


class SceneNotFoundError(SceneError):
    """The scene name is not a shipped scene and not an existing YAML file."""


class SceneFormatError(SceneError):
    """The YAML is unreadable, has an unknown or missing key, or a bad value."""


class MeshFileError(SceneError):
    """A mesh file is missing, unreadable or empty."""


class MeshNotWatertightError(SceneError):
    """A mesh is not watertight (it does not bound a solid: inside/outside is undefined)."""


DEFAULT_COLORS = {
    'halfspace': (0.6, 0.6, 0.7, 0.5),
    'box': (0.9, 0.55, 0.55, 1.0),
    'sphere': (0.5, 0.7, 0.9, 1.0),
    'mesh': (0.95, 0.93, 0.85, 1.0),
    'volume': (0.96, 0.94, 0.86, 1.0),
}


@dataclass(frozen=True)
class Pose:
    """Rigid transform: ``p_world = rotation @ p_local + position``."""

    position: np.ndarray  # (3,) m
    rotation: np.ndarray  # (3, 3)


@dataclass(frozen=True)
class SceneObject:
    """Fields shared by every object: name, contact stiffness [N/m], damping [N s/m], colour."""

    name: str
    stiffness: float
    damping: float
    color: tuple[float, float, float, float]
    forbidden: bool = field(default=False, kw_only=True)  # counted by the drilling score


@dataclass(frozen=True)
class HalfSpace(SceneObject):
    """Solid half-space ``normal . p <= offset``; its surface is horizontal when normal = z."""

    normal: np.ndarray  # (3,) unit
    offset: float  # m


@dataclass(frozen=True)
class Box(SceneObject):
    """Solid box of edge lengths ``size`` centred at ``pose``."""

    size: np.ndarray  # (3,) m
    pose: Pose


@dataclass(frozen=True)
class Sphere(SceneObject):
    """Solid sphere."""

    radius: float  # m
    center: np.ndarray  # (3,) m


@dataclass(frozen=True)
class Mesh(SceneObject):
    """Watertight triangle mesh, vertices already scaled and posed into the base frame."""

    vertices: np.ndarray  # (n, 3) m, base frame
    faces: np.ndarray  # (m, 3) int64
    source: str  # file it came from


@dataclass(frozen=True)
class Scene:
    """A named set of objects, all in the base frame."""

    name: str
    source: str
    objects: tuple[SceneObject, ...]


_COMMON_KEYS = {'name', 'type', 'stiffness', 'damping', 'color', 'forbidden'}
_TYPE_KEYS = {
    'halfspace': {'normal', 'offset'},
    'plane': {'normal', 'offset'},
    'box': {'size', 'pose'},
    'sphere': {'radius', 'pose'},
    'mesh': {'file', 'scale', 'pose'},
    'volume': {'file', 'procedural', 'spacing', 'origin', 'pose', 'tissues'},
}
_REQUIRED = {
    'halfspace': {'normal', 'offset'},
    'plane': {'normal', 'offset'},
    'box': {'size'},
    'sphere': {'radius'},
    'mesh': {'file'},
    'volume': set(),
}
MESH_SUFFIXES = ('.stl', '.obj', '.ply')


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _vector(src: str, where: str, value, n: int = 3) -> np.ndarray:
    if isinstance(value, (list, tuple)):
        value = [float(v) if isinstance(v, str) and _is_float(v) else v for v in value]
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise SceneFormatError(f'{src}: {where} must be a list of {n} numbers') from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise SceneFormatError(
            f'{src}: {where} must be a list of {n} finite numbers, got {value!r}'
        )
    return a


def _number(src: str, where: str, value, low: float = -math.inf, positive=False) -> float:
    if isinstance(value, str):  # PyYAML (YAML 1.1) reads 5.0e4 without a sign as a string
        try:
            value = float(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SceneFormatError(f'{src}: {where} must be a number, got {value!r}')
    x = float(value)
    if not math.isfinite(x) or x < low or (positive and x <= 0.0):
        bound = '> 0' if positive else f'>= {low}'
        raise SceneFormatError(f'{src}: {where} must be finite and {bound}, got {value!r}')
    return x


def _pose(src: str, where: str, value) -> Pose:
    if value is None:
        return Pose(_frozen(np.zeros(3)), _frozen(np.eye(3)))
    if not isinstance(value, dict):
        raise SceneFormatError(f'{src}: {where}.pose must be a mapping')
    unknown = set(value) - {'position', 'rpy', 'quaternion'}
    if unknown:
        raise SceneFormatError(f'{src}: {where}.pose: unknown key(s) {sorted(unknown)}')
    if 'rpy' in value and 'quaternion' in value:
        raise SceneFormatError(f'{src}: {where}.pose: give either rpy or quaternion, not both')
    position = _vector(src, f'{where}.pose.position', value.get('position', [0, 0, 0]))
    if 'quaternion' in value:
        q = _vector(src, f'{where}.pose.quaternion', value['quaternion'], 4)
        if np.linalg.norm(q) < 1e-9:
            raise SceneFormatError(f'{src}: {where}.pose.quaternion must be non-zero')
        rotation = matrix_from_quaternion(*q)
    else:
        rotation = matrix_from_rpy(*_vector(src, f'{where}.pose.rpy', value.get('rpy', [0, 0, 0])))
    return Pose(_frozen(position), _frozen(rotation))


def load_mesh_file(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Load a triangle mesh (STL/OBJ/PLY) with trimesh; check it is non-empty and watertight.

    A mesh that passed the checks before is read back from :mod:`virtual_env.mesh_cache`
    (same bytes, same arrays) without importing trimesh."""
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise MeshFileError(
            f'{path}: unsupported mesh format {path.suffix!r} '
            f'(use one of {", ".join(MESH_SUFFIXES)})'
        )
    if not path.is_file():
        raise MeshFileError(f'{path}: mesh file does not exist')
    try:
        if path.stat().st_size == 0:
            raise MeshFileError(f'{path}: mesh file is empty')
        return load_cached(path, _load_checked_mesh)
    except OSError as exc:
        raise MeshFileError(f'{path}: cannot read mesh: {exc}') from exc


def _load_checked_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh  # heavy import, only when a mesh is not in the cache

    try:
        mesh = trimesh.load(str(path), force='mesh', process=True)
    except ImportError as exc:
        # trimesh guesses a text encoding (with an optional module) for bytes that are no
        # binary mesh: the file is not a mesh, whatever the missing module
        raise MeshFileError(
            f'{path}: cannot read mesh: not a valid {path.suffix.lstrip(".").upper()} file'
        ) from exc
    except Exception as exc:  # noqa: BLE001 - trimesh raises many unrelated types
        raise MeshFileError(f'{path}: cannot read mesh: {exc}') from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshFileError(f'{path}: mesh file has no triangles')
    if not mesh.is_watertight:
        raise MeshNotWatertightError(
            f'{path}: mesh is not watertight ({len(mesh.faces)} '
            'triangles with open edges); the solid is undefined'
        )
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _parse_object(src: str, base_dir: Path, i: int, spec) -> SceneObject:
    where = f'objects[{i}]'
    if not isinstance(spec, dict):
        raise SceneFormatError(f'{src}: {where} must be a mapping')
    kind = spec.get('type')
    if kind not in _TYPE_KEYS:
        raise SceneFormatError(
            f'{src}: {where}.type must be one of {sorted(_TYPE_KEYS)}, got {kind!r}'
        )
    unknown = set(spec) - _COMMON_KEYS - _TYPE_KEYS[kind]
    if unknown:
        raise SceneFormatError(f'{src}: {where} ({kind}): unknown key(s) {sorted(unknown)}')
    contact = {'stiffness', 'damping'} if kind != 'volume' else set()  # volume: per tissue
    missing = (_REQUIRED[kind] | contact) - set(spec)
    if missing:
        raise SceneFormatError(f'{src}: {where} ({kind}): missing key(s) {sorted(missing)}')
    name = str(spec.get('name', f'{kind}_{i}'))
    where = f'{where} ({name})'
    if kind == 'volume':
        unknown = {'stiffness', 'damping'} & set(spec)
        if unknown:
            raise SceneFormatError(
                f'{src}: {where}: a volume takes stiffness and damping per tissue '
                f'("tissues"), not {sorted(unknown)}'
            )
    stiffness = _number(src, f'{where}.stiffness', spec.get('stiffness', 1.0), positive=True)
    damping = _number(src, f'{where}.damping', spec.get('damping', 0.0), low=0.0)
    forbidden = spec.get('forbidden', False)
    if not isinstance(forbidden, bool):
        raise SceneFormatError(f'{src}: {where}.forbidden must be true or false')
    color = spec.get('color', DEFAULT_COLORS['halfspace' if kind == 'plane' else kind])
    c = _vector(src, f'{where}.color', color, 4)
    if np.any(c < 0.0) or np.any(c > 1.0):
        raise SceneFormatError(f'{src}: {where}.color components must be in [0, 1]')
    common = {
        'name': name,
        'stiffness': stiffness,
        'damping': damping,
        'color': tuple(float(v) for v in c),
        'forbidden': forbidden,
    }
    if kind in ('halfspace', 'plane'):
        normal = _vector(src, f'{where}.normal', spec['normal'])
        norm = float(np.linalg.norm(normal))
        if norm < 1e-9:
            raise SceneFormatError(f'{src}: {where}.normal must be non-zero')
        offset = _number(src, f'{where}.offset', spec['offset'])
        return HalfSpace(**common, normal=_frozen(normal / norm), offset=offset / norm)
    pose = _pose(src, where, spec.get('pose'))
    if kind == 'volume':
        from .tissue import parse_volume_object  # tissue imports this module

        return parse_volume_object(src, base_dir, where, spec, common, pose)
    if kind == 'box':
        size = _vector(src, f'{where}.size', spec['size'])
        if np.any(size <= 0.0):
            raise SceneFormatError(f'{src}: {where}.size must be > 0')
        return Box(**common, size=_frozen(size), pose=pose)
    if kind == 'sphere':
        radius = _number(src, f'{where}.radius', spec['radius'], positive=True)
        return Sphere(**common, radius=radius, center=pose.position)
    # mesh
    file = spec['file']
    if not isinstance(file, str) or not file:
        raise SceneFormatError(f'{src}: {where}.file must be a file name')
    scale = spec.get('scale', 1.0)
    if isinstance(scale, (list, tuple)):
        s = _vector(src, f'{where}.scale', scale)
        if np.any(s <= 0.0):
            raise SceneFormatError(f'{src}: {where}.scale must be > 0')
    else:
        s = np.full(3, _number(src, f'{where}.scale', scale, positive=True))
    path = Path(file) if Path(file).is_absolute() else base_dir / file
    vertices, faces = load_mesh_file(path)
    world = (vertices * s) @ pose.rotation.T + pose.position
    return Mesh(**common, vertices=_frozen(world), faces=_frozen(faces), source=str(path))


def parse_scene(data, source: str, base_dir: Path, default_name: str = 'scene') -> Scene:
    """Build a :class:`Scene` from parsed YAML ``data``; files resolve from ``base_dir``."""
    if not isinstance(data, dict):
        raise SceneFormatError(f'{source}: a scene must be a mapping with an "objects" list')
    unknown = set(data) - {'name', 'objects'}
    if unknown:
        raise SceneFormatError(f'{source}: unknown key(s) {sorted(unknown)}')
    objects = data.get('objects')
    if not isinstance(objects, list) or not objects:
        raise SceneFormatError(f'{source}: "objects" must be a non-empty list')
    parsed = tuple(_parse_object(source, base_dir, i, o) for i, o in enumerate(objects))
    names = [o.name for o in parsed]
    if len(set(names)) != len(names):
        raise SceneFormatError(f'{source}: object names must be unique, got {names}')
    if sum(type(o).__name__ == 'VolumeObject' for o in parsed) > 1:
        raise SceneFormatError(f'{source}: at most one volume (voxel tooth) per scene')
    return Scene(name=str(data.get('name', default_name)), source=source, objects=parsed)


def load_scene_file(path: str | Path) -> Scene:
    """Load a scene YAML file."""
    path = Path(path)
    if not path.is_file():
        raise SceneNotFoundError(f'{path}: scene file does not exist')
    try:
        data = yaml_text.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise SceneFormatError(f'{path}: cannot read YAML: {exc}') from exc
    return parse_scene(data, str(path), path.parent, default_name=path.stem)


def shipped_scene_dirs() -> list[Path]:
    """Folders holding the shipped scenes: the ament share directory, then the source tree."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory('virtual_env')) / 'scenes')
    except (ImportError, LookupError, ValueError, OSError):
        pass
    dirs.append(Path(__file__).resolve().parent.parent / 'scenes')
    return dirs


def shipped_scene_names(dirs: list[Path] | None = None) -> list[str]:
    """Names of the shipped scenes (YAML stems)."""
    names = set()
    for d in dirs if dirs is not None else shipped_scene_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob('*.yaml'))
    return sorted(names)


def resolve_scene(name_or_path: str, dirs: list[Path] | None = None) -> Scene:
    """Load a scene given a YAML path or the name of a shipped scene (e.g. ``wall``, ``tooth``)."""
    if not name_or_path:
        raise SceneNotFoundError('scene: empty scene name')
    candidate = Path(name_or_path)
    if candidate.suffix in ('.yaml', '.yml') or '/' in name_or_path:
        return load_scene_file(candidate)
    search = dirs if dirs is not None else shipped_scene_dirs()
    for d in search:
        p = d / f'{name_or_path}.yaml'
        if p.is_file():
            return load_scene_file(p)
    raise SceneNotFoundError(
        f'{name_or_path}: unknown scene (shipped scenes: '
        f'{", ".join(shipped_scene_names(search)) or "none"}; '
        f'searched {", ".join(str(d) for d in search)})'
    )
