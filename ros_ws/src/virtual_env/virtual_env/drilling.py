"""Drilling: the removal model, the drill, and the mutable state of a voxel tooth (ROS-free).

Removal model
-------------
Abrasive removal by a rotating burr follows Archard's wear law (Archard 1953), the basis of
grinding models: the volume removed per sliding distance is ``K F / H``, so with the burr's
surface sliding at ``v_s = omega r`` over the tissue the volume rate is::

    Q = K * max(F - F0, 0) * omega * r / H          [m^3/s]

with ``F`` the contact force the user pushes with [N], ``F0`` the tissue's threshold (below
it the burr rubs), ``H`` the tissue's hardness [Pa] (:data:`tissue.DEFAULT_TISSUES`) and ``K``
a dimensionless wear coefficient. Two-body abrasive wear has K = 1e-2 to 1e-1 (Rabinowicz,
Friction and Wear of Materials, 2nd ed., ch. 8); K = 0.2 makes the model cut enamel
(H = 3.4 GPa) at about 1 mm^3/s with 1 N at 200 000 rpm with a 2 mm round burr, a quarter
of the 3.3-5.3 mm^3/s that 6 mm long cylindrical diamond burs cut in machinable glass-ceramic
(a substitute about as hard as enamel) under a similar load (J Prosthodont 2000;9:66-70) - a
round burr engages a fraction of that surface. Rate ratios between tissues are the inverse
hardness ratios: dentine cuts 5.7 times, caries 23 times faster than enamel at equal force.
The burr advances along its push (proxy -> TCP) at ``Q / (pi r^2)``, as if its full
cross-section were engaged, capped at ``max_feed``; the voxels the advanced burr overlaps are
removed. Only while the drill is on: a stopped burr is a rigid probe.

What the hand feels: pressing at force F the burr sinks at a speed proportional to F - F0, a
viscous resistance ``b_cut = pi r H / (K omega)``: 5 300 N s/m in enamel, 900 in dentine, 230 in
caries at 200 000 rpm (1 mm/s of progress costs 5.3, 0.9, 0.2 N) - harder enamel, softer
dentine and caries. Slower burrs cut proportionally slower.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from haptic_common.parameter_spec import spec_defaults

from . import _drill_kernels as dk
from . import _voxel_kernels as vk
from .node_parameters import VIRTUAL_ENV_NODE_PARAMETERS
from .tissue import (
    EMPTY,
    N_LABELS,
    PULP,
    TISSUES,
    TissueVolume,
    VolumeError,
    VolumeFileError,
    VolumeFormatError,
    VolumeObject,
)

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
DEFAULT_BURR_SPEED = VIRTUAL_ENV_NODE_PARAMETERS['burr_speed'].default  # rad/s, 200 000 rpm
EVENT_RING = 1 << 17  # removal events kept between two drains (131 072 voxels = 131 mm^3)


@dataclass(frozen=True)
@spec_defaults(VIRTUAL_ENV_NODE_PARAMETERS)
class CuttingModel:
    """Constants of the removal model and of the cutting feel (``vibration_amplitude``: the
    node parameter of the same name, default there)."""

    wear_coefficient: float = 0.2  # Archard K (see the module docstring)
    max_feed: float = 0.02  # m/s, fastest advance of the burr: force step <= k * max_feed * dt
    stiffness_rate: float = 20.0  # 1/s, fastest relative change of the contact stiffness
    vibration_amplitude: float  # N, spindle vibration while cutting (0 = off)
    vibration_frequency: float = 250.0  # Hz, where the hand's Pacinian sense is keenest

    def __post_init__(self):
        checks = {
            'wear_coefficient': (self.wear_coefficient, 0.0, 10.0),
            'max_feed': (self.max_feed, 0.0, 1.0),
            'stiffness_rate': (self.stiffness_rate, 0.0, 1e4),
            'vibration_amplitude': (self.vibration_amplitude, 0.0, 10.0),
            'vibration_frequency': (self.vibration_frequency, 0.0, 500.0),
        }
        for name, (v, lo, hi) in checks.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f'CuttingModel.{name} must be in [{lo}, {hi}], got {v!r}')
        if self.max_feed <= 0.0 or self.stiffness_rate <= 0.0:
            raise ValueError('CuttingModel.max_feed and stiffness_rate must be > 0')


def removal_rate(model: CuttingModel, force: float, burr_speed: float, burr_radius: float,
                 hardness: float, threshold: float) -> float:  # fmt: skip
    """Volume rate [m^3/s] of the model for a contact force [N] and burr speed [rad/s]."""
    return model.wear_coefficient * max(force - threshold, 0.0) * burr_speed * burr_radius / (
        hardness
    )


class ToothState:
    """The carved state of a scene's voxel tooth and the drill acting on it (per renderer).

    The constant model is the scene's :class:`VolumeObject`; this holds the current labels,
    the surface lists the haptic queries use, the removal-event ring, the display chunks to
    re-mesh and the session's counters. :meth:`reset` restores the volume bit for bit.
    """

    def __init__(self, obj: VolumeObject, obj_base: int, forbidden: np.ndarray,
                 model: CuttingModel | None = None, burr_radius: float = 0.001):  # fmt: skip
        self.object = obj
        self.volume: TissueVolume = obj.volume
        self.model = model if model is not None else CuttingModel()
        v = self.volume
        self.labels = v.labels.copy()
        self.radii = np.full(v.shape, 0.5 * v.spacing, dtype=np.float32)  # voxel balls, m
        self.slot = np.full(v.shape, -1, dtype=np.int16)
        nb = [(n + vk.BRICK - 1) // vk.BRICK for n in v.shape]
        self.brick_count = np.zeros(nb[0] * nb[1] * nb[2], dtype=np.int32)
        self.brick_items = np.zeros((self.brick_count.size, vk.BRICK_CAP, 3), dtype=np.int16)
        self.vmeta = np.zeros(vk.VMETA_SIZE)
        self.vmeta[0:3] = v.origin
        self.vmeta[vk.VM_H] = v.spacing
        self.vmeta[vk.VM_OBJ_BASE] = obj_base
        self.vmeta[vk.VM_ACTIVE] = 1.0
        self.rigid_vmeta = self.vmeta.copy()
        self.rigid_vmeta[vk.VM_ACTIVE] = 0.0
        # display chunks: MESH_CHUNK cells of the volume padded by one empty voxel (surface_mesh)
        self.chunks_shape = tuple(n // vk.MESH_CHUNK + 1 for n in v.shape)
        self.dirty = np.ones(self.chunks_shape, dtype=np.uint8)
        self.ev_lin = np.zeros(EVENT_RING, dtype=np.int64)
        self.ev_lab = np.zeros(EVENT_RING, dtype=np.uint8)
        self.ev_head = np.zeros(1, dtype=np.int64)
        self._ev_read = 0
        self.events_dropped = 0
        self.removed = np.zeros(N_LABELS, dtype=np.int64)
        self.stack = np.zeros((1 << 16, 3), dtype=np.int64)
        self.dstate = np.zeros(dk.DRILL_STATE_SIZE)
        self.tissue_table = np.zeros((N_LABELS, dk.TISSUE_COLUMNS))
        for i, t in enumerate(obj.tissues):
            self.tissue_table[i + 1] = (t.stiffness, t.damping, t.hardness, t.threshold_force)
        self.forbidden = np.ascontiguousarray(forbidden, dtype=np.int64)
        self.dprm = np.zeros(dk.DRILL_PARAMS_SIZE)
        self.set_model(self.model)
        self.dprm[dk.DP_BURR_RADIUS] = burr_radius
        self.set_drill(False, DEFAULT_BURR_SPEED)
        self.reset()

    # ---------------------------------------------------------------- controls
    def set_model(self, model: CuttingModel) -> None:
        self.model = model
        self.dprm[dk.DP_WEAR] = model.wear_coefficient
        self.dprm[dk.DP_MAX_FEED] = model.max_feed
        self.dprm[dk.DP_K_RATE] = model.stiffness_rate
        self.dprm[dk.DP_VIB_AMPLITUDE] = model.vibration_amplitude
        self.dprm[dk.DP_VIB_FREQUENCY] = model.vibration_frequency

    def set_drill(self, on: bool, burr_speed: float | None = None) -> None:
        """Switch the drill on/off; ``burr_speed`` [rad/s] (>= 0, finite) if given."""
        if burr_speed is not None:
            s = float(burr_speed)
            if not (math.isfinite(s) and 0.0 <= s <= 1e5):
                raise ValueError(f'burr speed must be in [0, 1e5] rad/s, got {burr_speed!r}')
            self.dprm[dk.DP_OMEGA] = s
        self.dprm[dk.DP_ON] = 1.0 if on else 0.0

    @property
    def drill_on(self) -> bool:
        return bool(self.dprm[dk.DP_ON])

    @property
    def burr_speed(self) -> float:
        """rad/s."""
        return float(self.dprm[dk.DP_OMEGA])

    # ---------------------------------------------------------------- state
    def reset(self) -> None:
        """Restore the original volume (bit for bit) and zero the session's counters."""
        self.labels[...] = self.volume.labels
        self.radii[...] = np.float32(0.5 * self.volume.spacing)
        self._after_labels_changed()
        self.removed[:] = 0
        self.dstate[:] = 0.0
        self.ev_head[0] = 0
        self._ev_read = 0
        self.events_dropped = 0

    def _after_labels_changed(self) -> None:
        self.surface_voxels = vk.build_surface(
            self.labels, self.slot, self.brick_count, self.brick_items
        )
        self.dirty[...] = 1

    @property
    def time(self) -> float:
        """s of rendered time since the last reset."""
        return float(self.dstate[dk.D_TIME])

    @property
    def pulp_exposed(self) -> bool:
        return bool(self.dstate[dk.D_EXPOSED])

    @property
    def pulp_exposure_time(self) -> float | None:
        return float(self.dstate[dk.D_EXPOSURE_TIME]) if self.pulp_exposed else None

    @property
    def cutting(self) -> bool:
        """The last cycle advanced the burr into the tooth."""
        return bool(self.dstate[dk.D_CUTTING])

    @property
    def feed(self) -> float:
        """m/s, the burr's advance in the last cycle."""
        return float(self.dstate[dk.D_FEED])

    @property
    def touched_tissue(self) -> str | None:
        lab = int(self.dstate[dk.D_TISSUE])
        return TISSUES[lab - 1] if lab > 0 else None

    def removed_voxels(self) -> dict[str, int]:
        return {name: int(self.removed[i + 1]) for i, name in enumerate(TISSUES)}

    def removed_mm3(self) -> dict[str, float]:
        vv = self.volume.voxel_volume * 1e9
        return {k: n * vv for k, n in self.removed_voxels().items()}

    def memory_bytes(self) -> dict[str, int]:
        """Bytes held for the volume: original and current labels, surface lists, slots."""
        return {
            'labels_original': int(self.volume.labels.nbytes),
            'labels_current': int(self.labels.nbytes),
            'voxel_radii': int(self.radii.nbytes),
            'surface_slots': int(self.slot.nbytes),
            'surface_lists': int(self.brick_items.nbytes + self.brick_count.nbytes),
            'event_ring': int(self.ev_lin.nbytes + self.ev_lab.nbytes),
        }

    def adopt(self, other: ToothState) -> None:
        """Take over the carved state and counters of ``other`` (the same tooth, e.g. the
        renderer was rebuilt for a new burr); raises ValueError for another tooth."""
        if other.volume is not self.volume:
            raise ValueError('adopt: the states belong to different teeth')
        self.labels[...] = other.labels
        self.radii[...] = other.radii
        self._after_labels_changed()
        self.removed[:] = other.removed
        self.dstate[:] = other.dstate
        self.dprm[dk.DP_ON] = other.dprm[dk.DP_ON]
        self.dprm[dk.DP_OMEGA] = other.dprm[dk.DP_OMEGA]

    # ---------------------------------------------------------------- events
    def drain_events(self, max_events: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Removal events since the last drain, oldest first: (voxel centres (n, 3) float64 m,
        base frame; tissue labels (n,) uint8). At most ``max_events``; the rest stays queued.
        Events overwritten in the ring before a drain are counted in ``events_dropped``."""
        head = int(self.ev_head[0])
        start = self._ev_read
        if head - start > EVENT_RING:
            self.events_dropped += head - start - EVENT_RING
            start = head - EVENT_RING
        stop = head if max_events is None else min(head, start + int(max_events))
        idx = np.arange(start, stop) % EVENT_RING
        self._ev_read = stop
        lin = self.ev_lin[idx]
        ny, nz = self.volume.shape[1], self.volume.shape[2]
        ijk = np.stack([lin // (ny * nz), (lin // nz) % ny, lin % nz], axis=1)
        return self.volume.origin + ijk * self.volume.spacing, self.ev_lab[idx].copy()

    @property
    def events_pending(self) -> int:
        return int(self.ev_head[0]) - self._ev_read

    def take_dirty_chunks(self, max_chunks: int | None = None) -> list[tuple[int, int, int]]:
        """Display chunks changed since the last call, at most ``max_chunks`` (their marks are
        cleared; the rest stay marked for the next call)."""
        idx = np.argwhere(self.dirty)[:max_chunks]
        self.dirty[tuple(idx.T)] = 0
        return [tuple(int(v) for v in c) for c in idx]

    # ---------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Write the carved state (labels and counters) to ``path`` (.npz)."""
        path = Path(path)
        if path.suffix.lower() != '.npz':
            raise VolumeFileError(f'{path}: tooth states are saved as .npz')
        try:
            np.savez_compressed(
                path,
                labels=self.labels,
                radii=self.radii,
                original_shape=np.array(self.volume.shape),
                spacing=np.float64(self.volume.spacing),
                origin=np.asarray(self.volume.origin),
                removed=self.removed,
                dstate=self.dstate,
            )
        except OSError as exc:
            raise VolumeFileError(f'{path}: cannot write: {exc}') from exc

    def load(self, path: str | Path) -> None:
        """Restore a state written by :meth:`save` for the same tooth; on any problem raise a
        :class:`VolumeError` and keep the current state."""
        path = Path(path)
        if not path.is_file():
            raise VolumeFileError(f'{path}: tooth state file does not exist')
        try:
            with np.load(path, allow_pickle=False) as data:
                need = {'labels', 'radii', 'spacing', 'origin', 'removed', 'dstate'}
                missing = need - set(data.files)
                if missing:
                    raise VolumeFormatError(
                        f'{path}: not a tooth state: missing {sorted(missing)}'
                    )
                labels = np.asarray(data['labels'])
                radii = np.asarray(data['radii'])
                spacing = float(data['spacing'])
                origin = np.asarray(data['origin'], dtype=np.float64)
                removed = np.asarray(data['removed'])
                dstate = np.asarray(data['dstate'], dtype=np.float64)
        except VolumeError:
            raise
        except (OSError, ValueError, EOFError, KeyError) as exc:
            raise VolumeFileError(f'{path}: cannot read tooth state: {exc}') from exc
        v = self.volume
        if labels.shape != v.shape or labels.dtype != np.uint8:
            raise VolumeFormatError(
                f'{path}: labels {labels.shape} {labels.dtype} do not fit this tooth '
                f'{v.shape} uint8'
            )
        if radii.shape != v.shape or radii.dtype != np.float32 or not np.all(
            np.abs(radii) <= 0.5 * v.spacing + 1e-9
        ):
            raise VolumeFormatError(f'{path}: voxel radii missing, of another shape or invalid')
        if abs(spacing - v.spacing) > 1e-12 or np.abs(origin - v.origin).max() > 1e-9:
            raise VolumeFormatError(f'{path}: the state belongs to a tooth placed elsewhere')
        grown = (labels != EMPTY) & (labels != v.labels)
        if np.any(grown):
            raise VolumeFormatError(
                f'{path}: {int(grown.sum())} voxels hold tissue this tooth never had there'
            )
        if removed.shape != (N_LABELS,) or dstate.shape != (dk.DRILL_STATE_SIZE,):
            raise VolumeFormatError(f'{path}: counters of another version of the state')
        self.labels[...] = labels
        self.radii[...] = radii
        self._after_labels_changed()
        self.removed[:] = removed
        self.dstate[:] = dstate
        self.ev_head[0] = 0
        self._ev_read = 0


def removal_cloud_fields() -> list[tuple[str, int, str]]:
    """PointCloud2 layout of removal events: (name, byte offset, numpy type)."""
    return [('x', 0, 'float32'), ('y', 4, 'float32'), ('z', 8, 'float32'), ('tissue', 12, 'uint8')]


REMOVAL_POINT_STEP = 16  # bytes per point (x, y, z float32, tissue uint8, 3 bytes padding)


def removal_cloud_data(points: np.ndarray, labels: np.ndarray) -> bytes:
    """The ``data`` of a sensor_msgs/PointCloud2 (little endian, ``point_step`` 16, one row)
    of removed voxel centres [m] and their tissue labels (1 enamel, 2 dentine, 3 pulp,
    4 caries), fields as :func:`removal_cloud_fields`."""
    dt = np.dtype(
        {'names': ['x', 'y', 'z', 'tissue'], 'formats': ['<f4', '<f4', '<f4', 'u1'],
         'offsets': [0, 4, 8, 12], 'itemsize': REMOVAL_POINT_STEP}
    )  # fmt: skip
    rec = np.zeros(len(points), dtype=dt)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    rec['x'], rec['y'], rec['z'] = p[:, 0], p[:, 1], p[:, 2]
    rec['tissue'] = np.asarray(labels, dtype=np.uint8)
    return rec.tobytes()


def parse_removal_cloud(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`removal_cloud_data` (for recorders and tests)."""
    raw = np.frombuffer(bytes(data), dtype=np.uint8).reshape(-1, REMOVAL_POINT_STEP)
    xyz = raw[:, :12].copy().view('<f4').reshape(-1, 3).astype(np.float64)
    return xyz, raw[:, 12].copy()


__all__ = [
    'CuttingModel',
    'PULP',
    'RPM',
    'ToothState',
    'removal_cloud_data',
    'removal_rate',
]
