"""The volumetric tooth: a labelled voxel volume (ROS-free, immutable model).

A :class:`TissueVolume` is a 3-D array of tissue labels on a regular, isotropic grid:
voxel ``(i, j, k)`` is a cube of edge ``spacing`` [m] centred at ``origin + spacing * (i, j, k)``
(axis-aligned with the frame the volume is placed in). Labels:

====  ========  =========================================================
code  tissue    role
====  ========  =========================================================
0     empty     air (or removed)
1     enamel    outer shell of the crown
2     dentine   bulk of the tooth
3     pulp      soft tissue of the pulp chamber; reaching it is an exposure
4     caries    the lesion to remove (the target)
====  ========  =========================================================

Volumes come from :func:`build_molar_volume` (procedural, from the shipped molar) or a file
(:func:`load_volume_file`): NumPy ``.npz`` (arrays ``labels``, ``spacing``, ``origin``),
``.npy`` (labels only; spacing and origin given by the caller) or NRRD (``.nrrd``, with
``space directions``/``space origin`` in the header; millimetres unless ``space units`` says
metres). Every problem raises a :class:`VolumeError` that names the file and the problem.

The procedural molar (documented in :class:`ToothLayers`) is the solid the shipped mesh
``meshes/molar.stl`` approximates: the mesh's vertices lie on :func:`tooth.molar_radius`, and a
voxel is tooth when its centre lies inside that star-shaped surface. Inside it, the layers are
defined from the depth below the outer surface (exact Euclidean distance transform): an enamel
shell thicker over the cusps than on the sides and ending at the cemento-enamel junction,
dentine below, a pulp chamber with four horns under the cusps, and a caries lesion that starts
in the central fissure and spreads along the dentine-enamel junction. The build is
deterministic: same parameters, same volume, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from pathlib import Path

import numpy as np

from .scene import Pose, SceneError, SceneFormatError, SceneObject

EMPTY, ENAMEL, DENTINE, PULP, CARIES = 0, 1, 2, 3, 4
TISSUES = ('enamel', 'dentine', 'pulp', 'caries')  # label - 1 -> name
TISSUE_LABELS = {name: i + 1 for i, name in enumerate(TISSUES)}
N_LABELS = len(TISSUES) + 1
VOLUME_SUFFIXES = ('.npz', '.npy', '.nrrd')
MAX_VOXELS = 64_000_000  # 64 MB of labels: larger volumes are refused, not half-loaded


class VolumeError(SceneError):
    """Base class of the problems of a tissue volume (bad file, bad values)."""


class VolumeFileError(VolumeError):
    """The volume file is missing, unreadable, or of an unsupported format."""


class VolumeFormatError(VolumeError):
    """The volume's arrays or metadata are wrong (shape, dtype, labels, spacing, origin)."""


@dataclass(frozen=True)
class TissueVolume:
    """Labelled voxel volume: ``labels[i, j, k]`` is the tissue of the voxel centred at
    ``origin + spacing * (i, j, k)`` [m]; read-only arrays."""

    labels: np.ndarray  # (nx, ny, nz) uint8, codes EMPTY..CARIES
    spacing: float  # m, voxel edge (isotropic)
    origin: np.ndarray  # (3,) m, centre of voxel (0, 0, 0)
    source: str

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.labels.shape)

    @property
    def voxel_volume(self) -> float:
        """m^3 of one voxel."""
        return self.spacing**3

    def counts(self) -> dict[str, int]:
        """Number of voxels of each tissue."""
        c = np.bincount(self.labels.ravel(), minlength=N_LABELS)
        return {name: int(c[i + 1]) for i, name in enumerate(TISSUES)}

    def volumes_mm3(self) -> dict[str, float]:
        """Volume of each tissue [mm^3]."""
        return {k: v * self.voxel_volume * 1e9 for k, v in self.counts().items()}

    def translated(self, offset: np.ndarray) -> TissueVolume:
        """The same volume with its origin moved by ``offset`` [m]."""
        origin = np.asarray(self.origin, dtype=np.float64) + np.asarray(offset, np.float64)
        origin.setflags(write=False)
        return TissueVolume(self.labels, self.spacing, origin, self.source)


