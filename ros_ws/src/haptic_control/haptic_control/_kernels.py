"""Compiled 1 kHz control cycle (numba, cached): everything after forward kinematics.

Nothing here allocates large arrays or validates its input; :mod:`haptic_control.controller`
prepares preallocated buffers and interprets the status bits. Conventions as in
:mod:`haptic_model.kinematics`: ``q_dot = J @ [v, w]``, actuator forces ``f`` (N, along +z)
produce the platform wrench ``J.T @ f`` at the platform origin. Wrenches named ``*_tcp`` act at
the tool centre point; the reference ``Fe`` is the wrench the device applies TO THE USER.
"""

import math

import numba
import numpy as np

from haptic_common.jit import JIT_OPTIONS as _JIT
from haptic_common.rotations import quaternion_from_matrix_into
from haptic_control._estimation_kernels import leg_estimate, leg_estimate_reset
from haptic_model import kernels as hm

# Indices into the float parameter vector ``p`` of :func:`control_cycle`.
P_CHAR_LENGTH = 0  # m, scales angular Jacobian columns for the singularity measure
P_SING_LOW = 1  # measure at/below which forces are fully derated (factor 0)
P_SING_HIGH = 2  # measure at/above which no derating (factor 1)
P_MAX_FORCE = 3  # N, reference force limit at the TCP
P_MAX_TORQUE = 4  # N m, reference torque limit
P_MAX_CURRENT = 5  # A, set-point limit (whole vector scaled)
P_COULOMB_SCALE = 6  # m/s, tanh smoothing of the Coulomb feed-forward
P_STROKE_LOW = 7  # m
P_STROKE_HIGH = 8  # m
P_STROKE_MARGIN = 9  # m
P_STROKE_K = 10  # N/m
P_STROKE_D = 11  # N s/m
P_WS_RADIUS = 12  # m, TCP workspace sphere radius about the home TCP
P_WS_K = 13  # N/m
P_WS_D = 14  # N s/m
P_KP = 15  # A/A
P_KI = 16  # 1/s
P_INT_LIMIT = 17  # A, integrator clamp per leg
P_CURRENT_ALPHA = 18  # low-pass factor of the measured current (Fm filter)
P_DT = 19  # s, this cycle's period
P_GRAVITY = 20  # m/s^2 (0 with gravity_compensation false)
# Used by fused_step only.
P_LINK_LENGTH = 21  # m
P_PLATFORM_MASS = 22  # kg
P_SLIDER_MASS = 23  # kg, weight and inertia
P_REFLECTED_INERTIA = 24  # kg, rotor inertia J / r^2 along each leg (inertia only)
P_LINK_MASS = 25  # kg
P_LINK_FRACTION = 26
P_FK_TOLERANCE = 27  # m
P_FK_MAX_ITERATIONS = 28
P_EST_G = 29  # estimator gains g, h/T, 2k/T^2 (haptic_model.estimators)
P_EST_H = 30
P_EST_K = 31
P_EST_ACCEL_ALPHA = 32
P_EST_RESET = 33  # 1: start the estimator at rest at this sample
P_EST_FORCE = 34  # 1: force observer (the measured force is the estimator's input), 0: abg
# Used by control_cycle.
P_INERTIA_TRANSLATION = 35  # scale of M X_dd along the TCP's translations
P_INERTIA_ROTATION = 36  # ... and rotations
P_DAMPING_TRANSLATION = 37  # N s/m, virtual damping of the TCP's velocity
P_DAMPING_ROTATION = 38  # N m s/rad, ... of its angular velocity
P_CONTACT_FORCE = 39  # N, reference force above which the tool is in contact
P_CONTACT_TORQUE = 40  # N m, reference torque above which the tool is in contact
P_CONTACT_RETURN = 41  # s, inertia compensation returns over this time after a contact
P_COULOMB_DEAD = 42  # m/s, leg speed below which no Coulomb feed-forward acts
P_FRICTION_PLAY = 43  # m, leg travel over which the contact Coulomb feed-forward reverses
P_CONTACT_FRICTION = 44  # 1: in contact the Coulomb feed-forward takes the play operator's sign
P_HOLD_INTEGRATOR = 45  # 1: no integration (the driver does not apply the commands) ...
P_INTEGRATOR_FADE = 46  # s, ... and the integrator fades out with this time constant
P_COUNT = 47

