"""Plausibility checks of the graph's inputs and their rejection counters (ROS-free).

Every subscriber of the graph checks each sample before it touches any state, and a rejected
sample changes nothing: it is counted by topic and reason (shown in /diagnostics as
``rejected_by_reason``) and dropped. Freshness is judged by *arrival* on the local clock (the
node's ROS clock: system time, or /clock with ``use_sim_time``); stamps are only checked for
plausibility: a valid ``builtin_interfaces/Time`` (``sec >= 0``, ``nanosec < 1e9``), not later
than the local clock plus a tolerance (``future``), and for streams whose stamp says which
sample they answer, not older than it by more than the tolerance (``stale``).

Reasons (each check returns one, or None):

* ``malformed`` -- the bytes are not the message (raw subscriptions);
* ``wrong_frame`` -- ``header.frame_id`` is not the graph's base frame;
* ``bad_stamp`` -- not a valid time;
* ``future`` / ``stale`` -- stamp implausible against the local clock (see above);
* ``out_of_order`` -- older than the last accepted sample of the stream;
* ``non_finite`` -- a NaN or an infinity;
* ``out_of_range`` -- finite but beyond any physical value of the device (e.g. a leg position
  outside its stroke by more than a margin, a force of 1e308);
* ``not_unit_quaternion`` -- an orientation whose norm is not 1 (within 1e-3);
* ``bad_layout`` -- names/lengths of a JointState are not the six legs.
"""

from __future__ import annotations

from collections.abc import Sequence
import math

NS_PER_S = 1_000_000_000
STAMP_TOLERANCE_S = 1.0
"""Default plausibility tolerance of a stamp against the local clock [s]."""
QUATERNION_NORM_TOLERANCE = 1e-3
"""|norm - 1| above this is not a unit quaternion (a float32 round trip gives ~1e-7)."""

REASONS = ('malformed', 'wrong_frame', 'bad_stamp', 'future', 'stale', 'out_of_order',
           'non_finite', 'out_of_range', 'not_unit_quaternion', 'bad_layout')


def stamp_seconds(sec: int, nanosec: int) -> float | None:
    """The stamp in seconds, or None when it is not a valid time."""
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        return None
    return sec + nanosec * 1e-9


def stamp_problem(sec: int, nanosec: int, now_s: float, tolerance_s: float, *,
                  stale: bool = False) -> str | None:
    """``bad_stamp``, ``future`` (later than ``now_s + tolerance_s``), with ``stale`` also
    ``stale`` (earlier than ``now_s - tolerance_s``), or None."""
    t = stamp_seconds(sec, nanosec)
    if t is None:
        return 'bad_stamp'
    if t > now_s + tolerance_s:
        return 'future'
    if stale and t < now_s - tolerance_s:
        return 'stale'
    return None


def values_problem(values: Sequence[float], limit: float) -> str | None:
    """``non_finite`` or ``out_of_range`` (``|v| > limit``) of any value, or None."""
    for v in values:
        if not math.isfinite(v):
            return 'non_finite'
    for v in values:
        if abs(v) > limit:
            return 'out_of_range'
    return None


def quaternion_problem(x: float, y: float, z: float, w: float) -> str | None:
    """``non_finite`` or ``not_unit_quaternion``, or None."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        return 'non_finite'
    if abs(math.sqrt(x * x + y * y + z * z + w * w) - 1.0) > QUATERNION_NORM_TOLERANCE:
        return 'not_unit_quaternion'
    return None


class Rejections:
    """Rejected samples by ``topic.reason`` (a node's diagnostics show :meth:`summary`)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.total = 0

    def reject(self, topic: str, reason: str) -> None:
        key = f'{topic}.{reason}'
        self.counts[key] = self.counts.get(key, 0) + 1
        self.total += 1

    def count(self, topic: str, reason: str | None = None) -> int:
        if reason is not None:
            return self.counts.get(f'{topic}.{reason}', 0)
        prefix = f'{topic}.'
        return sum(v for k, v in self.counts.items() if k.startswith(prefix))

    def summary(self) -> str:
        return ','.join(f'{k}={v}' for k, v in sorted(self.counts.items()))
