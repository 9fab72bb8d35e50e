"""control_node: the 1 kHz control loop of the haptic device (seed paper, section 4, Fig. 7).

Each ``leg_states`` message drives one cycle of :class:`haptic_control.controller.Controller`
and is answered by ``current_command`` (same stamp), then ``measured_cp``/``measured_cv``/
``measured_cf``. ``servo_cf`` (Fe at the TCP, base frame) is the reference. All topic names are
relative; see docs/interfaces.md. Every parameter is declared in control_node_parameters.yaml
(next to this module); :class:`haptic_common.parameters.ParameterBinding` declares them.

The two 1 kHz inputs (``leg_states``, ``servo_cf``) are taken raw by the node's input thread
(:mod:`haptic_common.raw_intake`, helper node ``<name>_intake``), not by the executor: the
executor's callback per message cost more CPU than the cycle (README, "The whole graph in real
time"). So is the driver's ``engagement``, taken before the ``leg_states`` queued with it: the
controller must know that the driver stopped applying its commands before it steps on samples
that show it (a loaded machine that delayed the executor's callback by 30-60 cycles after a
stall let the integrator wind up to its limit meanwhile, held it, and the driver's ramp then
pushed the hand with +44 N; issue 13). The executor (main thread) serves the rest: parameters,
diagnostics; ``_lock`` keeps the two threads off the controller's state at the same time.
In-process, a caller that spins the executor itself takes the inputs with
:meth:`ControlNode.poll`.
"""

from __future__ import annotations

import copy
from dataclasses import fields
import math
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String as StringMsg

from haptic_common import contract
from haptic_common.cdr import (
    JS_MALFORMED,
    JS_OK,
    CdrError,
    JointStateReader,
    RawTemplate,
    parse_wrench_stamped,
)
from haptic_common.contract import BASE_FRAME, LEG_NAMES
from haptic_common.engagement import DISENGAGED
from haptic_common.engagement import STATES as ENGAGEMENT_STATES
from haptic_common.gc_pauses import process_gc_pauses
from haptic_common.node import make_executor, run_node, running
from haptic_common.parameter_spec import config_from
from haptic_common.parameters import ParameterBinding
from haptic_common.qos import (
    DEPTH_OVERRIDES,
    INPUT_QOS,
    LATCHED_QOS,
    STREAM_INPUT_OVERRIDES,
    stream_input_qos,
    stream_qos,
)
from haptic_common.raw_intake import RawIntake
from haptic_common.realtime import (
    set_thread_name,
    try_cpu_affinity,
    try_fifo_priority,
)
from haptic_common.validation import stamp_problem, stamp_seconds, values_problem
from haptic_control.controller import CONTROL_NODE_PARAMETERS, Controller, ControllerConfig
from haptic_model import DeviceModel, default_config_path
from haptic_model.calibration import DeviceCalibration
from haptic_model.stats import SampleWindow

_BASE_BYTES = BASE_FRAME.encode()
_NAMES = list(LEG_NAMES)

_CONTROLLER_FIELDS = frozenset(f.name for f in fields(ControllerConfig))
POSITION_MARGIN_M = 0.02
"""A leg position further than this outside its stroke is no measurement (rejected)."""
CURRENT_LIMIT_FACTOR = 4.0
"""A measured current above this times the amplifier limit is no measurement (rejected)."""
TIME_BASE_RESET_S = 0.2
"""s (wall): leg_states older than the newest accepted one for this long are a new time base."""
REFERENCE_LIMIT = 1e4
"""N, N m: a servo_cf value beyond this is no wrench for a hand-held device (rejected)."""


def _validate_parameters(values: dict, changed: dict) -> str | None:
    """On-set: the controller's own rules across parameters (e.g. the derating ramp)."""
    if not _CONTROLLER_FIELDS.intersection(changed):
        return None
    try:
        config_from(ControllerConfig, values).validate()
    except (ValueError, TypeError) as err:
        return str(err)
    return None


