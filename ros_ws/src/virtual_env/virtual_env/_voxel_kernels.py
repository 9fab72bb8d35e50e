"""Numba kernels of the voxel tooth: surface lists, nearest solid voxel, removal.

The solid is the set of voxels with a label > 0; each solid voxel is a ball at its centre
``q`` for the burr's distance queries, of radius ``rho`` (``vrad``): h/2 for an intact voxel
(h the voxel edge), so the burr's clearance is ``|p - q| - rho`` to the nearest voxel. A 1 mm
burr resting on voxels spaced 0.1 mm sits in dips of at most r - sqrt(r^2 - h^2/2) = 2.4 um:
the staircase is not felt as steps. Cutting shaves the balls the burr advances into
(``rho = |c - q| - r``, so the burr at ``c`` just touches them) and removes a voxel once its
ball has shrunk to -h/2, when the burr's surface has swept through the whole cell: removal is
continuous at sub-voxel depth, and the burr never loses contact because a whole voxel
vanished under it. Only surface voxels (solid, with an empty 6-neighbour or the grid edge)
can be nearest to a point outside the solid, so the queries visit only those, kept in
per-brick lists (bricks of 8^3 voxels) that the removal updates incrementally.

``vmeta`` (float64): origin x, y, z [m], voxel edge h [m], index of the first tissue
pseudo-object (object index = base + label - 1), 1 when a volume is present.
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

from haptic_common.jit import JIT_OPTIONS

BRICK_SHIFT = 3
BRICK = 1 << BRICK_SHIFT  # voxels per brick edge
BRICK_CAP = BRICK**3  # a brick can never hold more surface voxels than voxels
MESH_CHUNK = 16  # voxels per edge of a display chunk (surface_mesh)
FAR = 1.0e9

VM_ORIGIN = 0
VM_H = 3
VM_OBJ_BASE = 4
VM_ACTIVE = 5
VMETA_SIZE = 6


def empty_voxel_arrays():
    """Voxel arrays of a scene without a volume (queries find nothing): labels, radii, brick
    counts, brick items, meta."""
    labels = np.zeros((1, 1, 1), np.uint8)
    return (labels, np.zeros((1, 1, 1), np.float32), np.zeros(1, np.int32),
            np.zeros((1, 1, 3), np.int16), np.zeros(VMETA_SIZE))  # fmt: skip


@njit(**JIT_OPTIONS, inline='always')
def _solid(labels, i, j, k):
    if i < 0 or j < 0 or k < 0:
        return False
    if i >= labels.shape[0] or j >= labels.shape[1] or k >= labels.shape[2]:
        return False
    return labels[i, j, k] != 0


@njit(**JIT_OPTIONS, inline='always')
def _is_surface(labels, i, j, k):
    return not (
        _solid(labels, i - 1, j, k)
        and _solid(labels, i + 1, j, k)
        and _solid(labels, i, j - 1, k)
        and _solid(labels, i, j + 1, k)
        and _solid(labels, i, j, k - 1)
        and _solid(labels, i, j, k + 1)
    )


@njit(**JIT_OPTIONS, inline='always')
def _brick_of(labels, i, j, k):
    nby = (labels.shape[1] + BRICK - 1) >> BRICK_SHIFT
    nbz = (labels.shape[2] + BRICK - 1) >> BRICK_SHIFT
    return ((i >> BRICK_SHIFT) * nby + (j >> BRICK_SHIFT)) * nbz + (k >> BRICK_SHIFT)


@njit(**JIT_OPTIONS, inline='always')
def _add_surface(labels, slot, count, items, i, j, k):
    b = _brick_of(labels, i, j, k)
    s = count[b]
    items[b, s, 0], items[b, s, 1], items[b, s, 2] = i, j, k
    slot[i, j, k] = s
    count[b] = s + 1


@njit(**JIT_OPTIONS, inline='always')
def _drop_surface(labels, slot, count, items, i, j, k):
    b = _brick_of(labels, i, j, k)
    s = slot[i, j, k]
    last = count[b] - 1
    if s != last:
        a0, a1, a2 = items[b, last, 0], items[b, last, 1], items[b, last, 2]
        items[b, s, 0], items[b, s, 1], items[b, s, 2] = a0, a1, a2
        slot[a0, a1, a2] = s
    count[b] = last
    slot[i, j, k] = -1


@njit(**JIT_OPTIONS)
def build_surface(labels, slot, count, items):
    """(Re)build the per-brick surface lists of ``labels``; returns the surface voxel count."""
    count[:] = 0
    n = 0
    for i in range(labels.shape[0]):
        for j in range(labels.shape[1]):
            for k in range(labels.shape[2]):
                slot[i, j, k] = -1
                if labels[i, j, k] != 0 and _is_surface(labels, i, j, k):
                    _add_surface(labels, slot, count, items, i, j, k)
                    n += 1
    return n


@njit(**JIT_OPTIONS)
def voxel_nearest(px, py, pz, labels, vrad, count, items, vmeta, reach):
    """Nearest solid voxel ball to p within ``reach``: (distance, unit normal from the voxel
    towards p, linear voxel index); (FAR, 0, 0, 1, -1) when none. The distance is negative
    when p lies inside a solid voxel (started inside the tooth)."""
    if vmeta[VM_ACTIVE] == 0.0:
        return FAR, 0.0, 0.0, 1.0, -1
    ox, oy, oz, h = vmeta[0], vmeta[1], vmeta[2], vmeta[VM_H]
    nx, ny, nz = labels.shape[0], labels.shape[1], labels.shape[2]
    fx, fy, fz = (px - ox) / h, (py - oy) / h, (pz - oz) / h
    ci, cj, ck = int(math.floor(fx + 0.5)), int(math.floor(fy + 0.5)), int(math.floor(fz + 0.5))
    inside = _solid(labels, ci, cj, ck)
    best = reach  # clearance of the best voxel so far
    if inside:
        best = FAR
    lim = reach + 0.5 * h
    g = lim / h
    i0 = max(int(math.floor(fx - g)), 0)
    j0 = max(int(math.floor(fy - g)), 0)
    k0 = max(int(math.floor(fz - g)), 0)
    i1 = min(int(math.ceil(fx + g)), nx - 1)
    j1 = min(int(math.ceil(fy + g)), ny - 1)
    k1 = min(int(math.ceil(fz + g)), nz - 1)
    bi = bj = bk = -1
    if i0 <= i1 and j0 <= j1 and k0 <= k1:
        nby = (ny + BRICK - 1) >> BRICK_SHIFT
        nbz = (nz + BRICK - 1) >> BRICK_SHIFT
        for a in range(i0 >> BRICK_SHIFT, (i1 >> BRICK_SHIFT) + 1):
            # distance from p to the brick's box of voxel centres, per axis (grid units)
            lo = a * BRICK
            hi = min(lo + BRICK - 1, nx - 1)
            dx = max(lo - fx, 0.0, fx - hi)
            for b in range(j0 >> BRICK_SHIFT, (j1 >> BRICK_SHIFT) + 1):
                lo = b * BRICK
                hi = min(lo + BRICK - 1, ny - 1)
                dy = max(lo - fy, 0.0, fy - hi)
                for c in range(k0 >> BRICK_SHIFT, (k1 >> BRICK_SHIFT) + 1):
                    brick = (a * nby + b) * nbz + c
                    m = count[brick]
                    if m == 0:
                        continue
                    lo = c * BRICK
                    hi = min(lo + BRICK - 1, nz - 1)
                    dz = max(lo - fz, 0.0, fz - hi)
                    lim = best + 0.5 * h  # no ball is larger than h/2
                    if (dx * dx + dy * dy + dz * dz) * h * h >= lim * lim:
                        continue
                    for s in range(m):
                        i, j, k = items[brick, s, 0], items[brick, s, 1], items[brick, s, 2]
                        ex, ey, ez = fx - i, fy - j, fz - k
                        d2 = (ex * ex + ey * ey + ez * ez) * h * h
                        lim = best + vrad[i, j, k]
                        if lim > 0.0 and d2 < lim * lim:
                            best = math.sqrt(d2) - vrad[i, j, k]
                            bi, bj, bk = i, j, k
    if bi < 0:
        if inside:
            return -0.5 * h, 0.0, 0.0, 1.0, (ci * ny + cj) * nz + ck
        return FAR, 0.0, 0.0, 1.0, -1
    qx, qy, qz = ox + bi * h, oy + bj * h, oz + bk * h
    ex, ey, ez = px - qx, py - qy, pz - qz
    d = math.sqrt(ex * ex + ey * ey + ez * ez)
    if d > 1e-15:
        ux, uy, uz = ex / d, ey / d, ez / d
    else:
        ux, uy, uz = 0.0, 0.0, 1.0
    lin = (bi * ny + bj) * nz + bk
    if inside:
        return -d - 0.5 * h, ux, uy, uz, lin
    return d - vrad[bi, bj, bk], ux, uy, uz, lin


@njit(**JIT_OPTIONS, inline='always')
def voxel_feature_distance(px, py, pz, lin, labels, vrad, vmeta):
    """Distance and unit normal of the voxel ball ``lin``; FAR when it has been removed."""
    ny, nz = labels.shape[1], labels.shape[2]
    i = lin // (ny * nz)
    j = (lin // nz) % ny
    k = lin % nz
    if lin < 0 or i >= labels.shape[0] or labels[i, j, k] == 0:
        return FAR, 0.0, 0.0, 1.0
    h = vmeta[VM_H]
    ex, ey, ez = px - (vmeta[0] + i * h), py - (vmeta[1] + j * h), pz - (vmeta[2] + k * h)
    d = math.sqrt(ex * ex + ey * ey + ez * ez)
    if d > 1e-15:
        return d - vrad[i, j, k], ex / d, ey / d, ez / d
    return -vrad[i, j, k], 0.0, 0.0, 1.0


@njit(**JIT_OPTIONS, inline='always')
def voxel_label(lin, labels):
    ny, nz = labels.shape[1], labels.shape[2]
    return labels[lin // (ny * nz), (lin // nz) % ny, lin % nz]


@njit(**JIT_OPTIONS, inline='always')
def _mark_dirty(dirty, i, j, k):
    """Display chunks whose marching-cubes cells use voxel (i, j, k). The mesher pads the
    volume by one empty layer, so the voxel is sample i + 1, used by the cells whose lower
    corners are i and i + 1: chunks i // MESH_CHUNK and (i + 1) // MESH_CHUNK."""
    ci, cj, ck = i // MESH_CHUNK, j // MESH_CHUNK, k // MESH_CHUNK
    ai = 1 if ((i + 1) % MESH_CHUNK == 0 and ci + 1 < dirty.shape[0]) else 0
    aj = 1 if ((j + 1) % MESH_CHUNK == 0 and cj + 1 < dirty.shape[1]) else 0
    ak = 1 if ((k + 1) % MESH_CHUNK == 0 and ck + 1 < dirty.shape[2]) else 0
    for a in range(ai + 1):
        for b in range(aj + 1):
            for c in range(ak + 1):
                dirty[ci + a, cj + b, ck + c] = 1


