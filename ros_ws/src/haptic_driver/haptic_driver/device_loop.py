"""The driver's device loop, ROS-free: one thread that exchanges with the device every period.

:class:`DeviceLoop` owns the backend, the command gate (validation, clamps, watchdog), the
timing and the counters. It publishes through a :class:`LoopOutputs` (the node's publishers;
a test passes plain Python) and takes commands through :meth:`DeviceLoop.submit_command`:
called by this thread itself when the node gives a ``take_commands`` (the loop waits for its
answers in ``take_commands``, :mod:`haptic_common.raw_intake`), or from any other thread
(which then wakes the loop). Two schedules (see the driver_node module docstring):

* real time: a dedicated thread paces the loop on absolute wall-clock deadlines
  (:class:`haptic_driver.timing.LoopPacer`), optionally SCHED_FIFO; stamps are the system
  clock at the cycle start. With a backend that simulates the coming period
  (``advances_plant``), the sample is published at the deadline and the period is simulated
  once its answer is in (or at the latest start that still ends in time);
* lockstep: the device advances one period only when the command answering the newest
  sample (same stamp) has arrived; stamps are simulation time ``k / rate_hz``, also on
  ``/clock``; an unanswered step is re-published every ``lockstep_republish_period``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
import time
from typing import Protocol

import numpy as np

from haptic_common.contract import LEG_NAMES
from haptic_common.realtime import set_thread_name, set_timer_slack, try_fifo_priority
from haptic_model import DeviceModel
from haptic_model.stats import SampleWindow

from .backend import N_LEGS, BackendError, BoardTimeoutError, DeviceBackend, LegSample
from .driver_config import NS_PER_S, DriverConfig
from .safety import CommandGate
from .tcp_guard import TcpGuard
from .timing import LoopPacer, PeriodMonitor

FINISH_ACK_TIMEOUT_S = 5.0  # at max_steps/duration: wait this long for subscribers to catch up
BACKEND_ERROR_LOG_PERIOD_S = 1.0  # a failing backend is logged at most once a second
ENGAGEMENT_REPUBLISH_S = 0.5
"""s (wall): the engagement state is published again this often while it does not change, so
that a controller which heard another publisher's state (or lost one) follows the driver's
again within this time rather than never (issue 13)."""
WATCHDOG_MAX_STEP_PERIODS = 2.0
"""The engagement ramp and the watchdog's fade advance at most this many periods per output
(haptic_driver.safety: a stalled loop resumes them where they were)."""


class Logger(Protocol):
    def info(self, message: str) -> object: ...
    def warning(self, message: str) -> object: ...
    def error(self, message: str) -> object: ...
    def fatal(self, message: str) -> object: ...


class LoopOutputs(Protocol):
    """Where the loop's samples go (the node's publishers)."""

    def publish_sample(self, sample: LegSample, t_ns: int) -> None:
        """leg_states (and the simulator's ground truth) stamped ``t_ns``."""

    def publish_clock(self, t_ns: int) -> None:
        """/clock (lockstep)."""

    def sample_subscribers(self) -> int:
        """How many subscriptions of leg_states are matched."""

    def flush(self, timeout_s: float) -> list[str]:
        """Wait until subscribers acknowledged everything; the topics that did not."""

    def publish_engagement(self, state: str) -> None:
        """The engagement state (haptic_common.engagement), on every change and again every
        ENGAGEMENT_REPUBLISH_S."""


TakeCommands = Callable[[float], int]
"""``take_commands(timeout_s)``: submit the queued commands (:meth:`DeviceLoop.submit_command`),
or wait up to ``timeout_s`` for one (0: do not wait); returns how many were submitted."""


def zero_counters() -> dict[str, int]:
    """The loop's counters at the start of a run."""
    return {'cycles': 0, 'backend_errors': 0, 'backend_timeouts': 0, 'republished': 0,
            'late_answers': 0}


def zero_loop_time() -> dict[str, float]:
    """The real-time loop's cumulative time split [s]: ``exchange`` (the backend: for the
    simulator the simulated period), ``publish`` (the sample and ground truth out),
    ``answer_wait`` (simulator: from the deadline to the start of the simulated period, i.e.
    ``publish`` plus the time blocked until the answer or the cut-off), ``busy_wait`` (the
    pacer's spin before a deadline; CPU). The benchmark divides them by the cycles."""
    return {'exchange_s': 0.0, 'publish_s': 0.0, 'answer_wait_s': 0.0, 'busy_wait_s': 0.0}


class DeviceLoop:
    """The device loop of one configuration (see the module docstring)."""

    def __init__(self, config: DriverConfig, backend: DeviceBackend, outputs: LoopOutputs,
                 logger: Logger, *, shutting_down: Callable[[], bool] = lambda: False,
                 finished: threading.Event | None = None,
                 failed: threading.Event | None = None,
                 take_commands: TakeCommands | None = None) -> None:
        self.config = config
        self._take_commands = take_commands
        self.backend = backend
        self._outputs = outputs
        self._log = logger
        self.finished = finished if finished is not None else threading.Event()
        """Set when max_steps/duration is reached."""
        self.failed = failed if failed is not None else threading.Event()
        """Set when the loop died of an unexpected error."""
        self.failure = ''
        self.gate = CommandGate(LEG_NAMES, config.command_timeout, config.fade_time,
                                config.max_current, exact_stamp=config.lockstep,
                                clock_skew_s=config.clock_skew_tolerance,
                                ramp_time_s=config.engagement_ramp_time,
                                max_step_s=WATCHDOG_MAX_STEP_PERIODS * config.period_s)
        self._engagement_published = ''
        self._engagement_published_at = -float('inf')
        self.guard = TcpGuard(DeviceModel.from_yaml(config.device_config_path),
                              config.max_tcp_force, config.max_tcp_torque, config.max_tcp_speed)
        self._guard_sample: LegSample | None = None  # the newest sample: legs and rates
        # load the guard's compiled kernel now, not in the loop's first cycle
        home = self.guard._device.home_legs
        self.guard.limit(np.full(N_LEGS, 1e-3), home, np.zeros(N_LEGS))
        self.monitor = PeriodMonitor(config.period_s)
        self.pacer: LoopPacer | None = None
        self.active = False
        """Motor output enabled (the node sets it on activate/deactivate)."""
        self.last_backend_error = ''
        self.last_sample_ns: int | None = None
        self.stats_lock = threading.Lock()
        self.counters = zero_counters()
        self.loop_time = zero_loop_time()
        """Where the loop thread's time went (real time; cumulative seconds, see
        :func:`zero_loop_time`)."""
        # real time: sample stamp -> matching command received here [s] (executor thread)
        self.command_latency = SampleWindow(16384)  # a 10 s diagnostics window at 1 kHz
        self._stop = threading.Event()
        self._answer = threading.Event()
        self._thread: threading.Thread | None = None
        self._zeros = np.zeros(N_LEGS)
        self._sim_wall_s = 0.5 * config.period_s  # running mean of one simulated period
        self._sim_wall_dev_s = 0.0  # and of its absolute deviation
        self._next_error_log = 0.0
        self._shutting_down = shutting_down
        # Initial sample with the motors off, taken now (not in the loop) so one-off costs of
        # the first exchange (e.g. JIT compilation in the simulator) do not disturb the loop.
        self._initial_sample = self.exchange(self._zeros, False)

    # -- life cycle (node thread) -----------------------------------------------------------

    def start(self) -> None:
        target = self._run_lockstep if self.config.lockstep else self._run_realtime
        self._thread = threading.Thread(target=self._run_guarded, args=(target,),
                                        name='device_loop', daemon=True)
        self._thread.start()

    def set_active(self, active: bool) -> None:
        """Enable or disable motor output; the watchdog restarts, so an old command is never
        applied after a re-activation."""
        if active:
            self.gate.reset()
            self.active = True
        else:
            self.active = False
            self.gate.reset()

    def stop(self) -> None:
        """Stop the thread (the node then closes the backend)."""
        self.active = False
        self._stop.set()
        self._answer.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # -- commands (executor thread) ---------------------------------------------------------

    def submit_command(self, names: Sequence[str], efforts: Sequence[float],
                       stamp_s: float | None, received_s: float) -> None:
        """A command stamped ``stamp_s`` (None: its stamp is no valid time, rejected)."""
        self.gate.submit(names, efforts, stamp_s, received_s)
        if self._take_commands is None:
            self._answer.set()  # wake the loop; it checks the gate itself
        if not self.config.lockstep and stamp_s is not None:
            self.command_latency.add(received_s - stamp_s)

    def reject_malformed(self) -> None:
        self.gate.reject_malformed()

    def _wait_command(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for a command (taken here, or submitted by another
        thread); True when one came."""
        take = self._take_commands
        if take is not None:
            return take(timeout_s) > 0
        came = self._answer.wait(timeout_s)
        self._answer.clear()
        return came

    def _take_queued(self) -> None:
        """Submit the commands that came while this thread slept or simulated, before the next
        sample is published: a late answer then counts for the sample it answers."""
        if self._take_commands is not None:
            self._take_commands(0.0)

    # -- the loop thread --------------------------------------------------------------------

    def _run_guarded(self, target: Callable[[], None]) -> None:
        try:
            target()
        except Exception as exc:  # noqa: BLE001 - any failure must stop the device loop
            if self._stop.is_set() or self._shutting_down():
                return  # shutting down: publishers may already be gone
            self.failure = f'device loop failed: {type(exc).__name__}: {exc}'
            self._log.fatal(self.failure)
            self.active = False
            try:
                self.backend.exchange(self._zeros, False)
            except Exception:  # noqa: BLE001, S110 - best effort before reporting
                pass
            self.failed.set()

    def exchange(self, setpoints: np.ndarray, enabled: bool,
                 update: tuple[np.ndarray, float] | None = None) -> LegSample | None:
        """One backend exchange; ``update`` = (set-points, seconds into the period) of a
        command that arrived during the period (simulating backends only). A backend error
        is counted and gives None."""
        try:
            if update is not None:
                return self.backend.exchange_with_update(setpoints, enabled, *update)
            return self.backend.exchange(setpoints, enabled)
        except BoardTimeoutError as exc:
            self.counters['backend_timeouts'] += 1
            self.last_backend_error = str(exc)
        except BackendError as exc:
            self.counters['backend_errors'] += 1
            self.last_backend_error = str(exc)
            now = time.monotonic()
            if now >= self._next_error_log:
                self._next_error_log = now + BACKEND_ERROR_LOG_PERIOD_S
                self._log.error(f'backend: {exc}')
        return None

    def _limits_reached(self, steps: int, device_time_ns: int) -> bool:
        config = self.config
        return (config.max_steps > 0 and steps >= config.max_steps) or (
            config.duration_ns > 0 and device_time_ns >= config.duration_ns
        )

    def _run_realtime(self) -> None:
        config, gate = self.config, self.gate
        period_ns = config.period_ns
        period_s = config.period_s
        set_thread_name('device_loop')  # its own line in top -H and /proc (the benchmark)
        # Sleep to the deadline without the default 50 us timer slack (SCHED_FIFO has none).
        set_timer_slack(1e-6)
        try_fifo_priority(config.realtime_priority, self._log, what='the device loop')
        self.pacer = pacer = LoopPacer(
            period_s,
            busy_wait_s=config.busy_wait,
            adaptive_margin=config.busy_wait_adaptive,
            resync_after=max(1.0, config.max_catch_up / period_s),
        )
        zeros = self._zeros
        first_ns: int | None = None
        steps = 0
        # A simulator's sample describes the end of the period it just ran: publish it when
        # that time comes (the next deadline), then simulate the period once its answer is in.
        deferred = bool(getattr(self.backend, 'advances_plant', False))
        pending: LegSample | None = None
        pacer.start()
        t_start = time.monotonic()
        while not self._stop.is_set():
            lateness = pacer.wait()
            woke = time.monotonic()
            now_ns = time.time_ns()
            self._take_queued()
            active = self.active
            if deferred and pending is not None:
                self._emit_sample(pending, now_ns)
                steps += 1
                pending = None
                sample = self._simulate_period(now_ns / NS_PER_S, woke - lateness, active)
            else:
                setpoints = self._guarded(gate.setpoints(now_ns / NS_PER_S)) if active else zeros
                begin = time.monotonic()
                sample = self.exchange(setpoints, active)
                self.loop_time['exchange_s'] += time.monotonic() - begin
            self.loop_time['busy_wait_s'] = pacer.spin_s
            if sample is None:
                continue
            if deferred:
                pending = sample
            else:
                self._emit_sample(sample, now_ns)
                steps += 1
            if first_ns is None:
                first_ns = now_ns
            if steps and self._limits_reached(steps, now_ns - first_ns + period_ns):
                self._finish(f'{steps} cycles done, {time.monotonic() - t_start:.3f} s, '
                             f'pacer {pacer.statistics()}')
                return

    def _simulate_period(self, stamp_s: float, deadline: float,
                         active: bool) -> LegSample | None:
        """Simulate the period that starts at the sample just published (``stamp_s``, wall
        clock; ``deadline``: monotonic time of that deadline).

        A board applies a command when it arrives, mid-period. So wait for the answer to the
        sample -- at most ``answer_wait``, and no longer than still lets the simulation end by
        the next deadline -- and let the set-points switch at its arrival time. While this
        thread waits, the executor thread has a core to take the command (on 2 cores the
        simulation used to run then, and delayed it). A later answer applies from the next
        period on (counted in ``late_answers``)."""
        gate = self.gate
        held = self._guarded(gate.setpoints(stamp_s)) if active else self._zeros
        if not active:
            return self.exchange(held, False)
        # start no later than lets a slow simulated period (mean + 3 mean deviations) end by
        # the next deadline
        slow_s = self._sim_wall_s + 3.0 * self._sim_wall_dev_s
        wait_s = min(self.config.answer_wait, self.config.period_s - slow_s - 2e-5)
        # from the deadline, not from the (possibly late) wake-up: a loop that woke late waits
        # less and is back on time by the next deadline, instead of carrying the lateness over
        # (wake late, wait the whole answer_wait, end the period late, wake late again)
        latest = deadline + max(0.0, wait_s)
        received = gate.answer_received(stamp_s)
        while received is None and not self._stop.is_set():
            remaining = latest - time.monotonic()
            if remaining <= 0.0:
                break
            self._wait_command(remaining)
            received = gate.answer_received(stamp_s)
        if received is not None and received - stamp_s > max(0.0, wait_s):
            # it came after the cut-off, and this thread saw it only because it ran late
            # itself (a starved loop): it applies from the next period, as any late answer
            received = None
        update = None
        if received is None:
            self.counters['late_answers'] += 1
        else:
            update = (self._guarded(gate.setpoints(received)), received - stamp_s)
        begin = time.monotonic()
        sample = self.exchange(held, True, update)
        end = time.monotonic()
        self.loop_time['answer_wait_s'] += begin - deadline
        self.loop_time['exchange_s'] += end - begin
        error = end - begin - self._sim_wall_s
        self._sim_wall_s += 0.05 * error
        self._sim_wall_dev_s += 0.05 * (abs(error) - self._sim_wall_dev_s)
        return sample

    def _guarded(self, setpoints: np.ndarray) -> np.ndarray:
        """The gate's set-points through the TCP guard (at the newest sample's pose)."""
        sample = self._guard_sample
        if sample is None or not setpoints.any():
            return setpoints
        return self.guard.limit(setpoints, sample.positions_m, sample.velocities_m_s)

    def _publish_engagement(self) -> None:
        """Tell the controller (topic ``engagement``) when the engagement state changed, and
        again every ENGAGEMENT_REPUBLISH_S."""
        state = self.gate.engagement
        now = time.monotonic()
        if (state != self._engagement_published
                or now - self._engagement_published_at >= ENGAGEMENT_REPUBLISH_S):
            self._engagement_published = state
            self._engagement_published_at = now
            publish = getattr(self._outputs, 'publish_engagement', None)
            if publish is not None:
                publish(state)

    def _emit_sample(self, sample: LegSample, now_ns: int) -> None:
        """Publish a real-time sample stamped ``now_ns`` and count the cycle."""
        self.gate.set_sample_stamp(now_ns / NS_PER_S)
        self.last_sample_ns = now_ns
        self._guard_sample = sample
        self._publish_engagement()
        begin = time.monotonic()
        self._outputs.publish_sample(sample, now_ns)
        self.loop_time['publish_s'] += time.monotonic() - begin
        with self.stats_lock:
            self.monitor.tick(time.monotonic())
            self.counters['cycles'] += 1

    def _run_lockstep(self) -> None:
        config, gate, monitor, outputs = self.config, self.gate, self.monitor, self._outputs
        period_ns = config.period_ns
        republish_s = config.lockstep_republish_period
        zeros = self._zeros
        step = 1
        t_ns = period_ns
        sample = self._initial_sample  # taken at configure, motors off
        while sample is None and not self._stop.is_set():
            sample = self.exchange(zeros, False)
        # Discovery of a new process takes a moment: a subscriber counted on the graph may not
        # be matched to this publisher yet, and would miss the first steps.
        wanted = config.lockstep_wait_for_subscribers
        while not self._stop.is_set() and outputs.sample_subscribers() < wanted:
            self._stop.wait(0.01)
        while not self._stop.is_set():
            self._take_queued()  # what came during the exchange answers the previous step
            t_s = t_ns / NS_PER_S
            gate.set_sample_stamp(t_s)  # from here on only an answer to t_ns counts
            self.last_sample_ns = t_ns
            outputs.publish_clock(t_ns)
            self._guard_sample = sample
            self._publish_engagement()
            outputs.publish_sample(sample, t_ns)
            with self.stats_lock:
                monitor.tick(time.monotonic())
                self.counters['cycles'] += 1
            last = self._limits_reached(step, t_ns)
            published = time.monotonic()
            # The gate decides (under its lock) whether t_ns is answered; the event only
            # wakes this thread early.
            while not self._stop.is_set() and not gate.answered(t_s):
                if self._wait_command(republish_s):
                    continue
                if last and time.monotonic() - published >= 1.0:
                    break
                # Nobody answered (yet): show the current step again.
                outputs.publish_clock(t_ns)
                outputs.publish_sample(sample, t_ns)
                self.counters['republished'] += 1
            if self._stop.is_set():
                return
            if last:
                self._finish(f'{step} steps done')
                return
            active = self.active
            setpoints = self._guarded(gate.setpoints(t_ns / NS_PER_S)) if active else zeros
            new_sample = self.exchange(setpoints, active)
            if new_sample is None:
                continue  # re-publishes this step; the next answer retries
            sample = new_sample
            step += 1
            t_ns += period_ns

    def _finish(self, why: str) -> None:
        self._log.info(f'finished: {why}')
        self.active = False
        self.exchange(self._zeros, False)
        # A recorder may still be catching up: samples not yet acknowledged would be lost
        # with this process's publisher history.
        unacked = self._outputs.flush(FINISH_ACK_TIMEOUT_S)
        if unacked:
            self._log.warning(f'exiting with unacknowledged samples on {", ".join(unacked)} '
                              f'after {FINISH_ACK_TIMEOUT_S} s')
        self.finished.set()
