"""Numba kernels of one rendering cycle, around the FCL shaft query the renderer makes in Python.

:func:`begin_cycle` checks the input, moves the proxy (``_geometry_kernels.solve_proxy``),
computes the burr's spring-damper force and finds the scene objects whose bounds the shaft
overlaps; :func:`finish_cycle` adds the shaft's wrench, runs the passivity observer/controller
and the limits, and stores the state for the next cycle. Two calls instead of a hundred Python
statements on numpy scalars, whose overhead was most of a cycle (benchmarks/
bench_virtual_env.py measures the cycle).
"""

from __future__ import annotations

import math

from numba import njit

from haptic_common.jit import JIT_OPTIONS

from ._geometry_kernels import solve_proxy

# state vector (float64) held by the Renderer between cycles
S_PROXY = 0  # 3: proxy (burr centre) position, m
S_X_PREV = 3  # 3: TCP of the previous cycle, m
S_F_PREV = 6  # 3: force output of the previous cycle, N
S_ENERGY = 9  # J absorbed by the environment during the current contact
S_INITIALISED = 10  # 1 once the proxy follows the TCP
S_UNOBSERVED = 11  # 1 while the device does not apply the output as rendered
# (the driver not engaged: renderer.Renderer.set_output_applied)
S_HAVE_PREV = 12  # 1 when S_X_PREV / S_F_PREV hold the previous cycle
S_BURR = 13  # 1 when the burr touched last cycle (warm-starts the solver's step)
S_PASSIVITY_DAMPING = 14  # N s/m applied this cycle
S_IN_CONTACT = 15
S_PENETRATION = 16  # m, deepest contact this cycle
S_N_CONTACTS = 17
S_ENGAGING = 18  # 1 while the force is ramped in (renderer.py: safe start)
S_T_PREV = 19  # 3: torque output of the previous cycle, N m
S_ENGAGE_CAP = 22  # 2: force (N) and torque (N m) limits of the ramp, growing at the rate
S_GHOST = 24  # 6: what is left of a handed-over output (force, torque), fading at the rate
S_SPRING_ENERGY = 30  # J, 1/2 k depth^2 of the burr's spring this cycle
STATE_SIZE = 31

# parameters (float64)
P_BURR_RADIUS = 0
P_S_MAX = 1  # m, longest proxy step
P_TOLERANCE = 2
P_MAX_ITERATIONS = 3
P_SHAFT_MID = 4  # m, shaft centre above the burr centre along tool z
P_SHAFT_HALF = 5  # m, half the shaft length
P_SHAFT_RADIUS = 6
P_PASSIVITY = 7  # 1 = passivity controller on
P_MAX_PASSIVITY_DAMPING = 8
P_MAX_FORCE = 9
P_MAX_TORQUE = 10
P_ENGAGE_RATE = 11  # N/s, largest change of the output force while engaging
P_ENGAGE_TORQUE_RATE = 12  # N m/s, the same for the torque
PARAMS_SIZE = 13
ENGAGE_MAX_DT_S = 0.005
"""s: the largest time one output of the engage ramp (and of a hand-over's fade) advances by."""

# solver output (float64): geometry.solve_proxy's 10 values, then the shaft centre
O_SHAFT_CENTRE = 10
OUT_SIZE = 13

# shaft bounds of the scene objects (float64 rows): kind, then a half-space's normal and
# offset or a bounded object's axis-aligned box lo, hi
SHAFT_HALFSPACE = 0.0
SHAFT_BOUNDED = 1.0

REJECTED, WAITING_FREE, RENDERED = 0, 1, 2

# begin_cycle takes the scene arrays one by one because Python calls it: numba's dispatcher
# types array arguments on its fast path, a tuple of arrays on its slower generic one. Between
# kernels they travel as one tuple (geometry.nearest_in).


