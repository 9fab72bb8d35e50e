"""Which measured velocity a pose is rendered with (ROS-free).

control_node publishes each sample's ``measured_cp`` and then its ``measured_cv``; the node
takes the two streams from their own queues. Whether the twist of a sample is taken before or
after the next pose depends on the moment the input thread drains (the middleware hands the
two over in separate steps), so "the newest twist" made the rendered velocity, and with it the
wall's damping and the passivity controller, depend on the processes' timing: two lockstep
sessions of the same commit were identical until the tool first touched the wall and then
differed in 16 % of the samples, by up to one encoder count. :class:`TwistHistory` keeps the
last few twists by stamp, so that a pose is rendered with the twist of the pose before it (the
one that has always arrived by then), whatever the order they were taken in.
"""

from __future__ import annotations

import numpy as np

HISTORY = 4
"""Twists kept (one or two would do in lockstep; a few more cost nothing)."""


class TwistHistory:
    """The last :data:`HISTORY` linear TCP velocities by their sample stamp."""

    def __init__(self) -> None:
        self._stamps = [float('nan')] * HISTORY
        self._velocities = np.zeros((HISTORY, 3))
        self._next = 0

    def add(self, stamp_s: float, vx: float, vy: float, vz: float) -> None:
        """Keep a sample's velocity [m/s], stamped ``stamp_s`` [s]; the oldest kept goes."""
        i = self._next
        self._stamps[i] = stamp_s
        row = self._velocities[i]
        row[0], row[1], row[2] = vx, vy, vz
        self._next = (i + 1) % HISTORY

    def at(self, stamp_s: float) -> np.ndarray | None:
        """The velocity of the sample stamped exactly ``stamp_s`` (a view, valid until the next
        :meth:`add`s overwrite it), or None when it is not kept."""
        stamps = self._stamps
        for i in range(HISTORY):
            if stamps[i] == stamp_s:
                return self._velocities[i]
        return None