def make_volume(labels, spacing, origin, source: str) -> TissueVolume:
    """Check and freeze a volume; raises :class:`VolumeFormatError` naming ``source``."""
    a = np.asarray(labels)
    if a.ndim != 3 or min(a.shape) < 1:
        raise VolumeFormatError(f'{source}: labels must be a 3-D array, got shape {a.shape}')
    if a.size > MAX_VOXELS:
        raise VolumeFormatError(
            f'{source}: {a.size} voxels exceed the limit of {MAX_VOXELS} (crop the volume)'
        )
    if max(a.shape) >= 32767:
        raise VolumeFormatError(f'{source}: a dimension of {a.shape} exceeds 32766 voxels')
    if a.dtype.kind not in 'iub':
        raise VolumeFormatError(
            f'{source}: labels must be integers (0 empty, 1 enamel, 2 dentine, 3 pulp, '
            f'4 caries), got dtype {a.dtype}'
        )
    if a.size and (a.min() < 0 or a.max() >= N_LABELS):
        bad = np.unique(a[(a < 0) | (a >= N_LABELS)])[:8]
        raise VolumeFormatError(
            f'{source}: unknown label value(s) {bad.tolist()} (allowed: 0 empty, 1 enamel, '
            f'2 dentine, 3 pulp, 4 caries)'
        )
    if not np.any(a):
        raise VolumeFormatError(f'{source}: the volume holds no tissue (all labels 0)')
    sp = np.asarray(spacing, dtype=np.float64).ravel()
    if sp.size not in (1, 3) or not np.all(np.isfinite(sp)) or np.any(sp <= 0.0):
        raise VolumeFormatError(
            f'{source}: spacing must be one or three finite numbers > 0 [m], got {spacing!r}'
        )
    if sp.size == 3 and (sp.max() - sp.min()) > 1e-6 * sp.max():
        raise VolumeFormatError(
            f'{source}: anisotropic spacing {sp.tolist()} m is not supported (resample to '
            'cubic voxels)'
        )
    h = float(sp[0])
    if not (1e-6 <= h <= 1e-3):
        raise VolumeFormatError(
            f'{source}: spacing {h!r} m is outside [1e-6, 1e-3] m (metres expected; the '
            'haptic model needs <= 0.1 mm for a tooth)'
        )
    o = np.asarray(origin, dtype=np.float64).ravel()
    if o.shape != (3,) or not np.all(np.isfinite(o)):
        raise VolumeFormatError(f'{source}: origin must be three finite numbers [m]')
    lab = np.ascontiguousarray(a, dtype=np.uint8)
    lab.setflags(write=False)
    o = o.copy()
    o.setflags(write=False)
    return TissueVolume(lab, h, o, source)


# ----------------------------------------------------------------------------- files
def _scalar_or_vector(name: str, data) -> np.ndarray:
    return np.asarray(data[name], dtype=np.float64)


