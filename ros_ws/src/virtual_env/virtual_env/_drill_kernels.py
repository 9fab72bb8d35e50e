"""Numba kernels of drilling: the cutting step on the 1 kHz path and the session's counters.

:func:`drill_step` runs between the renderer's two cycle kernels when the scene holds a voxel
tooth and the burr touches it. The proxy (burr centre, free of the solid) advances towards
the device TCP by the cut of this cycle, the voxels the advanced burr overlaps are removed,
and the burr's spring-damper force is recomputed from the advanced proxy. The proxy moves
continuously and by at most ``max feed * dt`` per cycle, so the force changes by at most
``k * max feed * dt`` per cycle from cutting: voxels vanishing under the burr never make it
jump. The stiffness follows the touched tissue through a rate limit for the same reason.

Removal model (Archard's wear law, as in grinding): volume rate
``Q = K (F - F0)+ v_s / H`` with ``F`` the contact force, ``F0`` the tissue's threshold,
``v_s = omega r`` the burr's surface speed and ``H`` the tissue's hardness; the burr advances
along the push (proxy -> TCP) at ``Q / (pi r^2)``, as if its whole cross-section were engaged.
"""

from __future__ import annotations

import math

from numba import njit

from haptic_common.jit import JIT_OPTIONS

from . import _render_kernels as rk
from ._geometry_kernels import nearest_in
from ._voxel_kernels import VM_OBJ_BASE, cut_sphere

TOUCH = 1e-6  # m, a rigid object this close to the burr counts as touched (cuts stop short)

# tissue table columns (rows = labels 0..4; row 0 unused)
T_STIFFNESS = 0  # N/m
T_DAMPING = 1  # N s/m
T_HARDNESS = 2  # Pa
T_THRESHOLD = 3  # N
TISSUE_COLUMNS = 4

# drill parameters (float64)
DP_ON = 0  # 1 while the drill runs
DP_OMEGA = 1  # rad/s burr speed
DP_WEAR = 2  # Archard wear coefficient K
DP_MAX_FEED = 3  # m/s, cap of the burr's advance
DP_K_RATE = 4  # 1/s, fastest relative change of the contact stiffness
DP_VIB_AMPLITUDE = 5  # N, spindle vibration while cutting (0 = off)
DP_VIB_FREQUENCY = 6  # Hz
DP_BURR_RADIUS = 7  # m
DRILL_PARAMS_SIZE = 8

# drill state (float64)
D_TIME = 0  # s of rendered time since the last reset
D_K_EFF = 1  # N/m, stiffness of the burr's tissue contact (rate-limited)
D_VOXEL_CONTACT = 2  # 1 when the burr touched the tooth last cycle
D_CUTTING = 3  # 1 when this cycle removed material or advanced the burr
D_FEED = 4  # m/s, advance of this cycle
D_TISSUE = 5  # label touched by the burr this cycle (0 = none)
D_EXPOSED = 6  # 1 once a pulp voxel has been removed
D_EXPOSURE_TIME = 7  # s (D_TIME) of the first pulp removal
D_PEAK_FORCE = 8  # N, largest output force magnitude
D_FORBIDDEN_CYCLES = 9  # cycles with a contact on a forbidden object (gingiva)
D_FORBIDDEN_EPISODES = 10  # separate forbidden contacts (rising edges)
D_FORBIDDEN_NOW = 11
D_CUT_TIME = 12  # s spent cutting
D_BLOCKED = 13  # cycles whose cut was refused because a rigid object is in the way
D_DRILL_TIME = 14  # s with the drill on
D_TOOTH_CONTACT_TIME = 15  # s with the burr on the tooth
D_REMOVED_CYCLE = 16  # voxels removed this cycle
D_FORCE_STEP_MAX = 17  # N, largest change of the output force between cycles while cutting
D_F_PREV = 18  # 3: output force of the previous cycle
D_CUTTING_PREV = 21
D_FORBIDDEN_TOUCH = 22  # 1 when the burr on the tooth also touches a forbidden rigid object
DRILL_STATE_SIZE = 23


