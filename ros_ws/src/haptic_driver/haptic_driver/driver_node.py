"""ROS 2 driver node of the 6-PSU haptic device (``ros2 run haptic_driver driver_node``).

A lifecycle node (``rclpy.lifecycle.Node``); with ``autostart`` (default) it configures and
activates itself, so a plain ``ros2 run`` drives the device. All topic names are relative
(``--ros-args -r __ns:=/haptic`` moves the device), except ``/clock`` and ``/diagnostics``.

Topics (see docs/interfaces.md):

* publishes ``leg_states`` (sensor_msgs/JointState, leg_1..leg_6): position [m], velocity
  [m/s], effort = measured motor current [A], one stamp = sample time, every device cycle;
* subscribes ``current_command`` (sensor_msgs/JointState): effort = current set-points [A],
  header.stamp = stamp of the ``leg_states`` it answers;
* publishes ``sim/interaction_wrench`` (WrenchStamped) and ``sim/true_pose`` (PoseStamped),
  ground truth of the simulated device, every cycle (sim backend only);
* publishes ``/clock`` (rosgraph_msgs/Clock) in lockstep mode;
* publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray) every ``diagnostics_period``.

Life cycle: *configure* creates and starts the backend and the device loop; from then on the
loop exchanges with the device every cycle and publishes ``leg_states``. Motor output is
enabled only while *active*; otherwise zeros are sent with ``enabled=False``. Activation and
deactivation reset the watchdog, so an old command is never applied after a re-activation.
*cleanup*/*shutdown* stop the loop and close the backend (which leaves the device safe).

Time:

* ``mode: realtime``: a dedicated thread paces the loop on absolute wall-clock deadlines
  (:class:`haptic_driver.timing.LoopPacer`: sleep to shortly before the deadline, busy-wait
  the rest), optionally with SCHED_FIFO priority (``realtime_priority``). Stamps are the
  system clock at the cycle start. An rclpy timer held only ~800 Hz on a loaded 2-core
  machine; this thread holds 1 kHz (see benchmarks/bench_driver_rate.py).
* ``mode: lockstep``: the device advances one period only when the ``current_command``
  answering the newest ``leg_states`` (same stamp) has arrived -- valid or rejected, a
  rejected one is simply not applied (the watchdog goes on counting in sim time). Stamps are
  simulation time ``k / rate_hz`` (k = 1, 2, ...), also published on ``/clock``. Until an
  answer arrives the current step (clock + samples) is re-published every
  ``lockstep_republish_period`` seconds of wall time, so late-starting controllers get going.
  The same scenario therefore gives bit-identical ``leg_states`` however loaded the machine
  is (re-published duplicates aside, which carry the same stamp and content).

``max_steps`` / ``duration`` (0 = unlimited) end the run: after the last sample (in
lockstep: after its answer arrived, or 1 s) the node sets :attr:`DriverNode.finished` and
``main`` exits with status 0.

Safety (module :mod:`haptic_driver.safety`): commands are validated (length, names, finite,
stamp not stale or from the future) and clamped to ``max_current``; a watchdog fades the
currents linearly to zero over ``fade_time`` when no valid command arrived for
``command_timeout``, so zero is reached ``command_timeout + fade_time`` after the last valid
command's sample at the latest.
"""

from __future__ import annotations

from collections.abc import Callable
import math
from pathlib import Path
import sys
import threading
import time
from typing import Any

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
import rclpy.lifecycle
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
import yaml

from haptic_common import contract
from haptic_common.cdr import JS_OK, JointStateReader, RawTemplate
from haptic_common.contract import LEG_NAMES
from haptic_common.node import EXECUTORS, make_executor, run_node, spin_until
from haptic_common.paths import package_file
from haptic_common.qos import INPUT_QOS, STREAM_QOS
from haptic_common.realtime import set_timer_slack, try_fifo_priority
from haptic_common.rotations import quaternion_from_matrix
from haptic_model.stats import SampleWindow

from .backend import N_LEGS, BackendError, BoardTimeoutError, DeviceBackend, LegSample
from .safety import CommandGate
from .timing import LoopPacer, PeriodMonitor

BACKENDS = ('sim', 'udp')
MODES = ('realtime', 'lockstep')
_NS_PER_S = 1_000_000_000
_FALLBACK_MAX_CURRENT = 8.0

BackendFactory = Callable[['DriverNode'], DeviceBackend]
"""Makes the backend from the node's parameters (tests inject their own)."""

FINISH_ACK_TIMEOUT_S = 5.0  # at max_steps/duration: wait this long for subscribers to catch up


class DriverConfigError(RuntimeError):
    """A parameter or configuration file is unusable (the message names it)."""


def _stamp(ns: int) -> TimeMsg:
    return TimeMsg(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)


