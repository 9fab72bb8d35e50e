"""Compiled per-substep math of the simulated device (numba): amplifier/motor and hand.

Called ten or more times per 1 ms period between ``mujoco.mj_step`` calls, so everything that
is not MuJoCo is one compiled call per substep working on MuJoCo's own arrays (no copies).
"""

import math

import numba
from numba import types
import numpy as np

from haptic_common.jit import JIT_OPTIONS as _JIT
from haptic_common.rotations import matrix_from_quaternion_into, quaternion_from_matrix_into
from haptic_common.rotations import matrix_from_rotation_vector_into as _rodrigues
from haptic_common.rotations import rotation_vector_from_matrix_into as rotation_log

# Layout of one leg's motor parameter vector (the work vector holds six, leg after leg).
M_FORCE_CONSTANT = 0  # N/A, Kt / r
M_BACK_EMF = 1  # V s/rad
M_RESISTANCE = 2  # ohm
M_INDUCTANCE = 3  # H
M_GAIN = 4  # V/A
M_SUPPLY = 5  # V
M_PULLEY = 6  # m
M_CURRENT_LIMIT = 7  # A, the amplifier's output current limit (device.yaml amplifier.max_current)
MOTOR_PARAMETERS = 8

# Layout of the hand vector: stiffness, damping, rotational stiffness, rotational damping.
HAND_PARAMETERS = 4

# Layout of the intended-state vector of one period (start and end, plus the rotation step).
I_P0, I_V0, I_W0, I_F0, I_G0 = 0, 3, 6, 9, 12
I_P1, I_V1, I_W1, I_F1, I_G1 = 13, 16, 19, 22, 25
I_PHI, I_R0 = 26, 29
INTENT_SIZE = 38


@numba.njit(**_JIT)
def _relax(i0, target, tau, t):
    """Exponential relaxation over t: (end value, integral of i dt)."""
    decay = math.exp(-t / tau)
    end = target + (i0 - target) * decay
    integral = target * t + (i0 - target) * tau * (1.0 - decay)
    return end, integral


@numba.njit(**_JIT)
def amplifier_current(i0, setpoint, omega, p, h):
    """Exact solution of the motor current over h with the motor speed ``omega`` held.

    ``L di/dt = V - R i - Ke omega`` with ``V = clip(gain (i_set - i), -Vs, Vs)``. The
    right-hand side is continuous, piecewise linear and decreasing in i, so i relaxes
    monotonically to its equilibrium through at most three linear pieces (saturated high,
    linear, saturated low); each piece is solved in closed form and the crossing times of the
    saturation boundaries found analytically. Returns (i(h), mean of i over h).
    """
    ke, res, ind = p[M_BACK_EMF], p[M_RESISTANCE], p[M_INDUCTANCE]
    gain, vs = p[M_GAIN], p[M_SUPPLY]
    emf = ke * omega
    low = setpoint - vs / gain  # below: V = +Vs
    high = setpoint + vs / gain  # above: V = -Vs
    if i0 < low:
        region = 1
    elif i0 > high:
        region = -1
    else:
        region = 0
    i = i0
    remaining = h
    integral = 0.0
    for _ in range(4):
        if region == 0:
            tau = ind / (gain + res)
            target = (gain * setpoint - emf) / (gain + res)
            boundary = low if target < low else (high if target > high else target)
        elif region == 1:
            tau = ind / res
            target = (vs - emf) / res
            boundary = low if target > low else target
        else:
            tau = ind / res
            target = (-vs - emf) / res
            boundary = high if target < high else target
        crossing = remaining
        if boundary != target:
            # i(t) = target + (i - target) e^{-t/tau} reaches the boundary at:
            ratio = (i - target) / (boundary - target)
            crossing = tau * math.log(ratio) if ratio > 1.0 else 0.0
        if crossing >= remaining:
            i, part = _relax(i, target, tau, remaining)
            integral += part
            remaining = 0.0
            break
        i, part = _relax(i, target, tau, crossing)
        integral += part
        remaining -= crossing
        i = boundary
        if region == 0:
            region = 1 if boundary == low else -1
        else:
            region = 0
    if remaining > 0.0:  # cannot happen (at most three pieces); keep the state finite
        integral += i * remaining
    return i, integral / h


