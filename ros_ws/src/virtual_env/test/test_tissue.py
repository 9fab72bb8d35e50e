"""The volumetric tooth: procedural layers, agreement with the shipped mesh, volume files and
their errors, the volume object of a scene."""

from pathlib import Path

import numpy as np
import pytest
import trimesh

from virtual_env.scene import SceneError, load_scene_file, resolve_scene
from virtual_env.tissue import (
    CARIES,
    DENTINE,
    ENAMEL,
    PULP,
    ToothLayers,
    VolumeError,
    VolumeFileError,
    VolumeFormatError,
    VolumeObject,
    build_molar_volume,
    load_volume_file,
    make_volume,
    save_volume_file,
    tissue_at,
)

MESH = Path(__file__).resolve().parent.parent / 'meshes' / 'molar.stl'


@pytest.fixture(scope='module')
def molar():
    return build_molar_volume()


def test_molar_volume_is_reproducible_and_layered(molar):
    again = build_molar_volume()
    assert np.array_equal(molar.labels, again.labels)
    assert molar.spacing == 1e-4
    c = molar.counts()
    assert all(c[t] > 0 for t in ('enamel', 'dentine', 'pulp', 'caries'))
    assert not molar.labels.flags.writeable
    # central column: caries at the fossa, then dentine, then the pulp chamber, no enamel
    # under the fissure lesion, enamel on the cusps
    o, h = molar.origin, molar.spacing
    i, j = int(round(-o[0] / h)), int(round(-o[1] / h))
    col = molar.labels[i, j]
    z = o[2] + h * np.arange(len(col))
    assert z[col == CARIES].min() == pytest.approx(ToothLayers().caries_center[2] - 0.8e-3, abs=h)
    assert z[col == PULP].max() == pytest.approx(-1.2e-3, abs=h)
    # >= 1 mm of dentine between the deepest caries and the pulp roof
    assert z[col == CARIES].min() - z[col == PULP].max() > 1.0e-3
    assert np.all(col[(z > z[col == PULP].max()) & (z < z[col == CARIES].min())] == DENTINE)
    cusp = molar.labels[int(round((0.0021 - o[0]) / h)), int(round((0.0018 - o[1]) / h))]
    assert ENAMEL in cusp


def test_enamel_thickness(molar):
    """The enamel shell along the vertical through a cusp is ~ enamel_occlusal thick."""
    o, h = molar.origin, molar.spacing
    col = molar.labels[int(round((0.0021 - o[0]) / h)), int(round((0.0018 - o[1]) / h))]
    n = np.count_nonzero(col == ENAMEL)
    assert 0.9e-3 <= n * h <= 1.6e-3


def winding_number(vertices, faces, pts):
    """Generalised winding number of a closed triangle mesh (van Oosterom-Strackee solid
    angles): 1 inside, 0 outside; independent of the voxelisation."""
    tri = vertices[faces]
    w = np.zeros(len(pts))
    for k in range(0, len(pts), 200):
        p = pts[k : k + 200, None, None, :]
        a, b, c = (tri[None, :, i, :] - p[:, :, 0, :] for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=-1) for x in (a, b, c))
        det = np.einsum('ijk,ijk->ij', a, np.cross(b, c))
        den = (la * lb * lc + np.einsum('ijk,ijk->ij', a, b) * lc
               + np.einsum('ijk,ijk->ij', b, c) * la + np.einsum('ijk,ijk->ij', c, a) * lb)
        w[k : k + 200] = np.arctan2(det, den).sum(axis=1) / (2.0 * np.pi)
    return w


def test_volume_matches_the_shipped_mesh(molar):
    """Independent check of the voxelisation: the shipped STL's winding number agrees with
    the labels for points away from the surface (the mesh is the same solid, faceted)."""
    from virtual_env.tooth import molar_radius

    mesh = trimesh.load(MESH, force='mesh')
    rng = np.random.default_rng(0)
    lo = molar.origin
    hi = molar.origin + (np.array(molar.shape) - 1) * molar.spacing
    pts = rng.uniform(lo, hi, size=(800, 3))
    R = np.linalg.norm(pts, axis=1)
    gap = np.abs(R - molar_radius(pts / R[:, None]))  # radial: >= the distance to the surface
    pts = pts[gap > 1.5e-4]
    inside_mesh = winding_number(np.asarray(mesh.vertices), np.asarray(mesh.faces), pts) > 0.5
    inside_vol = tissue_at(molar, pts) != 0
    assert len(pts) > 400
    assert np.mean(inside_mesh == inside_vol) > 0.99


def test_npz_npy_nrrd_round_trip(tmp_path, molar):
    p = tmp_path / 'tooth.npz'
    save_volume_file(p, molar)
    back = load_volume_file(p)
    assert np.array_equal(back.labels, molar.labels)
    assert back.spacing == molar.spacing
    np.testing.assert_array_equal(back.origin, molar.origin)
    np.save(tmp_path / 'labels.npy', molar.labels)
    with pytest.raises(VolumeFormatError, match='no spacing'):
        load_volume_file(tmp_path / 'labels.npy')
    v = load_volume_file(tmp_path / 'labels.npy', spacing=1e-4, origin=[0.0, 0.0, 0.0])
    assert np.array_equal(v.labels, molar.labels)
    import nrrd

    nrrd.write(str(tmp_path / 't.nrrd'), np.asarray(molar.labels),
               {'space directions': np.eye(3) * 0.1, 'space origin': [1.0, 2.0, 3.0],
                'space': 'left-posterior-superior'})  # fmt: skip
    n = load_volume_file(tmp_path / 't.nrrd')
    assert n.spacing == pytest.approx(1e-4)
    np.testing.assert_allclose(n.origin, [1e-3, 2e-3, 3e-3])
    assert np.array_equal(n.labels, molar.labels)