def load_volume_file(
    path: str | Path, spacing: float | None = None, origin=None
) -> TissueVolume:
    """Load a labelled volume. ``spacing`` [m] and ``origin`` [m] override (``.npz``, NRRD)
    or supply (``.npy``) the file's metadata."""
    path = Path(path)
    src = str(path)
    suffix = path.suffix.lower()
    if suffix not in VOLUME_SUFFIXES:
        raise VolumeFileError(
            f'{src}: unsupported volume format {path.suffix!r} '
            f'(use one of {", ".join(VOLUME_SUFFIXES)})'
        )
    if not path.is_file():
        raise VolumeFileError(f'{src}: volume file does not exist')
    if path.stat().st_size == 0:
        raise VolumeFileError(f'{src}: volume file is empty')
    file_spacing = file_origin = None
    if suffix in ('.npz', '.npy'):
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            raise VolumeFileError(f'{src}: cannot read NumPy file: {exc}') from exc
        if suffix == '.npz':
            with data:
                names = set(data.files)
                if 'labels' not in names:
                    raise VolumeFormatError(
                        f'{src}: .npz must hold an array "labels" (and "spacing", "origin"); '
                        f'found {sorted(names)}'
                    )
                try:
                    labels = data['labels']
                    if 'spacing' in names:
                        file_spacing = _scalar_or_vector('spacing', data)
                    if 'origin' in names:
                        file_origin = _scalar_or_vector('origin', data)
                except (OSError, ValueError, EOFError) as exc:
                    raise VolumeFileError(f'{src}: cannot read NumPy file: {exc}') from exc
        else:
            if not isinstance(data, np.ndarray):
                raise VolumeFormatError(f'{src}: .npy must hold one labels array')
            labels = data
    else:
        try:
            import nrrd
        except ImportError as exc:  # pragma: no cover - pynrrd is in requirements.txt
            raise VolumeFileError(f'{src}: NRRD needs the pynrrd package') from exc
        try:
            labels, header = nrrd.read(str(path))
        except Exception as exc:  # noqa: BLE001 - pynrrd raises several unrelated types
            raise VolumeFileError(f'{src}: cannot read NRRD file: {exc}') from exc
        file_spacing, file_origin = _nrrd_geometry(src, header)
    sp = spacing if spacing is not None else file_spacing
    org = origin if origin is not None else file_origin
    if sp is None:
        raise VolumeFormatError(f'{src}: no spacing in the file; give "spacing" [m]')
    if org is None:
        raise VolumeFormatError(f'{src}: no origin in the file; give "origin" [m]')
    return make_volume(labels, sp, org, src)


def _nrrd_geometry(src: str, header: dict):
    """Spacing and origin [m] of an NRRD header (axis-aligned space directions only)."""
    scale = 1e-3  # NRRD medical volumes are in millimetres
    units = header.get('space units')
    if units is not None:
        units = {str(u).strip().lower() for u in units}
        if units == {'m'}:
            scale = 1.0
        elif units != {'mm'}:
            raise VolumeFormatError(f'{src}: unsupported NRRD space units {sorted(units)}')
    spacing = origin = None
    directions = header.get('space directions')
    if directions is not None:
        d = np.asarray(directions, dtype=np.float64)
        if d.shape != (3, 3) or not np.all(np.isfinite(d)):
            raise VolumeFormatError(f'{src}: NRRD space directions must be a 3x3 matrix')
        off = d - np.diag(np.diag(d))
        if np.any(np.abs(off) > 1e-9 * np.abs(d).max()) or np.any(np.diag(d) <= 0.0):
            raise VolumeFormatError(
                f'{src}: NRRD space directions must be axis-aligned and positive (resample)'
            )
        spacing = np.diag(d) * scale
    elif 'spacings' in header:
        spacing = np.asarray(header['spacings'], dtype=np.float64) * scale
    if 'space origin' in header:
        origin = np.asarray(header['space origin'], dtype=np.float64) * scale
    return spacing, origin


def save_volume_file(path: str | Path, volume: TissueVolume, labels=None) -> None:
    """Write ``volume`` (or ``labels`` on its grid) as ``.npz`` (compressed)."""
    path = Path(path)
    if path.suffix.lower() != '.npz':
        raise VolumeFileError(f'{path}: volumes are saved as .npz')
    lab = volume.labels if labels is None else np.asarray(labels, dtype=np.uint8)
    if lab.shape != volume.labels.shape:
        raise VolumeFormatError(f'{path}: labels {lab.shape} do not match {volume.shape}')
    try:
        np.savez_compressed(
            path, labels=lab, spacing=np.float64(volume.spacing), origin=np.asarray(volume.origin)
        )
    except OSError as exc:
        raise VolumeFileError(f'{path}: cannot write: {exc}') from exc