@numba.njit(**_JIT)
def tcp_state(qpos, qvel, fq, fd, tcp_offset, out):
    """TCP position (3), velocity (3), angular velocity (3), rotation (9) into out (18,)."""
    R = np.empty((3, 3))
    # MuJoCo stores (w, x, y, z)
    matrix_from_quaternion_into(qpos[fq + 4], qpos[fq + 5], qpos[fq + 6], qpos[fq + 3], R)
    wl0, wl1, wl2 = qvel[fd + 3], qvel[fd + 4], qvel[fd + 5]
    wx = R[0, 0] * wl0 + R[0, 1] * wl1 + R[0, 2] * wl2
    wy = R[1, 0] * wl0 + R[1, 1] * wl1 + R[1, 2] * wl2
    wz = R[2, 0] * wl0 + R[2, 1] * wl1 + R[2, 2] * wl2
    rx = R[0, 0] * tcp_offset[0] + R[0, 1] * tcp_offset[1] + R[0, 2] * tcp_offset[2]
    ry = R[1, 0] * tcp_offset[0] + R[1, 1] * tcp_offset[1] + R[1, 2] * tcp_offset[2]
    rz = R[2, 0] * tcp_offset[0] + R[2, 1] * tcp_offset[1] + R[2, 2] * tcp_offset[2]
    out[0] = qpos[fq] + rx
    out[1] = qpos[fq + 1] + ry
    out[2] = qpos[fq + 2] + rz
    out[3] = qvel[fd] + wy * rz - wz * ry
    out[4] = qvel[fd + 1] + wz * rx - wx * rz
    out[5] = qvel[fd + 2] + wx * ry - wy * rx
    out[6], out[7], out[8] = wx, wy, wz
    for i in range(3):
        for j in range(3):
            out[9 + 3 * i + j] = R[i, j]


# Layout of the packed work vector of :func:`substep` (one array: fewer arguments to unbox).
W_CURRENTS = 0  # 6, motor currents [A] (state)
W_SETPOINTS = 6  # 6, current set-points [A]
W_MOTOR = 12  # 6 x MOTOR_PARAMETERS, leg 0 first (motors and amplifiers differ per leg)
W_HAND = W_MOTOR + 6 * MOTOR_PARAMETERS  # HAND_PARAMETERS
W_INTENT = W_HAND + HAND_PARAMETERS  # INTENT_SIZE
W_WRENCH_SUM = W_INTENT + INTENT_SIZE  # 6, sum of the hand wrench (TCP) over the substeps
W_TCP_OFFSET = W_WRENCH_SUM + 6  # 3, platform frame
W_COM = W_TCP_OFFSET + 3  # 3, platform CoM, platform frame
W_TIMESTEP = W_COM + 3  # substep h [s]
W_FRACTION = W_TIMESTEP + 1  # s in [0, 1): substep start within the period
W_ENABLED = W_FRACTION + 1  # 1.0 amplifiers enabled
W_HAS_HAND = W_ENABLED + 1  # 1.0 a hand holds the tool
W_V_START = W_HAS_HAND + 1  # 6, TCP velocity and angular velocity at the period start
W_HAND_MASS = W_V_START + 6  # kg, hand mass riding on the TCP (times the grip)
W_HAND_INERTIA = W_HAND_MASS + 1  # kg m^2, hand inertia (times the grip)
W_SUBSTEPS = W_HAND_INERTIA + 1  # substeps in the period
W_NEXT_SETPOINTS = W_SUBSTEPS + 1  # 6, set-points from substep W_SWITCH on [A]
W_SWITCH = W_NEXT_SETPOINTS + 6  # substep at which W_NEXT_SETPOINTS apply (>= n: never)
W_FRICTION_BIAS = W_SWITCH + 1  # 6, N: constant part of asymmetric Coulomb friction, downwards
W_VISCOUS_ASYMMETRY = W_FRICTION_BIAS + 6  # 6, N s/m: (up - down) / 2 of the viscous friction
WORK_SIZE = W_VISCOUS_ASYMMETRY + 6
# Layout of the packed index vector.
X_SLIDE_DOF = 0  # 6
X_ACTUATORS = 6  # 6
X_PLATFORM_BODY = 12
X_FREE_QPOS = 13
X_FREE_DOF = 14
INDEX_SIZE = 15


