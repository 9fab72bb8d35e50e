"""numba kernel of :mod:`haptic_control.estimation`: one alpha-beta-gamma step for six legs."""

from __future__ import annotations

import numba

from haptic_common.jit import JIT_OPTIONS


@numba.njit(**JIT_OPTIONS)
def abg_update(z, dt, gains, state, accel_alpha):
    """One alpha-beta-gamma step for six legs.

    ``state`` (4, 6): rows position, velocity, acceleration (raw filter), filtered acceleration.
    ``gains`` (3,) = g, h / T, 2 k / T^2 for this ``dt``; ``accel_alpha`` the low-pass factor.
    """
    g, h, k = gains[0], gains[1], gains[2]
    for i in range(6):
        x = state[0, i] + dt * state[1, i] + 0.5 * dt * dt * state[2, i]
        v = state[1, i] + dt * state[2, i]
        a = state[2, i]
        r = z[i] - x
        state[0, i] = x + g * r
        state[1, i] = v + h * r
        state[2, i] = a + k * r
        state[3, i] += accel_alpha * (state[2, i] - state[3, i])