@njit(**JIT_OPTIONS)
def cut_sphere(
    cx, cy, cz, radius, labels, vrad, slot, count, items, vmeta, ev_lin, ev_lab, ev_head,
    removed, dirty, stack,
):  # fmt: skip
    """Cut the solid with a sphere of ``radius`` at c: every voxel ball it overlaps shrinks to
    just touch it; a voxel whose ball shrinks to -h/2 (the sphere's surface has passed its
    whole cell) is removed. Keeps the surface lists, counts ``removed[label]``, logs (index,
    label) in the event ring and marks display chunks dirty. Visits the surface voxels near c
    and then those that removals expose. Returns the number removed."""
    ox, oy, oz, h = vmeta[0], vmeta[1], vmeta[2], vmeta[VM_H]
    nx, ny, nz = labels.shape[0], labels.shape[1], labels.shape[2]
    fx, fy, fz = (cx - ox) / h, (cy - oy) / h, (cz - oz) / h
    g = (radius + 0.5 * h) / h  # reach of the sphere plus an intact ball, grid units
    g2 = g * g
    gone = -0.5 * h + 1e-12
    i0 = max(int(math.floor(fx - g)), 0)
    j0 = max(int(math.floor(fy - g)), 0)
    k0 = max(int(math.floor(fz - g)), 0)
    i1 = min(int(math.ceil(fx + g)), nx - 1)
    j1 = min(int(math.ceil(fy + g)), ny - 1)
    k1 = min(int(math.ceil(fz + g)), nz - 1)
    if i0 > i1 or j0 > j1 or k0 > k1:
        return 0
    nby = (ny + BRICK - 1) >> BRICK_SHIFT
    nbz = (nz + BRICK - 1) >> BRICK_SHIFT
    sp = 0
    cap = stack.shape[0]
    for a in range(i0 >> BRICK_SHIFT, (i1 >> BRICK_SHIFT) + 1):
        dx = max(a * BRICK - fx, 0.0, fx - (a * BRICK + BRICK - 1))
        for b in range(j0 >> BRICK_SHIFT, (j1 >> BRICK_SHIFT) + 1):
            dy = max(b * BRICK - fy, 0.0, fy - (b * BRICK + BRICK - 1))
            for c in range(k0 >> BRICK_SHIFT, (k1 >> BRICK_SHIFT) + 1):
                dz = max(c * BRICK - fz, 0.0, fz - (c * BRICK + BRICK - 1))
                if dx * dx + dy * dy + dz * dz >= g2:
                    continue  # the whole brick is out of reach
                brick = (a * nby + b) * nbz + c
                for s in range(count[brick]):
                    ex = fx - items[brick, s, 0]
                    ey = fy - items[brick, s, 1]
                    ez = fz - items[brick, s, 2]
                    if ex * ex + ey * ey + ez * ez < g2 and sp < cap:
                        stack[sp, 0] = items[brick, s, 0]
                        stack[sp, 1] = items[brick, s, 1]
                        stack[sp, 2] = items[brick, s, 2]
                        sp += 1
    n = 0
    ring = ev_lin.shape[0]
    while sp > 0:
        sp -= 1
        i, j, k = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        lab = labels[i, j, k]
        if lab == 0:
            continue
        ex, ey, ez = (fx - i) * h, (fy - j) * h, (fz - k) * h
        rho = math.sqrt(ex * ex + ey * ey + ez * ez) - radius
        if rho >= vrad[i, j, k]:
            continue  # not overlapped
        if rho > gone:
            vrad[i, j, k] = rho  # shaved: the sphere touches it
            continue
        vrad[i, j, k] = 0.5 * h  # (an intact ball if it is ever restored)
        if slot[i, j, k] >= 0:
            _drop_surface(labels, slot, count, items, i, j, k)
        labels[i, j, k] = 0
        removed[lab] += 1
        e = ev_head[0] % ring
        ev_lin[e] = (i * ny + j) * nz + k
        ev_lab[e] = lab
        ev_head[0] += 1
        n += 1
        _mark_dirty(dirty, i, j, k)
        for q in range(6):
            a, b, c = i, j, k
            if q == 0:
                a -= 1
            elif q == 1:
                a += 1
            elif q == 2:
                b -= 1
            elif q == 3:
                b += 1
            elif q == 4:
                c -= 1
            else:
                c += 1
            if not _solid(labels, a, b, c):
                continue
            if slot[a, b, c] < 0:
                _add_surface(labels, slot, count, items, a, b, c)
            ex, ey, ez = fx - a, fy - b, fz - c
            if ex * ex + ey * ey + ez * ez < g2 and sp < cap:
                stack[sp, 0], stack[sp, 1], stack[sp, 2] = a, b, c
                sp += 1
    return n


