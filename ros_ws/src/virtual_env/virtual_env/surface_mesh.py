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

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve1d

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
        most ``max_chunks``; the others follow in the next calls."""
        return [self.mesh_chunk(c) for c in self.tooth.take_dirty_chunks(max_chunks)]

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
        from skimage.measure import marching_cubes

        t = self.tooth
        labels = t.labels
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
