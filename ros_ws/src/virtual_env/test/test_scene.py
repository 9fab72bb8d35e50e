"""Scene loading: shipped scenes, primitives, meshes, and the errors of bad scenes."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from virtual_env.scene import (
    Box,
    HalfSpace,
    Mesh,
    MeshFileError,
    MeshNotWatertightError,
    SceneError,
    SceneFormatError,
    SceneNotFoundError,
    load_scene_file,
    resolve_scene,
)


def write(tmp_path: Path, text: str, name='s.yaml') -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_wall_scene_values():
    s = resolve_scene('wall')
    (wall,) = s.objects
    assert isinstance(wall, HalfSpace)
    assert wall.offset == pytest.approx(0.19881468525362276, abs=1e-15)
    assert wall.stiffness == 5.0e4
    np.testing.assert_array_equal(wall.normal, [0, 0, 1])
    assert wall.offset == pytest.approx(0.168815 + 0.040 - 0.010, abs=1e-6)


def test_tooth_scene_placement():
    s = resolve_scene('tooth')
    tooth, jaw = s.objects
    assert isinstance(tooth, Mesh) and isinstance(jaw, Box)
    top = tooth.vertices[:, 2].max()
    assert 0.20881468525362276 - top == pytest.approx(0.003, abs=1e-6)
    assert len(tooth.faces) == 20480


def test_scene_by_path_with_mesh_scale_pose(tmp_path):
    trimesh.creation.box(extents=[1, 1, 1]).export(tmp_path / 'cube.obj')
    p = write(
        tmp_path,
        """
objects:
  - {name: cube, type: mesh, file: cube.obj, scale: 0.01,
     pose: {position: [0, 0, 1], quaternion: [0, 0, 0.3826834, 0.9238795]},
     stiffness: 1000, damping: 1}
  - {name: ball, type: sphere, radius: 0.01, stiffness: 1.0e3, damping: 0}
""",
    )
    s = resolve_scene(str(p))
    cube = s.objects[0]
    assert cube.vertices[:, 2].min() == pytest.approx(0.995)
    assert np.max(np.abs(cube.vertices[:, 0])) == pytest.approx(0.005 * np.sqrt(2))
    assert s.name == 's'


@pytest.mark.parametrize(
    'text, match',
    [
        (
            'objects: [{type: box, size: [1, 1, 1], stiffness: 1, damping: 0, colour: red}]',
            'unknown key',
        ),
        ('objects: [{type: box, size: [1, 1, 1], stiffness: 1}]', 'missing key'),
        ('objects: [{type: cone, stiffness: 1, damping: 0}]', 'type must be'),
        ('objects: [{type: box, size: [1, 1], stiffness: 1, damping: 0}]', 'size'),
        ('objects: [{type: sphere, radius: -1, stiffness: 1, damping: 0}]', 'radius'),
        (
            'objects: [{type: halfspace, normal: [0, 0, 0], offset: 0, stiffness: 1, damping: 0}]',
            'normal',
        ),
        ('objects: []', 'non-empty'),
        ('objcts: []', 'unknown key'),
        ('objects: [{type: box, size: [1, 1, 1], stiffness: .nan, damping: 0}]', 'stiffness'),
        ('{{{', 'cannot read YAML'),
    ],
)
def test_invalid_yaml_raises_format_error(tmp_path, text, match):
    p = write(tmp_path, text)
    with pytest.raises(SceneFormatError, match=match) as exc:
        load_scene_file(p)
    assert str(p) in str(exc.value)
    assert isinstance(exc.value, SceneError) and isinstance(exc.value, ValueError)


def mesh_scene(tmp_path, file):
    return write(tmp_path, f'objects: [{{type: mesh, file: {file}, stiffness: 1, damping: 0}}]')


def test_missing_mesh(tmp_path):
    with pytest.raises(MeshFileError, match='does not exist') as exc:
        load_scene_file(mesh_scene(tmp_path, 'nope.stl'))
    assert 'nope.stl' in str(exc.value)


def test_empty_mesh(tmp_path):
    (tmp_path / 'empty.stl').write_bytes(b'')
    with pytest.raises(MeshFileError, match='empty') as exc:
        load_scene_file(mesh_scene(tmp_path, 'empty.stl'))
    assert 'empty.stl' in str(exc.value)


def test_unreadable_mesh(tmp_path):
    (tmp_path / 'junk.ply').write_bytes(b'this is not a ply file at all')
    with pytest.raises(MeshFileError, match='junk.ply'):
        load_scene_file(mesh_scene(tmp_path, 'junk.ply'))


def test_unsupported_mesh_format(tmp_path):
    (tmp_path / 'm.dae').write_text('x')
    with pytest.raises(MeshFileError, match='unsupported'):
        load_scene_file(mesh_scene(tmp_path, 'm.dae'))


def test_non_watertight_mesh(tmp_path):
    m = trimesh.creation.box(extents=[1, 1, 1])
    m.update_faces(np.arange(len(m.faces) - 1))
    m.export(tmp_path / 'open.stl')
    with pytest.raises(MeshNotWatertightError, match='open.stl.*not watertight'):
        load_scene_file(mesh_scene(tmp_path, 'open.stl'))


def test_unknown_scene_name():
    with pytest.raises(SceneNotFoundError, match='no_such_scene.*unknown scene.*wall'):
        resolve_scene('no_such_scene')


def test_missing_scene_file(tmp_path):
    with pytest.raises(SceneNotFoundError, match='does not exist'):
        resolve_scene(str(tmp_path / 'x.yaml'))
