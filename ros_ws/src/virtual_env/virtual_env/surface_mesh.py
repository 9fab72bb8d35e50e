"""Display meshes of the carved tooth, one per chunk, re-meshed only where the drill cut.

The volume, padded by one empty voxel on every side, is split into chunks of
``MESH_CHUNK`` (16) marching-cubes cells per edge. The drill kernel marks every chunk whose
cells use a removed voxel (:attr:`drilling.ToothState.dirty`); :meth:`SurfaceMesher.update`
re-meshes just those (scikit-image's marching cubes on the occupancy, smoothed by a
[1, 2, 1]/4 filter per axis so that the 0.1 mm staircase does not show). A chunk reads one
sample beyond its cells for the filter, so neighbouring chunks agree on their shared
samples and their meshes meet without cracks.

Each update is a plain :class:`ChunkMesh` (chunk id, version, vertices, triangles, tissue per
vertex), the data structure a front end shows (docs/interfaces.md): replace the chunk's mesh
by the newest version; an empty mesh deletes it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
import threading
import time

import numpy as np

from haptic_common.realtime import set_normal_scheduling, set_thread_name

from ._voxel_kernels import MESH_CHUNK
from .drilling import ToothState


@dataclass(frozen=True)
class ChunkMesh:
    """The surface inside one display chunk (base frame, metres)."""

    chunk_id: tuple[int, int, int]  # chunk index (i, j, k) in the volume's chunk grid
    version: int  # increases each time this chunk is re-meshed (starts at 1)
    vertices: np.ndarray  # (n, 3) float32, m
    triangles: np.ndarray  # (m, 3) uint32 indices into vertices, counter-clockwise outside
    tissue: np.ndarray  # (n,) uint8 label of the tissue at each vertex (1 enamel .. 4 caries)

    @property
    def empty(self) -> bool:
        return len(self.triangles) == 0


_FILTER = np.array([0.25, 0.5, 0.25])


class SurfaceMesher:
    """Keeps the chunk versions of one :class:`ToothState` and meshes its dirty chunks."""

    def __init__(self, tooth: ToothState, smooth: bool = True):
        self.tooth = tooth
        self.smooth = smooth
        self.versions = np.zeros(tooth.chunks_shape, dtype=np.int64)

    def update(self, max_chunks: int | None = None) -> list[ChunkMesh]:
        """Meshes of the chunks changed since the last call (all of them after a reset), at
        most ``max_chunks``; the others follow in the next calls.

        Safe while another thread cuts the tooth (the 1 kHz render, without a lock): the
        dirty marks are cleared *before* the chunks' labels are copied, and the cut writes a
        label before it marks the chunk, so a cut is either in the copy or marks its chunk
        again for the next call; the meshing then runs on the copies."""
        chunks = self.tooth.take_dirty_chunks(max_chunks)
        regions = [self._region(c) for c in chunks]
        out = []
        for c, region in zip(chunks, regions, strict=True):
            self.versions[c] += 1
            out.append(self._mesh_region(c, int(self.versions[c]), region))
        return out

    def mesh_all(self) -> list[ChunkMesh]:
        """Every non-empty chunk, without touching the dirty marks (for a late joiner)."""
        out = []
        for c in np.ndindex(*self.tooth.chunks_shape):
            m = self._mesh(c, int(self.versions[c]))
            if not m.empty:
                out.append(m)
        return out

    def mesh_chunk(self, chunk: tuple[int, int, int]) -> ChunkMesh:
        self.versions[chunk] += 1
        return self._mesh(chunk, int(self.versions[chunk]))

    def _mesh(self, chunk, version: int) -> ChunkMesh:
        return self._mesh_region(chunk, version, self._region(chunk))

    def _region(self, chunk) -> np.ndarray:
        """Copy of the labels a chunk's mesh reads (its samples and the filter's halo, the
        padding empty)."""
        labels = self.tooth.labels
        shape = np.array(labels.shape)
        # cells with lower corners [lo, hi) of the padded volume use samples [lo, hi]; the
        # filter needs one more on each side. Padded sample s is voxel s - 1.
        lo = np.array(chunk) * MESH_CHUNK
        hi = np.minimum(lo + MESH_CHUNK, shape + 1)
        a, b = lo - 1, hi + 2  # padded samples [a, b) read, incl. the filter's halo
        region_labels = np.zeros(tuple(b - a), dtype=np.uint8)
        src_lo = np.maximum(a - 1, 0)  # voxel indices
        src_hi = np.minimum(b - 1, shape)
        if np.all(src_hi > src_lo):
            dst = src_lo + 1 - a
            n = src_hi - src_lo
            sl_dst = tuple(slice(d, d + m) for d, m in zip(dst, n, strict=True))
            sl_src = tuple(slice(s, s + m) for s, m in zip(src_lo, n, strict=True))
            region_labels[sl_dst] = labels[sl_src]
        return region_labels

    def _mesh_region(self, chunk, version: int, region_labels: np.ndarray) -> ChunkMesh:
        # imported here, like marching_cubes: only a scene with a voxel tooth meshes, and
        # scipy.ndimage costs every virtual_env start ~0.2 s of CPU (issue 13: restart time)
        from scipy.ndimage import convolve1d
        from skimage.measure import marching_cubes

        t = self.tooth
        lo = np.array(chunk) * MESH_CHUNK
        region = (region_labels != 0).astype(np.float32)
        if self.smooth:
            for axis in range(3):
                region = convolve1d(region, _FILTER, axis=axis, mode='nearest')
        field = region[1:-1, 1:-1, 1:-1]  # samples lo .. hi
        empty = ChunkMesh(tuple(int(c) for c in chunk), version, np.zeros((0, 3), np.float32),
                          np.zeros((0, 3), np.uint32), np.zeros(0, np.uint8))  # fmt: skip
        if field.min() >= 0.5 or field.max() <= 0.5 or min(field.shape) < 2:
            return empty
        verts, faces, _, _ = marching_cubes(field, level=0.5, allow_degenerate=False)
        if len(faces) == 0:
            return empty
        h = t.volume.spacing
        vox = verts + (lo - 1)  # voxel coordinates (padded sample s = voxel s - 1)
        world = t.volume.origin + vox * h
        # skimage orients triangles towards increasing values (into the solid): flip them
        faces = faces[:, ::-1]
        return ChunkMesh(
            tuple(int(c) for c in chunk),
            version,
            world.astype(np.float32),
            np.ascontiguousarray(faces, dtype=np.uint32),
            _vertex_tissue(region_labels, verts + 1.0),
        )


def _vertex_tissue(labels: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Label of a solid sample next to each vertex ``at`` (sample coordinates of ``labels``):
    the highest code among the 8 samples of its cell, so remaining caries shows."""
    n0, n1, n2 = (s - 1 for s in labels.shape)
    cell = labels[:n0, :n1, :n2].copy()
    for a, b, c in list(np.ndindex(2, 2, 2))[1:]:
        np.maximum(cell, labels[a : a + n0, b : b + n1, c : c + n2], out=cell)
    idx = np.minimum(np.floor(at).astype(np.int64), np.array(cell.shape) - 1)
    return cell[idx[:, 0], idx[:, 1], idx[:, 2]]