@numba.njit(**_JIT)
def substep(qpos, qvel, ctrl, xfrc, work, index):
    """Advance the motor currents over one substep and set MuJoCo's inputs for it.

    Motors: the current of each amplifier over the substep, exactly (motor speed held at the
    slider velocity / pulley radius); ``ctrl`` = force constant x *mean* current over the
    substep, less the asymmetric part of the leg's friction (MuJoCo's frictionloss and damping
    are symmetric): a constant bias (Coulomb up - down) / 2 and (viscous up - down) / 2 |v|,
    explicit at the substep's start velocity (h b / m ~ 1e-4: no stability concern).
    Hand: the spring-damper wrench to the intended state interpolated at fraction
    ``s`` of the period (position/velocity cubic Hermite, orientation along the geodesic,
    angular velocity, grip and active force linearly), at the TCP, moved to the platform
    body's CoM for ``xfrc_applied``; accumulated (TCP wrench) for the period's felt wrench.
    """
    currents = work[W_CURRENTS:W_CURRENTS + 6]
    setpoints = work[W_SETPOINTS:W_SETPOINTS + 6]
    hand = work[W_HAND:W_HAND + HAND_PARAMETERS]
    intent = work[W_INTENT:W_INTENT + INTENT_SIZE]
    wrench_sum = work[W_WRENCH_SUM:W_WRENCH_SUM + 6]
    tcp_offset = work[W_TCP_OFFSET:W_TCP_OFFSET + 3]
    com_local = work[W_COM:W_COM + 3]
    h = work[W_TIMESTEP]
    s = work[W_FRACTION]
    enabled = work[W_ENABLED] > 0.5
    has_hand = work[W_HAS_HAND] > 0.5
    slide_dof = index[X_SLIDE_DOF:X_SLIDE_DOF + 6]
    actuators = index[X_ACTUATORS:X_ACTUATORS + 6]
    platform_body = index[X_PLATFORM_BODY]
    fq = index[X_FREE_QPOS]
    fd = index[X_FREE_DOF]
    for k in range(6):
        motor = work[W_MOTOR + k * MOTOR_PARAMETERS:W_MOTOR + (k + 1) * MOTOR_PARAMETERS]
        rate = qvel[slide_dof[k]]
        if enabled:
            omega = rate / motor[M_PULLEY]
            i1, mean = amplifier_current(currents[k], setpoints[k], omega, motor, h)
            # The amplifier limits its output current (back-EMF of a leg driven against
            # the command would otherwise push it above the set-point range).
            limit = motor[M_CURRENT_LIMIT]
            if i1 > limit:
                i1 = limit
            elif i1 < -limit:
                i1 = -limit
            if mean > limit:
                mean = limit
            elif mean < -limit:
                mean = -limit
        else:
            i1, mean = 0.0, 0.0  # amplifier output open: no current can flow
        currents[k] = i1
        ctrl[actuators[k]] = (motor[M_FORCE_CONSTANT] * mean - work[W_FRICTION_BIAS + k]
                              - work[W_VISCOUS_ASYMMETRY + k] * abs(rate))
    if not has_hand:
        return
    grip = intent[I_G0] + s * (intent[I_G1] - intent[I_G0])
    for k in range(6):
        xfrc[platform_body, k] = 0.0
    if grip <= 0.0:
        return
    st = np.empty(18)
    tcp_state(qpos, qvel, fq, fd, tcp_offset, st)
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = st[9 + 3 * i + j]
    # Intended rotation: R_int = Exp(s phi) R_start, phi = log(R_end R_start^T).
    step = np.empty((3, 3))
    _rodrigues(s * intent[I_PHI], s * intent[I_PHI + 1], s * intent[I_PHI + 2], step)
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                rint = 0.0
                for n in range(3):
                    rint += step[i, n] * intent[I_R0 + 3 * n + m]
                acc += rint * R[j, m]  # (R_int R^T)_ij
            E[i, j] = acc
    err = np.empty(3)
    rotation_log(E, err)
    k_t, d_t, k_r, d_r = hand[0], hand[1], hand[2], hand[3]
    f = np.empty(3)
    tau = np.empty(3)
    # Intended position and velocity: cubic Hermite between the period's end states (uses
    # both positions and velocities: position error O(T^4), velocity error O(T^3)).
    period = work[W_SUBSTEPS] * h
    s2, s3 = s * s, s * s * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, 3 * s2 - 2 * s3, s3 - s2
    g00, g10, g01, g11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, 6 * s - 6 * s2, 3 * s2 - 2 * s
    for a in range(3):
        p0, p1 = intent[I_P0 + a], intent[I_P1 + a]
        v0, v1 = intent[I_V0 + a], intent[I_V1 + a]
        p_int = h00 * p0 + h10 * period * v0 + h01 * p1 + h11 * period * v1
        v_int = (g00 * p0 + g01 * p1) / period + g10 * v0 + g11 * v1
        w_int = intent[I_W0 + a] + s * (intent[I_W1 + a] - intent[I_W0 + a])
        f_act = intent[I_F0 + a] + s * (intent[I_F1 + a] - intent[I_F0 + a])
        f[a] = grip * (k_t * (p_int - st[a]) + d_t * (v_int - st[3 + a]) + f_act)
        tau[a] = grip * (k_r * err[a] + d_r * (w_int - st[6 + a]))
        wrench_sum[a] += f[a]
        wrench_sum[3 + a] += tau[a]
    # xfrc_applied acts at the body's CoM: torque about it = tau + (p_tcp - p_com) x f.
    cx = qpos[fq] + R[0, 0] * com_local[0] + R[0, 1] * com_local[1] + R[0, 2] * com_local[2]
    cy = qpos[fq + 1] + R[1, 0] * com_local[0] + R[1, 1] * com_local[1] + R[1, 2] * com_local[2]
    cz = qpos[fq + 2] + R[2, 0] * com_local[0] + R[2, 1] * com_local[1] + R[2, 2] * com_local[2]
    dx, dy, dz = st[0] - cx, st[1] - cy, st[2] - cz
    xfrc[platform_body, 0] = f[0]
    xfrc[platform_body, 1] = f[1]
    xfrc[platform_body, 2] = f[2]
    xfrc[platform_body, 3] = tau[0] + dy * f[2] - dz * f[1]
    xfrc[platform_body, 4] = tau[1] + dz * f[0] - dx * f[2]
    xfrc[platform_body, 5] = tau[2] + dx * f[1] - dy * f[0]


