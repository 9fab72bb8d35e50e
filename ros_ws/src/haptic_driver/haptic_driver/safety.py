"""Safety layer of the driver (ROS-free): command validation, clamping, watchdog with fade.

The driver is the last software between the controller and the motors, so every current
command passes three stages before it reaches the backend:

1. :class:`CommandValidator` -- a command is rejected (counted by reason, never applied) when

   * ``malformed``: its bytes are not a sensor_msgs/JointState (nothing else can be read);
   * ``wrong_length``: it does not carry exactly one effort per leg;
   * ``bad_names``: it names joints, but not a permutation of ``leg_1`` ... ``leg_6``
     (a correctly named command in another order is re-ordered, an unnamed one is taken in
     leg order);
   * ``non_finite``: an effort is NaN or infinite;
   * ``bad_stamp``: its stamp is no valid time (a negative ``sec``, ``nanosec`` >= 1e9; the
     node passes None for it);
   * ``future``: no sample published yet, or its stamp is later than the local clock at its
     arrival plus ``clock_skew_tolerance`` (real time), or newer than the newest sample
     (lockstep, where stamps are the simulation's steps);
   * ``stale``: its stamp is more than ``command_timeout`` older than the newest sample;
   * ``out_of_order``: its stamp is older than that of the last accepted command;
   * ``not_current_step`` (lockstep only): it answers an earlier step than the current one.

2. :func:`clamp_currents` -- accepted set-points are limited to +-``max_current``; every
   command with at least one clamped value is counted (``commands_clamped``) and so is every
   clamped value (``values_clamped``).

3. :class:`CurrentWatchdog` -- the applied set-points are those of the newest accepted
   command (ramped in over ``engagement_ramp_time`` after a start or a trip, see
   :mod:`haptic_common.engagement`), as long as its stamp is at most ``command_timeout``
   older than the time the set-points are applied. After that the watchdog *trips* (counted
   once per episode): the currents fall linearly from the last applied values to zero over
   ``fade_time`` and then stay at zero. Zero is thus reached at most
   ``command_timeout + fade_time`` after the sample the last valid command answered, in a
   loop that outputs every period. The ramp and the fade advance at most ``max_step_s`` (the
   driver: two periods) per output: a loop held up between two outputs (the middleware has
   blocked a publish for 0.5-2 s after another node was killed) goes on ramping or fading from
   where it was, instead of stepping by the stall's length (to zero, or to the full command).
   The first valid command after a trip ends the episode and is ramped in from the fraction
   still applied. Before any command (and after :meth:`CurrentWatchdog.reset`, e.g. on
   lifecycle activation) the output is zero.

Stamp policy (docs/interfaces.md). A command stamped with the stamp of a published sample
answers that sample (what control_node does; lockstep accepts nothing else). In real time a
client may also stamp with its own clock (``now()``, as CRTK and ros2_control clients do): such
a command is accepted when it is within ``command_timeout`` of the newest sample and not later
than the local clock at arrival plus ``clock_skew_tolerance``; it answers the newest sample at
its arrival (counted in ``commands_client_stamped``), and the watchdog times it from the
earlier of its stamp and its arrival, so a clock running ahead never extends a command's life.

All times are seconds on one time base: the stamps of the published samples (wall clock in
real-time mode, simulation time in lockstep), so the behaviour is deterministic in lockstep.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math
import threading

import numpy as np

from haptic_common.engagement import DISENGAGED, ENGAGED, ENGAGING, FADING, GainRamp

REJECTION_REASONS = (
    'malformed',
    'wrong_length',
    'bad_names',
    'non_finite',
    'bad_stamp',
    'future',
    'stale',
    'out_of_order',
    'not_current_step',
)
"""Every reason :class:`CommandValidator` may give, in the order they are checked."""

TIME_TOLERANCE_S = 1e-9
"""Time comparisons allow this much (the stamp resolution, 1 ns), so that float rounding of
``stamp + timeout`` never decides a boundary case."""


@dataclass(frozen=True)
class Validation:
    """Outcome of validating one command."""

    accepted: bool
    reason: str | None
    """One of :data:`REJECTION_REASONS` when rejected, None when accepted."""
    currents_a: np.ndarray | None
    """(n_legs,) set-points in leg order when accepted (not clamped yet)."""


def validate_command(
    names: Sequence[str],
    efforts: Sequence[float],
    stamp_s: float | None,
    sample_stamp_s: float | None,
    *,
    command_timeout_s: float,
    leg_names: Sequence[str],
    last_accepted_stamp_s: float | None = None,
    exact_stamp: bool = False,
    received_s: float | None = None,
    clock_skew_s: float = 0.0,
) -> Validation:
    """Check one command (pure function; see the module docstring for the reasons).

    ``stamp_s`` is None when the command's stamp is no valid time (``bad_stamp``).
    ``sample_stamp_s`` is the stamp of the newest published sample (None before the first:
    every command is then ``future``). With ``exact_stamp`` (lockstep) only a command whose
    stamp equals the newest sample's is accepted: older ones are ``not_current_step`` (or
    ``stale`` beyond the timeout), newer ones ``future``. Otherwise, given the local arrival
    time ``received_s``, a stamp up to ``received_s + clock_skew_s`` is accepted (a client's
    own clock); without it, up to the newest sample's stamp.
    """
    n_legs = len(leg_names)
    values = np.asarray(efforts, dtype=np.float64).ravel()
    if values.size != n_legs:
        return Validation(False, 'wrong_length', None)
    # plain-float checks: numpy's per-call overhead on six values was most of this function
    # (the driver validates every command, 1 kHz); ``names is leg_names``: the driver's
    # compiled reader found the legs in order
    if names is not leg_names and len(names) != 0:
        if len(names) != n_legs or set(names) != set(leg_names):
            return Validation(False, 'bad_names', None)
        if tuple(names) != tuple(leg_names):
            order = {name: i for i, name in enumerate(names)}
            values = values[[order[name] for name in leg_names]]
    if not all(map(math.isfinite, values.tolist())):
        return Validation(False, 'non_finite', None)
    if stamp_s is None:
        return Validation(False, 'bad_stamp', None)
    if not math.isfinite(stamp_s) or sample_stamp_s is None:
        return Validation(False, 'future', None)
    if exact_stamp or received_s is None:
        latest_s = sample_stamp_s
    else:
        latest_s = max(sample_stamp_s, received_s + clock_skew_s)
    if stamp_s > latest_s + TIME_TOLERANCE_S:
        return Validation(False, 'future', None)
    if sample_stamp_s - stamp_s > command_timeout_s + TIME_TOLERANCE_S:
        return Validation(False, 'stale', None)
    if last_accepted_stamp_s is not None and stamp_s < last_accepted_stamp_s:
        return Validation(False, 'out_of_order', None)
    if exact_stamp and stamp_s != sample_stamp_s:
        return Validation(False, 'not_current_step', None)
    return Validation(True, None, values.copy())


def clamp_currents(currents_a: np.ndarray, max_current_a: float) -> tuple[np.ndarray, int]:
    """Limit to +-max_current_a; return the limited copy and how many values were clamped."""
    values = np.asarray(currents_a, dtype=np.float64)
    # a NaN never exceeds the limit (nor does it here: max() then stays at or below it, or
    # returns NaN and the exact count below runs)
    if max(map(abs, values.ravel().tolist()), default=0.0) <= max_current_a:
        return values.copy(), 0
    over = np.abs(values) > max_current_a
    n = int(np.count_nonzero(over))
    if n == 0:
        return values.copy(), 0
    return np.clip(values, -max_current_a, max_current_a), n


class CommandValidator:
    """:func:`validate_command` + :func:`clamp_currents` with counters (not thread-safe)."""

    def __init__(
        self,
        leg_names: Sequence[str],
        command_timeout_s: float,
        max_current_a: float,
        *,
        exact_stamp: bool = False,
        clock_skew_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ValueError('command_timeout_s must be finite and > 0')
        if not (math.isfinite(max_current_a) and max_current_a >= 0):
            raise ValueError('max_current_a must be finite and >= 0')
        if not (math.isfinite(clock_skew_s) and clock_skew_s >= 0):
            raise ValueError('clock_skew_s must be finite and >= 0')
        self.clock_skew_s = float(clock_skew_s)
        self.leg_names = tuple(leg_names)
        self.command_timeout_s = float(command_timeout_s)
        self.max_current_a = float(max_current_a)
        self.exact_stamp = exact_stamp
        self.last_accepted_stamp_s: float | None = None
        self.accepted = 0
        self.rejected = dict.fromkeys(REJECTION_REASONS, 0)
        self.commands_clamped = 0
        self.values_clamped = 0
        self.client_stamped = 0
        """Accepted commands whose stamp is no sample's (stamped with the client's clock)."""

    def check(
        self,
        names: Sequence[str],
        efforts: Sequence[float],
        stamp_s: float | None,
        sample_stamp_s: float | None,
        received_s: float | None = None,
    ) -> Validation:
        """Validate and clamp one command; the returned currents are the clamped ones."""
        result = validate_command(
            names,
            efforts,
            stamp_s,
            sample_stamp_s,
            command_timeout_s=self.command_timeout_s,
            leg_names=self.leg_names,
            last_accepted_stamp_s=self.last_accepted_stamp_s,
            exact_stamp=self.exact_stamp,
            received_s=received_s,
            clock_skew_s=self.clock_skew_s,
        )
        if not result.accepted:
            self.rejected[result.reason] += 1
            return result
        assert result.currents_a is not None
        clamped, n = clamp_currents(result.currents_a, self.max_current_a)
        if n:
            self.commands_clamped += 1
            self.values_clamped += n
        self.accepted += 1
        if stamp_s != sample_stamp_s:
            self.client_stamped += 1
        self.last_accepted_stamp_s = stamp_s
        return Validation(True, None, clamped)

    def reset_stamp(self) -> None:
        """Forget the last accepted stamp (the counters stay)."""
        self.last_accepted_stamp_s = None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def statistics(self) -> dict[str, int]:
        stats = {'commands_accepted': self.accepted, 'commands_rejected': self.rejected_total}
        stats.update({f'commands_rejected.{k}': v for k, v in self.rejected.items()})
        stats['commands_client_stamped'] = self.client_stamped
        stats['commands_clamped'] = self.commands_clamped
        stats['values_clamped'] = self.values_clamped
        return stats


class CurrentWatchdog:
    """Newest valid command -> applied set-points: ramped in, fading to zero when commands stop.

    Watchdog states (``state``): ``idle`` (no command since reset: zeros), ``ok`` (command
    fresh), ``fading`` (tripped, linear ramp to zero), ``zero`` (tripped, ramp done).
    Engagement (``engagement``, :mod:`haptic_common.engagement`): the applied set-points are
    ``gain * command``; the gain rises at ``1 / ramp_time_s`` while the command is fresh (from
    0 after a reset or a completed fade, so the first command after a start, a restart or a
    trip is ramped in, never applied at once) and falls linearly over ``fade_time_s`` from a
    trip. With ``ramp_time_s == 0`` a fresh command is applied at once (the gain is 1).
    Between two outputs the ramp and the fade advance by the time between them, at most
    ``max_step_s`` (module docstring).
    """

    def __init__(self, n_legs: int, command_timeout_s: float, fade_time_s: float,
                 ramp_time_s: float = 0.0, max_step_s: float = math.inf) -> None:
        if not (math.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ValueError('command_timeout_s must be finite and > 0')
        if not (math.isfinite(fade_time_s) and fade_time_s >= 0):
            raise ValueError('fade_time_s must be finite and >= 0')
        if not (math.isfinite(ramp_time_s) and ramp_time_s >= 0):
            raise ValueError('ramp_time_s must be finite and >= 0')
        if not max_step_s > 0:  # also refuses NaN
            raise ValueError('max_step_s must be > 0')
        self.n_legs = n_legs
        self.max_step_s = float(max_step_s)
        self.command_timeout_s = float(command_timeout_s)
        self.fade_time_s = float(fade_time_s)
        self.trips = 0
        self.engagements = 0
        """Episodes of ramping in (from disengaged or from a fade)."""
        self._ramp = GainRamp(ramp_time_s)
        self._zeros = np.zeros(n_legs)
        self._out = np.zeros(n_legs)
        self.reset()

    def reset(self) -> None:
        """Back to ``idle``/disengaged: zero output until the next command (counts kept)."""
        self._command: np.ndarray | None = None
        self._command_stamp_s = -math.inf
        self._last_output = self._zeros.copy()
        self._trip_time_s: float | None = None
        self._trip_gain = 0.0
        self._fade_elapsed_s = 0.0
        self._last_t_s: float | None = None
        self._ramp.set(0.0)
        self.state = 'idle'
        self.engagement = DISENGAGED

    @property
    def gain(self) -> float:
        """Applied fraction of the command, in [0, 1]."""
        return self._ramp.gain

    def command(self, currents_a: np.ndarray, stamp_s: float) -> None:
        """A valid (validated, clamped) command answering the sample at ``stamp_s``."""
        self._command = np.array(currents_a, dtype=np.float64)
        self._command_stamp_s = float(stamp_s)

    def output(self, t_s: float) -> np.ndarray:
        """Set-points to apply at time ``t_s`` (same time base as the command stamps)."""
        last = self._last_t_s
        dt = 0.0 if last is None else min(max(0.0, t_s - last), self.max_step_s)
        self._last_t_s = t_s
        ramp = self._ramp
        if self._command is None:
            ramp.set(0.0)
            out = self._zeros
        elif t_s - self._command_stamp_s <= self.command_timeout_s + TIME_TOLERANCE_S:
            if self.engagement in (DISENGAGED, FADING):
                self.engagements += 1
            self._trip_time_s = None
            self.state = 'ok'
            gain = ramp.up(dt)
            self.engagement = ENGAGED if gain >= 1.0 else ENGAGING
            np.multiply(self._command, gain, out=self._out)
            out = self._out
        else:
            if self._trip_time_s is None:
                # Trip: the fade starts where the command would have expired, from the
                # fraction applied then.
                self.trips += 1
                self._trip_time_s = self._command_stamp_s + self.command_timeout_s
                self._trip_gain = ramp.gain
                self._fade_elapsed_s = min(max(0.0, t_s - self._trip_time_s),
                                           self.max_step_s)
            else:
                self._fade_elapsed_s += dt
            elapsed = self._fade_elapsed_s
            if self._trip_gain > 0.0 and elapsed < self.fade_time_s - TIME_TOLERANCE_S:
                self.state = 'fading'
                self.engagement = FADING
                gain = ramp.set(self._trip_gain * (1.0 - elapsed / self.fade_time_s))
                np.multiply(self._command, gain, out=self._out)
                out = self._out
            else:
                self.state = 'zero'
                self.engagement = DISENGAGED
                ramp.set(0.0)
                out = self._zeros
        self._last_output = out
        return out.copy()

    @property
    def last_output(self) -> np.ndarray:
        return self._last_output.copy()


class CommandGate:
    """Thread-safe pairing of :class:`CommandValidator` and :class:`CurrentWatchdog`.

    The subscription callback calls :meth:`submit` (executor thread); the device loop calls
    :meth:`set_sample_stamp` when it publishes a sample and :meth:`setpoints` once per cycle.
    """

    def __init__(
        self,
        leg_names: Sequence[str],
        command_timeout_s: float,
        fade_time_s: float,
        max_current_a: float,
        *,
        exact_stamp: bool = False,
        clock_skew_s: float = 0.0,
        ramp_time_s: float = 0.0,
        max_step_s: float = math.inf,
    ) -> None:
        self.validator = CommandValidator(
            leg_names, command_timeout_s, max_current_a, exact_stamp=exact_stamp,
            clock_skew_s=clock_skew_s,
        )
        self.exact_stamp = exact_stamp
        self.watchdog = CurrentWatchdog(len(leg_names), command_timeout_s, fade_time_s,
                                        ramp_time_s, max_step_s)
        self._lock = threading.Lock()
        self._sample_stamp_s: float | None = None
        self._answered_stamp_s: float | None = None
        self._answered_received_s: float | None = None

    def set_sample_stamp(self, stamp_s: float) -> None:
        with self._lock:
            self._sample_stamp_s = stamp_s

    def submit(
        self,
        names: Sequence[str],
        efforts: Sequence[float],
        stamp_s: float | None,
        received_s: float | None = None,
    ) -> Validation:
        """Check a command stamped ``stamp_s`` (received at ``received_s``, same clock; None:
        its stamp is no valid time)."""
        with self._lock:
            sample_s = self._sample_stamp_s
            result = self.validator.check(names, efforts, stamp_s, sample_s, received_s)
            if sample_s is None:
                return result
            if result.accepted:
                # The watchdog times a command from its stamp, never from later than its
                # arrival on the local clock (a client clock running ahead).
                since_s = (stamp_s if received_s is None or self.exact_stamp
                           else min(stamp_s, received_s))
                self.watchdog.command(result.currents_a, since_s)
            if stamp_s == sample_s or (result.accepted and not self.exact_stamp):
                # Answers the newest sample: its own stamp (valid or not: lockstep may
                # advance), or, stamped by the client's clock, the newest one at arrival.
                self._answered_stamp_s = sample_s
                self._answered_received_s = received_s
            return result

    def reject_malformed(self) -> None:
        """Count a command whose bytes could not be read (it answers nothing)."""
        with self._lock:
            self.validator.rejected['malformed'] += 1

    def answered(self, stamp_s: float) -> bool:
        """True when a command stamped ``stamp_s`` (valid or rejected) has arrived."""
        with self._lock:
            return self._answered_stamp_s == stamp_s

    def answer_received(self, stamp_s: float) -> float | None:
        """When the answer to the sample ``stamp_s`` was received (``received_s`` given to
        :meth:`submit`), or None: not answered (yet), or no time given."""
        with self._lock:
            if self._answered_stamp_s != stamp_s:
                return None
            return self._answered_received_s

    def setpoints(self, t_s: float) -> np.ndarray:
        with self._lock:
            return self.watchdog.output(t_s)

    def reset(self) -> None:
        """Zero output until the next command (on activation/deactivation)."""
        with self._lock:
            self.watchdog.reset()

    def statistics(self) -> dict[str, int | str]:
        with self._lock:
            stats: dict[str, int | str] = dict(self.validator.statistics())
            stats['watchdog_trips'] = self.watchdog.trips
            stats['watchdog_state'] = self.watchdog.state
            stats['engagement'] = self.watchdog.engagement
            stats['engagement_gain'] = round(self.watchdog.gain, 4)
            stats['engagements'] = self.watchdog.engagements
            return stats

    @property
    def engagement(self) -> str:
        """The engagement state after the latest :meth:`setpoints`."""
        with self._lock:
            return self.watchdog.engagement