# Rows of the per-leg calibration block ``cal`` (C_COUNT, 6) of control_cycle: the device's
# identified actuator constants (haptic_model.calibration), friction and back-EMF already
# multiplied by the friction/back-EMF compensation scales.
C_FORCE_CONSTANT = 0  # N/A, Kt / r
C_CURRENT_GAIN = 1  # amplifier static gain: set-point = wanted current / gain
C_CURRENT_OFFSET = 2  # A, current-sensor zero, subtracted from the measured current
C_BACK_EMF = 3  # N s/m, back-EMF current loss as a force per leg speed
C_COULOMB_MID = 4  # N, (up - down) / 2: constant part of the Coulomb friction
C_COULOMB_HALF = 5  # N, (up + down) / 2: the part that changes sign with the speed
C_VISCOUS_UP = 6  # N s/m, rising legs
C_VISCOUS_DOWN = 7  # N s/m, lowering legs
C_BACK_EMF_DEVICE = 8  # N s/m, the device's whole back-EMF loss (the PI leaves what ff does not)
C_COUNT = 9

# Rows of the vector block ``vec`` (V_COUNT, 6) of fused_step.
V_LEGS = 0
V_CURRENTS = 1
V_REFERENCE = 2
V_INTEGRATOR = 3
V_CURRENT_FILTERED = 4  # A, low-passed measured current less the sensor offset
V_COMMAND = 5
V_TCP_TWIST = 6
V_MEASURED_WRENCH = 7
V_ACCELERATION = 8
V_TCP = 9  # tcp_offset (0:3), home TCP position (3:6)
V_DIAG = 10  # measure, derate, wrench scale, current scale, FK iterations, FK residual
V_CAL = 11  # C_COUNT rows: the calibration block
V_INPUT = V_CAL + C_COUNT  # estimator input: acceleration the measured force causes [m/s^2]
V_FRICTION_ANCHOR = V_INPUT + 1  # m, per leg: the play operator's anchor (contact friction)
V_COUNT = V_FRICTION_ANCHOR + 1

# Indices into the weight vector ``w`` (each ramps between 0 and 1 on a strategy change).
W_REFERENCE = 0  # fade of Fe (stale servo_cf)
W_GRAVITY = 1  # G(X) of eq. (15)
W_DYNAMICS = 2  # M X_dd of eq. (15), ff(X_d): friction and back-EMF
W_PI = 3  # PI loop
W_FREE = 4  # inertia compensation and the compensation of the device's damping (viscous,
#   back-EMF): 0 in contact with a virtual object, back to 1 after it
W_MOTION = 5  # the dynamics terms fed by the velocity and acceleration estimates (inertia,
#   virtual damping, friction but its constant part, back-EMF): 0 while the driver does not
#   apply the commands as computed (haptic_control.controller, engagement)
W_COUNT = 6

# Status bits returned by control_cycle.
S_WRENCH_LIMITED = 1
S_CURRENT_LIMITED = 2
S_DERATED = 4
S_STROKE_WALL = 8
S_WORKSPACE_WALL = 16
S_SINGULAR = 32  # J could not be inverted: zero current
S_NONFINITE = 64  # a non-finite value appeared: zero current
S_UNREACHABLE = 128  # pose outside the reachable set: zero current
S_LEGS_NONFINITE = 256  # rejected input: zero current
S_CURRENTS_NONFINITE = 512  # rejected input: zero current
S_FK_FAILED = 1024  # forward kinematics failed from the warm start and from home
S_ZERO = S_SINGULAR | S_NONFINITE | S_UNREACHABLE | S_LEGS_NONFINITE | S_CURRENTS_NONFINITE \
    | S_FK_FAILED