@numba.njit(**_JIT)
def period_outputs(qpos, qvel, site_xpos, ends, joints, fq, fd, tcp_offset, platform, tcp,
                   twist, tcp_out):
    """Platform pose (4x4), TCP pose (4x4), platform twist (6,), TCP state (18,) of the state.

    Returns the largest loop-closure error [m] (link end to platform joint site).
    """
    tcp_state(qpos, qvel, fq, fd, tcp_offset, tcp_out)
    for i in range(4):
        for j in range(4):
            platform[i, j] = 0.0
            tcp[i, j] = 0.0
    platform[3, 3] = 1.0
    tcp[3, 3] = 1.0
    for i in range(3):
        for j in range(3):
            platform[i, j] = tcp_out[9 + 3 * i + j]
            tcp[i, j] = tcp_out[9 + 3 * i + j]
        platform[i, 3] = qpos[fq + i]
        tcp[i, 3] = tcp_out[i]
        twist[i] = qvel[fd + i]
        twist[3 + i] = tcp_out[6 + i]
    worst = 0.0
    for k in range(ends.shape[0]):
        a, b = ends[k], joints[k]
        dx = site_xpos[a, 0] - site_xpos[b, 0]
        dy = site_xpos[a, 1] - site_xpos[b, 1]
        dz = site_xpos[a, 2] - site_xpos[b, 2]
        worst = max(worst, math.sqrt(dx * dx + dy * dy + dz * dz))
    return worst