def bad(tmp_path, name, **arrays):
    p = tmp_path / name
    np.savez(p, **arrays)
    return p


@pytest.mark.parametrize(
    'arrays, match',
    [
        ({'spacing': 1e-4, 'origin': [0, 0, 0]}, 'must hold an array "labels"'),
        ({'labels': np.zeros((4, 4)), 'spacing': 1e-4, 'origin': [0, 0, 0]}, '3-D'),
        ({'labels': np.full((4, 4, 4), 7), 'spacing': 1e-4, 'origin': [0, 0, 0]}, 'unknown label'),
        ({'labels': np.ones((4, 4, 4)) * 0.5, 'spacing': 1e-4, 'origin': [0, 0, 0]}, 'integers'),
        ({'labels': np.zeros((4, 4, 4), np.uint8), 'spacing': 1e-4, 'origin': [0, 0, 0]},
         'no tissue'),
        ({'labels': np.ones((4, 4, 4), np.uint8), 'spacing': [1e-4, 1e-4, 2e-4],
          'origin': [0, 0, 0]}, 'anisotropic'),
        ({'labels': np.ones((4, 4, 4), np.uint8), 'spacing': 0.1, 'origin': [0, 0, 0]},
         'metres expected'),
        ({'labels': np.ones((4, 4, 4), np.uint8), 'spacing': 1e-4, 'origin': [0, np.nan, 0]},
         'origin'),
        ({'labels': np.ones((4, 4, 4), np.uint8), 'origin': [0, 0, 0]}, 'no spacing'),
    ],
)  # fmt: skip
def test_bad_volume_files_name_the_problem(tmp_path, arrays, match):
    p = bad(tmp_path, 'v.npz', **arrays)
    with pytest.raises(VolumeFormatError, match=match) as err:
        load_volume_file(p)
    assert str(p) in str(err.value)


def test_unreadable_volume_files(tmp_path):
    with pytest.raises(VolumeFileError, match='does not exist'):
        load_volume_file(tmp_path / 'missing.npz')
    (tmp_path / 'empty.npz').write_bytes(b'')
    with pytest.raises(VolumeFileError, match='empty'):
        load_volume_file(tmp_path / 'empty.npz')
    (tmp_path / 'junk.npz').write_bytes(b'not a zip file at all')
    with pytest.raises(VolumeFileError, match='cannot read'):
        load_volume_file(tmp_path / 'junk.npz')
    (tmp_path / 'v.vtk').write_text('x')
    with pytest.raises(VolumeFileError, match='unsupported'):
        load_volume_file(tmp_path / 'v.vtk')
    (tmp_path / 'junk.nrrd').write_text('NRRD0004\ngarbage\n')
    with pytest.raises(VolumeFileError, match='NRRD'):
        load_volume_file(tmp_path / 'junk.nrrd')
    assert issubclass(VolumeError, SceneError)


def test_drill_scene_has_a_volume_and_a_forbidden_gingiva():
    s = resolve_scene('drill_tooth')
    tooth, gingiva = s.objects
    assert isinstance(tooth, VolumeObject) and gingiva.forbidden and not tooth.forbidden
    # the lowest voxel layer is the gingiva's top face; the crown stands 7 mm proud
    top_face = gingiva.pose.position[2] + 0.5 * gingiva.size[2]
    assert tooth.volume.origin[2] == pytest.approx(top_face, abs=1e-9)
    assert tooth.tissue('enamel').hardness > tooth.tissue('dentine').hardness
    assert tooth.tissue('dentine').hardness > tooth.tissue('caries').hardness


def test_volume_scene_errors(tmp_path):
    labels = np.zeros((5, 5, 5), np.uint8)
    labels[1:4, 1:4, 1:4] = DENTINE
    save_volume_file(tmp_path / 'cube.npz', make_volume(labels, 1e-4, [0, 0, 0], 'test'))

    def scene(obj: str):
        p = tmp_path / 's.yaml'
        p.write_text(f'objects:\n  - {{name: t, type: volume, {obj}}}\n')
        return p

    s = load_scene_file(scene('file: cube.npz, tissues: {caries: {hardness: 2.0e8}}'))
    assert s.objects[0].tissue('caries').hardness == 2.0e8
    cases = [
        ('file: cube.npz, procedural: molar', 'either'),
        ('procedural: incisor', 'must be "molar"'),
        ('file: cube.npz, stiffness: 1.0e4', 'per tissue'),
        ('file: cube.npz, tissues: {bone: {hardness: 1}}', 'unknown tissue'),
        ('file: cube.npz, tissues: {enamel: {hardness: 0}}', 'hardness'),
        ('file: cube.npz, pose: {rpy: [0, 0, 1]}', 'only be translated'),
        ('file: missing.npz', 'does not exist'),
    ]
    for text, match in cases:
        with pytest.raises(SceneError, match=match):
            load_scene_file(scene(text))
    p = tmp_path / 'two.yaml'
    p.write_text('objects:\n  - {name: a, type: volume, file: cube.npz}\n'
                 '  - {name: b, type: volume, file: cube.npz}\n')  # fmt: skip
    with pytest.raises(SceneError, match='at most one volume'):
        load_scene_file(p)