class ControlNode(Node):
    """Subscribes leg_states and servo_cf, publishes current_command and the measured_* topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__('control_node', **kwargs)
        self.parameters = ParameterBinding(self, CONTROL_NODE_PARAMETERS,
                                           validate=_validate_parameters,
                                           apply=self._apply_parameters)
        values = self.parameters.values
        path = values['device_config'] or str(default_config_path('device.yaml'))
        self.device = DeviceModel.from_yaml(path)
        self.calibration = DeviceCalibration.load(values['calibration_file'], self.device)
        config = config_from(ControllerConfig, values)
        # Not engaged until the driver says so (topic engagement, latched): no integration and
        # no dynamics contribution while the driver applies nothing or only a part.
        self.controller = Controller(self.device, config, self.calibration,
                                     engagement=DISENGAGED)
        self._warm_up(config)
        self._sync = values['sync_servo_cf']
        self._sync_timeout = values['sync_timeout']
        self._stamp_tolerance = values['stamp_tolerance']
        self._backwards_since: float | None = None
        # Plausible leg_states: positions within the stroke +- this, currents within this.
        low, high = self.device.stroke
        self._position_range = (low - POSITION_MARGIN_M, high + POSITION_MARGIN_M)
        self._current_limit = CURRENT_LIMIT_FACTOR * self.device.amplifier.max_current

        # with sim time a deeper history (haptic_common.qos: a lockstep recorder's repairs)
        stream = stream_qos(bool(self.get_parameter('use_sim_time').value))
        self._cmd_pub = self.create_publisher(JointState, contract.CURRENT_COMMAND, stream)
        self._cp_pub = self.create_publisher(PoseStamped, contract.MEASURED_CP, stream)
        self._cv_pub = self.create_publisher(TwistStamped, contract.MEASURED_CV, stream)
        self._cf_pub = self.create_publisher(WrenchStamped, contract.MEASURED_CF, stream)
        self._diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, INPUT_QOS)
        # Raw (serialised) in and out: rclpy's message conversion costs more than the control
        # computation (see haptic_common.cdr and the README's benchmark section); taken by the
        # input thread, not the executor (module docstring).
        # Best effort (haptic_common.qos): reliable and best-effort publishers are both heard.
        self._lock = threading.Lock()
        self._intake = RawIntake(self, 'intake')
        # The driver's engagement state (latched): first, so that each drain takes it before
        # the leg_states queued with it (module docstring). Until it is heard the controller
        # takes the commands as not applied (no integration, no estimate-driven terms).
        self._engagement = 'unknown'
        self._intake.subscribe(StringMsg, contract.ENGAGEMENT, copy.copy(LATCHED_QOS),
                               self._take_engagement, DEPTH_OVERRIDES)
        self._intake.subscribe(JointState, contract.LEG_STATES, stream_input_qos(),
                               self._take_leg_states, STREAM_INPUT_OVERRIDES)
        self._intake.subscribe(WrenchStamped, contract.SERVO_CF, stream_input_qos(),
                               self._take_servo_cf, STREAM_INPUT_OVERRIDES)

        cmd = JointState()
        cmd.name = list(_NAMES)
        self._cmd_raw = RawTemplate(cmd, [('effort', 6)])
        cp, cv, cf = PoseStamped(), TwistStamped(), WrenchStamped()
        for msg in (cp, cv, cf):
            msg.header.frame_id = BASE_FRAME
        self._cp_raw = RawTemplate(cp, [f'pose.position.{a}' for a in 'xyz']
                                   + [f'pose.orientation.{a}' for a in 'xyzw'])
        self._cv_raw = RawTemplate(cv, [f'twist.linear.{a}' for a in 'xyz']
                                   + [f'twist.angular.{a}' for a in 'xyz'])
        self._cf_raw = RawTemplate(cf, [f'wrench.force.{a}' for a in 'xyz']
                                   + [f'wrench.torque.{a}' for a in 'xyz'])
        self._reader = JointStateReader(LEG_NAMES)

        # Lockstep synchronisation with servo_cf.
        self._last_cp_stamp: tuple[int, int] | None = None
        self._last_cf_stamp: tuple[int, int] | None = None
        self._pending: bytes | None = None
        self._pending_since = 0.0
        self._servo_seen = False
        self._sample_time = -math.inf  # stamp of the latest processed leg_states [s]

        # Diagnostics.
        self._arrivals = SampleWindow()
        self._compute = SampleWindow()
        # leg_states stamp -> current_command published [s]; only with wall-clock stamps (a
        # real-time driver), not with simulated time
        self._command_latency = SampleWindow()
        self._wall_stamps = not self.get_parameter('use_sim_time').value
        self._last_arrival: float | None = None
        self._fk_iter_max = 0
        self._fk_residual_max = 0.0
        self._measure_min = 1.0
        self._rejected_legs = 0
        self._rejected_servo = 0
        self._sync_timeouts = 0
        self._repeated_samples = 0
        """Samples with the stamp just answered (lockstep re-publishes an unanswered step):
        answered again with the same command, the controller not stepped."""
        self._answered_stamp: tuple[int, int] | None = None
        self._window_start = time.perf_counter()
        period = values['diagnostics_period']
        self._diag_timer = self.create_timer(period, self._publish_diagnostics)

    def _warm_up(self, config: ControllerConfig) -> None:
        """Compile (or load from numba's cache) every kernel before the first real sample."""
        scratch = Controller(self.device, config, self.calibration)
        for n in range(3):
            scratch.step(n * 1e-3, self.device.home_legs, np.zeros(6))
        msg = JointState()
        msg.name = list(_NAMES)
        msg.position = list(self.device.home_legs)
        msg.effort = [0.0] * 6
        JointStateReader(LEG_NAMES).read(serialize_message(msg))

    # -- parameters ------------------------------------------------------------------------

    def _apply_parameters(self, changed: dict) -> None:
        """Post-set: the values were validated by :func:`_validate_parameters`."""
        with self._lock:
            self._apply_parameters_locked(changed)

    def _apply_parameters_locked(self, changed: dict) -> None:
        controller_changes = {k: v for k, v in changed.items() if k in _CONTROLLER_FIELDS}
        if controller_changes:
            self.controller.update_config(**controller_changes)
        if 'sync_servo_cf' in changed:
            self._sync = changed['sync_servo_cf']
        if 'sync_timeout' in changed:
            self._sync_timeout = changed['sync_timeout']
        if 'strategy' in changed:
            self.get_logger().info(f'strategy -> {changed["strategy"]} (bumpless ramp)')

    # -- inputs ----------------------------------------------------------------------------

    def _now(self) -> float:
        """The local clock [s]: ROS time (/clock with use_sim_time, else system time)."""
        if self._wall_stamps:
            return time.time()
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject_servo(self, reason: str) -> None:
        self._rejected_servo += 1
        self.controller.stats.reject(f'servo_cf.{reason}')

    def _on_servo_cf(self, data: bytes) -> None:
        # Every check before any state changes: a rejected sample changes nothing.
        try:
            sec, nanosec, frame, values = parse_wrench_stamped(data)
        except CdrError:
            self._reject_servo('malformed')
            return
        if frame and frame != _BASE_BYTES:
            self._reject_servo('wrong_frame')
            return
        reason = stamp_problem(sec, nanosec, self._now(), self._stamp_tolerance)
        if reason is None and self._sample_time > -math.inf:
            t = stamp_seconds(sec, nanosec)
            if t < self._sample_time - self._stamp_tolerance:
                reason = 'stale'
        if reason is None:
            reason = values_problem(values, REFERENCE_LIMIT)
        if reason is not None:
            self._reject_servo(reason)
            return
        # Freshness: the arrival, on the clock of the (validated) samples.
        self.controller.set_reference(values, self._sample_time)
        self._servo_seen = True
        self._last_cf_stamp = (sec, nanosec)
        pending = self._pending
        if pending is not None and self._last_cf_stamp == self._last_cp_stamp:
            self._pending = None
            self._cycle(pending)

    def _take_servo_cf(self, data: bytes, _received_s: float) -> None:
        with self._lock:
            self._on_servo_cf(data)

    def _take_leg_states(self, data: bytes, _received_s: float) -> None:
        with self._lock:
            self._on_leg_states(data)

    def _take_engagement(self, data: bytes, _received_s: float) -> None:
        try:
            state = deserialize_message(data, StringMsg).data
        except Exception:  # noqa: BLE001 - rclpy raises several types for bad bytes
            self.controller.stats.reject('engagement.malformed')
            return
        with self._lock:
            self._engagement_changed(state)

    def _engagement_changed(self, state: str) -> None:
        if state not in ENGAGEMENT_STATES:
            self.controller.stats.reject('engagement.unknown_state')
            return
        if state != self._engagement:
            # debug: a loaded machine trips (and re-engages) the driver many times a minute
            self.get_logger().debug(f'driver engagement: {state}')
        self._engagement = state
        self.controller.set_engagement(state)

    def _on_leg_states(self, msg: bytes) -> None:
        now = time.perf_counter()
        if self._last_arrival is not None:
            self._arrivals.add(now - self._last_arrival)
        self._last_arrival = now
        if self._sync and self._servo_seen and self._last_cp_stamp is not None:
            if self._last_cf_stamp != self._last_cp_stamp:
                if self._pending is not None:  # a newer sample overtakes: answer the old one
                    self._cycle(self._pending)
                self._pending = msg
                self._pending_since = now
                return
        self._cycle(msg)

    def poll(self) -> None:
        """Take the queued inputs without waiting (in-process callers that spin the executor
        themselves) and release an expired pending cycle."""
        self._intake.drain()
        self.release_expired()

    def wait_for_inputs(self) -> None:
        """The input thread's step: wait for ``leg_states``/``servo_cf`` (the GIL released),
        handle them, release a pending (sync_servo_cf) cycle whose bounded wait has expired."""
        self._intake.wait(0.001 if self._pending is not None else 0.05)
        self.release_expired()

    def release_expired(self) -> None:
        """Release a pending (sync_servo_cf) cycle whose bounded wait has expired."""
        if self._pending is not None and (
            time.perf_counter() - self._pending_since > self._sync_timeout
        ):
            with self._lock:
                pending, self._pending = self._pending, None
                if pending is not None:
                    self._sync_timeouts += 1
                    self._cycle(pending)

    @property
    def waiting(self) -> bool:
        return self._pending is not None

    # -- the cycle -------------------------------------------------------------------------

    def _leg_states_problem(self, status: int) -> str | None:
        """Why the sample just read cannot be used (haptic_common.validation), or None."""
        if status != JS_OK:
            return 'bad_layout'
        reader = self._reader
        sec, nanosec = reader.stamp.tolist()
        reason = stamp_problem(sec, nanosec, self._now(), self._stamp_tolerance)
        if reason is not None:
            return reason
        if stamp_seconds(sec, nanosec) < self._sample_time:  # equal: a re-published step
            # A lone old sample is dropped; a new time base (a restarted lockstep driver
            # starts again at 0) is taken once it has lasted TIME_BASE_RESET_S.
            now = time.monotonic()
            if self._backwards_since is None:
                self._backwards_since = now
            if now - self._backwards_since < TIME_BASE_RESET_S:
                return 'out_of_order'
            self.get_logger().warning('leg_states stamps went back for good: new time base')
        self._backwards_since = None
        positions, currents = reader.positions, reader.efforts
        low, high = self._position_range
        limit = self._current_limit
        # (NaN fails every comparison: one test covers finite and in range; plain floats,
        # not four numpy reductions on six values, 1 kHz)
        if (all(low <= x <= high for x in positions.tolist())
                and all(-limit <= i <= limit for i in currents.tolist())):
            return None
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(currents))):
            return 'non_finite'
        return 'out_of_range'

    def _cycle(self, data: bytes) -> None:
        start = time.perf_counter()
        ctrl = self.controller
        reader = self._reader
        status = reader.read(data)
        reason = 'malformed' if status == JS_MALFORMED else self._leg_states_problem(status)
        if reason is not None:
            # Not answered, nothing changes: the driver keeps the last command until its
            # watchdog, and lockstep re-publishes the step.
            self._rejected_legs += 1
            ctrl.stats.reject(f'leg_states.{reason}')
            return
        sec, nanosec = reader.stamp.tolist()
        if (sec, nanosec) == self._answered_stamp:
            # The step again (lockstep re-publishes a step whose answer it has not seen):
            # the same answer. Stepping the controller with dt = 0 would be a bad period and
            # restart its estimator, so a loaded machine would change a lockstep run.
            self._repeated_samples += 1
            self._cmd_pub.publish(self._cmd_raw.fill(sec, nanosec,
                                                     ctrl.current_command.tolist()))
            return
        t = sec + nanosec * 1e-9
        self._sample_time = t
        # False: a safe zero-current answer (zero_current_cycles, by cause), not a rejection
        ok = ctrl.step(t, reader.positions, reader.efforts)
        self._cmd_pub.publish(self._cmd_raw.fill(sec, nanosec, ctrl.current_command.tolist()))
        self._answered_stamp = (sec, nanosec)
        if self._wall_stamps:
            self._command_latency.add(time.time() - (sec + nanosec * 1e-9))
        if ok:
            self._cp_pub.publish(self._cp_raw.fill(sec, nanosec, ctrl.tcp_pose.tolist()))
            self._last_cp_stamp = (sec, nanosec)
            self._cv_pub.publish(self._cv_raw.fill(sec, nanosec, ctrl.tcp_twist.tolist()))
            self._cf_pub.publish(self._cf_raw.fill(sec, nanosec,
                                                   ctrl.measured_wrench.tolist()))
            stats = ctrl.stats
            if stats.fk_iterations > self._fk_iter_max:
                self._fk_iter_max = stats.fk_iterations
            if stats.fk_residual > self._fk_residual_max:
                self._fk_residual_max = stats.fk_residual
            if stats.singularity_measure < self._measure_min:
                self._measure_min = stats.singularity_measure
        self._compute.add(time.perf_counter() - start)

    # -- diagnostics -----------------------------------------------------------------------

    def destroy_node(self) -> None:
        self._intake.destroy()
        super().destroy_node()

    def _publish_diagnostics(self) -> None:
        with self._lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self) -> None:
        now = time.perf_counter()
        elapsed = max(now - self._window_start, 1e-9)
        arrivals = self._arrivals.values()
        compute = self._compute.values()
        stats = self.controller.stats
        status = DiagnosticStatus(name='control_node: control loop', hardware_id='haptic_device')
        level = DiagnosticStatus.OK
        message = 'ok'
        if self._compute.count == 0:
            level, message = DiagnosticStatus.WARN, 'no leg_states'
        elif stats.zero_current or self._rejected_legs or self._rejected_servo:
            level, message = DiagnosticStatus.WARN, 'inputs rejected or zero current sent'
        status.level, status.message = level, message

        def pct(values, q):
            return float(np.percentile(values, q)) if values.size else 0.0

        values = {
            'strategy': self.controller.config.strategy,
            'driver_engagement': self._engagement,
            'integrator_held': self.controller.integrator_held,
            'loop_rate_hz': self._compute.count / elapsed,
            'period_mean_ms': 1e3 * float(arrivals.mean()) if arrivals.size else 0.0,
            'jitter_std_ms': 1e3 * float(arrivals.std()) if arrivals.size else 0.0,
            'period_max_ms': 1e3 * float(arrivals.max()) if arrivals.size else 0.0,
            'compute_median_us': 1e6 * pct(compute, 50),
            'compute_p99_us': 1e6 * pct(compute, 99),
            'compute_max_us': 1e6 * float(compute.max()) if compute.size else 0.0,
            'command_latency_median_ms': 1e3 * self._command_latency.percentile(50),
            'command_latency_p99_ms': 1e3 * self._command_latency.percentile(99),
            'fk_iterations_max': self._fk_iter_max,
            'fk_residual_max_m': self._fk_residual_max,
            'fk_failures': stats.fk_failures,
            'jacobian_inverse_condition_min': self._measure_min,
            'derate_factor': stats.derate,
            'wrench_limited_cycles': stats.wrench_limited,
            'current_limited_cycles': stats.current_limited,
            'derated_cycles': stats.derated,
            'stroke_wall_cycles': stats.stroke_wall,
            'workspace_wall_cycles': stats.workspace_wall,
            'zero_current_cycles': stats.zero_current,
            'zero_current_by_cause': ','.join(f'{k}={v}'
                                              for k, v in sorted(stats.zero_causes.items())),
            'rejected_leg_states': self._rejected_legs,
            'rejected_servo_cf': self._rejected_servo,
            'rejected_by_reason': ','.join(f'{k}={v}' for k, v in sorted(stats.rejected.items())),
            'reference_weight': float(self.controller.weights[0]),
            'sync_timeouts': self._sync_timeouts,
            'repeated_samples': self._repeated_samples,
            **process_gc_pauses().statistics(),
        }
        status.values = [KeyValue(key=key, value=f'{value:.6g}' if isinstance(value, float)
                                  else str(value)) for key, value in values.items()]
        out = DiagnosticArray()
        out.header.stamp = self.get_clock().now().to_msg()
        out.status = [status]
        self._diag_pub.publish(out)
        self._arrivals.clear()
        self._compute.clear()
        self._command_latency.clear()
        self._fk_iter_max = 0
        self._fk_residual_max = 0.0
        self._measure_min = 1.0
        self._window_start = now