@numba.njit(**_JIT)
def load_setpoints(setpoints, work, limit, clip, at):
    """Copy the set-points into the work vector at ``at`` (W_SETPOINTS or W_NEXT_SETPOINTS),
    clipped to +-limit; False if not finite."""
    for k in range(6):
        if not math.isfinite(setpoints[k]):
            return False
    for k in range(6):
        value = setpoints[k]
        if clip:
            value = min(max(value, -limit), limit)
        work[at + k] = value
    return True


@numba.njit(**_JIT)
def switch_setpoints(work, j):
    """At substep ``j`` == W_SWITCH the next set-points take over (a command that arrived
    during the period applies from then on, as on a board)."""
    if j == work[W_SWITCH]:
        for k in range(6):
            work[W_SETPOINTS + k] = work[W_NEXT_SETPOINTS + k]


# Layout of the per-period output buffer of :func:`finish_period`.
O_ENCODER, O_VELOCITY, O_MEASURED = 0, 6, 12
O_Q, O_QD, O_CURRENT = 18, 24, 30
O_PLATFORM, O_TCP, O_TWIST = 36, 52, 68
O_TCP_STATE = 74  # 18: TCP position, velocity, angular velocity, rotation
O_LAST_ENCODER = 92  # 6 (state: previous encoder reading)
O_CLOSURE = 98
O_FELT = 99  # 6, wrench the tool exerts on the hand, period mean
O_HAND = 105  # 6, wrench the hand applies to the tool, period mean
O_TCP_XYZQ = 111  # 7, TCP position and quaternion (x, y, z, w): sim/true_pose's values
OUTPUT_SIZE = 118


@numba.njit(**_JIT)
def begin_period(qpos, qvel, work, index):
    """Zero the hand-wrench sum and remember the TCP velocity at the period start."""
    st = np.empty(18)
    tcp_state(qpos, qvel, index[X_FREE_QPOS], index[X_FREE_DOF],
              work[W_TCP_OFFSET:W_TCP_OFFSET + 3], st)
    for k in range(6):
        work[W_WRENCH_SUM + k] = 0.0
        work[W_V_START + k] = st[3 + k]


@numba.njit(**_JIT)
def finish_period(qpos, qvel, site_xpos, slide_qpos, ends, joints, work, index, noise,
                  offset, resolution, period, difference, out):
    """Sensors and ground truth at the end of a period into ``out`` (layout O_*)."""
    slide_dof = index[X_SLIDE_DOF:X_SLIDE_DOF + 6]
    for k in range(6):
        q = qpos[slide_qpos[k]]
        qd = qvel[slide_dof[k]]
        encoder = math.floor(q / resolution + 0.5) * resolution
        out[O_Q + k] = q
        out[O_QD + k] = qd
        out[O_ENCODER + k] = encoder
        if difference:
            out[O_VELOCITY + k] = (encoder - out[O_LAST_ENCODER + k]) / period
        else:
            out[O_VELOCITY + k] = qd
        out[O_LAST_ENCODER + k] = encoder
        current = work[W_CURRENTS + k]
        out[O_CURRENT + k] = current
        out[O_MEASURED + k] = current + offset[k] + noise[k]
    tcp_offset = work[W_TCP_OFFSET:W_TCP_OFFSET + 3]
    platform = out[O_PLATFORM:O_PLATFORM + 16].reshape((4, 4))
    tcp = out[O_TCP:O_TCP + 16].reshape((4, 4))
    out[O_CLOSURE] = period_outputs(
        qpos, qvel, site_xpos, ends, joints, index[X_FREE_QPOS], index[X_FREE_DOF], tcp_offset,
        platform, tcp, out[O_TWIST:O_TWIST + 6], out[O_TCP_STATE:O_TCP_STATE + 18])
    for i in range(3):
        out[O_TCP_XYZQ + i] = tcp[i, 3]
    quaternion_from_matrix_into(tcp, out, O_TCP_XYZQ + 3)
    # Newton on the hand over the period: felt = M_h (v_end - v_start) / T - mean(applied).
    n = work[W_SUBSTEPS]
    for k in range(6):
        mean = work[W_WRENCH_SUM + k] / n
        inertia = work[W_HAND_MASS] if k < 3 else work[W_HAND_INERTIA]
        rate = (out[O_TCP_STATE + 3 + k] - work[W_V_START + k]) / period
        out[O_HAND + k] = mean
        out[O_FELT + k] = inertia * rate - mean if work[W_HAS_HAND] > 0.5 else 0.0


