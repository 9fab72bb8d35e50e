"""Procedural molar crown: a watertight, star-shaped triangle mesh (SI units, metres).

An icosphere (subdivision 5: 20480 triangles) is mapped radially onto a molar-like surface:
a rounded box (superellipse, exponent 4) whose top carries four cusps around a central fossa
with mesial-distal and buccal-lingual grooves. Every vertex moves along its own direction from
the centre, so the surface stays star-shaped: watertight, without self-intersections.

Run ``python -m virtual_env.tooth OUT.stl`` to write the mesh that ships in ``meshes/``.
"""

from __future__ import annotations

import sys

import numpy as np

# Crown half-sizes [m]: mesio-distal (x) 5.0 mm, bucco-lingual (y) 4.5 mm, occlusal half
# height above the centre 3.5 mm, root side below the centre 5.0 mm (buried in the jaw block).
HALF_X = 0.0050
HALF_Y = 0.0045
HALF_TOP = 0.0035
HALF_BOTTOM = 0.0050
CUSP_HEIGHT = 0.0012  # m, cusp tips above the rounded-box top
FOSSA_DEPTH = 0.0008  # m, central fossa below the rounded-box top


def _superellipsoid_radius(d: np.ndarray) -> np.ndarray:
    """Distance from the centre to a rounded box along unit directions ``d`` (n, 3)."""
    c = np.where(d[:, 2] >= 0.0, HALF_TOP, HALF_BOTTOM)
    p, q = 4.0, 3.0
    ax = np.abs(d[:, 0]) / HALF_X
    ay = np.abs(d[:, 1]) / HALF_Y
    az = np.abs(d[:, 2]) / c
    return 1.0 / ((ax**p + ay**p) ** (q / p) + az**q) ** (1.0 / q)


def molar_radius(d: np.ndarray) -> np.ndarray:
    """Distance [m] from the star centre to the crown surface along unit directions ``d``
    (n, 3). The mesh of :func:`make_molar` has its vertices on this surface; the volumetric
    tooth (:mod:`virtual_env.tissue`) is the solid it bounds."""
    r = _superellipsoid_radius(d)
    top = np.clip(d[:, 2], 0.0, None)  # occlusal weight: 0 on the sides and below
    # Cusps: four Gaussian bumps over the corners of the occlusal table.
    bumps = np.zeros(len(d))
    for sx, sy, amp in ((1, 1, 1.0), (1, -1, 0.9), (-1, 1, 0.85), (-1, -1, 0.8)):
        cx, cy = 0.42 * sx, 0.40 * sy
        dist2 = (d[:, 0] - cx) ** 2 + (d[:, 1] - cy) ** 2
        bumps += amp * np.exp(-dist2 / (2.0 * 0.16**2))
    fossa = np.exp(-(d[:, 0] ** 2 + d[:, 1] ** 2) / (2.0 * 0.35**2))
    grooves = np.exp(-(d[:, 1] ** 2) / (2.0 * 0.16**2)) + np.exp(-(d[:, 0] ** 2) / (2.0 * 0.16**2))
    relief = CUSP_HEIGHT * bumps - FOSSA_DEPTH * fossa - 0.25 * FOSSA_DEPTH * grooves
    return r + relief * top**2


def make_molar(subdivisions: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(vertices (n, 3) float64 [m], faces (m, 3) int64)`` of a molar crown.

    The crown is centred at the origin in x and y; z = 0 is the star centre, the cusp tips
    lie at :func:`occlusal_height` above it. ``subdivisions=5`` gives 20480 triangles.
    """
    import trimesh  # local import: trimesh is only needed to build the icosphere

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    d = np.asarray(sphere.vertices, dtype=np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    vertices = d * molar_radius(d)[:, None]
    faces = np.asarray(sphere.faces, dtype=np.int64)
    return vertices, faces


def occlusal_height(vertices: np.ndarray) -> float:
    """Height [m] of the highest cusp tip above the star centre."""
    return float(np.max(vertices[:, 2]))


def main(argv: list[str] | None = None) -> int:
    """Write the molar mesh to the STL file given as the only argument."""
    import trimesh

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print('usage: python -m virtual_env.tooth OUT.stl', file=sys.stderr)
        return 2
    vertices, faces = make_molar()
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    mesh.export(args[0])
    print(
        f'{args[0]}: {len(faces)} triangles, watertight={mesh.is_watertight}, '
        f'cusp tips {occlusal_height(vertices) * 1e3:.3f} mm above the centre'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
