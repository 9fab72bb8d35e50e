"""numba kernel of :mod:`haptic_control.estimation`: one leg-state estimator step for six legs
(the design is :mod:`haptic_model.estimators`).

One predictor-corrector per leg, state rows ``[x, v, d, a_f]``: position [m], velocity [m/s],
the acceleration the known input does not explain [m/s^2], and the low-passed acceleration
estimate. ``a_u`` is the known input acceleration (the measured actuator force through the leg
mass matrix for the force observer; zeros for the alpha-beta-gamma filter).
"""

import numba

from haptic_common.jit import JIT_OPTIONS


@numba.njit(**JIT_OPTIONS)
def leg_estimate(z, a_u, dt, gains, state, accel_alpha):
    """One step for six legs: predict with ``a_u + d``, correct with the encoder ``z``.

    ``gains`` (3,) = g, h / T, 2 k / T^2 for this ``dt``; ``accel_alpha`` the low-pass factor
    of the acceleration estimate ``state[3] += alpha (a_u + d - state[3])``.
    """
    g, h, k = gains[0], gains[1], gains[2]
    for i in range(6):
        a = a_u[i] + state[2, i]
        x = state[0, i] + dt * state[1, i] + 0.5 * dt * dt * a
        v = state[1, i] + dt * a
        r = z[i] - x
        state[0, i] = x + g * r
        state[1, i] = v + h * r
        state[2, i] += k * r
        state[3, i] += accel_alpha * (a_u[i] + state[2, i] - state[3, i])


@numba.njit(**JIT_OPTIONS)
def leg_estimate_reset(z, a_u, state):
    """Start at rest at ``z``: the input ``a_u`` (e.g. the force holding the weight) is
    balanced by the disturbance, so the acceleration estimate starts at zero."""
    for i in range(6):
        state[0, i] = z[i]
        state[1, i] = 0.0
        state[2, i] = -a_u[i]
        state[3, i] = 0.0
