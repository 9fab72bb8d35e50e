"""Numba kernel of the driver's TCP guard (haptic_driver.tcp_guard): the wrench the applied
currents make at the TCP and the TCP speed, from the leg sample alone."""

from __future__ import annotations

import math

import numba

from haptic_common.jit import JIT_OPTIONS as _JIT
from haptic_model.kernels import forward_kinematics, jacobian_from_links, legs_and_links, solve6

G_OK = 0
G_NO_POSE = 1  # forward kinematics failed: nothing known about the TCP
G_NOT_FINITE = 2  # a leg position or rate is not finite: no kinematics tried


@numba.njit(**_JIT)
def tcp_wrench_and_speed(legs, leg_rates, currents, force_per_amp, tcp_offset, base, platform,
                         link_length, tolerance, max_iterations, pose, work):
    """Warm-started FK (``pose`` in/out), then (status, |force| [N], |torque at the TCP| [N m],
    |TCP linear speed| [m/s]) of the actuator forces ``force_per_amp * currents``.

    ``work``: (4, 6, 7) scratch (q, links, rotated, Jacobian, solver)."""
    q = work[0, 0, :6]
    links = work[1, :, :3]
    rotated = work[1, :, 3:6]
    jac = work[2, :, :6]
    solver = work[3]
    twist = work[0, 1, :6]
    forces = work[0, 2, :6]
    for i in range(6):
        if not (math.isfinite(legs[i]) and math.isfinite(leg_rates[i])):
            return G_NOT_FINITE, 0.0, 0.0, 0.0
    _it, _res, status = forward_kinematics(legs, pose, base, platform, link_length, tolerance,
                                           max_iterations, pose)
    if status != 0 or legs_and_links(pose, base, platform, link_length, q, links, rotated) >= 0:
        return G_NO_POSE, 0.0, 0.0, 0.0
    jacobian_from_links(links, rotated, jac)
    for i in range(6):
        forces[i] = force_per_amp[i] * currents[i]
    # wrench at the platform origin W = J^T f; the TCP at d = R tcp_offset
    fx = fy = fz = tx = ty = tz = 0.0
    for i in range(6):
        fx += jac[i, 0] * forces[i]
        fy += jac[i, 1] * forces[i]
        fz += jac[i, 2] * forces[i]
        tx += jac[i, 3] * forces[i]
        ty += jac[i, 4] * forces[i]
        tz += jac[i, 5] * forces[i]
    dx = pose[0, 0] * tcp_offset[0] + pose[0, 1] * tcp_offset[1] + pose[0, 2] * tcp_offset[2]
    dy = pose[1, 0] * tcp_offset[0] + pose[1, 1] * tcp_offset[1] + pose[1, 2] * tcp_offset[2]
    dz = pose[2, 0] * tcp_offset[0] + pose[2, 1] * tcp_offset[1] + pose[2, 2] * tcp_offset[2]
    tx -= dy * fz - dz * fy
    ty -= dz * fx - dx * fz
    tz -= dx * fy - dy * fx
    force = math.sqrt(fx * fx + fy * fy + fz * fz)
    torque = math.sqrt(tx * tx + ty * ty + tz * tz)
    # twist of the platform origin from the leg rates: J twist = q_dot; TCP: v + w x d
    if not solve6(jac, leg_rates, twist, solver):
        return G_NO_POSE, force, torque, 0.0
    vx = twist[0] + twist[4] * dz - twist[5] * dy
    vy = twist[1] + twist[5] * dx - twist[3] * dz
    vz = twist[2] + twist[3] * dy - twist[4] * dx
    return G_OK, force, torque, math.sqrt(vx * vx + vy * vy + vz * vz)