@njit(**JIT_OPTIONS)
def drill_step(
    x, rot, v, dt, state, out, wrench, contact_points, contact_depths, contact_objects, dstate,
    dprm, tissue, labels, vrad, slot, count, items, vmeta, rigid_vmeta, ev_lin, ev_lab, ev_head,
    removed, dirty, stack, forbidden, prm, geo, reach,
):  # fmt: skip
    """Cut and re-render the burr after :func:`_render_kernels.begin_cycle` returned RENDERED.

    ``rigid_vmeta`` is ``vmeta`` with the volume switched off (queries of the rigid objects
    only). Returns the number of voxels removed.
    """
    dstate[D_TIME] += dt
    dstate[D_CUTTING] = 0.0
    dstate[D_FEED] = 0.0
    dstate[D_REMOVED_CYCLE] = 0.0
    dstate[D_FORBIDDEN_TOUCH] = 0.0
    if dprm[DP_ON] != 0.0:
        dstate[D_DRILL_TIME] += dt
    obj = int(out[6])
    base = int(vmeta[VM_OBJ_BASE])
    if state[rk.S_BURR] == 0.0 or obj < base:
        dstate[D_VOXEL_CONTACT] = 0.0
        dstate[D_TISSUE] = 0.0
        return 0
    lab = obj - base + 1
    dstate[D_TISSUE] = lab
    dstate[D_TOOTH_CONTACT_TIME] += dt
    k_t = tissue[lab, T_STIFFNESS]
    k = dstate[D_K_EFF]
    if dstate[D_VOXEL_CONTACT] == 0.0 or k <= 0.0:
        k = k_t  # a new contact starts from zero force: no jump to smooth
    else:
        step = dprm[DP_K_RATE] * dt * max(k, k_t)
        k = min(max(k_t, k - step), k + step)
    dstate[D_K_EFF] = k
    dstate[D_VOXEL_CONTACT] = 1.0
    r = prm[rk.P_BURR_RADIUS]
    tol = prm[rk.P_TOLERANCE]
    px, py, pz = state[rk.S_PROXY], state[rk.S_PROXY + 1], state[rk.S_PROXY + 2]
    ex, ey, ez = x[0] - px, x[1] - py, x[2] - pz
    depth = math.sqrt(ex * ex + ey * ey + ez * ez)
    n_removed = 0
    geo_rigid = (geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6], geo[7], geo[8],
                 geo[9], geo[10], geo[11], geo[12], geo[13], geo[14], geo[15], geo[16],
                 geo[17], geo[18], rigid_vmeta)  # fmt: skip
    # the burr rests on the tooth and maybe on a rigid object too (the nearest feature is only
    # one of them): the score counts a forbidden object touched either way
    d_rigid, _, _, _, o_rigid, _, _ = nearest_in(px, py, pz, geo_rigid, reach)
    if o_rigid >= 0 and d_rigid - r <= TOUCH and forbidden[o_rigid] != 0:
        dstate[D_FORBIDDEN_TOUCH] = 1.0
    excess = k * depth - tissue[lab, T_THRESHOLD]
    if dprm[DP_ON] != 0.0 and excess > 0.0 and depth > 1e-9:
        q = dprm[DP_WEAR] * excess * dprm[DP_OMEGA] * r / tissue[lab, T_HARDNESS]  # m^3/s
        feed = min(q / (math.pi * r * r), dprm[DP_MAX_FEED])
        s = min(feed * dt, depth)
        cx, cy, cz = px + s * ex / depth, py + s * ey / depth, pz + s * ez / depth
        if nearest_in(cx, cy, cz, geo_rigid, reach)[0] < r - tol:
            dstate[D_BLOCKED] += 1.0  # the jaw/gingiva is in the way: it is not removable
        elif s > 0.0:
            before = removed[3]
            n_removed = cut_sphere(
                cx, cy, cz, r, labels, vrad, slot, count, items, vmeta, ev_lin, ev_lab, ev_head,
                removed, dirty, stack,
            )  # fmt: skip
            if removed[3] > before and dstate[D_EXPOSED] == 0.0:
                dstate[D_EXPOSED] = 1.0
                dstate[D_EXPOSURE_TIME] = dstate[D_TIME]
            px, py, pz = cx, cy, cz
            state[rk.S_PROXY], state[rk.S_PROXY + 1], state[rk.S_PROXY + 2] = px, py, pz
            out[0], out[1], out[2] = px, py, pz
            dstate[D_CUTTING] = 1.0
            dstate[D_FEED] = s / dt if dt > 0.0 else 0.0
            dstate[D_CUT_TIME] += dt
            dstate[D_REMOVED_CYCLE] = n_removed
    # the burr's force from the (advanced) proxy, with the tissue's stiffness and damping
    nx, ny, nz = out[3], out[4], out[5]
    ex, ey, ez = px - x[0], py - x[1], pz - x[2]
    depth = math.sqrt(ex * ex + ey * ey + ez * ez)
    b = tissue[lab, T_DAMPING]
    vn = v[0] * nx + v[1] * ny + v[2] * nz
    fx, fy, fz = k * ex - b * vn * nx, k * ey - b * vn * ny, k * ez - b * vn * nz
    amp = dprm[DP_VIB_AMPLITUDE]
    if amp > 0.0 and dstate[D_CUTTING] != 0.0:
        # spindle vibration along the contact normal, in the hand's vibrotactile band
        a = amp * math.sin(2.0 * math.pi * dprm[DP_VIB_FREQUENCY] * dstate[D_TIME])
        fx, fy, fz = fx + a * nx, fy + a * ny, fz + a * nz
    fn = fx * nx + fy * ny + fz * nz
    if fn < 0.0:  # unilateral: never pull the tool into the tooth
        fx, fy, fz = fx - fn * nx, fy - fn * ny, fz - fn * nz
    wrench[0], wrench[1], wrench[2] = fx, fy, fz
    contact_points[0, 0], contact_points[0, 1], contact_points[0, 2] = (
        px - r * nx, py - r * ny, pz - r * nz
    )  # fmt: skip
    contact_depths[0] = depth
    contact_objects[0] = obj
    state[rk.S_PENETRATION] = depth
    m = prm[rk.P_SHAFT_MID]
    out[rk.O_SHAFT_CENTRE] = px + m * rot[0, 2]
    out[rk.O_SHAFT_CENTRE + 1] = py + m * rot[1, 2]
    out[rk.O_SHAFT_CENTRE + 2] = pz + m * rot[2, 2]
    return n_removed


