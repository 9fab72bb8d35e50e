"""Compiled inner loops of the kinematics and dynamics (numba, cached on disk).

The controller and the simulator call these 1-10 thousand times a second; numpy's per-call
overhead on 6x3 arrays costs more than the arithmetic, so the six-leg loops are written out and
compiled. Nothing here validates its input: :mod:`haptic_model.kinematics` and
:mod:`haptic_model.dynamics` do, and translate status codes into exceptions.

Notation (per leg i): ``r`` = platform point rotated into the base frame, ``P = t + r`` the
universal joint, ``s = b + q e_z`` the slider's spherical joint, ``a = P - s`` the link vector.
"""

import math

import numba
import numpy as np

from haptic_common.jit import JIT_OPTIONS as _JIT

POSE_OK = 0
POSE_NOT_FINITE = 1
POSE_BAD_LAST_ROW = 2
POSE_NOT_ORTHONORMAL = 3
POSE_NOT_RIGHT_HANDED = 4
ORTHONORMAL_TOLERANCE = 1e-6


@numba.njit(**_JIT)
def pose_status(pose):
    for i in range(4):
        for j in range(4):
            if not math.isfinite(pose[i, j]):
                return POSE_NOT_FINITE
    if (
        abs(pose[3, 0]) > 1e-12
        or abs(pose[3, 1]) > 1e-12
        or abs(pose[3, 2]) > 1e-12
        or abs(pose[3, 3] - 1.0) > 1e-12
    ):
        return POSE_BAD_LAST_ROW
    for i in range(3):
        for j in range(3):
            dot = pose[0, i] * pose[0, j] + pose[1, i] * pose[1, j] + pose[2, i] * pose[2, j]
            if abs(dot - (1.0 if i == j else 0.0)) > ORTHONORMAL_TOLERANCE:
                return POSE_NOT_ORTHONORMAL
    det = (
        pose[0, 0] * (pose[1, 1] * pose[2, 2] - pose[1, 2] * pose[2, 1])
        - pose[0, 1] * (pose[1, 0] * pose[2, 2] - pose[1, 2] * pose[2, 0])
        + pose[0, 2] * (pose[1, 0] * pose[2, 1] - pose[1, 1] * pose[2, 0])
    )
    if det < 0.0:
        return POSE_NOT_RIGHT_HANDED
    return POSE_OK


@numba.njit(**_JIT)
def legs_and_links(pose, base, platform, link_length, q, a, r):
    """Closed-form IK. Fills q (6,), a (6,3), r (6,3); returns -1 or the first unreachable leg.

    The slider sits below the platform joint (the mechanism's assembly mode), hence the minus
    sign in front of the square root.
    """
    bad = -1
    for i in range(6):
        for k in range(3):
            r[i, k] = (
                pose[k, 0] * platform[i, 0]
                + pose[k, 1] * platform[i, 1]
                + pose[k, 2] * platform[i, 2]
            )
        px = pose[0, 3] + r[i, 0]
        py = pose[1, 3] + r[i, 1]
        pz = pose[2, 3] + r[i, 2]
        dx = px - base[i, 0]
        dy = py - base[i, 1]
        h2 = link_length * link_length - dx * dx - dy * dy
        if h2 <= 0.0:
            if bad < 0:
                bad = i
            h2 = 0.0
        h = math.sqrt(h2)
        q[i] = pz - base[i, 2] - h
        a[i, 0] = dx
        a[i, 1] = dy
        a[i, 2] = h
    return bad


@numba.njit(**_JIT)
def jacobian_from_links(a, r, jac):
    """Row i = [a, r x a] / a_z, so that q_dot = J @ [v, w] (a . (P_dot - q_dot e_z) = 0)."""
    for i in range(6):
        inv = 1.0 / a[i, 2]
        jac[i, 0] = a[i, 0] * inv
        jac[i, 1] = a[i, 1] * inv
        jac[i, 2] = a[i, 2] * inv
        jac[i, 3] = (r[i, 1] * a[i, 2] - r[i, 2] * a[i, 1]) * inv
        jac[i, 4] = (r[i, 2] * a[i, 0] - r[i, 0] * a[i, 2]) * inv
        jac[i, 5] = (r[i, 0] * a[i, 1] - r[i, 1] * a[i, 0]) * inv