# ----------------------------------------------------------------------------- procedural
@dataclass(frozen=True)
class ToothLayers:
    """Geometry of the procedural molar's tissues, in the molar mesh's frame (metres; z = 0
    is the star centre, cusp tips at 3.96 mm, central fossa floor at 2.30 mm).

    Proportions follow a lower first molar scaled to this 10 x 9 mm crown: enamel about
    1.2 mm over the cusps and 0.8 mm on the axial walls, ending at the cemento-enamel
    junction (CEJ); pulp-chamber roof about 3.5 mm below the central fossa with horns under
    the cusps (Nelson, Wheeler's Dental Anatomy, 10th ed., ch. 11); an occlusal lesion of
    the fissure type (ICDAS 4-5), which undermines the enamel and spreads along the
    dentine-enamel junction, its deepest point 1.4 mm above the pulp roof, so that a cavity
    through all of it leaves >= 1 mm of dentine over the pulp.
    """

    spacing: float = 1.0e-4  # m, voxel edge
    z_bottom: float = -3.0e-3  # m, lowest voxel layer (the jaw/gingiva block starts there)
    enamel_occlusal: float = 1.2e-3  # m, enamel thickness where the surface faces up
    enamel_axial: float = 0.8e-3  # m, enamel thickness on the side walls
    z_cej: float = -1.6e-3  # m, cemento-enamel junction: no enamel below
    pulp_center: tuple[float, float, float] = (0.0, 0.0, -2.7e-3)  # m
    pulp_half: tuple[float, float, float] = (2.4e-3, 2.0e-3, 1.5e-3)  # m, roof at -1.2 mm
    pulp_exponent: float = 2.5  # superellipsoid exponent of the chamber
    horn_xy: tuple[float, float] = (1.6e-3, 1.4e-3)  # m, |x|, |y| of the four pulp horns
    horn_z: float = -1.2e-3  # m, horn centres (on the roof)
    horn_radii: tuple[float, float, float] = (0.5e-3, 0.5e-3, 0.6e-3)  # m, tops at -0.6 mm
    caries_center: tuple[float, float, float] = (0.0, 0.0, 1.0e-3)  # m, at the DEJ
    caries_half: tuple[float, float, float] = (1.4e-3, 1.2e-3, 0.8e-3)  # m, bottom at 0.2 mm
    fissure_radius: float = 0.45e-3  # m, lesion column from the fossa down to the DEJ

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            vals = v if isinstance(v, tuple) else (v,)
            if not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
                raise ValueError(f'ToothLayers.{f.name} must be finite, got {v!r}')
        if not (0.0 < self.spacing <= 1e-3):
            raise ValueError('ToothLayers.spacing must be in (0, 1e-3] m')


def build_molar_volume(layers: ToothLayers | None = None) -> TissueVolume:
    """The procedural molar as a labelled volume in the mesh's frame (see :class:`ToothLayers`).

    Deterministic: the same ``layers`` give the same labels, bit for bit.
    """
    from scipy.ndimage import distance_transform_edt

    from .tooth import HALF_X, HALF_Y, molar_radius

    L = layers if layers is not None else ToothLayers()
    h = L.spacing
    top = 4.2e-3  # above the cusp tips (3.96 mm)
    ax = np.arange(-math.ceil((HALF_X + 2e-4) / h), math.ceil((HALF_X + 2e-4) / h) + 1) * h
    ay = np.arange(-math.ceil((HALF_Y + 2e-4) / h), math.ceil((HALF_Y + 2e-4) / h) + 1) * h
    az = np.arange(round(L.z_bottom / h), math.ceil(top / h) + 1) * h
    X, Y, Z = np.meshgrid(ax, ay, az, indexing='ij')
    P = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    R = np.linalg.norm(P, axis=1)
    d = P / np.maximum(R, 1e-15)[:, None]
    d[R < 1e-15] = (0.0, 0.0, 1.0)  # the star centre itself: any direction
    inside = (R < molar_radius(d)).reshape(X.shape)
    # depth below the outer surface; the bottom face is cut by the jaw, not a surface: the
    # solid continues below it (edge padding deeper than the thickest enamel)
    n_pad = int(math.ceil(2.0 * max(L.enamel_occlusal, L.enamel_axial) / h)) + 2
    padded = np.pad(inside, ((0, 0), (0, 0), (n_pad, 0)), mode='edge')
    padded = np.pad(padded, 1, mode='constant', constant_values=False)
    depth = distance_transform_edt(padded)[1:-1, 1:-1, n_pad + 1 : -1] * h
    up = np.clip(d[:, 2], 0.0, 1.0).reshape(X.shape)
    t_enamel = L.enamel_axial + (L.enamel_occlusal - L.enamel_axial) * up**2
    labels = np.zeros(X.shape, dtype=np.uint8)
    labels[inside] = DENTINE
    labels[inside & (depth <= t_enamel) & (Z >= L.z_cej)] = ENAMEL
    c, a = np.array(L.pulp_center), np.array(L.pulp_half)
    e = L.pulp_exponent
    pulp = (
        np.abs((X - c[0]) / a[0]) ** e + np.abs((Y - c[1]) / a[1]) ** e
        + np.abs((Z - c[2]) / a[2]) ** e
    ) <= 1.0  # fmt: skip
    hr = np.array(L.horn_radii)
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            pulp |= (
                ((X - sx * L.horn_xy[0]) / hr[0]) ** 2 + ((Y - sy * L.horn_xy[1]) / hr[1]) ** 2
                + ((Z - L.horn_z) / hr[2]) ** 2
            ) <= 1.0  # fmt: skip
    labels[inside & pulp] = PULP
    cc, ch = np.array(L.caries_center), np.array(L.caries_half)
    lesion = (
        ((X - cc[0]) / ch[0]) ** 2 + ((Y - cc[1]) / ch[1]) ** 2 + ((Z - cc[2]) / ch[2]) ** 2
    ) <= 1.0
    lesion |= (X**2 + Y**2 <= L.fissure_radius**2) & (Z >= cc[2])
    labels[inside & lesion & ~pulp] = CARIES
    origin = np.array([ax[0], ay[0], az[0]])
    return make_volume(labels, h, origin, 'procedural molar (virtual_env.tissue.ToothLayers)')


