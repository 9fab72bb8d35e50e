"""mesh_cache: a mesh loaded and checked once is read back bit for bit without trimesh; any
change of the bytes, a bad entry or a failed load never gives a wrong (or a cached bad) mesh."""

from pathlib import Path

import numpy as np
import pytest

from virtual_env import mesh_cache
from virtual_env.scene import (
    MeshFileError,
    MeshNotWatertightError,
    _load_checked_mesh,
    load_mesh_file,
    resolve_scene,
)

MOLAR = Path(resolve_scene('tooth').objects[0].source)


class CountingLoader:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, path: Path):
        self.calls += 1
        return _load_checked_mesh(path)


def test_a_hit_is_the_loaded_mesh_bit_for_bit_and_loads_nothing(tmp_path):
    mesh = tmp_path / 'molar.stl'
    mesh.write_bytes(MOLAR.read_bytes())
    load = CountingLoader()
    first = mesh_cache.load_cached(mesh, load, tmp_path / 'cache')
    again = mesh_cache.load_cached(mesh, load, tmp_path / 'cache')
    assert load.calls == 1
    fresh = _load_checked_mesh(mesh)
    for got in (first, again):
        assert got[0].dtype == np.float64 and got[1].dtype == np.int64
        assert np.array_equal(got[0], fresh[0]) and np.array_equal(got[1], fresh[1])
        assert got[0].tobytes() == fresh[0].tobytes()


def test_changed_bytes_miss(tmp_path):
    mesh = tmp_path / 'molar.stl'
    data = bytearray(MOLAR.read_bytes())
    mesh.write_bytes(bytes(data))
    load = CountingLoader()
    mesh_cache.load_cached(mesh, load, tmp_path)
    data[84 + 12] ^= 0x01  # one bit of the first triangle's first vertex (binary STL)
    mesh.write_bytes(bytes(data))
    vertices, _ = mesh_cache.load_cached(mesh, load, tmp_path)
    assert load.calls == 2
    assert np.array_equal(vertices, _load_checked_mesh(mesh)[0])


def test_a_corrupt_or_inconsistent_entry_is_a_miss_and_is_replaced(tmp_path):
    mesh = tmp_path / 'molar.stl'
    mesh.write_bytes(MOLAR.read_bytes())
    load = CountingLoader()
    want = mesh_cache.load_cached(mesh, load, tmp_path)
    (entry,) = tmp_path.glob('*.npz')
    for bad in (b'junk', None):
        if bad is None:  # well-formed, but faces pointing past the vertices
            np.savez(entry, vertices=want[0][:3], faces=want[1])
        else:
            entry.write_bytes(bad)
        got = mesh_cache.load_cached(mesh, load, tmp_path)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert load.calls == 3
    assert mesh_cache.load_cached(mesh, load, tmp_path) is not None and load.calls == 3


def test_a_bad_mesh_is_never_cached(tmp_path):
    import trimesh

    open_box = trimesh.creation.box()
    open_box.faces = open_box.faces[:-1]
    path = tmp_path / 'open.stl'
    open_box.export(path)
    for _ in range(2):
        with pytest.raises(MeshNotWatertightError):
            mesh_cache.load_cached(path, _load_checked_mesh, tmp_path / 'cache')
    assert not list((tmp_path / 'cache').glob('*.npz'))


def test_no_writable_cache_still_loads(tmp_path):
    mesh = tmp_path / 'molar.stl'
    mesh.write_bytes(MOLAR.read_bytes())
    blocked = tmp_path / 'file'
    blocked.write_text('a file where the cache directory would be')
    vertices, faces = mesh_cache.load_cached(mesh, _load_checked_mesh, blocked / 'cache')
    assert len(faces) > 0 and np.all(np.isfinite(vertices))


def test_formats_that_may_depend_on_other_files_are_not_cached(tmp_path):
    import trimesh

    path = tmp_path / 'box.obj'
    trimesh.creation.box().export(path)
    load = CountingLoader()
    for _ in range(2):
        mesh_cache.load_cached(path, load, tmp_path / 'cache')
    assert load.calls == 2 and not (tmp_path / 'cache').exists()


def test_scene_loading_goes_through_the_cache_and_keeps_its_errors(tmp_path, monkeypatch):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    mesh = tmp_path / 'molar.stl'
    mesh.write_bytes(MOLAR.read_bytes())
    first = load_mesh_file(mesh)
    assert len(list((tmp_path / 'haptic6' / 'meshes').glob('*.npz'))) == 1
    assert all(np.array_equal(a, b) for a, b in zip(load_mesh_file(mesh), first, strict=True))
    junk = tmp_path / 'junk.stl'
    junk.write_bytes(b'\x00\x01 not a mesh' * 10)
    with pytest.raises(MeshFileError, match='junk.stl'):
        load_mesh_file(junk)