@numba.njit(**_JIT)
def solve6(matrix, rhs, out, work):
    """Solve matrix @ out = rhs (6x6) by Gaussian elimination with partial pivoting.

    ``work`` is a (6, 7) scratch array. Returns False when a pivot vanishes.
    """
    n = 6
    for i in range(n):
        for j in range(n):
            work[i, j] = matrix[i, j]
        work[i, n] = rhs[i]
    for col in range(n):
        pivot = col
        best = abs(work[col, col])
        for row in range(col + 1, n):
            value = abs(work[row, col])
            if value > best:
                best = value
                pivot = row
        if best < 1e-300:
            return False
        if pivot != col:
            for j in range(n + 1):
                tmp = work[col, j]
                work[col, j] = work[pivot, j]
                work[pivot, j] = tmp
        inv = 1.0 / work[col, col]
        for row in range(col + 1, n):
            factor = work[row, col] * inv
            if factor != 0.0:
                for j in range(col, n + 1):
                    work[row, j] -= factor * work[col, j]
    for i in range(n - 1, -1, -1):
        acc = work[i, n]
        for j in range(i + 1, n):
            acc -= work[i, j] * out[j]
        out[i] = acc / work[i, i]
    return True


@numba.njit(**_JIT)
def solve6_transposed(matrix, rhs, out, work):
    """Solve matrix.T @ out = rhs: forces from a wrench, tau = J^-T F."""
    transposed = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            transposed[i, j] = matrix[j, i]
    return solve6(transposed, rhs, out, work)


@numba.njit(**_JIT)
def rotate_by_vector(pose, wx, wy, wz):
    """pose[:3,:3] <- exp([w]x) @ pose[:3,:3] (Rodrigues), the platform update of Newton."""
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if angle < 1e-300:
        return
    kx = wx / angle
    ky = wy / angle
    kz = wz / angle
    c = math.cos(angle)
    s = math.sin(angle)
    v = 1.0 - c
    r00 = c + kx * kx * v
    r01 = kx * ky * v - kz * s
    r02 = kx * kz * v + ky * s
    r10 = ky * kx * v + kz * s
    r11 = c + ky * ky * v
    r12 = ky * kz * v - kx * s
    r20 = kz * kx * v - ky * s
    r21 = kz * ky * v + kx * s
    r22 = c + kz * kz * v
    for j in range(3):
        x = pose[0, j]
        y = pose[1, j]
        z = pose[2, j]
        pose[0, j] = r00 * x + r01 * y + r02 * z
        pose[1, j] = r10 * x + r11 * y + r12 * z
        pose[2, j] = r20 * x + r21 * y + r22 * z


@numba.njit(**_JIT)
def forward_kinematics(legs, guess, base, platform, link_length, tolerance, max_iterations, pose):
    """Newton-Raphson on the six leg equations, starting from ``guess``; result in ``pose``.

    Step: J dX = legs - q(X), then t += dv, R <- exp(dw) R. Returns (iterations, residual [m],
    status) with status 0 converged, 1 a leg unreachable at an iterate, 2 singular Jacobian,
    3 not converged.
    """
    q = np.empty(6)
    a = np.empty((6, 3))
    r = np.empty((6, 3))
    jac = np.empty((6, 6))
    err = np.empty(6)
    step = np.empty(6)
    work = np.empty((6, 7))
    saved = np.empty((4, 4))
    for i in range(4):
        for j in range(4):
            pose[i, j] = guess[i, j]
    residual = math.inf
    for iteration in range(max_iterations + 1):
        bad = legs_and_links(pose, base, platform, link_length, q, a, r)
        if bad >= 0:
            return iteration, residual, 1
        residual = 0.0
        for i in range(6):
            err[i] = legs[i] - q[i]
            if abs(err[i]) > residual:
                residual = abs(err[i])
        if residual <= tolerance:
            return iteration, residual, 0
        if iteration == max_iterations:
            break
        jacobian_from_links(a, r, jac)
        if not solve6(jac, err, step, work):
            return iteration, residual, 2
        # Backtracking: far from the solution (a cold start) a full Newton step can leave the
        # reachable set; halve it until the iterate is reachable again.
        for i in range(4):
            for j in range(4):
                saved[i, j] = pose[i, j]
        scale = 1.0
        for _ in range(12):
            pose[0, 3] += scale * step[0]
            pose[1, 3] += scale * step[1]
            pose[2, 3] += scale * step[2]
            rotate_by_vector(pose, scale * step[3], scale * step[4], scale * step[5])
            if legs_and_links(pose, base, platform, link_length, q, a, r) < 0:
                break
            for i in range(4):
                for j in range(4):
                    pose[i, j] = saved[i, j]
            scale *= 0.5
    return max_iterations, residual, 3


@numba.njit(**_JIT)
def _rotate(pose, x, y, z):
    return (
        pose[0, 0] * x + pose[0, 1] * y + pose[0, 2] * z,
        pose[1, 0] * x + pose[1, 1] * y + pose[1, 2] * z,
        pose[2, 0] * x + pose[2, 1] * y + pose[2, 2] * z,
    )