@njit(**JIT_OPTIONS)
def shaft_contact(
    px, py, pz, ax, ay, az, start, length, radius, labels, vrad, count, items, vmeta, res
):  # fmt: skip
    """Solid voxel balls overlapping the shaft, a cylinder of ``radius`` along the unit axis a
    from ``p + start a`` to ``p + length a``. Writes res = [depth-weighted mean normal (from
    the voxels to the axis) x, y, z, deepest penetration, depth-weighted contact point x, y,
    z, label of the deepest voxel] and returns the number of voxels in contact."""
    ox, oy, oz, h = vmeta[0], vmeta[1], vmeta[2], vmeta[VM_H]
    nx, ny, nz = labels.shape[0], labels.shape[1], labels.shape[2]
    lim = radius + 0.5 * h
    sx, sy, sz = px + start * ax, py + start * ay, pz + start * az
    tx, ty, tz = px + length * ax, py + length * ay, pz + length * az
    i0 = max(int(math.floor((min(sx, tx) - lim - ox) / h)), 0)
    j0 = max(int(math.floor((min(sy, ty) - lim - oy) / h)), 0)
    k0 = max(int(math.floor((min(sz, tz) - lim - oz) / h)), 0)
    i1 = min(int(math.ceil((max(sx, tx) + lim - ox) / h)), nx - 1)
    j1 = min(int(math.ceil((max(sy, ty) + lim - oy) / h)), ny - 1)
    k1 = min(int(math.ceil((max(sz, tz) + lim - oz) / h)), nz - 1)
    for q in range(8):
        res[q] = 0.0
    if i0 > i1 or j0 > j1 or k0 > k1:
        return 0
    nby = (ny + BRICK - 1) >> BRICK_SHIFT
    nbz = (nz + BRICK - 1) >> BRICK_SHIFT
    seg = length - start
    n = 0
    wsum = 0.0
    deepest = 0.0
    for a in range(i0 >> BRICK_SHIFT, (i1 >> BRICK_SHIFT) + 1):
        for b in range(j0 >> BRICK_SHIFT, (j1 >> BRICK_SHIFT) + 1):
            for c in range(k0 >> BRICK_SHIFT, (k1 >> BRICK_SHIFT) + 1):
                brick = (a * nby + b) * nbz + c
                for s in range(count[brick]):
                    i, j, k = items[brick, s, 0], items[brick, s, 1], items[brick, s, 2]
                    qx, qy, qz = ox + i * h, oy + j * h, oz + k * h
                    t = (qx - sx) * ax + (qy - sy) * ay + (qz - sz) * az
                    if t < 0.0 or t > seg:
                        continue
                    cx, cy, cz = sx + t * ax - qx, sy + t * ay - qy, sz + t * az - qz
                    dist = math.sqrt(cx * cx + cy * cy + cz * cz)
                    d = radius + vrad[i, j, k] - dist
                    if d <= 0.0 or dist < 1e-12:
                        continue
                    n += 1
                    wsum += d
                    res[0] += d * cx / dist
                    res[1] += d * cy / dist
                    res[2] += d * cz / dist
                    res[4] += d * qx
                    res[5] += d * qy
                    res[6] += d * qz
                    if d > deepest:
                        deepest = d
                        res[7] = labels[i, j, k]
    if n == 0:
        return 0
    L = math.sqrt(res[0] * res[0] + res[1] * res[1] + res[2] * res[2])
    if L < 1e-15:
        return 0
    res[0], res[1], res[2] = res[0] / L, res[1] / L, res[2] / L
    res[3] = deepest
    res[4], res[5], res[6] = res[4] / wsum, res[5] / wsum, res[6] / wsum
    return n