@numba.njit(**_JIT)
def pack_intent(out, p0, v0, w0, f0, g0, R0, p1, v1, w1, f1, g1, R1):
    """Fill the intended-state vector (layout I_*) from the period's start and end states."""
    for a in range(3):
        out[I_P0 + a] = p0[a]
        out[I_V0 + a] = v0[a]
        out[I_W0 + a] = w0[a]
        out[I_F0 + a] = f0[a]
        out[I_P1 + a] = p1[a]
        out[I_V1 + a] = v1[a]
        out[I_W1 + a] = w1[a]
        out[I_F1 + a] = f1[a]
    out[I_G0] = g0
    out[I_G1] = g1
    E = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for m in range(3):
                acc += R1[i, m] * R0[j, m]
            E[i, j] = acc  # R1 R0^T
            out[I_R0 + 3 * i + j] = R0[i, j]
    phi = np.empty(3)
    rotation_log(E, phi)
    out[I_PHI] = phi[0]
    out[I_PHI + 1] = phi[1]
    out[I_PHI + 2] = phi[2]


# MuJoCo's C ``mj_step(const mjModel*, mjData*)``, called by name: the compiled code refers to
# the symbol, which :func:`native_period_loop` registers with the JIT linker at the address of
# the libmujoco this process loaded, so that the loop is cached on disk like every kernel
# (pointers passed as 64-bit integers: the same register as a pointer on the x86-64 and
# AArch64 ABIs).
_MJ_STEP = types.ExternalFunction('mj_step', types.void(types.uint64, types.uint64))
_MJ_STEP_REGISTERED: bool | None = None
"""None: not tried yet; False: no libmujoco to call (the Python loop is used)."""


@numba.njit(**_JIT)
def period_loop(model_address, data_address, qpos, qvel, ctrl, xfrc, work, index, n):
    """One period of ``n`` substeps: set-points, kernel, ``mj_step``, with no Python between."""
    for j in range(n):
        work[W_FRACTION] = j / n
        switch_setpoints(work, j)
        substep(qpos, qvel, ctrl, xfrc, work, index)
        _MJ_STEP(model_address, data_address)


def native_period_loop():
    """:func:`period_loop` (~40 us less per 1 ms period than a Python loop over the substeps),
    or None when MuJoCo's C library cannot be found to call ``mj_step`` directly."""
    global _MJ_STEP_REGISTERED
    if _MJ_STEP_REGISTERED is None:
        _MJ_STEP_REGISTERED = _register_mj_step()
    return period_loop if _MJ_STEP_REGISTERED else None


def _register_mj_step() -> bool:
    """Make the symbol ``mj_step`` of the libmujoco that the Python bindings load known to the
    JIT linker (before the first call links :func:`period_loop`); False if there is none."""
    import ctypes
    import glob
    import os

    import llvmlite.binding as llvm

    try:
        import mujoco

        found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__),
                                              'libmujoco.so*')))
        if not found or ctypes.sizeof(ctypes.c_void_p) != 8:
            return False
        mj_step = ctypes.CDLL(found[0]).mj_step
    except (ImportError, OSError, AttributeError):
        return False
    llvm.add_symbol('mj_step', ctypes.cast(mj_step, ctypes.c_void_p).value)
    return True