@njit(**JIT_OPTIONS)
def score_cycle(wrench, state, contact_objects, forbidden, dstate):
    """Session counters after the cycle's final wrench: peak force, forbidden contacts, the
    largest force step between cycles while cutting."""
    fx, fy, fz = wrench[0], wrench[1], wrench[2]
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    if f > dstate[D_PEAK_FORCE]:
        dstate[D_PEAK_FORCE] = f
    if dstate[D_CUTTING] != 0.0 and dstate[D_CUTTING_PREV] != 0.0:
        gx = fx - dstate[D_F_PREV]
        gy = fy - dstate[D_F_PREV + 1]
        gz = fz - dstate[D_F_PREV + 2]
        g = math.sqrt(gx * gx + gy * gy + gz * gz)
        if g > dstate[D_FORCE_STEP_MAX]:
            dstate[D_FORCE_STEP_MAX] = g
    dstate[D_F_PREV], dstate[D_F_PREV + 1], dstate[D_F_PREV + 2] = fx, fy, fz
    dstate[D_CUTTING_PREV] = dstate[D_CUTTING]
    hit = dstate[D_FORBIDDEN_TOUCH] != 0.0
    for i in range(int(state[rk.S_N_CONTACTS])):
        o = contact_objects[i]
        if 0 <= o < forbidden.shape[0] and forbidden[o] != 0:
            hit = True
    if hit:
        dstate[D_FORBIDDEN_CYCLES] += 1.0
        if dstate[D_FORBIDDEN_NOW] == 0.0:
            dstate[D_FORBIDDEN_EPISODES] += 1.0
    dstate[D_FORBIDDEN_NOW] = 1.0 if hit else 0.0