@njit(**JIT_OPTIONS)
def begin_cycle(
    x,
    rot,
    v,
    dt,
    state,
    features,
    out,
    contact_points,
    contact_normals,
    contact_depths,
    contact_objects,
    wrench,
    shaft_hits,
    object_bounds,
    stiffness,
    damping,
    prm,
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
    """Proxy and burr force for the TCP ``x`` (3,), ``rot`` (3, 3), velocity ``v`` (3,).

    Returns REJECTED (a non-finite input; nothing changed), WAITING_FREE (no proxy yet: the
    renderer places it first, see ``Renderer._acquire``; zero wrench) or RENDERED; then
    ``wrench[:3]`` holds the burr force,
    ``out[O_SHAFT_CENTRE:]`` the shaft centre and ``shaft_hits[i]`` is 1 for every object
    whose bounds the shaft overlaps (to be checked with FCL). Returns the number of hits + 2
    when RENDERED, so ``>= RENDERED``.
    """
    geo = (hs, spheres, boxes, tris, fnorm, blo, bhi, bchild, bstart, bcount, border, obj_hs,
           obj_sp, obj_bx, obj_tri, vlabels, vrad, vcount, vitems, vmeta)  # fmt: skip
    for i in range(3):
        if not (math.isfinite(x[i]) and math.isfinite(v[i])):
            return REJECTED
        for j in range(3):
            if not math.isfinite(rot[i, j]):
                return REJECTED
    if not math.isfinite(dt):
        return REJECTED
    for i in range(6):
        wrench[i] = 0.0
    state[S_N_CONTACTS] = 0.0
    state[S_PENETRATION] = 0.0
    r = prm[P_BURR_RADIUS]
    s_max = prm[P_S_MAX]
    tol = prm[P_TOLERANCE]
    xx, xy, xz = x[0], x[1], x[2]
    if state[S_INITIALISED] == 0.0:
        state[S_IN_CONTACT] = 0.0
        return WAITING_FREE
    step0 = s_max
    if state[S_BURR] != 0.0 and state[S_HAVE_PREV] != 0.0:
        ex = xx - state[S_X_PREV]
        ey = xy - state[S_X_PREV + 1]
        ez = xz - state[S_X_PREV + 2]
        step0 = min(step0, max(2.0 * math.sqrt(ex * ex + ey * ey + ez * ez), 1e-6))
    solve_proxy(
        state[S_PROXY : S_PROXY + 3],
        x,
        r,
        s_max,
        step0,
        tol,
        int(prm[P_MAX_ITERATIONS]),
        out,
        features,
        geo,
        reach,
    )
    px, py, pz = out[0], out[1], out[2]
    state[S_PROXY], state[S_PROXY + 1], state[S_PROXY + 2] = px, py, pz
    obj = int(out[6])
    ex, ey, ez = px - xx, py - xy, pz - xz
    depth = math.sqrt(ex * ex + ey * ey + ez * ez)
    # in contact: the proxy touches, or rests on the planes of touched features (which may
    # hold it a fraction of a micrometre off a convex edge after a large catch-up move)
    burr = obj >= 0 and (out[7] <= 2.0 * tol or out[9] > 0) and depth > 1e-9
    state[S_BURR] = 1.0 if burr else 0.0
    state[S_SPRING_ENERGY] = 0.0
    if burr:
        # spring-damper between proxy and TCP, damping along the proxy's contact normal
        nx, ny, nz = out[3], out[4], out[5]
        k = stiffness[obj]
        b = damping[obj]
        vn = v[0] * nx + v[1] * ny + v[2] * nz
        fx, fy, fz = k * ex - b * vn * nx, k * ey - b * vn * ny, k * ez - b * vn * nz
        fn = fx * nx + fy * ny + fz * nz
        if fn < 0.0:  # unilateral: damping must not pull the tool into the surface
            fx, fy, fz = fx - fn * nx, fy - fn * ny, fz - fn * nz
        wrench[0], wrench[1], wrench[2] = fx, fy, fz
        contact_points[0, 0] = px - r * nx
        contact_points[0, 1] = py - r * ny
        contact_points[0, 2] = pz - r * nz
        contact_normals[0, 0], contact_normals[0, 1], contact_normals[0, 2] = nx, ny, nz
        contact_depths[0] = depth
        contact_objects[0] = obj
        state[S_N_CONTACTS] = 1.0
        state[S_PENETRATION] = depth
        state[S_SPRING_ENERGY] = 0.5 * k * depth * depth
    # shaft: centre on the proxy along tool z, bounds of the segment +- radius
    ax, ay, az = rot[0, 2], rot[1, 2], rot[2, 2]
    m = prm[P_SHAFT_MID]
    h = prm[P_SHAFT_HALF]
    rs = prm[P_SHAFT_RADIUS]
    cx, cy, cz = px + m * ax, py + m * ay, pz + m * az
    out[O_SHAFT_CENTRE], out[O_SHAFT_CENTRE + 1], out[O_SHAFT_CENTRE + 2] = cx, cy, cz
    hx, hy, hz = abs(h * ax) + rs, abs(h * ay) + rs, abs(h * az) + rs
    hits = 0
    for i in range(object_bounds.shape[0]):
        o = object_bounds[i]
        hit = False
        if o[0] == SHAFT_HALFSPACE:  # both segment ends above the plane by > radius?
            dc = o[1] * cx + o[2] * cy + o[3] * cz - o[4]
            hit = dc - h * abs(o[1] * ax + o[2] * ay + o[3] * az) <= rs
        else:
            hit = not (
                cx - hx > o[4]
                or cy - hy > o[5]
                or cz - hz > o[6]
                or cx + hx < o[1]
                or cy + hy < o[2]
                or cz + hz < o[3]
            )
        shaft_hits[i] = 1 if hit else 0
        if hit:
            hits += 1
    return RENDERED + hits


@njit(**JIT_OPTIONS)
def finish_cycle(
    x,
    v,
    dt,
    sfx,
    sfy,
    sfz,
    stx,
    sty,
    stz,
    shaft_contacts,
    shaft_depth,
    state,
    wrench,
    contact_normals,
    prm,
):
    """Add the shaft's wrench (force ``sf*``, torque ``st*`` about the TCP) to the burr force in
    ``wrench``, apply the passivity controller and the limits, and keep the state."""
    fx, fy, fz = wrench[0] + sfx, wrench[1] + sfy, wrench[2] + sfz
    tx, ty, tz = stx, sty, stz
    xx, xy, xz = x[0], x[1], x[2]
    vx, vy, vz = v[0], v[1], v[2]
    nc = state[S_N_CONTACTS] + shaft_contacts
    state[S_N_CONTACTS] = nc
    if shaft_depth > state[S_PENETRATION]:
        state[S_PENETRATION] = shaft_depth
    state[S_IN_CONTACT] = 1.0 if nc > 0 else 0.0
    # passivity observer / controller on the linear port. The force is held (ZOH) over a
    # cycle, so the energy the environment gave the device in the last cycle is exactly
    # f_prev . (x - x_prev); the observer sums what the environment absorbed during a
    # contact, and a negative sum is dissipated by damping in this cycle.
    if state[S_HAVE_PREV] != 0.0:
        state[S_ENERGY] -= (
            state[S_F_PREV] * (xx - state[S_X_PREV])
            + state[S_F_PREV + 1] * (xy - state[S_X_PREV + 1])
            + state[S_F_PREV + 2] * (xz - state[S_X_PREV + 2])
        )
    state[S_PASSIVITY_DAMPING] = 0.0
    if ((state[S_ENGAGING] != 0.0 or state[S_UNOBSERVED] != 0.0)
            and state[S_ENERGY] < state[S_SPRING_ENERGY]):
        # engaging (safe start): the contact was found, not built up under observation, and
        # its force is held below the spring's; unobserved: the device does not apply the
        # output (the driver fades, ramps in or is disengaged), so the force integrated above
        # is not the one applied and the motion was not driven by it. Either way the observer
        # is credited with what the spring holds, so its release as the tool lifts off is not
        # read as generated energy
        state[S_ENERGY] = state[S_SPRING_ENERGY]
    if nc == 0:
        state[S_ENERGY] = 0.0
    elif prm[P_PASSIVITY] != 0.0:
        # predict the energy at the end of this cycle (force held, velocity v) and damp what
        # would go negative: one step ahead of the observer
        predicted = state[S_ENERGY] - (fx * vx + fy * vy + fz * vz) * dt
        v2 = vx * vx + vy * vy + vz * vz
        if predicted < 0.0 and v2 > 1e-12 and dt > 0.0:
            alpha = min(-predicted / (v2 * dt), prm[P_MAX_PASSIVITY_DAMPING])
            fx, fy, fz = fx - alpha * vx, fy - alpha * vy, fz - alpha * vz
            state[S_PASSIVITY_DAMPING] = alpha
            if state[S_BURR] != 0.0:  # stay unilateral: may remove force, never pull in
                nx, ny, nz = contact_normals[0, 0], contact_normals[0, 1], contact_normals[0, 2]
                fn = fx * nx + fy * ny + fz * nz
                if fn < 0.0:
                    fx, fy, fz = fx - fn * nx, fy - fn * ny, fz - fn * nz
    fm = math.sqrt(fx * fx + fy * fy + fz * fz)
    if fm > prm[P_MAX_FORCE]:
        s = prm[P_MAX_FORCE] / fm
        fx, fy, fz = fx * s, fy * s, fz * s
    tm = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tm > prm[P_MAX_TORQUE]:
        s = prm[P_MAX_TORQUE] / tm
        tx, ty, tz = tx * s, ty * s, tz * s
    if not (math.isfinite(fm) and math.isfinite(tm)):
        fx = fy = fz = tx = ty = tz = 0.0
    if state[S_ENGAGING] != 0.0:
        # safe start / hand-over: the rendered wrench is capped by a limit that grows at the
        # engage rate from 0 (it follows any drop at once: lifting off leaves no force behind),
        # plus what a hand-over left of the old output, fading at the same rate. Done once the
        # cap holds the rendered wrench and nothing of the old output is left.
        # the ramp advances per output, by at most ENGAGE_MAX_DT_S: a renderer that stalled
        # (a loaded machine, a start-up) resumes where its output was, not at the cap the
        # stall's wall time would give (a step the hand feels)
        ramp_dt = min(max(dt, 0.0), ENGAGE_MAX_DT_S)
        fcap = state[S_ENGAGE_CAP] + prm[P_ENGAGE_RATE] * ramp_dt
        tcap = state[S_ENGAGE_CAP + 1] + prm[P_ENGAGE_TORQUE_RATE] * ramp_dt
        state[S_ENGAGE_CAP], state[S_ENGAGE_CAP + 1] = fcap, tcap
        done = True
        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
        if fm > fcap:
            done = False
            s = fcap / fm
            fx, fy, fz = fx * s, fy * s, fz * s
        tm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if tm > tcap:
            done = False
            s = tcap / tm
            tx, ty, tz = tx * s, ty * s, tz * s
        gx, gy, gz = state[S_GHOST], state[S_GHOST + 1], state[S_GHOST + 2]
        gm = math.sqrt(gx * gx + gy * gy + gz * gz)
        if gm > 0.0:
            s = max(gm - prm[P_ENGAGE_RATE] * ramp_dt, 0.0) / gm
            gx, gy, gz = gx * s, gy * s, gz * s
            state[S_GHOST], state[S_GHOST + 1], state[S_GHOST + 2] = gx, gy, gz
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            done = done and s == 0.0
        gx, gy, gz = state[S_GHOST + 3], state[S_GHOST + 4], state[S_GHOST + 5]
        gm = math.sqrt(gx * gx + gy * gy + gz * gz)
        if gm > 0.0:
            s = max(gm - prm[P_ENGAGE_TORQUE_RATE] * ramp_dt, 0.0) / gm
            gx, gy, gz = gx * s, gy * s, gz * s
            state[S_GHOST + 3], state[S_GHOST + 4], state[S_GHOST + 5] = gx, gy, gz
            tx, ty, tz = tx + gx, ty + gy, tz + gz
            done = done and s == 0.0
        if done:
            state[S_ENGAGING] = 0.0
    wrench[0], wrench[1], wrench[2], wrench[3], wrench[4], wrench[5] = fx, fy, fz, tx, ty, tz
    state[S_F_PREV], state[S_F_PREV + 1], state[S_F_PREV + 2] = fx, fy, fz
    state[S_T_PREV], state[S_T_PREV + 1], state[S_T_PREV + 2] = tx, ty, tz
    state[S_X_PREV], state[S_X_PREV + 1], state[S_X_PREV + 2] = xx, xy, xz
    state[S_HAVE_PREV] = 1.0