@numba.njit(**_JIT)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@numba.njit(**_JIT)
def cartesian_force_full(
    pose,
    twist,
    twist_dot,
    gravity,
    base,
    platform,
    link_length,
    platform_mass,
    platform_inertia,
    platform_com,
    slider_mass,
    reflected_inertia,
    link_mass,
    link_com_distance,
    link_inertia,
    out,
):
    """Generalised Cartesian force F (6,) of eq. (12b): F = M(X) X_dd + V(X, X_d) + G(X).

    Derived by virtual power (Jourdain), which for these quasi-velocities is the Lagrange
    equation of the paper: F . dX = sum over bodies of (inertial - gravity force) . (partial
    velocity of the body) dX. Bodies: the platform (rigid, CoM offset allowed), six sliders
    (point masses ``slider_mass`` along z), six motor rotors (their inertia reflected to the leg,
    ``reflected_inertia`` = J / r^2 [kg]: inertia along the leg, no weight -- the motors sit on
    the base), six links (point mass at the CoM plus a slender rod's transverse inertia, angular
    velocity perpendicular to the link as the universal joint imposes).
    ``gravity`` is g [m/s^2] along -z (0 turns it off). Returns -1 or an unreachable leg.
    """
    q = np.empty(6)
    a = np.empty((6, 3))
    r = np.empty((6, 3))
    jac = np.empty((6, 6))
    bad = legs_and_links(pose, base, platform, link_length, q, a, r)
    jacobian_from_links(a, r, jac)
    vx, vy, vz, wx, wy, wz = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    ax0, ay0, az0 = twist_dot[0], twist_dot[1], twist_dot[2]
    dwx, dwy, dwz = twist_dot[3], twist_dot[4], twist_dot[5]
    for k in range(6):
        out[k] = 0.0

    # Platform: CoM c = t + R c_local; F_lin += f, F_ang += rc x f + tau (about the CoM).
    rcx, rcy, rcz = _rotate(pose, platform_com[0], platform_com[1], platform_com[2])
    ex, ey, ez = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
    fx, fy, fz = _cross(wx, wy, wz, rcx, rcy, rcz)
    gx, gy, gz = _cross(wx, wy, wz, fx, fy, fz)
    fx = platform_mass * (ax0 + ex + gx)
    fy = platform_mass * (ay0 + ey + gy)
    fz = platform_mass * (az0 + ez + gz + gravity)
    # World inertia I_w = R I R^T, torque = I_w dw + w x I_w w.
    iw = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                for n in range(3):
                    acc += pose[i, m] * platform_inertia[m, n] * pose[j, n]
            iw[i, j] = acc
    hx = iw[0, 0] * wx + iw[0, 1] * wy + iw[0, 2] * wz
    hy = iw[1, 0] * wx + iw[1, 1] * wy + iw[1, 2] * wz
    hz = iw[2, 0] * wx + iw[2, 1] * wy + iw[2, 2] * wz
    gyx, gyy, gyz = _cross(wx, wy, wz, hx, hy, hz)
    tx = iw[0, 0] * dwx + iw[0, 1] * dwy + iw[0, 2] * dwz + gyx
    ty = iw[1, 0] * dwx + iw[1, 1] * dwy + iw[1, 2] * dwz + gyy
    tz = iw[2, 0] * dwx + iw[2, 1] * dwy + iw[2, 2] * dwz + gyz
    mx, my, mz = _cross(rcx, rcy, rcz, fx, fy, fz)
    out[0] += fx
    out[1] += fy
    out[2] += fz
    out[3] += mx + tx
    out[4] += my + ty
    out[5] += mz + tz

    lam = link_com_distance / link_length
    inv_l2 = 1.0 / (link_length * link_length)
    for i in range(6):
        rx, ry, rz = r[i, 0], r[i, 1], r[i, 2]
        lx, ly, lz = a[i, 0], a[i, 1], a[i, 2]
        # Platform joint velocity and acceleration.
        cx, cy, cz = _cross(wx, wy, wz, rx, ry, rz)
        pdx, pdy, pdz = vx + cx, vy + cy, vz + cz
        ex, ey, ez = _cross(dwx, dwy, dwz, rx, ry, rz)
        gx, gy, gz = _cross(wx, wy, wz, cx, cy, cz)
        pddx, pddy, pddz = ax0 + ex + gx, ay0 + ey + gy, az0 + ez + gz
        # Leg rate and acceleration from a . (P_dot - q_dot e_z) = 0 and its derivative.
        qd = 0.0
        for k in range(6):
            qd += jac[i, k] * twist[k]
        adx, ady, adz = pdx, pdy, pdz - qd
        qdd = (lx * pddx + ly * pddy + lz * pddz + adx * adx + ady * ady + adz * adz) / lz
        addx, addy, addz = pddx, pddy, pddz - qdd

        # Slider and rotor: (m_s + J/r^2) q_dd + m_s g along z, partial velocity = J row.
        fs = (slider_mass + reflected_inertia) * qdd + slider_mass * gravity
        # Link CoM c = P - lam a: acceleration (1 - lam) P_dd + lam q_dd e_z.
        fcx = link_mass * ((1.0 - lam) * pddx)
        fcy = link_mass * ((1.0 - lam) * pddy)
        fcz = link_mass * ((1.0 - lam) * pddz + lam * qdd + gravity)
        # Link rotation: alpha = a x a_dd / L^2, torque I_t alpha; its power tau . (a x a_d)/L^2
        # = a_d . u with u = (tau x a) / L^2, and a_d = P_dot - (J row . twist) e_z.
        alx, aly, alz = _cross(lx, ly, lz, addx, addy, addz)
        scale = link_inertia * inv_l2
        tlx, tly, tlz = scale * alx, scale * aly, scale * alz
        ux, uy, uz = _cross(tlx, tly, tlz, lx, ly, lz)
        ux *= inv_l2
        uy *= inv_l2
        uz *= inv_l2

        # Terms whose partial velocity is P_dot = v - r x w: F_lin += f, F_ang += r x f.
        px = (1.0 - lam) * fcx + ux
        py = (1.0 - lam) * fcy + uy
        pz = (1.0 - lam) * fcz + uz
        mx, my, mz = _cross(rx, ry, rz, px, py, pz)
        # Terms whose partial velocity is q_dot e_z: F += J row * scalar.
        along = fs + lam * fcz - uz
        out[0] += px + jac[i, 0] * along
        out[1] += py + jac[i, 1] * along
        out[2] += pz + jac[i, 2] * along
        out[3] += mx + jac[i, 3] * along
        out[4] += my + jac[i, 4] * along
        out[5] += mz + jac[i, 5] * along
    return bad


