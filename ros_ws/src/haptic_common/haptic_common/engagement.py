"""Engagement of the motor output: the state machine the driver runs and the controller
follows (ROS-free; docs/interfaces.md, topic ``engagement``).

A haptic device held in a hand must never kick: force is always *ramped in*. The driver owns
the state (:class:`haptic_driver.safety.CurrentWatchdog` runs it on the applied set-points);
it publishes every change on ``engagement`` (std_msgs/String, latched) and in /diagnostics,
and the controller holds its force integrator whenever the state is not :data:`ENGAGED`, so
nothing winds up while the commands are not (fully) applied.

States:

* :data:`DISENGAGED` -- nothing applied: not active, no valid command yet (start, or a
  restart of the driver or of the controller), or after a watchdog fade ended;
* :data:`ENGAGING` -- valid commands again: the applied fraction of the command (the gain)
  rises from where it was to 1 at ``1 / ramp_time`` per second, so the set-points (and the
  force at the hand) never step;
* :data:`ENGAGED` -- gain 1: the commands are applied as they are;
* :data:`FADING` -- the commands stopped (watchdog trip): the gain falls linearly to 0.

A command that arrives while :data:`FADING` resumes :data:`ENGAGING` from the current gain.
"""

from __future__ import annotations

DISENGAGED = 'disengaged'
ENGAGING = 'engaging'
ENGAGED = 'engaged'
FADING = 'fading'
STATES = (DISENGAGED, ENGAGING, ENGAGED, FADING)
"""Every engagement state, as published on ``engagement``."""


def integrator_may_run(state: str) -> bool:
    """The controller integrates its force error only while the commands are applied as
    computed (any other state would wind the integrator up against a current that cannot
    follow)."""
    return state == ENGAGED


class GainRamp:
    """The applied fraction of the command, rate-limited both ways (sample time, seconds).

    ``up(dt)`` rises by ``dt / ramp_time_s`` (at once with ``ramp_time_s == 0``), ``down``
    sets a value on the fade; the gain always stays in [0, 1].
    """

    def __init__(self, ramp_time_s: float) -> None:
        if not ramp_time_s >= 0.0:  # also refuses NaN
            raise ValueError('ramp_time_s must be >= 0')
        self.ramp_time_s = float(ramp_time_s)
        self.gain = 0.0

    def up(self, dt_s: float) -> float:
        if self.ramp_time_s <= 0.0:
            self.gain = 1.0
        else:
            self.gain = min(1.0, self.gain + max(dt_s, 0.0) / self.ramp_time_s)
        return self.gain

    def set(self, gain: float) -> float:
        self.gain = min(1.0, max(0.0, gain))
        return self.gain
