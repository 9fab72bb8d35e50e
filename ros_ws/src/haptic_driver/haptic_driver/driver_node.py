"""ROS 2 driver node of the 6-PSU haptic device (``ros2 run haptic_driver driver_node``).

A lifecycle node (``rclpy.lifecycle.Node``); with ``autostart`` (default) it configures and
activates itself, so a plain ``ros2 run`` drives the device. All topic names are relative
(``--ros-args -r __ns:=/haptic`` moves the device), except ``/clock`` and ``/diagnostics``.

Topics (see docs/interfaces.md):

* publishes ``leg_states`` (sensor_msgs/JointState, leg_1..leg_6): position [m], velocity
  [m/s], effort = measured motor current [A], one stamp = sample time, every device cycle;
* subscribes ``current_command`` (sensor_msgs/JointState, best effort: hears reliable and
  best-effort publishers): effort = current set-points [A], header.stamp = stamp of the
  ``leg_states`` it answers (or the client's clock, real time; docs/interfaces.md); taken by
  the device loop's thread itself, not by the executor (:mod:`haptic_common.raw_intake`,
  through a helper node ``<name>_command_intake``);
* publishes ``sim/interaction_wrench`` (WrenchStamped) and ``sim/true_pose`` (PoseStamped),
  ground truth of the simulated device, every cycle (sim backend only);
* publishes ``engagement`` (std_msgs/String, latched) on every change of the engagement state
  (:mod:`haptic_common.engagement`: the set-points are ramped in over
  ``engagement_ramp_time`` after a start or a trip; the controller holds its integrator
  unless ``engaged``), and again every 0.5 s (a controller that heard another publisher's
  state follows the driver's again);
* publishes ``/clock`` (rosgraph_msgs/Clock) in lockstep mode;
* publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period``.

Life cycle: *configure* builds the backend from the parameters (:mod:`.backend_factory`),
starts it and the device loop (:class:`haptic_driver.device_loop.DeviceLoop`, its own thread:
real time on wall-clock deadlines, or lockstep with the controller); from then on the loop
exchanges with the device every cycle and publishes ``leg_states``. Motor output is enabled
only while *active*; otherwise zeros are sent with ``enabled=False``. Activation and
deactivation reset the watchdog, so an old command is never applied after a re-activation.
*cleanup*/*shutdown* stop the loop and close the backend (which leaves the device safe).
Parameters (``driver_node_parameters.yaml``) are read on configure and locked while
configured.

``max_steps`` / ``duration`` (0 = unlimited) end the run: after the last sample (in lockstep:
after its answer arrived, or 1 s) the node sets :attr:`DriverNode.finished` and ``main``
exits with status 0.

Safety (module :mod:`haptic_driver.safety`): commands are validated (length, names, finite,
a valid stamp, not stale or from the future: the stamp of the sample it answers, or in real
time the client's own clock within ``clock_skew_tolerance``) and clamped to ``max_current``; a
watchdog fades the currents linearly to zero over ``fade_time`` when no valid command arrived for
``command_timeout``, so zero is reached ``command_timeout + fade_time`` after the last valid
command's sample at the latest.

This module is the ROS wiring only: parameters, publishers, the subscription, the life cycle
and ``main``.
"""

from __future__ import annotations

from pathlib import Path
import sys
import threading
import time
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
import rclpy.lifecycle
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_msgs.msg import String as StringMsg

from haptic_common import contract
from haptic_common.cdr import JS_OK, JointStateReader, RawTemplate
from haptic_common.contract import LEG_NAMES
from haptic_common.gc_pauses import freeze_heap, process_gc_pauses
from haptic_common.node import (
    DELIVER_ON_STOP_S,
    deliver_published,
    make_executor,
    run_node,
    spin_until,
)
from haptic_common.parameter_spec import InvalidParameterError, config_from
from haptic_common.parameters import ParameterBinding
from haptic_common.qos import (
    INPUT_QOS,
    LATCHED_QOS,
    STREAM_INPUT_OVERRIDES,
    stream_input_qos,
    stream_qos,
)
from haptic_common.raw_intake import RawIntake
from haptic_common.realtime import (
    CpuListError,
    try_cpu_affinity,
    try_fifo_priority,
)

from .backend import BackendError, LegSample
from .backend_factory import BackendFactory, make_backend
from .device_loop import DeviceLoop
from .diagnostics import ERROR, OK, WARN, DriverDiagnostics, format_value, status
from .driver_config import (
    DRIVER_NODE_PARAMETERS,
    NS_PER_S,
    DriverConfig,
    DriverConfigError,
    device_max_current,
)
from .ground_truth import GroundTruth

