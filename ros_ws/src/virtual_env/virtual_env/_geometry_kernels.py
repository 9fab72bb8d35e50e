"""Numba kernels: exact point-to-surface distance and the god-object (proxy) solver.

The burr is a sphere of radius ``r`` whose centre is kept at distance >= ``r`` from every
surface; that is a point constraint, so the kernels only need the closest point of a point to
half-spaces, spheres, boxes and triangle meshes (an AABB tree, nearest child first).
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

from haptic_common.jit import JIT_OPTIONS

from ._voxel_kernels import VM_OBJ_BASE, voxel_feature_distance, voxel_label, voxel_nearest

FAR = 1.0e9


@njit(**JIT_OPTIONS, inline='always')
def _closest_on_triangle(px, py, pz, t):
    """Closest point of triangle ``t`` (9 floats: a, b, c) to p (Ericson, RTCD 5.1.5)."""
    ax, ay, az = t[0], t[1], t[2]
    bx, by, bz = t[3], t[4], t[5]
    cx, cy, cz = t[6], t[7], t[8]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return ax, ay, az
    bpx, bpy, bpz = px - bx, py - by, pz - bz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return ax + v * abx, ay + v * aby, az + v * abz
    cpx, cpy, cpz = px - cx, py - cy, pz - cz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


LEAF_SIZE = 4


@njit(**JIT_OPTIONS)
def build_bvh(tris):
    """Axis-aligned bounding-volume hierarchy over triangles (median split on the longest
    axis). Returns (lo (N, 3), hi (N, 3), child (N, 2), start (N,), count (N,), order (T,)),
    ``count > 0`` marks a leaf holding triangles ``order[start:start + count]``."""
    n = tris.shape[0]
    cen = np.empty((n, 3))
    tlo = np.empty((n, 3))
    thi = np.empty((n, 3))
    for i in range(n):
        for k in range(3):
            a, b, c = tris[i, k], tris[i, 3 + k], tris[i, 6 + k]
            tlo[i, k] = min(a, b, c)
            thi[i, k] = max(a, b, c)
            cen[i, k] = (a + b + c) / 3.0
    cap = 2 * n + 1
    lo = np.empty((cap, 3))
    hi = np.empty((cap, 3))
    child = np.full((cap, 2), -1, np.int64)
    start = np.zeros(cap, np.int64)
    count = np.zeros(cap, np.int64)
    order = np.arange(n)
    stack = np.empty((cap, 3), np.int64)  # node, begin, end
    nodes = 1
    sp = 0
    stack[sp, 0], stack[sp, 1], stack[sp, 2] = 0, 0, n
    sp += 1
    while sp > 0:
        sp -= 1
        node, b, e = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        for k in range(3):
            lo[node, k] = np.inf
            hi[node, k] = -np.inf
        for j in range(b, e):
            t = order[j]
            for k in range(3):
                lo[node, k] = min(lo[node, k], tlo[t, k])
                hi[node, k] = max(hi[node, k], thi[t, k])
        if e - b <= LEAF_SIZE:
            start[node] = b
            count[node] = e - b
            continue
        axis = 0
        ext = -1.0
        for k in range(3):
            if hi[node, k] - lo[node, k] > ext:
                ext = hi[node, k] - lo[node, k]
                axis = k
        seg = order[b:e].copy()
        keys = np.empty(e - b)
        for j in range(e - b):
            keys[j] = cen[seg[j], axis]
        idx = np.argsort(keys)
        for j in range(e - b):
            order[b + j] = seg[idx[j]]
        m = (b + e) // 2
        left, right = nodes, nodes + 1
        nodes += 2
        child[node, 0], child[node, 1] = left, right
        stack[sp, 0], stack[sp, 1], stack[sp, 2] = left, b, m
        sp += 1
        stack[sp, 0], stack[sp, 1], stack[sp, 2] = right, m, e
        sp += 1
    return (
        lo[:nodes].copy(),
        hi[:nodes].copy(),
        child[:nodes].copy(),
        start[:nodes].copy(),
        count[:nodes].copy(),
        order,
    )


@njit(**JIT_OPTIONS, inline='always')
def _box_dist2(px, py, pz, lo, hi, i):
    dx = max(lo[i, 0] - px, 0.0, px - hi[i, 0])
    dy = max(lo[i, 1] - py, 0.0, py - hi[i, 1])
    dz = max(lo[i, 2] - pz, 0.0, pz - hi[i, 2])
    return dx * dx + dy * dy + dz * dz


# Feature kinds of the nearest-feature query (with an index into the kind's array; a voxel's
# index is its linear index in the volume)
HALFSPACE, SPHERE, BOX, TRIANGLE, VOXEL = 0, 1, 2, 3, 4


@njit(**JIT_OPTIONS, inline='always')
def _halfspace_distance(px, py, pz, hs, i):
    d = hs[i, 0] * px + hs[i, 1] * py + hs[i, 2] * pz - hs[i, 3]
    return d, hs[i, 0], hs[i, 1], hs[i, 2]


@njit(**JIT_OPTIONS, inline='always')
def _sphere_distance(px, py, pz, spheres, i):
    vx, vy, vz = px - spheres[i, 0], py - spheres[i, 1], pz - spheres[i, 2]
    L = math.sqrt(vx * vx + vy * vy + vz * vz)
    if L > 1e-15:
        return L - spheres[i, 3], vx / L, vy / L, vz / L
    return L - spheres[i, 3], 0.0, 0.0, 1.0


@njit(**JIT_OPTIONS, inline='always')
def _box_distance(px, py, pz, boxes, i):
    b = boxes[i]
    vx, vy, vz = px - b[0], py - b[1], pz - b[2]
    # local coordinates: rotation stored row-major, columns are the box axes
    lx = b[3] * vx + b[6] * vy + b[9] * vz
    ly = b[4] * vx + b[7] * vy + b[10] * vz
    lz = b[5] * vx + b[8] * vy + b[11] * vz
    hx, hy, hz = b[12], b[13], b[14]
    qx, qy, qz = min(max(lx, -hx), hx), min(max(ly, -hy), hy), min(max(lz, -hz), hz)
    ex, ey, ez = lx - qx, ly - qy, lz - qz
    L = math.sqrt(ex * ex + ey * ey + ez * ez)
    if L > 0.0:
        d = L
        ex, ey, ez = ex / L, ey / L, ez / L
    else:  # inside: leave through the nearest face
        fx, fy, fz = hx - abs(lx), hy - abs(ly), hz - abs(lz)
        ex, ey, ez = 0.0, 0.0, 0.0
        if fx <= fy and fx <= fz:
            d = -fx
            ex = 1.0 if lx >= 0.0 else -1.0
        elif fy <= fz:
            d = -fy
            ey = 1.0 if ly >= 0.0 else -1.0
        else:
            d = -fz
            ez = 1.0 if lz >= 0.0 else -1.0
    nx = b[3] * ex + b[4] * ey + b[5] * ez
    ny = b[6] * ex + b[7] * ey + b[8] * ez
    nz = b[9] * ex + b[10] * ey + b[11] * ez
    return d, nx, ny, nz


@njit(**JIT_OPTIONS, inline='always')
def _triangle_distance(px, py, pz, tris, fnorm, t):
    qx, qy, qz = _closest_on_triangle(px, py, pz, tris[t])
    ex, ey, ez = px - qx, py - qy, pz - qz
    d = math.sqrt(ex * ex + ey * ey + ez * ez)
    if d > 1e-15:
        return d, ex / d, ey / d, ez / d
    return d, fnorm[t, 0], fnorm[t, 1], fnorm[t, 2]


@njit(**JIT_OPTIONS)
def feature_distance(px, py, pz, kind, index, hs, spheres, boxes, tris, fnorm):
    """Distance and unit normal (surface towards p) of one feature of :func:`nearest`."""
    if kind == HALFSPACE:
        return _halfspace_distance(px, py, pz, hs, index)
    if kind == SPHERE:
        return _sphere_distance(px, py, pz, spheres, index)
    if kind == BOX:
        return _box_distance(px, py, pz, boxes, index)
    return _triangle_distance(px, py, pz, tris, fnorm, index)


@njit(**JIT_OPTIONS)
def feature_distance_in(px, py, pz, kind, index, geo):
    """:func:`feature_distance` for any kind, voxels included, with the scene as one tuple; a
    removed voxel is FAR away."""
    if kind == VOXEL:
        return voxel_feature_distance(px, py, pz, index, geo[15], geo[16], geo[19])
    return feature_distance(px, py, pz, kind, index, geo[0], geo[1], geo[2], geo[3], geo[4])


@njit(**JIT_OPTIONS)
def nearest(
    px,
    py,
    pz,
    hs,
    spheres,
    boxes,
    tris,
    fnorm,
    blo,
    bhi,
    bchild,
    bstart,
    bcount,
    border,
    reach,
    obj_hs,
    obj_sp,
    obj_bx,
    obj_tri,
    vlabels,
    vrad,
    vcount,
    vitems,
    vmeta,
):
    """Nearest feature of p: (distance (negative inside a primitive or a solid voxel), unit
    normal from the surface towards p, object index, feature kind, feature index). Triangles
    and voxels further than ``reach`` are not seen: without one nearer,
    (reach, 0, 0, 1, -1, -1, -1) stands for 'far'. A voxel's object index is the volume's
    tissue pseudo-object (``vmeta``'s base + label - 1, see :mod:`._voxel_kernels`)."""
    best = FAR
    bnx, bny, bnz = 0.0, 0.0, 1.0
    bobj = bkind = bidx = -1
    for i in range(hs.shape[0]):
        d, nx, ny, nz = _halfspace_distance(px, py, pz, hs, i)
        if d < best:
            best, bnx, bny, bnz, bobj, bkind, bidx = d, nx, ny, nz, obj_hs[i], HALFSPACE, i
    for i in range(spheres.shape[0]):
        d, nx, ny, nz = _sphere_distance(px, py, pz, spheres, i)
        if d < best:
            best, bnx, bny, bnz, bobj, bkind, bidx = d, nx, ny, nz, obj_sp[i], SPHERE, i
    for i in range(boxes.shape[0]):
        d, nx, ny, nz = _box_distance(px, py, pz, boxes, i)
        if d < best:
            best, bnx, bny, bnz, bobj, bkind, bidx = d, nx, ny, nz, obj_bx[i], BOX, i
    if tris.shape[0] > 0:
        tb2 = reach * reach
        tbest = -1
        stack = np.empty(128, np.int64)
        sp = 0
        if _box_dist2(px, py, pz, blo, bhi, 0) < tb2:
            stack[0] = 0
            sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            if _box_dist2(px, py, pz, blo, bhi, node) >= tb2:
                continue
            if bcount[node] > 0:
                for j in range(bstart[node], bstart[node] + bcount[node]):
                    t = border[j]
                    qx, qy, qz = _closest_on_triangle(px, py, pz, tris[t])
                    ex, ey, ez = px - qx, py - qy, pz - qz
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 < tb2:
                        tb2 = d2
                        tbest = t
                continue
            a, b = bchild[node, 0], bchild[node, 1]
            da = _box_dist2(px, py, pz, blo, bhi, a)
            db = _box_dist2(px, py, pz, blo, bhi, b)
            if da > db:
                a, b, da, db = b, a, db, da
            if db < tb2 and sp < 127:
                stack[sp] = b
                sp += 1
            if da < tb2 and sp < 127:
                stack[sp] = a
                sp += 1
        if tbest >= 0 and math.sqrt(tb2) < best:
            d, nx, ny, nz = _triangle_distance(px, py, pz, tris, fnorm, tbest)
            best, bnx, bny, bnz, bobj, bkind, bidx = d, nx, ny, nz, obj_tri[tbest], TRIANGLE, tbest
    d, nx, ny, nz, lin = voxel_nearest(px, py, pz, vlabels, vrad, vcount, vitems, vmeta, reach)
    if d < best:
        obj = int(vmeta[VM_OBJ_BASE]) + voxel_label(lin, vlabels) - 1
        best, bnx, bny, bnz, bobj, bkind, bidx = d, nx, ny, nz, obj, VOXEL, lin
    if best >= FAR:
        return reach, 0.0, 0.0, 1.0, -1, -1, -1
    return best, bnx, bny, bnz, bobj, bkind, bidx


@njit(**JIT_OPTIONS, inline='always')
def nearest_in(px, py, pz, geo, reach):
    """:func:`nearest` with the scene arrays packed in one tuple (calls between kernels)."""
    (hs, spheres, boxes, tris, fnorm, blo, bhi, bchild, bstart, bcount, border, obj_hs, obj_sp,
     obj_bx, obj_tri, vlabels, vrad, vcount, vitems, vmeta) = geo  # fmt: skip
    return nearest(px, py, pz, hs, spheres, boxes, tris, fnorm, blo, bhi, bchild, bstart, bcount,
                   border, reach, obj_hs, obj_sp, obj_bx, obj_tri, vlabels, vrad, vcount, vitems,
                   vmeta)  # fmt: skip


MAX_PLANES = 6  # constraint planes of the direct (multi-contact god-object) solution
MAX_REFINEMENTS = 3  # re-linearisations of the planes at a candidate held off the surface


@njit(**JIT_OPTIONS)
def _project_on_planes(x0, x1, x2, planes, k):
    """Closest point to x of the polyhedron {q : n_i . q >= b_i, i < k} (rows of ``planes``:
    nx, ny, nz, b; unit normals), by enumerating active sets of at most three planes (the
    KKT point: feasible, multipliers >= 0). Returns (q0, q1, q2, active-set bit mask), the
    mask -1 when the planes admit no solution."""
    for size in range(4):
        for mask in range(1 << k):
            cnt = 0
            idx0 = idx1 = idx2 = -1
            for i in range(k):
                if mask & (1 << i):
                    if cnt == 0:
                        idx0 = i
                    elif cnt == 1:
                        idx1 = i
                    else:
                        idx2 = i
                    cnt += 1
            if cnt != size:
                continue
            # q = x + sum(lam_i n_i) with n_j . q = b_j on the active set
            q0, q1, q2 = x0, x1, x2
            ok = True
            # rounding in q grows with the multipliers (near-parallel active planes need large
            # ones): the feasibility tolerance scales with them
            scale = 1.0
            if size == 1:
                a = planes[idx0]
                lam = a[3] - (a[0] * x0 + a[1] * x1 + a[2] * x2)
                if lam < 0.0:
                    continue
                scale += lam
                q0, q1, q2 = x0 + lam * a[0], x1 + lam * a[1], x2 + lam * a[2]
            elif size == 2:
                a, b = planes[idx0], planes[idx1]
                g01 = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
                det = 1.0 - g01 * g01
                if det < 1e-9:
                    continue
                ra = a[3] - (a[0] * x0 + a[1] * x1 + a[2] * x2)
                rb = b[3] - (b[0] * x0 + b[1] * x1 + b[2] * x2)
                la = (ra - g01 * rb) / det
                lb = (rb - g01 * ra) / det
                if la < 0.0 or lb < 0.0:
                    continue
                scale += la + lb
                q0 = x0 + la * a[0] + lb * b[0]
                q1 = x1 + la * a[1] + lb * b[1]
                q2 = x2 + la * a[2] + lb * b[2]
            elif size == 3:
                a, b, c = planes[idx0], planes[idx1], planes[idx2]
                gab = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
                gac = a[0] * c[0] + a[1] * c[1] + a[2] * c[2]
                gbc = b[0] * c[0] + b[1] * c[1] + b[2] * c[2]
                ra = a[3] - (a[0] * x0 + a[1] * x1 + a[2] * x2)
                rb = b[3] - (b[0] * x0 + b[1] * x1 + b[2] * x2)
                rc = c[3] - (c[0] * x0 + c[1] * x1 + c[2] * x2)
                # Gram matrix [[1, gab, gac], [gab, 1, gbc], [gac, gbc, 1]], solved with its
                # adjugate (symmetric)
                det = 1.0 + 2.0 * gab * gac * gbc - gab * gab - gac * gac - gbc * gbc
                if det < 1e-9:
                    continue
                j00, j11, j22 = 1.0 - gbc * gbc, 1.0 - gac * gac, 1.0 - gab * gab
                j01, j02, j12 = gac * gbc - gab, gab * gbc - gac, gab * gac - gbc
                la = (j00 * ra + j01 * rb + j02 * rc) / det
                lb = (j01 * ra + j11 * rb + j12 * rc) / det
                lc = (j02 * ra + j12 * rb + j22 * rc) / det
                if la < 0.0 or lb < 0.0 or lc < 0.0:
                    continue
                scale += la + lb + lc
                q0 = x0 + la * a[0] + lb * b[0] + lc * c[0]
                q1 = x1 + la * a[1] + lb * b[1] + lc * c[1]
                q2 = x2 + la * a[2] + lb * b[2] + lc * c[2]
            for i in range(k):
                pl = planes[i]
                if pl[0] * q0 + pl[1] * q1 + pl[2] * q2 < pl[3] - 1e-12 * scale:
                    ok = False
                    break
            if ok:
                return q0, q1, q2, mask
    return x0, x1, x2, -1


@njit(**JIT_OPTIONS)
def solve_proxy(
    p0,
    x,
    r,
    s_max,
    step0,
    tol,
    max_iter,
    out,
    features,
    geo,
    reach,
):
    """Move the proxy (burr centre) from the free position ``p0`` towards the device TCP ``x``.

    1. Direct solution (multi-contact god-object, after Zilles and Salisbury 1995): the proxy
       goes to the point nearest ``x`` on the free side of the offset planes
       ``n . q >= n . c + r`` of the touched features (``c`` the feature's point nearest the
       proxy). The planes start from the features the proxy touched last cycle (``features``,
       rows of kind and index, -1 = none; updated here) or, without any, from the surface
       point nearest ``x``; a candidate that still collides adds the plane of the feature it
       hits. The first free candidate within ``s_max`` of the proxy is taken: one distance
       query per cycle while sliding, even in a concave fossa touching four facets.
    2. Otherwise (large motion, no free candidate) iterate: step at most ``s`` (<= s_max < r)
       towards ``x`` and project back to free space along the nearest normals; ``s`` starts at
       ``step0`` (small when the proxy rested converged on a surface last cycle: warm start)
       and halves whenever the projection undoes most of the step.
    Either way the proxy moves less than ``s_max`` (< r) per step between free positions, so
    its centre stays on the free side: thin walls and cusps cannot be popped through.
    Unfinished motion continues in the next cycle.
    ``geo`` is the scene: (hs, spheres, boxes, tris, fnorm, blo, bhi, bchild, bstart, bcount,
    border, obj_hs, obj_sp, obj_bx, obj_tri, vlabels, vrad, vcount, vitems, vmeta) as
    :func:`nearest` takes them; ``reach`` as there. A feature that no longer exists (a voxel
    removed by the drill since last cycle) is dropped from the warm start.
    Writes out = [px, py, pz, nx, ny, nz, object, clearance, iterations, features touched].
    """
    px, py, pz = p0[0], p0[1], p0[2]
    x0, x1, x2 = x[0], x[1], x[2]
    it = 0
    planes = np.empty((MAX_PLANES, 4))
    pkind = np.empty(MAX_PLANES, np.int64)
    pidx = np.empty(MAX_PLANES, np.int64)
    k = 0
    for i in range(features.shape[0]):
        if features[i, 0] < 0:
            continue
        d, nx, ny, nz = feature_distance_in(px, py, pz, features[i, 0], features[i, 1], geo)
        if d >= 0.5 * FAR:
            continue
        planes[k, 0], planes[k, 1], planes[k, 2] = nx, ny, nz
        planes[k, 3] = nx * px + ny * py + nz * pz - d + r
        pkind[k], pidx[k] = features[i, 0], features[i, 1]
        k += 1
    try_direct = k > 0
    direct = False  # a free candidate was found (position c, nearest feature f)
    cx, cy, cz = px, py, pz
    fd, fnx, fny, fnz, fobj, fkind, fidx = 0.0, 0.0, 0.0, 1.0, -1, -1, -1
    ux, uy, uz = x0 - px, x1 - py, x2 - pz
    if k == 0 and ux * ux + uy * uy + uz * uz <= s_max * s_max:
        # free motion: x is within s_max of a free proxy, so on the free side (>= r - s_max
        # from every surface); one query within reach tells whether the burr fits there
        d, nx, ny, nz, obj, kind, idx = nearest_in(x0, x1, x2, geo, reach)
        if d >= r - tol:
            cx, cy, cz = x0, x1, x2
            fd, fnx, fny, fnz, fobj, fkind, fidx = d, nx, ny, nz, obj, kind, idx
            direct = True
        else:
            planes[0, 0], planes[0, 1], planes[0, 2] = nx, ny, nz
            planes[0, 3] = nx * x0 + ny * x1 + nz * x2 - d + r
            pkind[0], pidx[0] = kind, idx
            k = 1
            try_direct = True
    elif k == 0:
        far = 4.0 * reach
        d, nx, ny, nz, obj, kind, idx = nearest_in(x0, x1, x2, geo, far)
        if obj >= 0 and d < far:
            cx, cy, cz = x0 - d * nx, x1 - d * ny, x2 - d * nz  # nearest surface point
            if (px - cx) * nx + (py - cy) * ny + (pz - cz) * nz < 0.0:
                nx, ny, nz = -nx, -ny, -nz  # x is behind the surface the proxy is in front of
            if d < r or (nx * (x0 - cx) + ny * (x1 - cy) + nz * (x2 - cz)) < 0.0:
                planes[0, 0], planes[0, 1], planes[0, 2] = nx, ny, nz
                planes[0, 3] = nx * cx + ny * cy + nz * cz + r
                pkind[0], pidx[0] = kind, idx
                k = 1
                try_direct = True
    mask = accepted_mask = 0
    refinements = 0
    while try_direct:
        qx, qy, qz, mask = _project_on_planes(x0, x1, x2, planes, k)
        ex, ey, ez = qx - px, qy - py, qz - pz
        if mask < 0 or ex * ex + ey * ey + ez * ez > s_max * s_max:
            mask = accepted_mask
            break
        d2, mx, my, mz, obj2, kind2, idx2 = nearest_in(qx, qy, qz, geo, reach)
        if d2 >= r - tol:
            cx, cy, cz = qx, qy, qz
            fd, fnx, fny, fnz, fobj, fkind, fidx = d2, mx, my, mz, obj2, kind2, idx2
            direct = True
            if mask == 0 or d2 - r <= 2.0 * tol or refinements == MAX_REFINEMENTS:
                break
            # held off the surface by planes linearised at the old proxy (a convex edge or
            # vertex curves away from them): re-linearise them at the candidate and solve again
            refinements += 1
            for i in range(k):
                d, nx, ny, nz = feature_distance_in(qx, qy, qz, pkind[i], pidx[i], geo)
                planes[i, 0], planes[i, 1], planes[i, 2] = nx, ny, nz
                planes[i, 3] = nx * qx + ny * qy + nz * qz - d + r
            accepted_mask = mask
            continue
        if k == MAX_PLANES:
            mask = accepted_mask
            break
        planes[k, 0], planes[k, 1], planes[k, 2] = mx, my, mz
        planes[k, 3] = mx * qx + my * qy + mz * qz - d2 + r
        pkind[k], pidx[k] = kind2, idx2
        k += 1
    if direct:
        px, py, pz = cx, cy, cz
    else:
        mask = 0
        step = min(step0, s_max)
        while it < max_iter:
            it += 1
            ux, uy, uz = x0 - px, x1 - py, x2 - pz
            L = math.sqrt(ux * ux + uy * uy + uz * uz)
            if L < 1e-12:
                break
            s = min(L, step) / L
            qx, qy, qz = px + ux * s, py + uy * s, pz + uz * s
            for _ in range(6):
                d, nx, ny, nz, obj, _, _ = nearest_in(qx, qy, qz, geo, reach)
                if d >= r - tol:
                    break
                push = r - d + 0.5 * tol
                qx, qy, qz = qx + nx * push, qy + ny * push, qz + nz * push
            mx, my, mz = qx - px, qy - py, qz - pz
            moved = math.sqrt(mx * mx + my * my + mz * mz)
            px, py, pz = qx, qy, qz
            if moved < 0.5 * min(L, step):
                step *= 0.5
                if step < 4.0 * tol:
                    break
        fd, fnx, fny, fnz, fobj, fkind, fidx = nearest_in(px, py, pz, geo, reach)
    # features for the next cycle: the planes the proxy rests on, and the nearest feature if
    # it touches
    features[:, 0] = -1
    n = 0
    for i in range(k):
        if mask & (1 << i) and n < features.shape[0]:
            features[n, 0], features[n, 1] = pkind[i], pidx[i]
            n += 1
    if fkind >= 0 and fd - r <= 2.0 * tol and n < features.shape[0]:
        known = False
        for i in range(n):
            if features[i, 0] == fkind and features[i, 1] == fidx:
                known = True
        if not known:
            features[n, 0], features[n, 1] = fkind, fidx
            n += 1
    out[0], out[1], out[2] = px, py, pz
    out[3], out[4], out[5] = fnx, fny, fnz
    out[6] = fobj
    out[7] = fd - r
    out[8] = it
    out[9] = n


# Directions of the inside test's rays: irrational-looking so that a ray rarely grazes an edge
# or a vertex of a mesh built on a grid; three of them vote.
_RAYS = np.array([
    [0.5773502691896258, 0.5773502691896258, 0.5773502691896258],
    [-0.26726124191242440, 0.5345224838248488, 0.8017837257372732],
    [0.8164965809277261, -0.4082482904638631, -0.4082482904638631],
])


@njit(**JIT_OPTIONS, inline='always')
def _ray_hits_box(px, py, pz, ix, iy, iz, lo, hi, i):
    """Slab test of the ray p + t d (t >= 0, inverse direction i) against box ``i``."""
    ta, tb = (lo[i, 0] - px) * ix, (hi[i, 0] - px) * ix
    t0, t1 = max(0.0, min(ta, tb)), max(ta, tb)
    ta, tb = (lo[i, 1] - py) * iy, (hi[i, 1] - py) * iy
    t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    ta, tb = (lo[i, 2] - pz) * iz, (hi[i, 2] - pz) * iz
    t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0 <= t1


@njit(**JIT_OPTIONS, inline='always')
def _ray_crosses_triangle(px, py, pz, dx, dy, dz, t):
    """Moller-Trumbore: does the ray p + s d (s > 0) cross triangle ``t`` (9 floats)?"""
    e1x, e1y, e1z = t[3] - t[0], t[4] - t[1], t[5] - t[2]
    e2x, e2y, e2z = t[6] - t[0], t[7] - t[1], t[8] - t[2]
    hx, hy, hz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x
    a = e1x * hx + e1y * hy + e1z * hz
    if abs(a) < 1e-30:
        return False  # parallel to the triangle's plane
    f = 1.0 / a
    sx, sy, sz = px - t[0], py - t[1], pz - t[2]
    u = f * (sx * hx + sy * hy + sz * hz)
    if u < 0.0 or u > 1.0:
        return False
    qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
    v = f * (dx * qx + dy * qy + dz * qz)
    if v < 0.0 or u + v > 1.0:
        return False
    return f * (e2x * qx + e2y * qy + e2z * qz) > 0.0


@njit(**JIT_OPTIONS)
def inside_mesh(px, py, pz, tris, blo, bhi, bchild, bstart, bcount, border, obj_tri, n_objects):
    """Index of a (closed) mesh object that contains p, or -1.

    :func:`nearest` gives a triangle's *unsigned* distance, which cannot tell a point deep in a
    mesh from one in free space; this is the parity of the crossings of rays from p with each
    object's triangles (through the AABB tree), the majority of three rays so that one ray
    grazing an edge cannot flip it. Used at (re)acquisition only, not every cycle."""
    if tris.shape[0] == 0:
        return -1
    votes = np.zeros(n_objects, np.int64)
    crossings = np.zeros(n_objects, np.int64)
    stack = np.empty(128, np.int64)
    for r in range(_RAYS.shape[0]):
        dx, dy, dz = _RAYS[r, 0], _RAYS[r, 1], _RAYS[r, 2]
        ix, iy, iz = 1.0 / dx, 1.0 / dy, 1.0 / dz
        crossings[:] = 0
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            node = stack[sp]
            if not _ray_hits_box(px, py, pz, ix, iy, iz, blo, bhi, node):
                continue
            if bcount[node] > 0:
                for j in range(bstart[node], bstart[node] + bcount[node]):
                    t = border[j]
                    if _ray_crosses_triangle(px, py, pz, dx, dy, dz, tris[t]):
                        crossings[obj_tri[t]] += 1
                continue
            if sp < 126:
                stack[sp] = bchild[node, 0]
                stack[sp + 1] = bchild[node, 1]
                sp += 2
        for o in range(n_objects):
            votes[o] += crossings[o] & 1
    for o in range(n_objects):
        if votes[o] >= 2:
            return o
    return -1