@numba.njit(**_JIT)
def cartesian_force_simplified(
    pose,
    twist_dot,
    gravity,
    base,
    platform,
    link_length,
    platform_mass,
    platform_inertia,
    platform_com,
    slider_mass,
    reflected_inertia,
    link_mass,
    fraction,
    out,
):
    """Eq. (15) without ff: F = M_s(X) X_dd + G_s(X); no velocity-product terms at all.

    Each link is split into two point masses: ``fraction`` of it rides on the slider, the rest
    on the platform joint. Inertia and gravity use the same split; the reflected rotor inertia
    is in the slider's inertia only, not in its weight. The result is linear in ``twist_dot``
    and in ``gravity`` separately, so a caller can weight M_s X_dd and G_s independently by
    scaling the two inputs.
    """
    q = np.empty(6)
    a = np.empty((6, 3))
    r = np.empty((6, 3))
    jac = np.empty((6, 6))
    bad = legs_and_links(pose, base, platform, link_length, q, a, r)
    jacobian_from_links(a, r, jac)
    ax0, ay0, az0 = twist_dot[0], twist_dot[1], twist_dot[2]
    dwx, dwy, dwz = twist_dot[3], twist_dot[4], twist_dot[5]
    rcx, rcy, rcz = _rotate(pose, platform_com[0], platform_com[1], platform_com[2])
    ex, ey, ez = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
    fx = platform_mass * (ax0 + ex)
    fy = platform_mass * (ay0 + ey)
    fz = platform_mass * (az0 + ez + gravity)
    mx, my, mz = _cross(rcx, rcy, rcz, fx, fy, fz)
    out[0] = fx
    out[1] = fy
    out[2] = fz
    for i in range(3):
        acc = 0.0
        for m in range(3):
            for n in range(3):
                for j in range(3):
                    acc += pose[i, m] * platform_inertia[m, n] * pose[j, n] * twist_dot[3 + j]
        out[3 + i] = acc
    out[3] += mx
    out[4] += my
    out[5] += mz
    leg_weight_mass = slider_mass + fraction * link_mass
    leg_inertial_mass = leg_weight_mass + reflected_inertia
    joint_mass = (1.0 - fraction) * link_mass
    for i in range(6):
        rx, ry, rz = r[i, 0], r[i, 1], r[i, 2]
        ex, ey, ez = _cross(dwx, dwy, dwz, rx, ry, rz)
        fx = joint_mass * (ax0 + ex)
        fy = joint_mass * (ay0 + ey)
        fz = joint_mass * (az0 + ez + gravity)
        mx, my, mz = _cross(rx, ry, rz, fx, fy, fz)
        qdd = 0.0
        for k in range(6):
            qdd += jac[i, k] * twist_dot[k]
        fs = leg_inertial_mass * qdd + leg_weight_mass * gravity
        out[0] += fx + jac[i, 0] * fs
        out[1] += fy + jac[i, 1] * fs
        out[2] += fz + jac[i, 2] * fs
        out[3] += mx + jac[i, 3] * fs
        out[4] += my + jac[i, 4] * fs
        out[5] += mz + jac[i, 5] * fs
    return bad