_LEVELS = {OK: DiagnosticStatus.OK, WARN: DiagnosticStatus.WARN, ERROR: DiagnosticStatus.ERROR}


def _stamp(ns: int) -> TimeMsg:
    return TimeMsg(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def _max_current_default(values: dict) -> float:
    """The declared default of max_current: the amplifier limit of the device file."""
    return device_max_current(config_from(DriverConfig, values).device_config_path)


class DriverNode(rclpy.lifecycle.Node):
    """The device driver (see the module docstring)."""

    def __init__(
        self,
        node_name: str = 'driver_node',
        *,
        backend_factory: BackendFactory | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(node_name, **kwargs)
        self._backend_factory = backend_factory or (
            lambda config: make_backend(config, self.get_logger()))
        self._loop: DeviceLoop | None = None
        self.parameters = ParameterBinding(
            self, DRIVER_NODE_PARAMETERS, validate=self._validate_parameters,
            default_overrides={'max_current': _max_current_default})
        self.finished = threading.Event()
        """Set when max_steps/duration is reached (main() then exits with status 0)."""
        self.failed = threading.Event()
        """Set when the device loop died of an unexpected error (main() exits non-zero)."""
        self._ground_truth: GroundTruth | None = None
        self._leg_states_raw = RawTemplate(
            JointState(name=list(LEG_NAMES)), [('position', 6), ('velocity', 6), ('effort', 6)]
        )
        self._leg_values = [0.0] * 18
        self._command_reader = JointStateReader(LEG_NAMES, need_positions=False)
        # Load the compiled reader now: its first call would otherwise hold up the executor
        # thread when the first command arrives, long enough for that command to go stale.
        self._command_reader.read(serialize_message(
            JointState(name=list(LEG_NAMES), effort=[0.0] * len(LEG_NAMES))))
        self._pubs: dict[str, Any] = {}
        self._command_intake: RawIntake | None = None
        # Commands are taken once the start-up transitions are done (start(): configure and
        # activate), as an executor spun after start() would: otherwise a lockstep loop could
        # step on answers before the activation and the run would depend on that race.
        self._commands_open = threading.Event()
        self._starting = False
        self._hand_input = None  # sim/hand_target + sim/hand_grip (sim, hand_follows_target)
        self._diagnostics = DriverDiagnostics()
        self._diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS,
                                                INPUT_QOS)
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(
            self.parameters['diagnostics_period'], self._publish_diagnostics,
            clock=self._wall_clock)

    # -- parameters -------------------------------------------------------------------------

    @property
    def config(self) -> DriverConfig:
        """The parameters as a frozen, typed configuration."""
        return config_from(DriverConfig, self.parameters.values)

    def param(self, name: str) -> Any:
        return self.parameters[name]

    def _validate_parameters(self, values: dict, changed: dict) -> str | None:
        if self._loop is not None:
            return ('driver parameters are read on configure: deactivate and clean up the node '
                    'first')
        return None

    # -- life cycle -------------------------------------------------------------------------

    @property
    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    @property
    def failure(self) -> str:
        return self._loop.failure if self._loop is not None and self.failed.is_set() else ''

    def start(self) -> bool:
        """configure + activate (what autostart does); False when either failed."""
        self._starting = True
        try:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                return False
            return self.trigger_activate() == TransitionCallbackReturn.SUCCESS
        finally:
            self._starting = False
            self._commands_open.set()

    def on_configure(self, state: Any) -> TransitionCallbackReturn:
        self._commands_open.clear()
        try:
            self._configure(self.config)
        except (DriverConfigError, BackendError, OSError, ValueError) as exc:
            self.get_logger().error(f'configure failed: {exc}')
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        if not self._starting:  # a configure on its own (lifecycle service): take commands now
            self._commands_open.set()
        return TransitionCallbackReturn.SUCCESS

    def _configure(self, config: DriverConfig) -> None:
        device_config = config.device_config_path
        if not device_config or not Path(device_config).is_file():
            raise DriverConfigError(f'device_config file not found: {device_config!r}')
        device_max = device_max_current(device_config)
        if config.max_current > device_max:
            # the motor rating is a hard ceiling: no parameter may exceed it
            raise DriverConfigError(
                f'max_current {config.max_current} A exceeds the motor rating (amplifier '
                f'max_current) {device_max} A of {device_config}')
        self.finished.clear()
        self.failed.clear()
        backend = self._backend_factory(config)
        try:
            backend.start()
            loop = DeviceLoop(config, backend, self, self.get_logger(),
                              shutting_down=lambda: not self.context.ok(),
                              finished=self.finished, failed=self.failed,
                              take_commands=self._take_commands)
        except BaseException:
            backend.close()
            raise
        self._loop = loop
        truth = GroundTruth(backend)
        self._ground_truth = truth if truth.available and config.publish_ground_truth else None

        stream = stream_qos(config.lockstep)
        self._pubs['leg_states'] = self.create_publisher(JointState, contract.LEG_STATES,
                                                         stream)
        if self._ground_truth is not None:
            header = {'header': Header(frame_id=config.frame_id)}
            self._pose_raw = RawTemplate(
                PoseStamped(**header),
                [f'pose.position.{a}' for a in 'xyz'] + [f'pose.orientation.{a}' for a in 'xyzw'],
            )
            self._wrench_raw = RawTemplate(
                WrenchStamped(**header),
                [f'wrench.force.{a}' for a in 'xyz'] + [f'wrench.torque.{a}' for a in 'xyz'],
            )
            self._pubs['wrench'] = self.create_publisher(
                WrenchStamped, contract.SIM_INTERACTION_WRENCH, stream)
            self._pubs['pose'] = self.create_publisher(PoseStamped, contract.SIM_TRUE_POSE,
                                                       stream)
        if config.lockstep:
            self._pubs['clock'] = self.create_publisher(ClockMsg, contract.CLOCK, INPUT_QOS)
        follower = getattr(backend, 'followed_target', None)
        if follower is not None:
            from .hand_input import HandTargetInput

            self._hand_input = HandTargetInput(self, follower, config.frame_id)
        # latched: a controller that (re)starts learns the state at once
        self._pubs['engagement'] = self.create_publisher(StringMsg, contract.ENGAGEMENT,
                                                         LATCHED_QOS)
        # taken by the loop thread itself (command_intake) and read in place (haptic_common.cdr):
        # no executor callback, no rclpy message conversion
        self._command_intake = RawIntake(self, 'command_intake')
        self._command_intake.subscribe(JointState, contract.CURRENT_COMMAND, stream_input_qos(),
                                       self._on_command, STREAM_INPUT_OVERRIDES)
        freeze_heap()  # the device and its kernels: out of the collector's reach (gc_pauses)
        loop.start()
        self.get_logger().info(
            f'configured: backend={config.backend} mode={config.mode} '
            f'rate={config.rate_hz} Hz max_current={config.max_current} A '
            f'command_timeout={config.command_timeout} s fade_time={config.fade_time} s'
        )

    def on_activate(self, state: Any) -> TransitionCallbackReturn:
        assert self._loop is not None
        self._loop.set_active(True)
        self.get_logger().info('active: motor output enabled')
        return super().on_activate(state)

    def on_deactivate(self, state: Any) -> TransitionCallbackReturn:
        if self._loop is not None:
            self._loop.set_active(False)
        self.get_logger().info('inactive: motor output disabled')
        return super().on_deactivate(state)

    def on_cleanup(self, state: Any) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: Any) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: Any) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        """Stop the loop, close the backend (device safe), drop the topic endpoints."""
        loop, self._loop = self._loop, None
        if loop is not None:
            loop.stop()
            try:
                loop.backend.close()
            except BackendError as exc:
                self.get_logger().error(f'closing the backend: {exc}')
        # the device is safe now: only then let reliable subscribers (a lockstep recorder) have
        # the last samples before the endpoints go (run_node is told not to wait: main)
        if self._pubs and self.context.ok():
            deliver_published(self._pubs.values(), DELIVER_ON_STOP_S, self.get_logger())
        for pub in self._pubs.values():
            self.destroy_publisher(pub)
        self._pubs = {}
        if self._command_intake is not None:
            self._command_intake.destroy()
            self._command_intake = None
        if self._hand_input is not None:
            self._hand_input.destroy()
            self._hand_input = None
        self._ground_truth = None

    def destroy_node(self) -> None:
        self._teardown()
        super().destroy_node()

    # -- commands (device loop thread) ------------------------------------------------------

    def _take_commands(self, timeout_s: float) -> int:
        intake = self._command_intake
        if intake is None or not self._commands_open.wait(timeout_s):
            return 0
        return intake.wait(timeout_s)

    def _on_command(self, data: bytes, received_s: float) -> None:
        loop = self._loop
        if loop is None:
            return
        reader = self._command_reader
        if reader.read(data) == JS_OK:  # the six legs in order: read in place
            sec, nanosec = reader.stamp.tolist()
            names, efforts = LEG_NAMES, reader.efforts
        else:
            # Any other layout (legs re-ordered or unnamed, wrong lengths, ...) takes the slow
            # path, so that the validator can name the problem.
            try:
                msg = deserialize_message(data, JointState)
            except Exception:  # noqa: BLE001 - rclpy raises several types for bad bytes
                loop.reject_malformed()
                return
            sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
            names, efforts = msg.name, msg.effort
        # a builtin_interfaces/Time has sec >= 0 and nanosec < 1e9; anything else is no time
        # (rejected as bad_stamp). Exact seconds (an integer number of ns over 1e9): lockstep
        # compares them with the samples' stamps.
        valid = sec >= 0 and 0 <= nanosec < NS_PER_S
        loop.submit_command(names, efforts, (sec * NS_PER_S + nanosec) / NS_PER_S if valid
                            else None, received_s)

    # -- the loop's outputs (device loop thread) --------------------------------------------

    def publish_engagement(self, state: str) -> None:
        self._pubs['engagement'].publish(StringMsg(data=state))

    def publish_clock(self, t_ns: int) -> None:
        self._pubs['clock'].publish(ClockMsg(clock=_stamp(t_ns)))

    def publish_sample(self, sample: LegSample, t_ns: int) -> None:
        # leg_states from a pre-serialised template: no rclpy message conversion between the
        # deadline and the sample leaving (haptic_common.cdr)
        sec, nanosec = divmod(t_ns, NS_PER_S)
        values = self._leg_values
        values[0:6] = sample.positions_m.tolist()
        values[6:12] = sample.velocities_m_s.tolist()
        values[12:18] = sample.currents_a.tolist()
        self._pubs['leg_states'].publish(self._leg_states_raw.fill(sec, nanosec, values))
        truth = self._ground_truth
        if truth is None:
            return
        pose, wrench = truth.message_values()
        if pose is not None:
            self._pubs['pose'].publish(self._pose_raw.fill(sec, nanosec, pose))
        if wrench is not None:
            self._pubs['wrench'].publish(self._wrench_raw.fill(sec, nanosec, wrench))

    def sample_subscribers(self) -> int:
        return self._pubs['leg_states'].get_subscription_count()

    def flush(self, timeout_s: float) -> list[str]:
        return [name for name, pub in self._pubs.items()
                if not pub.wait_for_all_acked(Duration(seconds=timeout_s))]

    # -- diagnostics (executor thread) ------------------------------------------------------

    def diagnostics_values(self) -> dict[str, Any]:
        """Everything /diagnostics reports, as name -> value."""
        values = self._diagnostics.values(self.config, self._loop, self.lifecycle_state)
        if self._hand_input is not None:
            values.update(self._hand_input.statistics())
        values.update(process_gc_pauses().statistics())
        return values

    def _publish_diagnostics(self) -> None:
        config = self.config
        values = self.diagnostics_values()
        level, message = status(values, failure=self.failure, finished=self.finished.is_set(),
                                lockstep=config.lockstep)
        diagnostic = DiagnosticStatus(
            name=f'{self.get_fully_qualified_name()}: device',
            hardware_id=f"haptic_device ({values['backend']})",
            level=_LEVELS[level], message=message,
            values=[KeyValue(key=k, value=format_value(v)) for k, v in values.items()])
        array = DiagnosticArray(status=[diagnostic])
        loop = self._loop
        if config.lockstep and loop is not None and loop.last_sample_ns is not None:
            array.header.stamp = _stamp(loop.last_sample_ns)
        else:
            array.header.stamp = _stamp(time.time_ns())
        self._diag_pub.publish(array)


def _spin(node: DriverNode, executor: Any) -> int:
    if node.param('mode') == 'realtime':
        # before start(): the loop thread inherits both, then raises its own priority
        try:
            try_cpu_affinity(node.param('cpu_affinity'), node.get_logger(),
                             what='the driver process')
        except CpuListError as exc:
            node.get_logger().fatal(f'cpu_affinity: {exc}')
            return 2
        try_fifo_priority(
            node.param('communication_priority'), node.get_logger(), whole_process=True,
            what='the communication threads')
    if node.param('autostart') and not node.start():
        node.get_logger().error('start-up failed (see above); exiting')
        return 1
    spin_until(executor, lambda: node.finished.is_set() or node.failed.is_set(),
               context=node.context)
    return 1 if node.failed.is_set() else 0


def main(args: list[str] | None = None) -> int:
    # The executor thread must get the GIL quickly from the device loop (default 5 ms).
    sys.setswitchinterval(0.0005)
    return run_node(DriverNode, args=args, spin=_spin, name='driver_node', deliver_s=0.0,
                    executor=lambda node: make_executor(node.param('executor')),
                    startup_errors={ParameterException: 2, InvalidParameterError: 2})


if __name__ == '__main__':
    sys.exit(main())
