"""Dirty-chunk display meshes: closed, the tooth's volume, only changed chunks re-meshed."""

from collections import Counter

import numpy as np
import pytest

from virtual_env import _voxel_kernels as vk
from virtual_env.renderer import Renderer
from virtual_env.scene import resolve_scene
from virtual_env.surface_mesh import SurfaceMesher


@pytest.fixture(scope='module')
def tooth():
    return Renderer(resolve_scene('drill_tooth')).tooth


def combined(meshes):
    verts, faces, off = [], [], 0
    for m in meshes:
        if not m.empty:
            verts.append(m.vertices.astype(np.float64))
            faces.append(m.triangles.astype(np.int64) + off)
            off += len(m.vertices)
    return np.vstack(verts), np.vstack(faces)


def signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum('ij,ij->i', a, np.cross(b, c)).sum() / 6.0)


def cut(tooth, centre, radius):
    return vk.cut_sphere(*centre, radius, tooth.labels, tooth.radii, tooth.slot,
                         tooth.brick_count, tooth.brick_items, tooth.vmeta, tooth.ev_lin,
                         tooth.ev_lab, tooth.ev_head, tooth.removed, tooth.dirty,
                         tooth.stack)  # fmt: skip


def test_chunks_stitch_into_a_closed_surface_of_the_tooth_volume(tooth):
    tooth.reset()
    mesher = SurfaceMesher(tooth, smooth=False)
    meshes = mesher.update()
    assert len(meshes) == int(np.prod(tooth.chunks_shape))  # all dirty after a reset
    v, f = combined(meshes)
    # weld the chunks' shared vertices, then every edge is shared by an even number of faces
    v, inv = np.unique(np.round(v, 9), axis=0, return_inverse=True)
    f = inv.ravel()[f]
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    counts = Counter(map(tuple, edges))
    assert all(c % 2 == 0 for c in counts.values())
    # outward triangles; marching cubes at 0.5 on the occupancy encloses one voxel per voxel
    n_solid = int(np.count_nonzero(tooth.labels))
    assert signed_volume(v, f) == pytest.approx(n_solid * tooth.volume.voxel_volume, rel=2e-3)


def test_only_the_cut_chunks_are_remeshed(tooth):
    tooth.reset()
    mesher = SurfaceMesher(tooth)
    mesher.update()
    assert mesher.update() == []
    top = tooth.volume.origin + np.array(tooth.volume.shape) * tooth.volume.spacing
    centre = np.array([0.0, 0.0, top[2] - 1.9e-3])  # the fossa floor
    n = cut(tooth, centre, 0.7e-3)  # removes the voxels swept through: within 0.65 mm
    assert 500 < n < 1500  # about 1 mm^3
    updates = mesher.update()
    assert 1 <= len(updates) <= 8
    chunk = np.array(tooth.volume.shape) // vk.MESH_CHUNK + 1
    assert all(np.all(np.array(m.chunk_id) < chunk) for m in updates)
    assert all(m.version == 2 for m in updates)
    # the new surface runs round the cut: some vertices lie on its sphere
    v = np.vstack([m.vertices for m in updates if not m.empty])
    d = np.linalg.norm(v - centre, axis=1)
    assert np.any(np.abs(d - 0.65e-3) < tooth.volume.spacing)
    assert all(m.tissue.shape == (len(m.vertices),) for m in updates)
    assert {int(t) for m in updates for t in m.tissue} <= {1, 2, 3, 4}


def test_background_mesher_meshes_in_its_thread_while_the_tooth_is_cut(tooth):
    """The mesher's thread publishes every chunk while this thread keeps cutting; after the
    last cut, one more pass re-meshes exactly what it dirtied (no cut is lost between the
    dirty marks and the copy); replace(None) stops the batches, errors are counted."""
    import threading
    import time

    from virtual_env.surface_mesh import BackgroundMesher

    tooth.reset()
    got, threads = {}, set()

    def publish(mesher, meshes):
        threads.add(threading.get_ident())
        for m in meshes:
            got[m.chunk_id] = m

    worker = BackgroundMesher(0.001, 4, publish)
    mesher = SurfaceMesher(tooth)
    worker.replace(mesher)
    worker.start()
    try:
        z_top = tooth.volume.origin[2] + tooth.volume.shape[2] * tooth.volume.spacing
        for k in range(40):  # cuts while the thread meshes
            cut(tooth, (0.0, 0.0, z_top - 0.0002 * k), 0.0008)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and (tooth.dirty.any() or worker.busy_since is not None):
            time.sleep(0.01)
        assert not tooth.dirty.any()
        assert threads and threading.get_ident() not in threads
        worker.replace(None)
        batches = worker.batches
        # every published chunk is the mesh of the final labels
        fresh = SurfaceMesher(tooth)
        for chunk, m in got.items():
            ref = fresh.mesh_chunk(chunk)
            assert m.empty == ref.empty and np.array_equal(m.triangles, ref.triangles), chunk
        tooth.dirty[...] = 1
        time.sleep(0.05)
        assert worker.batches == batches  # no mesher: no batches
        worker.replace(SurfaceMesher(tooth))
        worker._publish = lambda mesher, meshes: 1 / 0
        end = time.monotonic() + 10.0
        while time.monotonic() < end and worker.errors == 0:
            time.sleep(0.01)
        assert worker.errors >= 1 and worker._thread.is_alive()
    finally:
        worker.stop()
        tooth.reset()
    assert not worker._thread.is_alive()