@numba.njit(**_JIT)
def all_finite(x):
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@numba.njit(**_JIT)
def symmetric_eig_extremes(m, work):
    """(smallest, largest) eigenvalue of the symmetric 6x6 ``m``: cyclic Jacobi, ``work`` 6x6."""
    n = 6
    for i in range(n):
        for j in range(n):
            work[i, j] = m[i, j]
    for _sweep in range(30):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += work[i, j] * work[i, j]
        scale = 0.0
        for i in range(n):
            scale += work[i, i] * work[i, i]
        if off <= 1e-24 * scale:
            break
        for p in range(n):
            for q in range(p + 1, n):
                apq = work[p, q]
                if abs(apq) < 1e-300:
                    continue
                theta = (work[q, q] - work[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp = work[k, p]
                    akq = work[k, q]
                    work[k, p] = c * akp - s * akq
                    work[k, q] = s * akp + c * akq
                for k in range(n):
                    apk = work[p, k]
                    aqk = work[q, k]
                    work[p, k] = c * apk - s * aqk
                    work[q, k] = s * apk + c * aqk
    lo = work[0, 0]
    hi = work[0, 0]
    for i in range(1, n):
        if work[i, i] < lo:
            lo = work[i, i]
        if work[i, i] > hi:
            hi = work[i, i]
    return lo, hi


@numba.njit(**_JIT)
def singularity_measure(jac, char_length, work_a, work_b):
    """sigma_min / sigma_max of J with angular columns divided by ``char_length``.

    The same number as :func:`haptic_model.kinematics.singularity_measure`, from the
    eigenvalues of A^T A (Jacobi) instead of an SVD.
    """
    for i in range(6):
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += jac[k, i] * jac[k, j]
            si = 1.0 if i < 3 else 1.0 / char_length
            sj = 1.0 if j < 3 else 1.0 / char_length
            work_a[i, j] = acc * si * sj
    lo, hi = symmetric_eig_extremes(work_a, work_b)
    if hi <= 0.0 or lo <= 0.0:
        return 0.0
    return math.sqrt(lo / hi)


@numba.njit(**_JIT)
def control_cycle(
    pose,
    qd,
    qdd,
    i_meas,
    fe_tcp,
    tcp_offset,
    home_tcp,
    base,
    platform,
    link_length,
    platform_mass,
    platform_inertia,
    platform_com,
    slider_mass,
    reflected_inertia,
    link_mass,
    link_fraction,
    p,
    cal,
    w,
    integ,
    i_filt,
    jac,
    work6,
    work7,
    i_cmd,
    tcp_pose7,
    tcp_twist,
    meas_wrench_tcp,
    diag,
    anchor,
):
    """One control cycle after FK. Fills ``i_cmd`` (A), TCP pose/twist, measured TCP wrench.

    ``integ`` (PI integrator, A) and ``i_filt`` (low-passed measured current less the sensor
    offset, A) are state. ``cal`` (C_COUNT, 6) is the device's calibration (C_* rows), ``w``
    the strategy weights (W_*): the reference Fe always (faded), gravity G(X) with
    ``w[W_GRAVITY]``, inertia M X_dd and ff (friction, back-EMF) with ``w[W_DYNAMICS]``, the PI
    loop with ``w[W_PI]``; the dynamics terms fed by the velocity and acceleration estimates
    (all but gravity and the constant part of the friction) also with ``w[W_MOTION]``.
    ``qdd`` is the estimated leg acceleration; the inertia term scales
    it per TCP direction and by ``w[W_FREE]``, which this cycle updates (0 while the
    reference says the tool is in contact, back to 1 over P_CONTACT_RETURN after it), and so
    does the compensation of the viscous friction and back-EMF (the device keeps its own
    damping in contact); the
    virtual damping of the TCP twist is a dynamics term too. Every strategy converts force to
    set-point through the calibration
    (force constant, amplifier gain): that is the device's unit conversion, not a
    compensation. ``diag`` (4,) receives singularity measure, derating factor, wrench scale,
    current scale. ``anchor`` (6,) is the state of the Coulomb feed-forward's play operator
    (its direction in contact), reset to the legs when P_EST_RESET is set. Returns a bit set of the
    S_* flags.
    """
    status = 0
    q = np.empty(6)
    a = np.empty((6, 3))
    r = np.empty((6, 3))
    bad = hm.legs_and_links(pose, base, platform, link_length, q, a, r)
    if bad >= 0:
        for i in range(6):
            i_cmd[i] = 0.0
            integ[i] = 0.0
        return S_UNREACHABLE
    hm.jacobian_from_links(a, r, jac)

    # Singularity measure and derating factor.
    measure = singularity_measure(jac, p[P_CHAR_LENGTH], work6, np.empty((6, 6)))
    lo = p[P_SING_LOW]
    hi = p[P_SING_HIGH]
    if measure >= hi:
        derate = 1.0
    elif measure <= lo:
        derate = 0.0
    else:
        derate = (measure - lo) / (hi - lo)
    if derate < 1.0:
        status |= S_DERATED
    diag[0] = measure
    diag[1] = derate

    # Twist and its derivative of the platform from the leg rates: J X_d = q_d.
    twist = np.empty(6)
    twist_dot = np.empty(6)
    if not hm.solve6(jac, qd, twist, work7) or not hm.solve6(jac, qdd, twist_dot, work7):
        for i in range(6):
            i_cmd[i] = 0.0
            integ[i] = 0.0
        return S_SINGULAR

    # TCP offset in the base frame, TCP pose and twist.
    dx = pose[0, 0] * tcp_offset[0] + pose[0, 1] * tcp_offset[1] + pose[0, 2] * tcp_offset[2]
    dy = pose[1, 0] * tcp_offset[0] + pose[1, 1] * tcp_offset[1] + pose[1, 2] * tcp_offset[2]
    dz = pose[2, 0] * tcp_offset[0] + pose[2, 1] * tcp_offset[1] + pose[2, 2] * tcp_offset[2]
    tcp_pose7[0] = pose[0, 3] + dx
    tcp_pose7[1] = pose[1, 3] + dy
    tcp_pose7[2] = pose[2, 3] + dz
    wx, wy, wz = twist[3], twist[4], twist[5]
    tcp_twist[0] = twist[0] + wy * dz - wz * dy
    tcp_twist[1] = twist[1] + wz * dx - wx * dz
    tcp_twist[2] = twist[2] + wx * dy - wy * dx
    tcp_twist[3] = wx
    tcp_twist[4] = wy
    tcp_twist[5] = wz
    quaternion_from_matrix_into(pose, tcp_pose7, 3)

    # Reference wrench at the TCP: limit (whole vector scaled), fade, derate.
    fnorm = math.sqrt(fe_tcp[0] ** 2 + fe_tcp[1] ** 2 + fe_tcp[2] ** 2)
    tnorm = math.sqrt(fe_tcp[3] ** 2 + fe_tcp[4] ** 2 + fe_tcp[5] ** 2)
    wscale = 1.0
    if fnorm > p[P_MAX_FORCE]:
        wscale = p[P_MAX_FORCE] / fnorm
    if tnorm > p[P_MAX_TORQUE] and p[P_MAX_TORQUE] / tnorm < wscale:
        wscale = p[P_MAX_TORQUE] / tnorm
    if wscale < 1.0:
        status |= S_WRENCH_LIMITED
    diag[2] = wscale
    k_ref = wscale * w[W_REFERENCE] * derate
    # Contact: inertia compensation and the compensation of the device's own damping off at
    # once (a stiff virtual object on a device without its inertia and damping is unstable,
    # haptic_model.stability), back in over P_CONTACT_RETURN after.
    if fnorm * k_ref > p[P_CONTACT_FORCE] or tnorm * k_ref > p[P_CONTACT_TORQUE]:
        w[W_FREE] = 0.0
    elif w[W_FREE] < 1.0:
        w[W_FREE] = min(1.0, w[W_FREE] + p[P_DT] / max(p[P_CONTACT_RETURN], 1e-9))
    fx = k_ref * fe_tcp[0]
    fy = k_ref * fe_tcp[1]
    fz = k_ref * fe_tcp[2]
    tx = k_ref * fe_tcp[3]
    ty = k_ref * fe_tcp[4]
    tz = k_ref * fe_tcp[5]

    # Workspace wall: sphere about the home TCP, spring + damper only while penetrating.
    ex = tcp_pose7[0] - home_tcp[0]
    ey = tcp_pose7[1] - home_tcp[1]
    ez = tcp_pose7[2] - home_tcp[2]
    dist = math.sqrt(ex * ex + ey * ey + ez * ez)
    depth = dist - p[P_WS_RADIUS]
    if depth > 0.0 and dist > 0.0:
        nx, ny, nz = ex / dist, ey / dist, ez / dist
        vn = tcp_twist[0] * nx + tcp_twist[1] * ny + tcp_twist[2] * nz
        push = p[P_WS_K] * depth + p[P_WS_D] * vn
        if push > 0.0:
            fx -= push * nx
            fy -= push * ny
            fz -= push * nz
            status |= S_WORKSPACE_WALL

    # Wrench on the user at the TCP -> same wrench about the platform origin: tau += d x f.
    wr = np.empty(6)
    wr[0] = fx
    wr[1] = fy
    wr[2] = fz
    wr[3] = tx + dy * fz - dz * fy
    wr[4] = ty + dz * fx - dx * fz
    wr[5] = tz + dx * fy - dy * fx

    # Feed-forward of eq. (15): F = M X_dd + G (simplified model), derated. The kernel is
    # linear in the acceleration and in g separately, so scaling them weights M X_dd by
    # W_DYNAMICS and G by W_GRAVITY in one call. The acceleration is scaled per TCP
    # direction: a_tcp = a + alpha x d, a_tcp' = s_t a_tcp, alpha' = s_r alpha, a' = a_tcp' -
    # alpha' x d (J_dot terms left out, as in eq. 15).
    wg = w[W_GRAVITY]
    wd = w[W_DYNAMICS]
    if wg > 0.0 or wd > 0.0:
        dyn = np.empty(6)
        wm = wd * w[W_MOTION]
        st = wm * w[W_FREE] * p[P_INERTIA_TRANSLATION]
        sr = wm * w[W_FREE] * p[P_INERTIA_ROTATION]
        ax, ay, az = twist_dot[3], twist_dot[4], twist_dot[5]
        cx = twist_dot[0] + ay * dz - az * dy
        cy = twist_dot[1] + az * dx - ax * dz
        cz = twist_dot[2] + ax * dy - ay * dx
        ax, ay, az = sr * ax, sr * ay, sr * az
        twist_dot[0] = st * cx - (ay * dz - az * dy)
        twist_dot[1] = st * cy - (az * dx - ax * dz)
        twist_dot[2] = st * cz - (ax * dy - ay * dx)
        twist_dot[3] = ax
        twist_dot[4] = ay
        twist_dot[5] = az
        hm.cartesian_force_simplified(
            pose,
            twist_dot,
            wg * p[P_GRAVITY],
            base,
            platform,
            link_length,
            platform_mass,
            platform_inertia,
            platform_com,
            slider_mass,
            reflected_inertia,
            link_mass,
            link_fraction,
            dyn,
        )
        for k in range(6):
            wr[k] += derate * dyn[k]
        # Virtual damping at the TCP (the damping the hand needs with the device's own
        # compensated, haptic_model.stability): on the wrench about the platform origin.
        bt = wm * derate * p[P_DAMPING_TRANSLATION]
        br = wm * derate * p[P_DAMPING_ROTATION]
        gx = -bt * tcp_twist[0]
        gy = -bt * tcp_twist[1]
        gz = -bt * tcp_twist[2]
        wr[0] += gx
        wr[1] += gy
        wr[2] += gz
        wr[3] += -br * tcp_twist[3] + dy * gz - dz * gy
        wr[4] += -br * tcp_twist[4] + dz * gx - dx * gz
        wr[5] += -br * tcp_twist[5] + dx * gy - dy * gx

    # Actuator forces: J^T f = Fe_platform + F. Transposed solve with preallocated scratch.
    jt = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            jt[i, j] = jac[j, i]
    f_des = np.empty(6)
    if not hm.solve6(jt, wr, f_des, work7):
        for i in range(6):
            i_cmd[i] = 0.0
            integ[i] = 0.0
        return S_SINGULAR

    low = p[P_STROKE_LOW] + p[P_STROKE_MARGIN]
    high = p[P_STROKE_HIGH] - p[P_STROKE_MARGIN]
    alpha = p[P_CURRENT_ALPHA]
    wpi = w[W_PI]
    cmax = 0.0
    i_des = np.empty(6)
    errs = np.empty(6)
    for i in range(6):
        v = qd[i]
        kf = cal[C_FORCE_CONSTANT, i]
        # ff(X_d): friction (mechanical, the motors must produce it), per direction: the
        # constant part (up - down) / 2 plus the sign-changing part, tanh-smoothed, and only
        # beyond a dead band of leg speed: near rest its slope would be a negative damping of
        # ~100 N s/m per leg, which with the estimate's noise pumps a stick-slip limit cycle;
        # the plant's stiction holds the rest. Viscous part on the whole speed.
        viscous = cal[C_VISCOUS_UP, i] if v >= 0.0 else cal[C_VISCOUS_DOWN, i]
        slide = abs(v) - p[P_COULOMB_DEAD]
        sliding = math.tanh(slide / p[P_COULOMB_SCALE]) if slide > 0.0 else 0.0
        if v < 0.0:
            sliding = -sliding
        coulomb = cal[C_COULOMB_HALF, i] * sliding
        # Play operator on the leg position: +-1 in the direction the leg last travelled,
        # reversing linearly over P_FRICTION_PLAY of travel the other way. It keeps that
        # direction at rest and needs no speed estimate: in contact (a push held on a wall, the
        # speed ~0 and only noise, stiction holding part of the push) the Coulomb term takes it
        # (P_CONTACT_FRICTION), at the same level, blended back to the speed law with the
        # other contact terms (W_FREE).
        play = p[P_FRICTION_PLAY]
        if p[P_EST_RESET] != 0.0:
            anchor[i] = q[i]
        travel = q[i] - anchor[i]
        if travel > play:
            anchor[i] = q[i] - play
            travel = play
        elif travel < -play:
            anchor[i] = q[i] + play
            travel = -play
        if w[W_FREE] < 1.0 and p[P_CONTACT_FRICTION] != 0.0:
            coulomb = w[W_FREE] * coulomb + (1.0 - w[W_FREE]) * cal[C_COULOMB_HALF, i] \
                * travel / play
        # (the constant part a load, like gravity: in also while the motion terms are out)
        fric = cal[C_COULOMB_MID, i] + w[W_MOTION] * (coulomb + w[W_FREE] * viscous * v)
        # Stroke walls: push away from the end, never pull (passive spring + damper).
        wall = 0.0
        if q[i] < low:
            wall = p[P_STROKE_K] * (low - q[i]) - p[P_STROKE_D] * v
            if wall < 0.0:
                wall = 0.0
        elif q[i] > high:
            wall = -p[P_STROKE_K] * (q[i] - high) - p[P_STROKE_D] * v
            if wall > 0.0:
                wall = 0.0
        if wall != 0.0:
            status |= S_STROKE_WALL
        # The current that should flow for the wanted actuator force.
        i_des[i] = (f_des[i] + wd * fric + wall) / kf
        # Fm filter (Fig. 7) in current space, sensor zero removed, then PI on the error: the
        # current that should flow less the back-EMF loss the feed-forward leaves on purpose
        # (back_emf_compensation < 1), which the loop then keeps as damping.
        i_filt[i] += alpha * (i_meas[i] - cal[C_CURRENT_OFFSET, i] - i_filt[i])
        bemf = wd * w[W_MOTION] * w[W_FREE] * cal[C_BACK_EMF, i]  # the back-EMF loss compensated
        err = i_des[i] - (cal[C_BACK_EMF_DEVICE, i] - bemf) * v / kf \
            - i_filt[i]
        errs[i] = err
        u = p[P_KP] * err + integ[i]
        # Set-point: that current plus the back-EMF loss (amplifier, not mechanics) and the
        # PI correction, through the amplifier's static gain.
        i_cmd[i] = (i_des[i] + bemf * v / kf + wpi * u) / cal[
            C_CURRENT_GAIN, i]
        if abs(i_cmd[i]) > cmax:
            cmax = abs(i_cmd[i])

    cscale = 1.0
    if cmax > p[P_MAX_CURRENT]:
        cscale = p[P_MAX_CURRENT] / cmax
        status |= S_CURRENT_LIMITED
        for i in range(6):
            i_cmd[i] *= cscale
    diag[3] = cscale

    # Integrator with anti-windup: clamp, and no integration that deepens a saturation. While
    # the driver does not apply the commands it does not integrate and fades out: what it holds
    # may have wound up before the controller heard of it (a stall, a late engagement message)
    # and would come back with the driver's ramp.
    dt = p[P_DT]
    lim = p[P_INT_LIMIT]
    fade = 1.0 - dt / max(p[P_INTEGRATOR_FADE], 1e-9)
    if fade < 0.0:
        fade = 0.0
    for i in range(6):
        if wpi <= 0.0:
            integ[i] = 0.0
            continue
        if p[P_HOLD_INTEGRATOR] > 0.0:
            integ[i] *= fade
            continue
        err = errs[i]
        if cscale < 1.0 and err * i_cmd[i] > 0.0:
            continue
        integ[i] += dt * p[P_KI] * err
        if integ[i] > lim:
            integ[i] = lim
        elif integ[i] < -lim:
            integ[i] = -lim

    # Measured wrench at the TCP from the filtered currents: J^T (Kf i) shifted, tau -= d x f.
    for k in range(6):
        acc = 0.0
        for i in range(6):
            acc += jac[i, k] * cal[C_FORCE_CONSTANT, i] * i_filt[i]
        meas_wrench_tcp[k] = acc
    mfx, mfy, mfz = meas_wrench_tcp[0], meas_wrench_tcp[1], meas_wrench_tcp[2]
    meas_wrench_tcp[3] -= dy * mfz - dz * mfy
    meas_wrench_tcp[4] -= dz * mfx - dx * mfz
    meas_wrench_tcp[5] -= dx * mfy - dy * mfx

    for i in range(6):
        if not math.isfinite(i_cmd[i]):
            for j in range(6):
                i_cmd[j] = 0.0
                integ[j] = 0.0
            return status | S_NONFINITE
    for i in range(6):
        if not math.isfinite(integ[i]) or not math.isfinite(i_filt[i]):
            integ[i] = 0.0
            i_filt[i] = 0.0
    return status


@numba.njit(**_JIT)
def _zero_command(vec):
    for i in range(6):
        vec[V_COMMAND, i] = 0.0
        vec[V_INTEGRATOR, i] = 0.0


@numba.njit(**_JIT)
def fused_step(vec, geo, inert, poses, est, leg_mass_inv, p, w, jac, work6, work7, tcp_pose7):
    """The whole cycle in one call: input checks, FK, estimation, :func:`control_cycle`.

    ``geo`` (12, 3): base points then platform points; ``inert`` (4, 3): platform inertia
    rows then the platform CoM; ``poses`` (2, 4, 4): the warm-start/result pose and the home
    pose; ``est`` (4, 6) the estimator state (see haptic_control.estimation);
    ``leg_mass_inv`` (6, 6) the inverse leg-space mass matrix the force observer divides the
    measured actuator forces by. Returns the S_* bit set; any bit of S_ZERO means the command
    is zero current.
    """
    legs = vec[V_LEGS]
    if not all_finite(legs):
        _zero_command(vec)
        return S_LEGS_NONFINITE
    if not all_finite(vec[V_CURRENTS]):
        _zero_command(vec)
        return S_CURRENTS_NONFINITE
    base = geo[:6]
    platform = geo[6:]
    pose = poses[0]
    home = poses[1]
    link_length = p[P_LINK_LENGTH]
    tol = p[P_FK_TOLERANCE]
    maxit = int(p[P_FK_MAX_ITERATIONS])
    iterations, residual, status = hm.forward_kinematics(
        legs, pose, base, platform, link_length, tol, maxit, pose
    )
    if status != 0:
        iterations, residual, status = hm.forward_kinematics(
            legs, home, base, platform, link_length, tol, maxit, pose
        )
        if status != 0:
            for i in range(4):
                for j in range(4):
                    pose[i, j] = home[i, j]
            _zero_command(vec)
            return S_FK_FAILED
    vec[V_DIAG, 4] = iterations
    vec[V_DIAG, 5] = residual

    # Estimator input: the acceleration the measured actuator forces cause (force observer).
    a_u = vec[V_INPUT]
    if p[P_EST_FORCE] != 0.0:
        force = np.empty(6)
        for i in range(6):
            force[i] = vec[V_CAL + C_FORCE_CONSTANT, i] * (
                vec[V_CURRENTS, i] - vec[V_CAL + C_CURRENT_OFFSET, i])
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += leg_mass_inv[i, j] * force[j]
            a_u[i] = acc
    else:
        for i in range(6):
            a_u[i] = 0.0
    if p[P_EST_RESET] != 0.0:
        leg_estimate_reset(legs, a_u, est)
    else:
        gains = np.empty(3)
        gains[0] = p[P_EST_G]
        gains[1] = p[P_EST_H]
        gains[2] = p[P_EST_K]
        leg_estimate(legs, a_u, p[P_DT], gains, est, p[P_EST_ACCEL_ALPHA])
    for i in range(6):
        vec[V_ACCELERATION, i] = est[3, i]
    diag = np.empty(4)
    status = control_cycle(
        pose, est[1], vec[V_ACCELERATION], vec[V_CURRENTS], vec[V_REFERENCE],
        vec[V_TCP, :3], vec[V_TCP, 3:], base, platform, link_length, p[P_PLATFORM_MASS],
        inert[:3], inert[3], p[P_SLIDER_MASS], p[P_REFLECTED_INERTIA], p[P_LINK_MASS],
        p[P_LINK_FRACTION], p, vec[V_CAL:V_CAL + C_COUNT], w,
        vec[V_INTEGRATOR], vec[V_CURRENT_FILTERED], jac, work6, work7, vec[V_COMMAND],
        tcp_pose7, vec[V_TCP_TWIST], vec[V_MEASURED_WRENCH], diag, vec[V_FRICTION_ANCHOR],
    )
    for k in range(4):
        vec[V_DIAG, k] = diag[k]
    return status