def tissue_at(volume: TissueVolume, points: np.ndarray) -> np.ndarray:
    """Labels of the voxels containing ``points`` (n, 3) [m] (0 outside the grid)."""
    idx = np.rint((np.asarray(points, np.float64) - volume.origin) / volume.spacing)
    idx = idx.astype(np.int64)
    ok = np.all((idx >= 0) & (idx < np.array(volume.shape)), axis=1)
    out = np.zeros(len(idx), dtype=np.uint8)
    out[ok] = volume.labels[idx[ok, 0], idx[ok, 1], idx[ok, 2]]
    return out


# ----------------------------------------------------------------------------- properties
@dataclass(frozen=True)
class TissueProperties:
    """Contact and cutting properties of one tissue.

    ``stiffness``/``damping``: the burr's contact spring-damper [N/m, N s/m] (damping >= k T/2
    at 1 kHz for a passive contact). ``hardness`` [Pa] sets the cutting resistance through the
    removal model (:mod:`virtual_env.drilling`); ``threshold_force`` [N]: no removal below it.
    """

    stiffness: float
    damping: float
    hardness: float
    threshold_force: float

    def __post_init__(self):
        for name in ('stiffness', 'hardness'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {v!r}')
        for name in ('damping', 'threshold_force'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {v!r}')


# Hardness: Vickers hardness of sound enamel 3.0-3.9 GPa and of sound dentine 0.5-0.7 GPa;
# carious (infected/affected) dentine drops to Knoop 5-25, about 0.05-0.25 GPa (Fusayama's
# caries-detector studies; Pugach et al. 2009); the pulp is soft connective tissue, given a
# token 10 MPa so that the burr sinks into it. Stiffness: all hard tissues are rigid for a
# haptic device (E = 20-80 GPa); the rendered stiffness is the device's (40 N/mm for enamel as
# the rigid tooth) and falls with the tissue's softness so that caries and pulp feel softer.
# Threshold: below a few tenths of a newton a burr rubs instead of cutting; dentists cut with
# 0.35-1.0 N (35-105 g measured during air-turbine cutting, J Oral Rehabil 1995;22:67-72).
DEFAULT_TISSUES = {
    'enamel': TissueProperties(stiffness=4.0e4, damping=25.0, hardness=3.4e9, threshold_force=0.2),
    'dentine': TissueProperties(stiffness=3.0e4, damping=20.0, hardness=0.6e9,
                                threshold_force=0.1),  # fmt: skip
    'pulp': TissueProperties(stiffness=2.0e3, damping=2.0, hardness=1.0e7, threshold_force=0.0),
    'caries': TissueProperties(stiffness=1.5e4, damping=10.0, hardness=0.15e9,
                               threshold_force=0.05),  # fmt: skip
}


@dataclass(frozen=True)
class VolumeObject(SceneObject):
    """A removable voxel tooth in a scene: the volume placed in the base frame (origin already
    translated by the object's pose) and the properties of its four tissues. ``stiffness`` and
    ``damping`` of the object are those of its enamel."""

    volume: TissueVolume
    tissues: tuple[TissueProperties, ...]  # indexed by label - 1 (enamel, dentine, pulp, caries)

    def tissue(self, name: str) -> TissueProperties:
        return self.tissues[TISSUE_LABELS[name] - 1]


_TISSUE_KEYS = {'stiffness', 'damping', 'hardness', 'threshold_force'}


def parse_volume_object(src, base_dir: Path, where: str, spec: dict, common: dict, pose: Pose):
    """The ``volume`` object of a scene file (see :mod:`virtual_env.scene`)."""
    from .scene import _number, _vector

    if np.abs(pose.rotation - np.eye(3)).max() > 1e-12:
        raise SceneFormatError(
            f'{src}: {where}.pose: a volume can only be translated (its grid is axis-aligned)'
        )
    has_file, has_proc = 'file' in spec, 'procedural' in spec
    if has_file == has_proc:
        raise SceneFormatError(f'{src}: {where}: give either "file" or "procedural: molar"')
    spacing = None
    if 'spacing' in spec:
        spacing = _number(src, f'{where}.spacing', spec['spacing'], positive=True)
    origin = _vector(src, f'{where}.origin', spec['origin']) if 'origin' in spec else None
    if has_proc:
        if spec['procedural'] != 'molar':
            raise SceneFormatError(
                f'{src}: {where}.procedural must be "molar", got {spec["procedural"]!r}'
            )
        if origin is not None:
            raise SceneFormatError(f'{src}: {where}: a procedural volume takes no origin')
        try:
            layers = ToothLayers(spacing=spacing) if spacing is not None else ToothLayers()
        except ValueError as exc:
            raise SceneFormatError(f'{src}: {where}.spacing: {exc}') from exc
        volume = build_molar_volume(layers)
    else:
        file = spec['file']
        if not isinstance(file, str) or not file:
            raise SceneFormatError(f'{src}: {where}.file must be a file name')
        path = Path(file) if Path(file).is_absolute() else base_dir / file
        volume = load_volume_file(path, spacing=spacing, origin=origin)
    volume = volume.translated(pose.position)
    overrides = spec.get('tissues', {}) or {}
    if not isinstance(overrides, dict):
        raise SceneFormatError(f'{src}: {where}.tissues must be a mapping of tissue names')
    unknown = set(overrides) - set(TISSUES)
    if unknown:
        raise SceneFormatError(
            f'{src}: {where}.tissues: unknown tissue(s) {sorted(unknown)} (use {list(TISSUES)})'
        )
    tissues = []
    for name in TISSUES:
        values = dict(DEFAULT_TISSUES[name].__dict__)
        o = overrides.get(name, {}) or {}
        if not isinstance(o, dict) or set(o) - _TISSUE_KEYS:
            raise SceneFormatError(
                f'{src}: {where}.tissues.{name}: a mapping of {sorted(_TISSUE_KEYS)}'
            )
        for key, val in o.items():
            values[key] = _number(src, f'{where}.tissues.{name}.{key}', val, low=0.0)
        try:
            tissues.append(TissueProperties(**values))
        except ValueError as exc:
            raise SceneFormatError(f'{src}: {where}.tissues.{name}: {exc}') from exc
    common = dict(common, stiffness=tissues[0].stiffness, damping=tissues[0].damping)
    return VolumeObject(**common, volume=volume, tissues=tuple(tissues))
