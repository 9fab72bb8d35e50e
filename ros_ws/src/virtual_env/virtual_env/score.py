"""The trainee's score of a drilling session and pictures of the cavity (ROS-free).

:func:`drilling_score` reads a :class:`drilling.ToothState` (its removed-voxel counts and the
session counters the drill kernel keeps) into one JSON-ready dict; :func:`plot_cavity` draws
the tooth before and after, in 3-D and in a section through the cavity, with matplotlib.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _drill_kernels as dk
from .drilling import ToothState
from .tissue import CARIES, DENTINE, ENAMEL, PULP, TISSUES

TISSUE_COLORS = {
    ENAMEL: (0.96, 0.94, 0.86),
    DENTINE: (0.93, 0.80, 0.55),
    PULP: (0.85, 0.25, 0.30),
    CARIES: (0.35, 0.22, 0.12),
}


def drilling_score(tooth: ToothState) -> dict:
    """Score of the session since the last reset: volumes [mm^3], shares, pulp exposure,
    forbidden contacts, peak force [N], times [s]."""
    ds = tooth.dstate
    removed = tooth.removed_mm3()
    original = tooth.volume.volumes_mm3()
    caries_total = original['caries']
    healthy = removed['enamel'] + removed['dentine'] + removed['pulp']
    return {
        'removed_mm3': {k: round(v, 4) for k, v in removed.items()},
        'original_mm3': {k: round(v, 4) for k, v in original.items()},
        'caries_removed_share': (removed['caries'] / caries_total) if caries_total else None,
        'caries_left_mm3': round(caries_total - removed['caries'], 4),
        'healthy_removed_mm3': round(healthy, 4),
        'healthy_enamel_removed_mm3': round(removed['enamel'], 4),
        'healthy_dentine_removed_mm3': round(removed['dentine'], 4),
        'pulp_exposed': tooth.pulp_exposed,
        'pulp_exposure_time_s': tooth.pulp_exposure_time,
        'forbidden_contacts': int(ds[dk.D_FORBIDDEN_EPISODES]),
        'forbidden_contact_time_s': float(ds[dk.D_FORBIDDEN_CYCLES]) * 1e-3,
        'peak_force_n': float(ds[dk.D_PEAK_FORCE]),
        'largest_force_step_while_cutting_n': float(ds[dk.D_FORCE_STEP_MAX]),
        'time_s': float(ds[dk.D_TIME]),
        'drill_on_time_s': float(ds[dk.D_DRILL_TIME]),
        'cutting_time_s': float(ds[dk.D_CUT_TIME]),
        'tooth_contact_time_s': float(ds[dk.D_TOOTH_CONTACT_TIME]),
        'cuts_blocked_by_rigid_objects': int(ds[dk.D_BLOCKED]),
    }


def _surface(labels: np.ndarray, origin, spacing, box, step: int = 1):
    """Marching-cubes mesh of the solid inside the voxel box (lo, hi), with vertex labels."""
    from skimage.measure import marching_cubes

    lo, hi = box
    sub = labels[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    padded = np.pad(sub, 1)
    verts, faces, _, _ = marching_cubes((padded != 0).astype(np.float32), level=0.5,
                                        step_size=step)  # fmt: skip
    idx = np.clip(np.rint(verts).astype(int), 0, np.array(padded.shape) - 1)
    # label of the nearest solid sample, looking one step inwards along each axis if needed
    lab = padded[idx[:, 0], idx[:, 1], idx[:, 2]]
    for axis in range(3):
        for step in (-1, 1):
            j = idx.copy()
            j[:, axis] = np.clip(j[:, axis] + step, 0, padded.shape[axis] - 1)
            cand = padded[j[:, 0], j[:, 1], j[:, 2]]
            lab = np.where(lab == 0, cand, lab)
    world = origin + (verts - 1 + lo) * spacing
    return world, faces, lab


def plot_cavity(tooth: ToothState, path: str | Path, title: str = '') -> Path:
    """Figure of the tooth before and after (3-D surfaces coloured by tissue at 0.2 mm, and
    the section through the cavity's centre in the x-z plane), written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    v = tooth.volume
    before, after = v.labels, tooth.labels
    cut = (before != 0) & (after == 0)
    centre = (np.rint(np.argwhere(cut).mean(axis=0)).astype(int) if np.any(cut)
              else np.array(v.shape) // 2)  # fmt: skip
    full = (np.zeros(3, int), np.array(v.shape))
    fig = plt.figure(figsize=(12, 9))
    mm = 1e3
    for col, (labels, name) in enumerate(((before, 'before'), (after, 'after'))):
        ax = fig.add_subplot(2, 2, col + 1, projection='3d')
        world, faces, lab = _surface(labels, v.origin, v.spacing, full, step=2)
        colors = np.array([TISSUE_COLORS.get(int(lb), (0.7, 0.7, 0.7)) for lb in
                           lab[faces].max(axis=1)])  # fmt: skip
        # light from above-left: shade each face by its normal
        tri = world[faces]
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
        shade = 0.45 + 0.55 * np.clip(nrm @ np.array([-0.3, -0.4, 0.87]), 0.0, 1.0)
        poly = Poly3DCollection(tri * mm, facecolors=colors * shade[:, None], edgecolors='none')
        ax.add_collection3d(poly)
        lo_w, hi_w = world.min(axis=0) * mm, world.max(axis=0) * mm
        ax.set_xlim(lo_w[0], hi_w[0])
        ax.set_ylim(lo_w[1], hi_w[1])
        ax.set_zlim(lo_w[2], hi_w[2])
        ax.set_box_aspect(hi_w - lo_w)
        ax.view_init(elev=60, azim=-60)
        ax.set_xlabel('x [mm]')
        ax.set_ylabel('y [mm]')
        ax.set_zlabel('z [mm]')
        ax.set_title(f'{name}: the crown from above')
        ax2 = fig.add_subplot(2, 2, col + 3)
        sec = labels[:, centre[1], :].T
        rgb = np.ones(sec.shape + (3,))
        for code, c in TISSUE_COLORS.items():
            rgb[sec == code] = c
        if col == 1:
            removed = cut[:, centre[1], :].T
            rgb[removed] = (0.55, 0.75, 0.95)
        ext = [v.origin[0] * mm, (v.origin[0] + v.shape[0] * v.spacing) * mm,
               v.origin[2] * mm, (v.origin[2] + v.shape[2] * v.spacing) * mm]  # fmt: skip
        ax2.imshow(rgb, origin='lower', extent=ext, interpolation='nearest')
        ax2.set_xlabel('x [mm]')
        ax2.set_ylabel('z [mm]')
        ax2.set_title(f'{name}: section y = {(v.origin[1] + centre[1] * v.spacing) * mm:.2f} mm'
                      + (' (removed: blue)' if col else ''))  # fmt: skip
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in TISSUE_COLORS.values()]
    fig.legend(handles, [TISSUES[k - 1] for k in TISSUE_COLORS], loc='lower center', ncol=4)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