def _float(lo: float, hi: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def _int(lo: int, hi: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


def _default_path(name: str, package: str) -> str:
    """``config/<name>`` shipped by ``package``; '' when it ships none."""
    try:
        return str(package_file(package, 'config', name))
    except FileNotFoundError:
        return ''


def _device_max_current(path: str) -> float:
    """amplifier.max_current of a device.yaml, or the fallback when unreadable."""
    try:
        with open(path, encoding='utf-8') as stream:
            value = float(yaml.safe_load(stream)['amplifier']['max_current'])
    except (OSError, TypeError, KeyError, ValueError, yaml.YAMLError):
        return _FALLBACK_MAX_CURRENT
    return value if math.isfinite(value) and value > 0 else _FALLBACK_MAX_CURRENT


# name -> (default, description, range or None). The defaults that depend on files are
# filled in by DriverNode._declare_parameters.
PARAMETERS: dict[str, tuple[Any, str, Any]] = {
    'autostart': (True, 'configure and activate at start (so a plain ros2 run drives)', None),
    'backend': ('sim', "device backend: 'sim' (simulated device) or 'udp' (real board)", None),
    'mode': ('realtime', "'realtime' (wall clock, rate_hz) or 'lockstep' (sim time, /clock)",
             None),
    'rate_hz': (1000.0, 'device rate [Hz] (period of the loop and of the simulation)',
                _float(1.0, 10000.0)),
    'command_timeout': (0.010, 'watchdog: currents fade when no valid command for this [s]; '
                        'commands older than this vs the newest sample are rejected',
                        _float(0.0005, 1.0)),
    'fade_time': (0.005, 'watchdog: linear ramp of the currents to zero [s]',
                  _float(0.0, 1.0)),
    'max_current': (_FALLBACK_MAX_CURRENT, 'set-points are clamped to +-this [A] (default: '
                    'amplifier.max_current of device_config)', _float(0.0, 50.0)),
    'device_config': ('', 'device.yaml path (empty: installed haptic_model config/device.yaml)',
                      None),
    'sim_config': ('', "driver.yaml with the 'sim:' section (empty: installed "
                   'haptic_driver config/driver.yaml)', None),
    'user_script': ('', 'user_session YAML of the scripted hand motion (sim; empty: the hand '
                    'holds still at home)', None),
    'seed': (-1, "seed of the simulator's sensor noise; -1 = sim_config's sim.seed",
             _int(-1, 2**31 - 1)),
    'publish_ground_truth': (True, 'publish sim/interaction_wrench and sim/true_pose (sim)',
                             None),
    'frame_id': (contract.BASE_FRAME, 'frame of the ground-truth pose and wrench', None),
    'max_steps': (0, 'exit (status 0) after this many device cycles; 0 = unlimited',
                  _int(0, 2**62)),
    'duration': (0.0, 'exit (status 0) after this much device time [s]; 0 = unlimited',
                 _float(0.0, 1.0e7)),
    'lockstep_republish_period': (0.1, 'lockstep: re-publish the current step while no '
                                  'command answers it, every this [s] of wall time',
                                  _float(0.005, 10.0)),
    'lockstep_wait_for_subscribers': (0, 'lockstep: publish the first step only once this '
                                      'many subscribers of leg_states are matched (e.g. '
                                      'control + recorder = 2, so no step goes unrecorded); '
                                      '0 = do not wait', _int(0, 100)),
    'diagnostics_period': (1.0, 'period of /diagnostics [s] (wall time)', _float(0.05, 60.0)),
    'answer_wait': (0.0006, 'realtime, simulated device: after publishing a sample, wait at '
                    'most this long for its answer before simulating the period (the command '
                    'then applies from its arrival; a later one from the next period) [s]; '
                    'shortened so the simulation still ends by the next deadline',
                    _float(0.0, 0.01)),
    'busy_wait': (0.0002, 'realtime: busy-wait this long before each deadline [s]',
                  _float(0.0, 0.005)),
    'max_catch_up': (0.05, 'realtime: a loop late by more than this [s] restarts its '
                     'schedule instead of catching up in a burst', _float(0.0, 10.0)),
    'realtime_priority': (10, 'realtime: SCHED_FIFO priority of the loop thread; 0 = normal '
                          'scheduling (a warning is logged when not permitted)', _int(0, 99)),
    'communication_priority': (5, 'realtime: SCHED_FIFO priority of the other threads '
                               '(executor, DDS), set at start, so that commands are received '
                               'while other nodes run; keep it below realtime_priority and '
                               "give the controller's process the same (control_node "
                               'realtime_priority); 0 = normal scheduling', _int(0, 99)),
    'executor': ('events', "executor of main(): 'events' (rclpy EventsExecutor, spin_once) or "
                 "'single_threaded'", None),
    'udp.board_host': ('127.0.0.1', 'udp: board IP address or host name', None),
    'udp.board_port': (47801, 'udp: board UDP port (commands)', _int(1, 65535)),
    'udp.local_host': ('127.0.0.1', 'udp: local address to bind (0.0.0.0: any)', None),
    'udp.local_port': (47802, 'udp: local UDP port (state packets); 0 = any free',
                       _int(0, 65535)),
    'udp.timeout': (0.05, 'udp: no new state packet for this long is a board timeout [s]',
                    _float(0.001, 10.0)),
    'udp.connect_timeout': (1.0, 'udp: wait this long for the first state packet [s]',
                            _float(0.01, 60.0)),
    'udp.velocity_filter_hz': (0.0, 'udp: low-pass cut-off of the differenced velocity '
                               '[Hz]; 0 = raw', _float(0.0, 10000.0)),
}

_CHOICES = {'backend': BACKENDS, 'mode': MODES, 'executor': EXECUTORS}


class GroundTruth:
    """Adapter to the simulator's ground truth (TCP pose and the wrench the hand feels).

    Reads ``backend.last_truth`` (:class:`haptic_driver.sim_backend.SimTruth`: ``tcp_pose``
    4x4, ``felt_wrench`` (6,)) after each exchange; backends without it publish no truth.
    """

    def __init__(self, backend: DeviceBackend) -> None:
        self._backend = backend

    @property
    def available(self) -> bool:
        return hasattr(self._backend, 'last_truth')

    def pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position (3,) [m], quaternion (x, y, z, w)) of the TCP, base frame."""
        truth = getattr(self._backend, 'last_truth', None)
        if truth is None:
            return None
        return _pose_parts(truth.tcp_pose)

    def wrench(self) -> np.ndarray | None:
        """(6,) [fx, fy, fz, tx, ty, tz] the hand feels, at the TCP, base frame."""
        truth = getattr(self._backend, 'last_truth', None)
        if truth is None:
            return None
        return np.asarray(truth.felt_wrench, dtype=np.float64).reshape(6)


def _pose_parts(value: Any) -> tuple[np.ndarray, np.ndarray]:
    """A (4, 4) transform, a (7,) [x y z qx qy qz qw] or a (position, quaternion) pair."""
    if isinstance(value, tuple) and len(value) == 2:
        position, quat = value
        return np.asarray(position, dtype=np.float64), np.asarray(quat, dtype=np.float64)
    array = np.asarray(value, dtype=np.float64)
    if array.shape == (7,):
        return array[:3], array[3:]
    if array.shape == (4, 4):
        return array[:3, 3].copy(), quaternion_from_matrix(array)
    raise ValueError(f'cannot read a pose from shape {array.shape}')


def make_backend(node: DriverNode) -> DeviceBackend:
    """The backend named by the ``backend`` parameter (raises DriverConfigError)."""
    name = node.param('backend')
    period_s = node.period_ns / _NS_PER_S
    if name == 'udp':
        from .udp_backend import UdpBackend, UdpBackendConfig

        try:
            config = UdpBackendConfig(
                board_host=node.param('udp.board_host'),
                board_port=node.param('udp.board_port'),
                local_host=node.param('udp.local_host'),
                local_port=node.param('udp.local_port'),
                period_s=period_s,
                timeout_s=node.param('udp.timeout'),
                connect_timeout_s=node.param('udp.connect_timeout'),
                max_current_a=node.param('max_current') or 1e-9,
                velocity_filter_hz=node.param('udp.velocity_filter_hz'),
            )
        except (BackendError, ValueError) as exc:
            raise DriverConfigError(f'udp backend: {exc}') from exc
        return UdpBackend(config)
    if name == 'sim':
        return _make_sim_backend(node, period_s)
    raise DriverConfigError(f"unknown backend '{name}' (expected one of {', '.join(BACKENDS)})")


def _make_sim_backend(node: DriverNode, period_s: float) -> DeviceBackend:
    """SimBackend from device_config, sim_config (section ``sim:``), user_script and seed."""
    device_config = node.device_config_path()
    sim_config = node.param('sim_config') or _default_path('driver.yaml', 'haptic_driver')
    if not sim_config:
        raise DriverConfigError('sim_config is empty and no installed config/driver.yaml found')
    if not Path(sim_config).is_file():
        raise DriverConfigError(f'sim_config file not found: {sim_config}')
    user_script = node.param('user_script')
    if user_script and not Path(user_script).is_file():
        raise DriverConfigError(f'user_script file not found: {user_script}')
    try:
        from haptic_model.device import DeviceModel
        from haptic_model.errors import ConfigError
        from haptic_model.user import IntendedMotion, UserModelError

        from .sim_backend import SimBackend
        from .sim_device import SimConfig, SimConfigError, load_hand_and_motion
    except ImportError as exc:
        raise DriverConfigError(f'sim backend unavailable: {exc}') from exc
    try:
        device = DeviceModel.from_yaml(device_config)
        config = SimConfig.from_yaml(sim_config)
        # The hand file is relative to driver.yaml; installed, it lives in haptic_model's share.
        config_dir = Path(sim_config).parent
        hand_file = config.hand_parameters_file
        if config.hand_enabled and hand_file and not (config_dir / hand_file).is_file():
            fallback = _default_path(hand_file, 'haptic_model')
            if fallback:
                config_dir = Path(fallback).parent
        hand, motion = load_hand_and_motion(device, config, config_dir)
        if user_script:
            if hand is None:
                node.get_logger().warning(
                    f'user_script {user_script} ignored: sim.hand_enabled is false')
            else:
                motion = IntendedMotion.from_yaml(user_script, device.home_tcp_position,
                                                  device.home_pose[:3, :3])
    except (ConfigError, SimConfigError, UserModelError, OSError) as exc:
        raise DriverConfigError(f'sim backend configuration: {exc}') from exc
    seed = node.param('seed')
    return SimBackend(device, config, hand, motion, seed=None if seed < 0 else seed,
                      period_s=period_s)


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
        self._backend_factory = backend_factory or make_backend
        self._declare_parameters()
        self.finished = threading.Event()
        """Set when max_steps/duration is reached (main() then exits with status 0)."""
        self.failed = threading.Event()
        """Set when the device loop died of an unexpected error (main() exits non-zero)."""
        self.failure = ''
        self._backend: DeviceBackend | None = None
        self._ground_truth: GroundTruth | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._answer = threading.Event()
        self._active = False
        self._gate: CommandGate | None = None
        self._pacer: LoopPacer | None = None
        self._sim_wall_s = 0.0  # running estimate of one simulated period (real-time loop)
        self._sim_wall_dev_s = 0.0
        self._answer_wait_s = 0.0
        self._period_s = 0.001
        self._leg_states_raw = RawTemplate(
            JointState(name=list(LEG_NAMES)), [('position', 6), ('velocity', 6), ('effort', 6)]
        )
        self._leg_values = [0.0] * 18
        self._command_reader = JointStateReader(LEG_NAMES, need_positions=False)
        self._monitor: PeriodMonitor | None = None
        self._stats_lock = threading.Lock()
        self._counters = self._zero_counters()
        self._last_sample_ns: int | None = None
        self._lockstep = False
        # real-time mode: sample stamp -> matching command received here [s] (executor thread)
        self._command_latency = SampleWindow(16384)  # a 10 s diagnostics window at 1 kHz
        self._frame_id = contract.BASE_FRAME
        self._max_steps = 0
        self._duration_ns = 0
        self._last_backend_error = ''
        self._initial_sample: LegSample | None = None
        self._pubs: dict[str, Any] = {}
        self._command_sub = None
        self._diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS,
                                                INPUT_QOS)
        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._diag_timer = self.create_timer(
            self.param('diagnostics_period'), self._publish_diagnostics, clock=self._wall_clock
        )
        self._diag_wall_last = time.monotonic()
        self._diag_steps_last = 0
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # -- parameters -------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        for name, (default, description, limits) in PARAMETERS.items():
            if name == 'max_current':
                continue  # its default depends on device_config
            self._declare(name, default, description, limits)
        device_config = self.device_config_path()
        self._declare('max_current', _device_max_current(device_config),
                      *PARAMETERS['max_current'][1:])

    def _declare(self, name: str, default: Any, description: str, limits: Any) -> None:
        descriptor = ParameterDescriptor(description=description)
        if name in _CHOICES:
            descriptor.additional_constraints = 'one of: ' + ', '.join(_CHOICES[name])
        if limits:
            if isinstance(limits[0], FloatingPointRange):
                descriptor.floating_point_range = limits
            else:
                descriptor.integer_range = limits
        self.declare_parameter(name, default, descriptor)

    def param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def device_config_path(self) -> str:
        return self.param('device_config') or _default_path('device.yaml', 'haptic_model')

    @property
    def period_ns(self) -> int:
        return max(1, round(_NS_PER_S / self.param('rate_hz')))

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        ours = [p.name for p in params if p.name in PARAMETERS]
        for p in params:
            if p.name in _CHOICES and p.value not in _CHOICES[p.name]:
                return SetParametersResult(
                    successful=False,
                    reason=f"{p.name} must be one of {', '.join(_CHOICES[p.name])}",
                )
        if ours and self._backend is not None:
            return SetParametersResult(
                successful=False,
                reason='driver parameters are read on configure: deactivate and clean up '
                'the node first',
            )
        return SetParametersResult(successful=True)

    # -- life cycle -------------------------------------------------------------------------

    @property
    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    def start(self) -> bool:
        """configure + activate (what autostart does); False when either failed."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return False
        return self.trigger_activate() == TransitionCallbackReturn.SUCCESS

    def on_configure(self, state: Any) -> TransitionCallbackReturn:
        try:
            self._configure()
        except (DriverConfigError, BackendError, OSError, ValueError) as exc:
            self.get_logger().error(f'configure failed: {exc}')
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def _configure(self) -> None:
        mode = self.param('mode')
        if mode not in MODES:
            raise DriverConfigError(f"unknown mode '{mode}' (expected one of {', '.join(MODES)})")
        if self.param('backend') not in BACKENDS:
            raise DriverConfigError(
                f"unknown backend '{self.param('backend')}' "
                f"(expected one of {', '.join(BACKENDS)})"
            )
        device_config = self.device_config_path()
        if not device_config or not Path(device_config).is_file():
            raise DriverConfigError(f'device_config file not found: {device_config!r}')
        device_max = _device_max_current(device_config)
        max_current = self.param('max_current')
        if max_current > device_max:
            self.get_logger().warning(
                f'max_current {max_current} A exceeds the amplifier limit {device_max} A '
                f'of {device_config}'
            )
        self._lockstep = mode == 'lockstep'
        self._frame_id = self.param('frame_id')
        self._max_steps = self.param('max_steps')
        self._duration_ns = round(self.param('duration') * _NS_PER_S)
        self._gate = CommandGate(
            LEG_NAMES,
            self.param('command_timeout'),
            self.param('fade_time'),
            max_current,
            exact_stamp=self._lockstep,
        )
        self._monitor = PeriodMonitor(self.period_ns / _NS_PER_S)
        self._counters = self._zero_counters()
        backend = self._backend_factory(self)
        self._backend = backend
        backend.start()
        # Initial sample with the motors off, taken here (not in the loop) so one-off costs of
        # the first exchange (e.g. JIT compilation in the simulator) do not disturb the loop.
        self._initial_sample = self._exchange(np.zeros(N_LEGS), False)
        truth = GroundTruth(backend)
        self._ground_truth = truth if truth.available and self.param('publish_ground_truth') \
            else None

        self._pubs['leg_states'] = self.create_publisher(JointState, contract.LEG_STATES,
                                                         STREAM_QOS)
        if self._ground_truth is not None:
            header = {'header': Header(frame_id=self._frame_id)}
            self._pose_raw = RawTemplate(
                PoseStamped(**header),
                [f'pose.position.{a}' for a in 'xyz'] + [f'pose.orientation.{a}' for a in 'xyzw'],
            )
            self._wrench_raw = RawTemplate(
                WrenchStamped(**header),
                [f'wrench.force.{a}' for a in 'xyz'] + [f'wrench.torque.{a}' for a in 'xyz'],
            )
            self._pubs['wrench'] = self.create_publisher(
                WrenchStamped, contract.SIM_INTERACTION_WRENCH, STREAM_QOS)
            self._pubs['pose'] = self.create_publisher(PoseStamped, contract.SIM_TRUE_POSE,
                                                       STREAM_QOS)
        if self._lockstep:
            self._pubs['clock'] = self.create_publisher(ClockMsg, contract.CLOCK, INPUT_QOS)
        # raw: the command is read in place (haptic_common.cdr), no rclpy message conversion
        self._command_sub = self.create_subscription(
            JointState, contract.CURRENT_COMMAND, self._on_command, INPUT_QOS, raw=True
        )
        self._stop.clear()
        self.finished.clear()
        target = self._run_lockstep if self._lockstep else self._run_realtime
        self._thread = threading.Thread(target=self._run_guarded, args=(target,),
                                        name='device_loop', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"configured: backend={self.param('backend')} mode={mode} "
            f"rate={self.param('rate_hz')} Hz max_current={max_current} A "
            f"command_timeout={self.param('command_timeout')} s "
            f"fade_time={self.param('fade_time')} s"
        )

    def on_activate(self, state: Any) -> TransitionCallbackReturn:
        assert self._gate is not None
        self._gate.reset()
        self._active = True
        self.get_logger().info('active: motor output enabled')
        return super().on_activate(state)

    def on_deactivate(self, state: Any) -> TransitionCallbackReturn:
        self._active = False
        if self._gate is not None:
            self._gate.reset()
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
        self._active = False
        self._stop.set()
        self._answer.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
        backend, self._backend = self._backend, None
        if backend is not None:
            try:
                backend.close()
            except BackendError as exc:
                self.get_logger().error(f'closing the backend: {exc}')
        for pub in self._pubs.values():
            self.destroy_publisher(pub)
        self._pubs = {}
        if self._command_sub is not None:
            self.destroy_subscription(self._command_sub)
            self._command_sub = None
        self._ground_truth = None

    def destroy_node(self) -> None:
        self._teardown()
        super().destroy_node()

    # -- commands (executor thread) ---------------------------------------------------------

    def _on_command(self, data: bytes) -> None:
        gate = self._gate
        if gate is None:
            return
        received_s = time.time()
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
                gate.reject_malformed()
                return
            sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
            names, efforts = msg.name, msg.effort
        stamp_s = (sec * _NS_PER_S + nanosec) / _NS_PER_S
        gate.submit(names, efforts, stamp_s, received_s)
        self._answer.set()  # wake the loop; it checks the gate itself
        if not self._lockstep:
            self._command_latency.add(received_s - stamp_s)

    # -- device loop (its own thread) -------------------------------------------------------

    @staticmethod
    def _zero_counters() -> dict[str, int]:
        return {'cycles': 0, 'backend_errors': 0, 'backend_timeouts': 0, 'republished': 0,
                'late_answers': 0}

    def _run_guarded(self, target: Callable[[], None]) -> None:
        try:
            target()
        except Exception as exc:  # noqa: BLE001 - any failure must stop the device loop
            if self._stop.is_set() or not self.context.ok():
                return  # shutting down: publishers may already be gone
            self.failure = f'device loop failed: {type(exc).__name__}: {exc}'
            self.get_logger().fatal(self.failure)
            self._active = False
            backend = self._backend
            if backend is not None:
                try:
                    backend.exchange(np.zeros(N_LEGS), False)
                except Exception:  # noqa: BLE001, S110 - best effort before reporting
                    pass
            self.failed.set()

    def _exchange(self, setpoints: np.ndarray, enabled: bool,
                  update: tuple[np.ndarray, float] | None = None) -> LegSample | None:
        """One backend exchange; ``update`` = (set-points, seconds into the period) of a
        command that arrived during the period (simulating backends only)."""
        assert self._backend is not None
        try:
            if update is not None:
                return self._backend.exchange_with_update(setpoints, enabled, *update)
            return self._backend.exchange(setpoints, enabled)
        except BoardTimeoutError as exc:
            self._counters['backend_timeouts'] += 1
            self._last_backend_error = str(exc)
        except BackendError as exc:
            self._counters['backend_errors'] += 1
            self._last_backend_error = str(exc)
            self.get_logger().error(f'backend: {exc}', throttle_duration_sec=1.0)
        return None

    def _limits_reached(self, steps: int, device_time_ns: int) -> bool:
        return (self._max_steps > 0 and steps >= self._max_steps) or (
            self._duration_ns > 0 and device_time_ns >= self._duration_ns
        )

    def _run_realtime(self) -> None:
        assert self._gate is not None and self._monitor is not None
        gate = self._gate
        period_ns = self.period_ns
        period_s = period_ns / _NS_PER_S
        # Sleep to the deadline without the default 50 us timer slack (SCHED_FIFO has none).
        set_timer_slack(1e-6)
        try_fifo_priority(self.param('realtime_priority'), self.get_logger(),
                          what='the device loop')
        catch_up = self.param('max_catch_up')
        self._pacer = pacer = LoopPacer(
            period_s,
            busy_wait_s=self.param('busy_wait'),
            resync_after=max(1.0, catch_up / period_s),
        )
        zeros = np.zeros(N_LEGS)
        first_ns: int | None = None
        steps = 0
        # A simulator's sample describes the end of the period it just ran: publish it when
        # that time comes (the next deadline), then simulate the period once its answer is in.
        deferred = bool(getattr(self._backend, 'advances_plant', False))
        pending: LegSample | None = None
        self._sim_wall_s = 0.5 * period_s  # running mean of one simulated period's wall time
        self._sim_wall_dev_s = 0.0  # and of its absolute deviation
        self._answer_wait_s = self.param('answer_wait')  # parameters are fixed while configured
        self._period_s = period_s
        pacer.start()
        t_start = time.monotonic()
        while not self._stop.is_set():
            pacer.wait()
            woke = time.monotonic()
            now_ns = time.time_ns()
            active = self._active
            if deferred and pending is not None:
                self._emit_sample(pending, now_ns)
                steps += 1
                pending = None
                sample = self._simulate_period(now_ns / _NS_PER_S, woke, active, zeros)
            else:
                setpoints = gate.setpoints(now_ns / _NS_PER_S) if active else zeros
                sample = self._exchange(setpoints, active)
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

    def _simulate_period(self, stamp_s: float, woke: float, active: bool,
                         zeros: np.ndarray) -> LegSample | None:
        """Simulate the period that starts at the sample just published (``stamp_s``, wall
        clock; ``woke``: monotonic time of that deadline).

        A board applies a command when it arrives, mid-period. So wait for the answer to the
        sample -- at most ``answer_wait``, and no longer than still lets the simulation end by
        the next deadline -- and let the set-points switch at its arrival time. While this
        thread waits, the executor thread has a core to take the command (on 2 cores the
        simulation used to run then, and delayed it). A later answer applies from the next
        period on (counted in ``late_answers``)."""
        gate = self._gate
        assert gate is not None
        held = gate.setpoints(stamp_s) if active else zeros
        if not active:
            return self._exchange(held, False)
        # start no later than lets a slow simulated period (mean + 3 mean deviations) end by
        # the next deadline
        slow_s = self._sim_wall_s + 3.0 * self._sim_wall_dev_s
        latest = woke + max(0.0, min(self._answer_wait_s, self._period_s - slow_s - 2e-5))
        received = gate.answer_received(stamp_s)
        while received is None and not self._stop.is_set():
            remaining = latest - time.monotonic()
            if remaining <= 0.0:
                break
            self._answer.wait(remaining)
            self._answer.clear()
            received = gate.answer_received(stamp_s)
        update = None
        if received is None:
            self._counters['late_answers'] += 1
        else:
            update = (gate.setpoints(received), received - stamp_s)
        begin = time.monotonic()
        sample = self._exchange(held, True, update)
        error = time.monotonic() - begin - self._sim_wall_s
        self._sim_wall_s += 0.05 * error
        self._sim_wall_dev_s += 0.05 * (abs(error) - self._sim_wall_dev_s)
        return sample

    def _emit_sample(self, sample: LegSample, now_ns: int) -> None:
        """Publish a real-time sample stamped ``now_ns`` and count the cycle."""
        assert self._gate is not None and self._monitor is not None
        self._gate.set_sample_stamp(now_ns / _NS_PER_S)
        self._last_sample_ns = now_ns
        self._publish_sample(sample, now_ns)
        with self._stats_lock:
            self._monitor.tick(time.monotonic())
            self._counters['cycles'] += 1

    def _run_lockstep(self) -> None:
        assert self._gate is not None and self._monitor is not None
        gate, monitor = self._gate, self._monitor
        period_ns = self.period_ns
        republish_s = self.param('lockstep_republish_period')
        zeros = np.zeros(N_LEGS)
        step = 1
        t_ns = period_ns
        sample = self._initial_sample  # taken in configure, motors off
        while sample is None and not self._stop.is_set():
            sample = self._exchange(zeros, False)
        # Discovery of a new process takes a moment: a subscriber counted on the graph may not
        # be matched to this publisher yet, and would miss the first steps.
        wanted = self.param('lockstep_wait_for_subscribers')
        leg_states = self._pubs['leg_states']
        while not self._stop.is_set() and leg_states.get_subscription_count() < wanted:
            self._stop.wait(0.01)
        while not self._stop.is_set():
            t_s = t_ns / _NS_PER_S
            gate.set_sample_stamp(t_s)  # from here on only an answer to t_ns counts
            self._last_sample_ns = t_ns
            self._publish_clock(t_ns)
            self._publish_sample(sample, t_ns)
            with self._stats_lock:
                monitor.tick(time.monotonic())
                self._counters['cycles'] += 1
            last = self._limits_reached(step, t_ns)
            published = time.monotonic()
            # The gate decides (under its lock) whether t_ns is answered; the event only
            # wakes this thread early.
            while not self._stop.is_set() and not gate.answered(t_s):
                if self._answer.wait(republish_s):
                    self._answer.clear()
                    continue
                if last and time.monotonic() - published >= 1.0:
                    break
                # Nobody answered (yet): show the current step again.
                self._publish_clock(t_ns)
                self._publish_sample(sample, t_ns)
                self._counters['republished'] += 1
            if self._stop.is_set():
                return
            if last:
                self._finish(f'{step} steps done')
                return
            active = self._active
            setpoints = gate.setpoints(t_ns / _NS_PER_S) if active else zeros
            new_sample = self._exchange(setpoints, active)
            if new_sample is None:
                continue  # re-publishes this step; the next answer retries
            sample = new_sample
            step += 1
            t_ns += period_ns

    def _finish(self, why: str) -> None:
        self.get_logger().info(f'finished: {why}')
        self._active = False
        if self._backend is not None:
            self._exchange(np.zeros(N_LEGS), False)
        # A recorder may still be catching up: samples not yet acknowledged would be lost
        # with this process's publisher history.
        unacked = [name for name, pub in self._pubs.items()
                   if not pub.wait_for_all_acked(Duration(seconds=FINISH_ACK_TIMEOUT_S))]
        if unacked:
            self.get_logger().warning(
                f'exiting with unacknowledged samples on {", ".join(unacked)} after '
                f'{FINISH_ACK_TIMEOUT_S} s')
        self.finished.set()

    # -- publishing -------------------------------------------------------------------------

    def _publish_clock(self, t_ns: int) -> None:
        self._pubs['clock'].publish(ClockMsg(clock=_stamp(t_ns)))

    def _publish_sample(self, sample: LegSample, t_ns: int) -> None:
        # leg_states from a pre-serialised template: no rclpy message conversion between the
        # deadline and the sample leaving (haptic_common.cdr)
        sec, nanosec = divmod(t_ns, _NS_PER_S)
        values = self._leg_values
        values[0:6] = sample.positions_m.tolist()
        values[6:12] = sample.velocities_m_s.tolist()
        values[12:18] = sample.currents_a.tolist()
        self._pubs['leg_states'].publish(self._leg_states_raw.fill(sec, nanosec, values))
        truth = self._ground_truth
        if truth is None:
            return
        pose = truth.pose()
        if pose is not None:
            position, quat = pose
            self._pubs['pose'].publish(
                self._pose_raw.fill(sec, nanosec, [*position.tolist(), *quat.tolist()])
            )
        wrench = truth.wrench()
        if wrench is not None:
            self._pubs['wrench'].publish(self._wrench_raw.fill(sec, nanosec, wrench.tolist()))

    # -- diagnostics (executor thread) ------------------------------------------------------

    def diagnostics_values(self) -> dict[str, Any]:
        """Everything /diagnostics reports, as name -> value."""
        values: dict[str, Any] = {
            'lifecycle_state': self.lifecycle_state,
            'motor_output_enabled': self._active,
            'backend': self.param('backend'),
            'mode': self.param('mode'),
            'rate_hz_nominal': self.param('rate_hz'),
        }
        now = time.monotonic()
        with self._stats_lock:
            stats = self._monitor.report() if self._monitor is not None else None
            counters = dict(self._counters)
        wall = max(now - self._diag_wall_last, 1e-9)
        values['steps_per_wall_second'] = (counters['cycles'] - self._diag_steps_last) / wall
        self._diag_wall_last = now
        self._diag_steps_last = counters['cycles']
        if stats is not None:
            values['rate_hz'] = stats.rate_hz
            values['period_mean_s'] = stats.mean_period_s
            values['period_jitter_std_s'] = stats.std_period_s
            values['period_min_s'] = stats.min_period_s
            values['period_max_s'] = stats.max_period_s
            values['period_max_abs_jitter_s'] = stats.max_abs_jitter_s
            values['period_p99_abs_jitter_s'] = stats.p99_abs_jitter_s
            values['late_periods'] = stats.late_periods
        values.update(counters)
        if self._pacer is not None and not self._lockstep_mode():
            values.update({f'pacer.{k}': v for k, v in self._pacer.statistics().items()})
        if self._last_sample_ns is not None:
            values['sample_time_s'] = self._last_sample_ns / _NS_PER_S
        if not self._lockstep_mode():
            latency = self._command_latency
            values['command_latency_median_s'] = latency.percentile(50)
            values['command_latency_p99_s'] = latency.percentile(99)
            values['command_latency_max_s'] = float(latency.values().max(initial=0.0))
            latency.clear()
        if self._gate is not None:
            values.update(self._gate.statistics())
            values['current_clamps'] = values['commands_clamped']
        if self._last_backend_error:
            values['last_backend_error'] = self._last_backend_error
        backend = self._backend
        if backend is not None:
            try:
                values.update({f'backend.{k}': v for k, v in backend.statistics().items()})
            except Exception as exc:  # noqa: BLE001 - diagnostics must not kill the node
                values['backend.statistics_error'] = str(exc)
        return values

    def _lockstep_mode(self) -> bool:
        return self.param('mode') == 'lockstep'

    def _publish_diagnostics(self) -> None:
        values = self.diagnostics_values()
        status = DiagnosticStatus()
        status.name = f'{self.get_fully_qualified_name()}: device'
        status.hardware_id = f"haptic_device ({values['backend']})"
        level, message = DiagnosticStatus.OK, 'running'
        state = values['lifecycle_state']
        if self.failed.is_set():
            level, message = DiagnosticStatus.ERROR, self.failure
        elif state != 'active':
            level, message = DiagnosticStatus.WARN, f'{state}: motor output disabled'
        elif values.get('watchdog_state') in ('idle', 'fading', 'zero'):
            level, message = DiagnosticStatus.WARN, (
                f"watchdog {values['watchdog_state']}: no valid current_command, currents zero"
            )
        elif (not self._lockstep_mode() and math.isfinite(values.get('rate_hz', math.nan))
              and values['rate_hz'] < 0.9 * values['rate_hz_nominal']):
            level, message = DiagnosticStatus.WARN, f"rate {values['rate_hz']:.1f} Hz low"
        if self.finished.is_set():
            message = 'finished (max_steps/duration reached)'
        status.level = level
        status.message = message
        status.values = [KeyValue(key=k, value=_format(v)) for k, v in values.items()]
        array = DiagnosticArray()
        if self._lockstep_mode() and self._last_sample_ns is not None:
            array.header.stamp = _stamp(self._last_sample_ns)
        else:
            array.header.stamp = _stamp(time.time_ns())
        array.status = [status]
        self._diag_pub.publish(array)


def _format(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _spin(node: DriverNode, executor: Any) -> int:
    if node.param('mode') == 'realtime':
        # before start(): the loop thread inherits this, then raises its own priority
        try_fifo_priority(node.param('communication_priority'), node.get_logger(),
                          whole_process=True, what='the communication threads')
    if node.param('autostart') and not node.start():
        node.get_logger().error('start-up failed (see above); exiting')
        return 1
    spin_until(executor, lambda: node.finished.is_set() or node.failed.is_set(),
               context=node.context)
    return 1 if node.failed.is_set() else 0


def main(args: list[str] | None = None) -> int:
    # The executor thread must get the GIL quickly from the device loop (default 5 ms).
    sys.setswitchinterval(0.0005)
    return run_node(DriverNode, args=args, spin=_spin, name='driver_node',
                    executor=lambda node: make_executor(node.param('executor')),
                    startup_errors={ParameterException: 2})


if __name__ == '__main__':
    sys.exit(main())
