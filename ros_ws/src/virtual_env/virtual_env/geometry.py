"""Numba kernels: exact point-to-surface distance and the god-object (proxy) solver.

The burr is a sphere of radius ``r`` whose centre is kept at distance >= ``r`` from every
surface; that is a point constraint, so the kernels only need the closest point of a point to
half-spaces, spheres, boxes and triangle meshes (an AABB tree, nearest child first).
"""

from __future__ import annotations

import math

from numba import njit
import numpy as np

FAR = 1.0e9


@njit(cache=True, inline='always')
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


@njit(cache=True)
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


@njit(cache=True, inline='always')
def _box_dist2(px, py, pz, lo, hi, i):
    dx = max(lo[i, 0] - px, 0.0, px - hi[i, 0])
    dy = max(lo[i, 1] - py, 0.0, py - hi[i, 1])
    dz = max(lo[i, 2] - pz, 0.0, pz - hi[i, 2])
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def closest(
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
):
    """Distance from p to the nearest surface (negative inside a primitive), the unit normal
    pointing from that surface towards p, and the index of its object. Triangles further than
    ``reach`` are not seen: without one nearer, (reach, 0, 0, 1, -1) stands for 'far'."""
    best = FAR
    bnx, bny, bnz = 0.0, 0.0, 1.0
    bobj = -1
    for i in range(hs.shape[0]):
        d = hs[i, 0] * px + hs[i, 1] * py + hs[i, 2] * pz - hs[i, 3]
        if d < best:
            best, bnx, bny, bnz, bobj = d, hs[i, 0], hs[i, 1], hs[i, 2], obj_hs[i]
    for i in range(spheres.shape[0]):
        vx, vy, vz = px - spheres[i, 0], py - spheres[i, 1], pz - spheres[i, 2]
        L = math.sqrt(vx * vx + vy * vy + vz * vz)
        d = L - spheres[i, 3]
        if d < best:
            if L > 1e-15:
                best, bnx, bny, bnz = d, vx / L, vy / L, vz / L
            else:
                best, bnx, bny, bnz = d, 0.0, 0.0, 1.0
            bobj = obj_sp[i]
    for i in range(boxes.shape[0]):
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
        if d < best:
            best = d
            bnx = b[3] * ex + b[4] * ey + b[5] * ez
            bny = b[6] * ex + b[7] * ey + b[8] * ez
            bnz = b[9] * ex + b[10] * ey + b[11] * ez
            bobj = obj_bx[i]
    if tris.shape[0] > 0:
        tbest = reach
        tb2 = reach * reach
        tnx, tny, tnz = 0.0, 0.0, 1.0
        tobj = -1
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
                        d = math.sqrt(d2)
                        tbest = d
                        tobj = obj_tri[t]
                        if d > 1e-15:
                            tnx, tny, tnz = ex / d, ey / d, ez / d
                        else:
                            tnx, tny, tnz = fnorm[t, 0], fnorm[t, 1], fnorm[t, 2]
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
        if tbest < best:
            best, bnx, bny, bnz, bobj = tbest, tnx, tny, tnz, tobj
    if best >= FAR:
        return reach, 0.0, 0.0, 1.0, -1
    return best, bnx, bny, bnz, bobj


@njit(cache=True)
def solve_proxy(
    p0,
    x,
    r,
    s_max,
    step0,
    tol,
    max_iter,
    out,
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
):
    """Move the proxy (burr centre) from the free position ``p0`` towards the device TCP ``x``.

    1. Direct solution: if the nearest surface point ``c`` of ``x`` gives a free candidate
       ``c + r n`` (``n`` oriented towards the proxy's side) within ``s_max`` of the proxy, take
       it: that is the exact god-object for a locally convex surface (two distance queries).
    2. Otherwise (concave corners, large motion) iterate: step at most ``s`` (<= s_max < r)
       towards ``x`` and project back to free space along the nearest normals; ``s`` starts at
       ``step0`` (small when the proxy rested converged on a surface last cycle: warm start)
       and halves whenever the projection undoes most of the step. A step from a free position ends
       >= r - s_max from every surface, so the centre stays on the free side: thin walls and
       cusps cannot be popped through. Unfinished motion continues in the next cycle.
    Writes out = [px, py, pz, nx, ny, nz, object, clearance, iterations].
    """
    px, py, pz = p0[0], p0[1], p0[2]
    it = 0
    far = 4.0 * reach
    d, nx, ny, nz, obj = closest(
        x[0],
        x[1],
        x[2],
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
        far,
        obj_hs,
        obj_sp,
        obj_bx,
        obj_tri,
    )
    direct = False
    if obj >= 0 and d < far:
        cx, cy, cz = x[0] - d * nx, x[1] - d * ny, x[2] - d * nz  # nearest surface point
        if (px - cx) * nx + (py - cy) * ny + (pz - cz) * nz < 0.0:
            nx, ny, nz = -nx, -ny, -nz  # x is behind the surface the proxy is in front of
        if d < r or (nx * (x[0] - cx) + ny * (x[1] - cy) + nz * (x[2] - cz)) < 0.0:
            qx, qy, qz = cx + r * nx, cy + r * ny, cz + r * nz
            ex, ey, ez = qx - px, qy - py, qz - pz
            if ex * ex + ey * ey + ez * ez <= s_max * s_max:
                d2, mx, my, mz, obj2 = closest(
                    qx,
                    qy,
                    qz,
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
                )
                if d2 >= r - tol:
                    px, py, pz = qx, qy, qz
                    direct = True
    if not direct:
        step = min(step0, s_max)
        while it < max_iter:
            it += 1
            ux, uy, uz = x[0] - px, x[1] - py, x[2] - pz
            L = math.sqrt(ux * ux + uy * uy + uz * uz)
            if L < 1e-12:
                break
            s = min(L, step) / L
            qx, qy, qz = px + ux * s, py + uy * s, pz + uz * s
            for _ in range(6):
                d, nx, ny, nz, obj = closest(
                    qx,
                    qy,
                    qz,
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
                )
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
    d, nx, ny, nz, obj = closest(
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
    )
    out[0], out[1], out[2] = px, py, pz
    out[3], out[4], out[5] = nx, ny, nz
    out[6] = obj
    out[7] = d - r
    out[8] = it
