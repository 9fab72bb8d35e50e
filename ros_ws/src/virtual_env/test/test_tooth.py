"""Procedural molar: size, watertightness, and the shipped STL matches the generator."""

from pathlib import Path

import numpy as np
import trimesh

from virtual_env.tooth import make_molar, occlusal_height

SHIPPED = Path(__file__).resolve().parent.parent / 'meshes' / 'molar.stl'


def test_molar_is_watertight_20k():
    v, f = make_molar()
    m = trimesh.Trimesh(v, f, process=True)
    assert len(f) == 20480
    assert m.is_watertight and m.is_volume
    assert 0.003 < occlusal_height(v) < 0.005
    extent = v.max(axis=0) - v.min(axis=0)
    np.testing.assert_allclose(extent[:2], [0.010, 0.009], atol=2e-4)


def test_molar_has_cusps_above_fossa():
    v, _ = make_molar()
    centre = v[(np.abs(v[:, 0]) < 3e-4) & (np.abs(v[:, 1]) < 3e-4) & (v[:, 2] > 0)]
    assert occlusal_height(v) - centre[:, 2].max() > 0.001


def test_shipped_mesh_matches_generator():
    m = trimesh.load(SHIPPED, force='mesh')
    v, _ = make_molar()
    np.testing.assert_allclose(m.bounds, [v.min(axis=0), v.max(axis=0)], atol=1e-6)
    assert len(m.faces) == 20480
