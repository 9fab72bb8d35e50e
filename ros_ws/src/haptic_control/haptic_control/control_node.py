"""control_node: the 1 kHz control loop of the haptic device (seed paper, section 4, Fig. 7).

Each ``leg_states`` message drives one cycle of :class:`haptic_control.controller.Controller`
and is answered by ``current_command`` (same stamp), then ``measured_cp``/``measured_cv``/
``measured_cf``. ``servo_cf`` (Fe at the TCP, base frame) is the reference. All topic names are
relative; see docs/interfaces.md and the README's parameter table (config/control.yaml).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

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
from haptic_common.node import make_executor, run_node
from haptic_common.qos import INPUT_QOS, STREAM_QOS
from haptic_common.realtime import try_fifo_priority
from haptic_control.controller import STRATEGIES, Controller, ControllerConfig
from haptic_control.estimation import ESTIMATOR_KINDS
from haptic_model import DeviceModel, default_config_path
from haptic_model.calibration import DeviceCalibration
from haptic_model.stats import SampleWindow

_BASE_BYTES = BASE_FRAME.encode()
_NAMES = list(LEG_NAMES)

# name: (default, description, (low, high) or None). Floats, ints, bools and strings.
PARAMETERS: dict[str, tuple[object, str, tuple[float, float] | None]] = {
    'strategy': ('computed_torque_pi', f'control strategy, one of {", ".join(STRATEGIES)}; '
                 'switchable at run time (bumpless)', None),
    'transition_time': (0.05, 's, ramp of feed-forward/PI weights on a strategy change',
                        (0.0, 2.0)),
    'estimator': ('force_observer', 'leg estimator: force_observer (the measured actuator '
                  'force is an input) or alpha_beta_gamma (positions only)', None),
    'estimator_bandwidth_hz': (150.0, 'Hz, triple pole of the leg estimator', (1.0, 300.0)),
    'accel_cutoff_hz': (40.0, 'Hz, first-order low-pass on the acceleration estimate',
                        (1.0, 500.0)),
    'current_filter_hz': (200.0, 'Hz, low-pass of the measured currents (Fm of Fig. 7)',
                          (1.0, 500.0)),
    'kp': (0.3, 'A/A, proportional gain of the per-actuator current PI', (0.0, 5.0)),
    'ki': (150.0, '1/s, integral gain of the current PI', (0.0, 2000.0)),
    'integrator_limit': (2.0, 'A, clamp of each PI integrator (anti-windup)', (0.0, 8.0)),
    'inertia_compensation': (0.8, 'scale of the inertia term M X_dd of eq. (15) along the '
                             "TCP's translations (1.0 is not stable with a light grip, README)",
                             (0.0, 1.5)),
    'rotational_inertia_compensation': (0.8, 'scale of M X_dd along the rotations at the TCP',
                                        (0.0, 1.5)),
    'friction_compensation': (0.6, 'scale of the friction terms of ff() (1 = calibrated values; '
                              'below 1 a released device comes to rest)', (0.0, 1.5)),
    'friction_dead_band': (0.003, 'm/s, leg speed below which no Coulomb feed-forward acts '
                           '(no stick-slip limit cycle at rest)', (0.0, 0.1)),
    'back_emf_compensation': (1.0, 'scale of the back-EMF term of ff()', (0.0, 1.5)),
    'gravity_compensation': (True, 'include G(X) of eq. (15) in the feed-forward', None),
    'virtual_damping': (10.0, 'N s/m, damping of the TCP velocity (what a light grip needs '
                        "once the device's own is compensated)", (0.0, 500.0)),
    'rotational_virtual_damping': (0.04, 'N m s/rad, damping of the TCP angular velocity',
                                   (0.0, 10.0)),
    'contact_force_threshold': (0.1, 'N, reference force that means contact: inertia, '
                                'viscous and back-EMF compensation off', (0.0, 100.0)),
    'contact_torque_threshold': (0.005, 'N m, reference torque that means contact',
                                 (0.0, 10.0)),
    'contact_return_time': (0.1, 's, those compensations ramp back in after a contact',
                            (0.0, 5.0)),
    'max_current': (6.0, 'A, current vector scaled so that no |i| exceeds this '
                    '(capped by device amplifier.max_current)', (0.0, 8.0)),
    'max_force': (25.0, 'N, reference force limit at the TCP (whole wrench scaled)',
                  (0.0, 100.0)),
    'max_torque': (1.5, 'N m, reference torque limit (whole wrench scaled)', (0.0, 10.0)),
    'singularity_low': (0.02, 'inverse condition number of the scaled Jacobian at which '
                        'forces are fully derated', (0.0, 1.0)),
    'singularity_high': (0.06, 'inverse condition number above which forces are not derated',
                         (0.0, 1.0)),
    'stroke_margin': (0.005, 'm, soft-wall zone inside each stroke end', (0.0, 0.03)),
    'stroke_stiffness': (4000.0, 'N/m, stroke soft-wall spring per leg', (0.0, 50000.0)),
    'stroke_damping': (30.0, 'N s/m, stroke soft-wall damper per leg', (0.0, 500.0)),
    'workspace_radius': (0.045, 'm, TCP workspace sphere about the home TCP', (0.001, 0.2)),
    'workspace_stiffness': (2000.0, 'N/m, workspace soft-wall spring', (0.0, 50000.0)),
    'workspace_damping': (20.0, 'N s/m, workspace soft-wall damper', (0.0, 500.0)),
    'reference_timeout': (0.02, 's, servo_cf older than this is stale and fades out',
                          (0.0, 10.0)),
    'reference_fade_time': (0.05, 's, ramp of the reference to zero when stale (and back)',
                            (0.0, 5.0)),
    'fk_tolerance': (1e-9, 'm, forward-kinematics leg residual tolerance', (1e-13, 1e-5)),
    'fk_max_iterations': (20, 'Newton iterations allowed per cycle', (1, 100)),
    'max_period': (0.05, 's, longer gaps between leg_states re-initialise the estimator',
                   (0.002, 10.0)),
}
NODE_ONLY = {
    'device_config': ('', 'path of device.yaml; empty = the installed config/device.yaml',
                      None),
    'calibration_file': ('', "the device's calibration (force constant, amplifier static "
                         'gain, current-sensor zero, friction and back-EMF per leg, '
                         'haptic_model.calibration) as written by python -m '
                         'haptic_driver.identification; empty = the installed '
                         'config/calibration.yaml (identified on the default simulated '
                         'device); "nominal" = device.yaml\'s values (an uncalibrated device)',
                         None),
    'sync_servo_cf': (False, 'lockstep: before a cycle wait (bounded) for the servo_cf whose '
                      'stamp equals the previous measured_cp stamp', None),
    'sync_timeout': (0.05, 's wall time, longest wait for the matching servo_cf', (0.0, 5.0)),
    'diagnostics_period': (1.0, 's, period of /diagnostics', (0.05, 60.0)),
    'realtime_priority': (5, 'SCHED_FIFO priority of the whole process (DDS threads included), '
                          'set at start, with wall-clock time only (ignored with '
                          "use_sim_time); match the driver's communication_priority; "
                          '0 = normal scheduling', (0, 99)),
}
_READ_ONLY = {'device_config', 'calibration_file', 'realtime_priority'}  # at start only


def _descriptor(name: str, default: object, text: str, bounds) -> ParameterDescriptor:
    desc = ParameterDescriptor(name=name, description=text, read_only=name in _READ_ONLY)
    if isinstance(default, bool):
        desc.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        desc.type = ParameterType.PARAMETER_INTEGER
        if bounds:
            desc.integer_range = [IntegerRange(from_value=int(bounds[0]),
                                               to_value=int(bounds[1]), step=1)]
    elif isinstance(default, float):
        desc.type = ParameterType.PARAMETER_DOUBLE
        if bounds:
            desc.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                            to_value=float(bounds[1]),
                                                            step=0.0)]
    else:
        desc.type = ParameterType.PARAMETER_STRING
        if name == 'strategy':
            desc.additional_constraints = f'one of: {", ".join(STRATEGIES)}'
        elif name == 'estimator':
            desc.additional_constraints = f'one of: {", ".join(ESTIMATOR_KINDS)}'
    return desc


class ControlNode(Node):
    """Subscribes leg_states and servo_cf, publishes current_command and the measured_* topics."""

    def __init__(self, **kwargs) -> None:
        super().__init__('control_node', **kwargs)
        for name, (default, text, bounds) in {**PARAMETERS, **NODE_ONLY}.items():
            self.declare_parameter(name, default, _descriptor(name, default, text, bounds))
        path = self.get_parameter('device_config').value or str(default_config_path('device.yaml'))
        self.device = DeviceModel.from_yaml(path)
        self.calibration = DeviceCalibration.load(
            str(self.get_parameter('calibration_file').value), self.device)
        config = ControllerConfig(**{name: self.get_parameter(name).value for name in PARAMETERS})
        self.controller = Controller(self.device, config, self.calibration)
        self._warm_up(config)
        self._sync = bool(self.get_parameter('sync_servo_cf').value)
        self._sync_timeout = float(self.get_parameter('sync_timeout').value)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._cmd_pub = self.create_publisher(JointState, contract.CURRENT_COMMAND, STREAM_QOS)
        self._cp_pub = self.create_publisher(PoseStamped, contract.MEASURED_CP, STREAM_QOS)
        self._cv_pub = self.create_publisher(TwistStamped, contract.MEASURED_CV, STREAM_QOS)
        self._cf_pub = self.create_publisher(WrenchStamped, contract.MEASURED_CF, STREAM_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, INPUT_QOS)
        # Raw (serialised) in and out: rclpy's message conversion costs more than the control
        # computation (see haptic_common.cdr and the README's benchmark section).
        self.create_subscription(JointState, contract.LEG_STATES, self._on_leg_states,
                                 INPUT_QOS, raw=True)
        self.create_subscription(WrenchStamped, contract.SERVO_CF, self._on_servo_cf,
                                 INPUT_QOS, raw=True)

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
        self._window_start = time.perf_counter()
        period = float(self.get_parameter('diagnostics_period').value)
        self._diag_timer = self.create_timer(period, self._publish_diagnostics)

    def _warm_up(self, config: ControllerConfig) -> None:
        """Compile (or load from numba's cache) every kernel before the first real sample."""
        scratch = Controller(self.device, ControllerConfig(**config.__dict__), self.calibration)
        for n in range(3):
            scratch.step(n * 1e-3, self.device.home_legs, np.zeros(6))
        msg = JointState()
        msg.name = list(_NAMES)
        msg.position = list(self.device.home_legs)
        msg.effort = [0.0] * 6
        JointStateReader(LEG_NAMES).read(serialize_message(msg))

    # -- parameters ------------------------------------------------------------------------

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {}
        node_changes = {}
        for param in params:
            if param.name in PARAMETERS:
                value = param.value
                default = PARAMETERS[param.name][0]
                if isinstance(default, float) and isinstance(value, int):
                    value = float(value)
                changes[param.name] = value
            elif param.name in NODE_ONLY:
                node_changes[param.name] = param.value
        try:
            if changes:
                self.controller.update_config(**changes)
        except (ValueError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        if 'sync_servo_cf' in node_changes:
            self._sync = bool(node_changes['sync_servo_cf'])
        if 'sync_timeout' in node_changes:
            self._sync_timeout = float(node_changes['sync_timeout'])
        if 'strategy' in changes:
            self.get_logger().info(f'strategy -> {changes["strategy"]} (bumpless ramp)')
        return SetParametersResult(successful=True)

    # -- inputs ----------------------------------------------------------------------------

    def _on_servo_cf(self, data: bytes) -> None:
        try:
            sec, nanosec, frame, values = parse_wrench_stamped(data)
        except CdrError:
            self._rejected_servo += 1
            self.controller.stats.reject('reference_malformed')
            return
        if frame and frame != _BASE_BYTES:
            self._rejected_servo += 1
            self.controller.stats.reject('reference_frame')
            return
        if not self.controller.set_reference(values, self._sample_time):
            self._rejected_servo += 1
            return
        self._servo_seen = True
        self._last_cf_stamp = (sec, nanosec)
        pending = self._pending
        if pending is not None and self._last_cf_stamp == self._last_cp_stamp:
            self._pending = None
            self._cycle(pending)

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
        """Release a pending (sync_servo_cf) cycle whose bounded wait has expired."""
        if self._pending is not None and (
            time.perf_counter() - self._pending_since > self._sync_timeout
        ):
            pending, self._pending = self._pending, None
            self._sync_timeouts += 1
            self._cycle(pending)

    @property
    def waiting(self) -> bool:
        return self._pending is not None

    # -- the cycle -------------------------------------------------------------------------

    def _cycle(self, data: bytes) -> None:
        start = time.perf_counter()
        ctrl = self.controller
        reader = self._reader
        status = reader.read(data)
        if status == JS_MALFORMED:  # cannot even answer it
            self._rejected_legs += 1
            ctrl.stats.reject('leg_states_malformed')
            return
        sec, nanosec = reader.stamp.tolist()
        ok = status == JS_OK
        if ok:
            t = sec + nanosec * 1e-9
            self._sample_time = t
            ok = ctrl.step(t, reader.positions, reader.efforts)
        else:
            ctrl.stats.reject('leg_states_malformed')
            ctrl.zero_output()
        if not ok:
            self._rejected_legs += 1
        self._cmd_pub.publish(self._cmd_raw.fill(sec, nanosec, ctrl.current_command.tolist()))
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

    def _publish_diagnostics(self) -> None:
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
            'rejected_leg_states': self._rejected_legs,
            'rejected_servo_cf': self._rejected_servo,
            'rejected_by_reason': ','.join(f'{k}={v}' for k, v in sorted(stats.rejected.items())),
            'reference_weight': float(self.controller.weights[0]),
            'sync_timeouts': self._sync_timeouts,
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
    """spin_once until ``until()``; a cycle waiting for its servo_cf (``sync_servo_cf``) is
    released by :meth:`ControlNode.poll` after every spin."""
    context = node.context
    while context.ok() and (until is None or not until()):
        executor.spin_once(timeout_sec=0.001 if node.waiting else 0.05)
        node.poll()


def _spin(node: ControlNode, executor: Any) -> None:
    node.get_logger().info(
        f'ready: strategy {node.controller.config.strategy}, kernels compiled, '
        f'calibration: {node.calibration.source or "(no source given)"}')
    # Real-time graphs: the whole process at SCHED_FIFO realtime_priority, so that a cycle
    # runs as soon as leg_states arrives, not after whatever else shares the cores.
    if not node.get_parameter('use_sim_time').value:
        try_fifo_priority(int(node.get_parameter('realtime_priority').value), node.get_logger(),
                          whole_process=True, what='the control process')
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