def spin(node: ControlNode, executor: Any, until=None) -> None:
    """The inputs on their own thread (``control_inputs``, started here: it inherits the
    process's scheduling), the executor on this one, until ``until()`` or the stop."""
    context = node.context

    def go_on() -> bool:
        return running(context) and (until is None or not until())

    failure: list[BaseException] = []

    def inputs() -> None:
        set_thread_name('control_inputs')
        try:
            while go_on():
                node.wait_for_inputs()
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread, re-raised
            failure.append(exc)

    thread = threading.Thread(target=inputs, name='control_inputs', daemon=True)
    thread.start()
    try:
        while go_on() and not failure:
            executor.spin_once(timeout_sec=0.05)
    finally:
        thread.join(timeout=1.0)
    if failure:
        raise failure[0]


def _spin(node: ControlNode, executor: Any) -> None:
    node.get_logger().info(
        f'ready: strategy {node.controller.config.strategy}, kernels compiled, '
        f'calibration: {node.calibration.source or "(no source given)"}')
    # Real-time graphs: the whole process at SCHED_FIFO realtime_priority, so that a cycle
    # runs as soon as leg_states arrives, not after whatever else shares the cores.
    if not node.get_parameter('use_sim_time').value:
        try_cpu_affinity(node.parameters['cpu_affinity'], node.get_logger(),
                         what='the control process')
        try_fifo_priority(
            node.parameters['realtime_priority'], node.get_logger(), whole_process=True,
            what='the control process')
    spin(node, executor)


def _executor_kind(argv: list[str]) -> str:
    kind = 'events'
    for arg in argv:
        if arg.startswith('--executor='):
            kind = arg.split('=', 1)[1]
    return kind


def main(args=None) -> int:
    return run_node(ControlNode, args=args, spin=_spin, name='control_node',
                    executor=lambda node: make_executor(_executor_kind(sys.argv)))


if __name__ == '__main__':
    sys.exit(main())