class BackgroundMesher:
    """Re-meshes a tooth in a thread of its own, off the thread that renders and cuts.

    Every ``period`` [s] the thread takes up to ``max_chunks`` dirty chunks of the current
    :class:`SurfaceMesher` (:meth:`SurfaceMesher.update`) and hands the meshes to
    ``publish(mesher, meshes)``, in this thread. The render never waits for it (no lock is
    shared with the cut; see :meth:`SurfaceMesher.update`). :meth:`replace` swaps the mesher
    (a new scene or tooth) between two batches, so no mesh of the old tooth is published after
    it returns. An error of a batch is counted and given to ``on_error``; the thread goes on.
    Numba kernels run without the GIL; the Python part of a batch contends with the render
    thread for it (see the node's ``main`` for the switch interval).
    """

    def __init__(self, period: float, max_chunks: int,
                 publish: Callable[[SurfaceMesher, list[ChunkMesh]], None],
                 on_error: Callable[[Exception], None] | None = None,
                 name: str = 'tooth_mesher'):
        if not (period > 0.0 and max_chunks >= 1):
            raise ValueError(f'BackgroundMesher: period {period!r} s must be > 0 and '
                             f'max_chunks {max_chunks!r} >= 1')
        self.period = float(period)
        self.max_chunks = int(max_chunks)
        self._publish = publish
        self._on_error = on_error
        self._mesher: SurfaceMesher | None = None
        self._batch = threading.Lock()  # held while a batch is meshed and published
        self._stop = threading.Event()
        self.batches = 0  # batches that meshed at least one chunk
        self.chunks = 0  # chunk meshes published
        self.errors = 0
        self.busy_since: float | None = None  # perf_counter() when the running batch began
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    @property
    def native_id(self) -> int | None:
        """The meshing thread's OS id (None before :meth:`start`)."""
        return self._thread.native_id

    def replace(self, mesher: SurfaceMesher | None) -> None:
        """Mesh ``mesher`` from the next batch on (None: nothing); waits for a running batch."""
        with self._batch:
            self._mesher = mesher

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        # Meshing is background work: normal scheduling even when started by a SCHED_FIFO
        # thread (virtual_env's render path, haptic_common.realtime), whose policy it inherits.
        set_normal_scheduling()
        set_thread_name(self._thread.name)  # its own line in top -H and /proc
        while not self._stop.wait(self.period):
            with self._batch:
                mesher = self._mesher
                if mesher is None:
                    continue
                self.busy_since = time.perf_counter()
                try:
                    meshes = mesher.update(self.max_chunks)
                    if meshes:
                        self._publish(mesher, meshes)
                        self.batches += 1
                        self.chunks += len(meshes)
                except Exception as exc:  # noqa: BLE001 - counted and reported, thread lives on
                    self.errors += 1
                    if self._on_error is not None:
                        self._on_error(exc)
                finally:
                    self.busy_since = None
