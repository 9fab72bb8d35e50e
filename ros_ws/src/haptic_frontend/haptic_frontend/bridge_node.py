"""frontend_bridge: the graph on a Foxglove WebSocket, and the browser view on HTTP.

``ros2 run haptic_frontend frontend_bridge`` serves ``ws://127.0.0.1:8765`` (subprotocol
``foxglove.sdk.v1``, the Foxglove SDK's server: the project's page, the Foxglove app and
Lichtblick connect the same way) and the page on ``http://127.0.0.1:8080/``.

Channels (docs/interfaces.md): ``/scene``, ``/tool``, ``/contacts``, ``/tooth_mesh``
(foxglove.SceneUpdate; the carved tooth's changed chunks from ``tooth_mesh``, coalesced to at
most one update per display frame, every chunk to a client that subscribes),
``/measured_cp`` (foxglove.PoseInFrame), ``/servo_cf``, ``/measured_cf``,
``/sim/interaction_wrench`` (geometry_msgs/msg/WrenchStamped as JSON), sampled from the 1 kHz
topics at ``display_rate_hz``, and ``/frontend/state`` (JSON, ``state_rate_hz``). Services:
``select_scene``, ``set_strategy``, ``reset``, ``recording``, ``drill``. Client publish:
``sim/hand_target`` (PoseStamped or PoseInFrame JSON) and ``sim/hand_grip`` (Float64 JSON),
forwarded to the ROS topics of the same names, and ``frontend/ack`` (``{"log_time_s": t}``,
not forwarded): the flow control of the display channels (:mod:`haptic_frontend.flow`), which
are held back while a client that acknowledges is more than ``max_in_flight`` behind.

Threads: the ROS executor (main thread) owns every ROS object and every channel log; the SDK
calls the listener and the service handlers on its own threads, which only parse and
validate, then hand a job to the ROS side (a queue and a guard condition) and wait for its
answer with a timeout. The 1 kHz subscriptions are best-effort, depth 1, raw and
not spun (the display timer takes the newest sample), so neither a slow bridge nor a slow or
vanished browser can hold up a publisher: the SDK drops the oldest data messages of a client
whose queue is full, and the display waits for an acknowledging client that is behind.
"""

from __future__ import annotations

from collections.abc import Callable
import concurrent.futures
import datetime
import gc
import ipaddress
import json
import math
import os
from pathlib import Path
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import foxglove
from foxglove import Channel, MessageSchema, Schema, Service, ServiceSchema
from foxglove.channels import PoseInFrameChannel, SceneUpdateChannel
from foxglove.websocket import Capability, ServerListener, StatusLevel
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterEvent,
    ParameterType,
)
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

from haptic_common import contract
from haptic_common.cdr import CdrError, parse_pose_stamped, parse_wrench_stamped
from haptic_common.log_throttle import ThrottledLog
from haptic_common.marker_cdr import MarkerCdrError, read_marker_array
from haptic_common.node import try_shutdown
from haptic_common.qos import LATCHED_QOS

from . import entities, state
from .flow import AckError, DisplayFlow, FlowLimits, parse_ack
from .requests import (
    PARSERS,
    REQUEST_SCHEMAS,
    RESPONSE_SCHEMA,
    Drill,
    HandTarget,
    Recording,
    RequestError,
    Reset,
    SelectScene,
    SetStrategy,
    parse_hand_grip,
    parse_hand_target,
    response,
)
from .tooth_chunks import ToothChunks
from .web import WebServer

SAMPLED = {  # ROS topic -> (message type, Foxglove channel topic)
    contract.MEASURED_CP: (PoseStamped, '/measured_cp'),
    contract.SERVO_CF: (WrenchStamped, '/servo_cf'),
    contract.MEASURED_CF: (WrenchStamped, '/measured_cf'),
    contract.SIM_INTERACTION_WRENCH: (WrenchStamped, '/sim/interaction_wrench'),
}
DISPLAY_CHANNELS = frozenset({channel for _type, channel in SAMPLED.values()}
                             | {'/tool', '/contacts'})
"""The channels of each display tick: held back for a client that is behind (flow)."""
CLIENT_TOPICS = (contract.SIM_HAND_TARGET, contract.SIM_HAND_GRIP)
ACK_TOPIC = 'frontend/ack'
"""Client channel of the display's acknowledgements (haptic_frontend.flow; not forwarded)."""
TOOL_DEFAULTS = {'burr_radius': 0.001, 'shaft_radius': 0.0005, 'shaft_length': 0.02}
_NS = 1_000_000_000
RECORDER_START_TIMEOUT_S = 30.0
TOOTH_REQUEST_TIMEOUT_S = 2.0
"""s without an answer from virtual_env's resend_tooth_mesh after which it is asked again."""
RAD_S_PER_RPM = 2.0 * math.pi / 60.0


class BridgeError(RuntimeError):
    """The ROS side could not do what a client asked (the message says why)."""


def _float_range(low: float, high: float) -> list[FloatingPointRange]:
    return [FloatingPointRange(from_value=low, to_value=high, step=0.0)]


# name: (default, description, range or None, read-only)
PARAMETERS: dict[str, tuple[Any, str, Any, bool]] = {
    'host': ('127.0.0.1', 'address of the WebSocket and HTTP servers; anything but a loopback '
             'address exposes the simulator to the network', None, True),
    'port': (8765, 'WebSocket port (Foxglove protocol, subprotocol foxglove.sdk.v1); 0 = any '
             'free port', [IntegerRange(from_value=0, to_value=65535, step=1)], True),
    'http_port': (8080, 'port of the browser view; 0 = any free port, -1 = no HTTP server',
                  [IntegerRange(from_value=-1, to_value=65535, step=1)], True),
    'web_root': ('', 'folder of the built page (empty: the installed share/haptic_frontend/web)',
                 None, True),
    'display_rate_hz': (60.0, 'rate of the pose, tool, contact and wrench channels [Hz], '
                        'sampled from the 1 kHz topics', _float_range(1.0, 500.0), True),
    'state_rate_hz': (10.0, 'rate of the /frontend/state channel [Hz]',
                      _float_range(0.5, 50.0), True),
    'control_node': ('control_node', 'name of the control node (strategy), relative to '
                     "this node's namespace", None, True),
    'virtual_env_node': ('virtual_env_node', 'name of the virtual environment node (scene, '
                         'tool, proxy reset, drilling)', None, True),
    'frame_id': ('base', 'base frame of every pose and entity', None, True),
    'device_config': ('', 'device.yaml (the home pose for reset tool); empty = installed',
                      None, True),
    'service_timeout': (30.0, 'longest wait for a node to answer a service call [s] (a scene '
                        'change builds the new scene inside virtual_env first)',
                        _float_range(0.1, 60.0), False),
    'message_backlog': (128, 'data messages queued per client before the oldest are dropped '
                        '(once its socket is full: a client that does not acknowledge, see '
                        'max_in_flight, can fall behind by what the socket buffers hold)',
                        [IntegerRange(from_value=16, to_value=100000, step=1)], True),
    'max_in_flight': (0.25, 'most the display channels run ahead of the slowest client that '
                      'acknowledges on frontend/ack (the browser view does) [s]; further '
                      'display ticks are held and counted', _float_range(0.02, 10.0), True),
    'tooth_mesh_max_chunks': (4096, 'most display chunks of the carved tooth kept (and sent '
                              'to a client that joins); further chunks are refused and '
                              'counted', [IntegerRange(from_value=1, to_value=1000000, step=1)],
                              True),
    'force_arrow_scale': (0.001, 'contact arrow length per newton of rendered force [m/N]',
                          _float_range(0.0, 0.1), False),
    'recording_dir': ('recordings', 'folder of the recordings started from a client', None,
                      True),
    'recorder_package': ('haptic_tools', 'package of the rosbag2 recorder executable', None,
                         True),
    'recorder_executable': ('recorder_node', 'the rosbag2 recorder executable', None, True),
    'drill_enabled_parameter': ('drill', "virtual_env's bool parameter that switches "
                                'material removal on', None, True),
    'burr_speed_parameter': ('burr_speed', "virtual_env's double parameter of the burr speed "
                             '[rad/s] (the drill service takes rpm and converts)', None, True),
    'nice': (0, 'niceness added to every thread of the bridge at start, to leave the cores '
             'to virtual_env on a crowded machine (driver and control run SCHED_FIFO and are '
             'never delayed by it); 0 = none', [IntegerRange(from_value=0, to_value=19, step=1)],
             True),
}


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def marker_objects(msg: MarkerArray) -> list[entities.SceneObject]:
    """virtual_env's scene markers (cubes, spheres, triangle lists) as SceneObjects."""
    kinds = {Marker.CUBE: 'cube', Marker.SPHERE: 'sphere', Marker.TRIANGLE_LIST: 'triangles'}
    out = []
    for m in msg.markers:
        if m.action != Marker.ADD or m.type not in kinds:
            continue
        p, q, s, c = m.pose.position, m.pose.orientation, m.scale, m.color
        vertices = None
        if m.type == Marker.TRIANGLE_LIST:
            import numpy as np

            vertices = np.array([(v.x, v.y, v.z) for v in m.points], dtype=np.float64)
        out.append(entities.SceneObject(
            name=m.ns or f'object_{m.id}', kind=kinds[m.type], position=(p.x, p.y, p.z),
            orientation=(q.x, q.y, q.z, q.w), size=(s.x, s.y, s.z),
            color=(c.r, c.g, c.b, c.a), vertices=vertices))
    return out


class _Listener(ServerListener):
    """SDK callbacks (SDK threads): hand everything to the bridge, which locks."""

    def __init__(self, bridge: FrontendBridge) -> None:
        self._bridge = bridge

    def on_subscribe(self, client, channel) -> None:
        self._bridge.client_subscribed(client.id, channel.topic)

    def on_unsubscribe(self, client, channel) -> None:
        self._bridge.client_unsubscribed(client.id, channel.topic)

    def on_client_advertise(self, client, channel) -> None:
        self._bridge.client_advertised(client.id, channel.id, channel.topic, channel.encoding)

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        self._bridge.client_unadvertised(client.id, client_channel_id)

    def on_message_data(self, client, client_channel_id, data) -> None:
        self._bridge.client_message(client.id, client_channel_id, data)


class FrontendBridge(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('frontend_bridge', **kwargs)
        for name, (default, text, bounds, read_only) in PARAMETERS.items():
            desc = ParameterDescriptor(description=text, read_only=read_only)
            if bounds and isinstance(bounds[0], FloatingPointRange):
                desc.floating_point_range = bounds
            elif bounds:
                desc.integer_range = bounds
            self.declare_parameter(name, default, desc)
        p = self.param
        self.frame_id = p('frame_id')
        self._lock = threading.Lock()
        # a client's flood of bad requests: one log line per kind and period, decided before
        # rclpy's logger (whose own throttle costs ~0.8 ms a call; haptic_common.log_throttle)
        self._warn = ThrottledLog(self.get_logger().warning, 2.0)
        self._error = ThrottledLog(self.get_logger().error, 5.0)
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        # SDK threads queue work for the ROS thread and trigger this guard condition
        self._wake = self.create_guard_condition(self._run_jobs)
        self._home = self._home_pose()

        # -- ROS side -------------------------------------------------------------------
        # The 1 kHz topics: best effort, depth 1, on a second node that no executor spins, so
        # no callback runs per sample (4 kHz of them cost this process most of a core): DDS
        # keeps the newest sample and the display timer takes it (rclpy's executors take
        # messages the same way, Subscription.handle.take_message).
        self._sampler = rclpy.create_node(f'{self.get_name()}_sampler',
                                          namespace=self.get_namespace(),
                                          context=self.context,
                                          start_parameter_services=False)
        sampled_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self._sampled = {topic: self._sampler.create_subscription(
            msg_type, topic, lambda _: None, sampled_qos, raw=True)
            for topic, (msg_type, _) in SAMPLED.items()}
        self._last_stamp: dict[str, int] = dict.fromkeys(SAMPLED, 0)
        self.create_subscription(MarkerArray, contract.SCENE_MARKERS, self._on_scene,
                                 LATCHED_QOS, raw=True)
        self.create_subscription(MarkerArray, contract.CONTACT_MARKERS, self._on_contacts, 1)
        # volatile and reliable like virtual_env's publisher (depth 100: 10 Hz batches); raw,
        # read by marker_cdr into arrays (rclpy's Point objects cost ~1 ms per 100 triangles)
        self.create_subscription(MarkerArray, contract.TOOTH_MESH, self._on_tooth_mesh,
                                 QoSProfile(depth=100), raw=True)
        self.create_subscription(DiagnosticArray, contract.DIAGNOSTICS, self._on_diagnostics,
                                 50)
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 50)
        self._pub_target = self.create_publisher(PoseStamped, contract.SIM_HAND_TARGET,
                                                 LATCHED_QOS)
        self._pub_grip = self.create_publisher(Float64, contract.SIM_HAND_GRIP, LATCHED_QOS)
        ns = self.get_namespace().rstrip('/')
        self._nodes = {'control': f'{ns}/{p("control_node")}',
                       'virtual_env': f'{ns}/{p("virtual_env_node")}'}
        self._set_clients = {k: self.create_client(SetParameters, f'{n}/set_parameters')
                             for k, n in self._nodes.items()}
        self._get_clients = {k: self.create_client(GetParameters, f'{n}/get_parameters')
                             for k, n in self._nodes.items()}
        self._reset_proxy = self.create_client(Trigger, f'{self._nodes["virtual_env"]}/'
                                               'reset_proxy')
        # tooth_mesh is volatile: after a start or a scene change the bridge asks for it all.
        # virtual_env's drilling services are in the graph's namespace, like its topics, not
        # under the node as reset_proxy is (docs/interfaces.md)
        self._resend_tooth = self.create_client(Trigger, 'resend_tooth_mesh')
        self._drill_names = (p('drill_enabled_parameter'), p('burr_speed_parameter'))

        # what the graph is doing (ROS thread writes; the state timer reads)
        self.remote: dict[str, Any] = {'strategy': None, 'scene': None, **TOOL_DEFAULTS,
                                       'drill_available': None, 'drill_enabled': None,
                                       'burr_speed_rpm': None}
        self._probed: dict[str, bool] = dict.fromkeys(self._nodes, False)
        self._book = state.DiagnosticsBook()
        self._scene_objects: list[entities.SceneObject] = []
        self._scene_message = None
        self.scene_version = 0
        self._scene_resend = False
        self.tooth = ToothChunks(int(p('tooth_mesh_max_chunks')))
        self._tooth_resend = False  # a client subscribed /tooth_mesh: send every chunk
        # virtual_env has not answered the newest request for its whole tooth yet: asked again
        # (state rate) until it has; (monotonic time, future) of the request in flight
        self._tooth_wanted = False
        self._tooth_call: tuple[float, Any] | None = None
        self._contacts: MarkerArray | None = None
        self._contacts_new = False
        self._proxy: tuple[float, float, float] | None = None
        self.counters = {'poses_sent': 0, 'hand_targets_forwarded': 0, 'hand_targets_rejected':
                         0, 'hand_grips_forwarded': 0, 'client_messages_rejected': 0,
                         'samples_rejected': 0, 'service_calls': 0, 'service_failures': 0}
        self._last_error = ''
        self._rate_window = (time.monotonic(), 0)
        self.rates: dict[str, float] = {}

        # -- client side (guarded by self._lock) ------------------------------------------
        self._subscribers: dict[str, set[int]] = {}
        self._client_channels: dict[tuple[int, int], str] = {}
        self._pending_target: HandTarget | None = None
        self._pending_grip: float | None = None
        self._hand_target = (list(self._home[0]), list(self._home[1]), 1.0)
        self._recording: dict[str, Any] | None = None

        self.flow = DisplayFlow(FlowLimits(max_in_flight_s=float(p('max_in_flight'))))

        # -- the servers -----------------------------------------------------------------
        self._fox = foxglove.Context()
        self._channels = self._make_channels()
        host = p('host')
        if not is_loopback(host):
            self.get_logger().warning(
                f'host {host!r} is not a loopback address: anyone on the network can drive '
                'the simulator')
        self.server = foxglove.start_server(
            name='haptic6 frontend_bridge', host=host, port=p('port'),
            capabilities=[Capability.Services, Capability.ClientPublish, Capability.Time],
            supported_encodings=['json'], server_listener=_Listener(self),
            services=self._make_services(), context=self._fox,
            message_backlog_size=int(p('message_backlog')))
        self.web = None
        if p('http_port') >= 0:
            root = p('web_root') or self._installed_web_root()
            self.web = WebServer(root, host, p('http_port'),
                                 {'ws_port': self.server.port, 'frame_id': self.frame_id})
            self.web.start()
        self.create_timer(1.0 / p('display_rate_hz'), self._display)
        self.create_timer(1.0 / p('state_rate_hz'), self._publish_state)
        url = f'http://{host}:{self.web.port}/' if self.web else '(no page)'
        self.get_logger().info(f'WebSocket ws://{host}:{self.server.port} (foxglove.sdk.v1), '
                               f'view {url}')

    def param(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _home_pose(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        from haptic_model import DeviceModel, default_config_path

        path = self.param('device_config') or str(default_config_path('device.yaml'))
        device = DeviceModel.from_yaml(path)
        R = device.home_pose[:3, :3]
        w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
        q = (0.0, 0.0, 0.0, 1.0) if w < 1e-6 else (
            (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
            (R[1, 0] - R[0, 1]) / (4 * w), w)
        return tuple(float(v) for v in device.home_tcp_position), tuple(float(v) for v in q)

    @staticmethod
    def _installed_web_root() -> str:
        from ament_index_python.packages import get_package_share_directory

        return str(Path(get_package_share_directory('haptic_frontend')) / 'web')

    def _make_channels(self) -> dict[str, Any]:
        ctx = self._fox
        channels: dict[str, Any] = {
            '/scene': SceneUpdateChannel('/scene', context=ctx),
            '/tool': SceneUpdateChannel('/tool', context=ctx),
            '/contacts': SceneUpdateChannel('/contacts', context=ctx),
            '/tooth_mesh': SceneUpdateChannel('/tooth_mesh', context=ctx),
            '/measured_cp': PoseInFrameChannel('/measured_cp', context=ctx),
            '/frontend/state': Channel('/frontend/state', context=ctx, schema=Schema(
                name='haptic_frontend.State', encoding='jsonschema',
                data=json.dumps({'type': 'object'}).encode()), message_encoding='json'),
        }
        wrench = Schema(name='geometry_msgs/msg/WrenchStamped', encoding='jsonschema',
                        data=json.dumps(entities.WRENCH_STAMPED_SCHEMA).encode())
        for topic in ('/servo_cf', '/measured_cf', '/sim/interaction_wrench'):
            channels[topic] = Channel(topic, context=ctx, schema=wrench,
                                      message_encoding='json')
        return channels

    def _make_services(self) -> list[Service]:
        services = []
        response_schema = MessageSchema(encoding='json', schema=Schema(
            name='haptic_frontend.Response', encoding='jsonschema',
            data=json.dumps(RESPONSE_SCHEMA).encode()))
        for name, schema in REQUEST_SCHEMAS.items():
            request = MessageSchema(encoding='json', schema=Schema(
                name=f'haptic_frontend.{name}', encoding='jsonschema',
                data=json.dumps(schema).encode()))
            services.append(Service(name, schema=ServiceSchema(
                f'haptic_frontend/{name}', request=request, response=response_schema),
                handler=self._handler(name)))
        return services

    # == SDK threads =======================================================================

    def _handler(self, name: str) -> Callable:
        parse = PARSERS[name]

        def handle(request) -> bytes:
            with self._lock:
                self.counters['service_calls'] += 1
            try:
                parsed = parse(request.payload)
                if isinstance(parsed, Recording):
                    return self._recording_call(parsed)  # processes, files: not ROS
                return self.on_ros(lambda done: self._dispatch(parsed, done))
            except Exception as exc:
                with self._lock:
                    self.counters['service_failures'] += 1
                    self._last_error = f'{name}: {exc}'
                raise

        return handle

    def on_ros(self, job: Callable[[concurrent.futures.Future], None]) -> Any:
        """Run ``job(done)`` on the ROS thread and wait for ``done`` (service_timeout)."""
        done: concurrent.futures.Future = concurrent.futures.Future()
        self._jobs.put((job, done))
        self._wake.trigger()
        timeout = float(self.param('service_timeout'))
        try:
            return done.result(timeout)
        except concurrent.futures.TimeoutError:
            raise BridgeError(f'the ROS side did not answer within {timeout:g} s') from None

    def client_subscribed(self, client_id: int, topic: str) -> None:
        with self._lock:
            self._subscribers.setdefault(topic, set()).add(client_id)
            if topic == '/scene':
                self._scene_resend = True  # sent by the display timer, once subscribed
            elif topic == '/tooth_mesh':
                self._tooth_resend = True

    def client_unsubscribed(self, client_id: int, topic: str) -> None:
        with self._lock:
            self._subscribers.get(topic, set()).discard(client_id)
        if topic in DISPLAY_CHANNELS:
            self.flow.forget(client_id)  # gone, or no more display: not waited for

    def client_advertised(self, client_id: int, channel_id: int, topic: str,
                          encoding: str) -> None:
        name = topic.lstrip('/')
        with self._lock:
            if (name in CLIENT_TOPICS or name == ACK_TOPIC) and encoding == 'json':
                self._client_channels[(client_id, channel_id)] = name
                return
            self.counters['client_messages_rejected'] += 1
        self._warn_clients(f'client channel {topic!r} ({encoding}) ignored: the bridge takes '
                           f'{", ".join(CLIENT_TOPICS + (ACK_TOPIC,))} in JSON',
                           'client_advertise')

    def client_unadvertised(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            self._client_channels.pop((client_id, channel_id), None)

    def client_message(self, client_id: int, channel_id: int, data: bytes) -> None:
        with self._lock:
            topic = self._client_channels.get((client_id, channel_id))
        try:
            if topic is None:
                raise RequestError(f'message on unknown client channel {channel_id}')
            if topic == ACK_TOPIC:
                try:
                    self.flow.acknowledged(client_id, parse_ack(data), time.monotonic())
                except AckError as exc:
                    self._refuse_client('client_messages_rejected', str(exc), 'ack')
                return
            if topic == 'sim/hand_target':
                target = parse_hand_target(data, self.frame_id)
                with self._lock:
                    self._pending_target = target
            else:
                grip = parse_hand_grip(data)
                with self._lock:
                    self._pending_grip = grip
        except RequestError as exc:
            self._refuse_client('hand_targets_rejected', str(exc), 'hand_target')
            return
        self._wake.trigger()  # the pending target/grip: published by _run_jobs

    def _refuse_client(self, counter: str, message: str, status_id: str) -> None:
        """A client's message refused: counted, kept as the last error, told to the clients."""
        with self._lock:
            self.counters[counter] += 1
            self._last_error = message
        self._warn_clients(message, status_id)

    def _warn_clients(self, message: str, status_id: str) -> None:
        self._warn(status_id, message)
        try:
            self.server.publish_status(message, StatusLevel.Warning, id=status_id)
        except RuntimeError:
            pass  # server stopped

    # == ROS thread ========================================================================

    def _run_jobs(self) -> None:
        while True:
            try:
                job, done = self._jobs.get_nowait()
            except queue.Empty:
                break
            if job is None:
                continue
            try:
                job(done)
            except Exception as exc:  # noqa: BLE001 - the caller gets it as the call's error
                if not done.done():
                    done.set_exception(exc)
        self._publish_hand()

    def _publish_hand(self) -> None:
        with self._lock:
            target, self._pending_target = self._pending_target, None
            grip, self._pending_grip = self._pending_grip, None
        if target is not None:
            position, orientation = target.position, target.orientation
            if orientation is None:
                orientation = self._hand_target[1]
            self._send_target(position, orientation)
        if grip is not None:
            self._send_grip(grip)

    def _send_target(self, position, orientation) -> None:
        msg = PoseStamped()
        msg.header.frame_id = self.frame_id
        msg.header.stamp = self.get_clock().now().to_msg()
        pp, q = msg.pose.position, msg.pose.orientation
        pp.x, pp.y, pp.z = (float(v) for v in position)
        q.x, q.y, q.z, q.w = (float(v) for v in orientation)
        self._pub_target.publish(msg)
        with self._lock:
            self._hand_target = (list(position), list(orientation), self._hand_target[2])
            self.counters['hand_targets_forwarded'] += 1

    def _send_grip(self, grip: float) -> None:
        self._pub_grip.publish(Float64(data=float(grip)))
        with self._lock:
            self._hand_target = (*self._hand_target[:2], float(grip))
            self.counters['hand_grips_forwarded'] += 1

    def _dispatch(self, request: Any, done: concurrent.futures.Future) -> None:
        if isinstance(request, SelectScene):
            self._set_parameters('virtual_env', {'scene': request.scene}, done,
                                 f'scene {request.scene!r} selected')
        elif isinstance(request, SetStrategy):
            self._set_parameters('control', {'strategy': request.strategy}, done,
                                 f'strategy {request.strategy}')
        elif isinstance(request, Reset):
            self._reset(request.target, done)
        elif isinstance(request, Drill):
            self._drill(request, done)
        else:  # pragma: no cover - PARSERS and _dispatch list the same requests
            raise BridgeError(f'no handler for {request!r}')

    def _set_parameters(self, node: str, values: dict[str, Any],
                        done: concurrent.futures.Future, message: str,
                        undeclared: str | None = None) -> None:
        """SetParameters on ``node``; ``undeclared``: the error when the node does not
        declare them (a feature it does not have)."""
        client = self._set_clients[node]
        if not client.service_is_ready():
            raise BridgeError(f'{self._nodes[node]} is not running ({client.srv_name} not '
                              'available)')
        request = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        future = client.call_async(request)

        def answered(f) -> None:
            try:
                results = f.result().results
            except Exception as exc:  # noqa: BLE001 - reported to the caller
                done.set_exception(BridgeError(f'{self._nodes[node]}: {exc}'))
                return
            refused = [f'{k}={v!r}: {r.reason}' for (k, v), r in zip(values.items(), results,
                                                                      strict=False)
                       if not r.successful]
            if refused and undeclared and any('undeclared' in r.reason for r in results):
                done.set_exception(BridgeError(undeclared))
                return
            if refused:
                done.set_exception(BridgeError(f'{self._nodes[node]} refused '
                                               + '; '.join(refused)))
                return
            self.remote.update({k: v for k, v in values.items() if k in ('scene', 'strategy')})
            done.set_result(response(message, **values))

        future.add_done_callback(answered)

    def _reset(self, target: str, done: concurrent.futures.Future) -> None:
        if target in ('tool', 'all'):
            self._send_target(*self._home)
            self._send_grip(1.0)
        if target == 'tool':
            done.set_result(response('hand target back at the home pose, firm grip'))
            return
        client = self._reset_proxy
        if not client.service_is_ready():
            raise BridgeError(f'{client.srv_name} not available (is virtual_env_node running?)')

        def answered(f) -> None:
            try:
                result = f.result()
            except Exception as exc:  # noqa: BLE001
                done.set_exception(BridgeError(f'{client.srv_name}: {exc}'))
                return
            if result.success:
                done.set_result(response(f'{target} reset: {result.message}'))
            else:
                done.set_exception(BridgeError(f'{client.srv_name}: {result.message}'))

        client.call_async(Trigger.Request()).add_done_callback(answered)

    def _drill(self, request: Drill, done: concurrent.futures.Future) -> None:
        enabled_name, speed_name = self._drill_names
        unavailable = (f'drilling not available: {self._nodes["virtual_env"]} has no '
                       f'parameter {enabled_name!r} (no material removal)')
        if self.remote['drill_available'] is False:
            raise BridgeError(unavailable)
        values: dict[str, Any] = {}
        if request.enabled is not None:
            values[enabled_name] = request.enabled
        if request.burr_speed_rpm is not None:
            values[speed_name] = request.burr_speed_rpm * RAD_S_PER_RPM  # SI on the ROS side
        self._set_parameters('virtual_env', values, done, 'drill ' + ', '.join(
            f'{k}={v}' for k, v in values.items()), undeclared=unavailable)

    # -- recording (an SDK thread: files and processes, no ROS) -----------------------------

    def _recording_call(self, request: Recording) -> bytes:
        with self._lock:
            active = self._recording
            if request.action == 'start':
                if active is not None:
                    raise BridgeError(f'already recording to {active["path"]} (stop it first)')
                path = self._recording_path(request)
                self._recording = {'format': request.format, 'path': str(path),
                                   'started': time.time(), 'handle': None}
            elif active is None:
                raise BridgeError('not recording')
            else:
                self._recording = None
        if request.action == 'start':
            try:
                handle = self._start_recording(request.format, path)
            except Exception:
                with self._lock:
                    self._recording = None
                raise
            with self._lock:
                self._recording['handle'] = handle
            return response(f'recording {request.format} to {path}', path=str(path),
                            format=request.format)
        summary = self._stop_recording(active)
        return response(f'recording stopped: {active["path"]}', path=active['path'],
                        format=active['format'], summary=summary)

    def _recording_path(self, request: Recording) -> Path:
        folder = Path(self.param('recording_dir')).resolve()
        name = request.name or 'session_' + datetime.datetime.now().strftime('%Y%m%d_%H%M%S')
        path = folder / (name + '.mcap' if request.format == 'mcap' and not
                         name.endswith('.mcap') else name)
        if path.exists():
            raise BridgeError(f'{path} exists: choose another name')
        return path

    def _start_recording(self, fmt: str, path: Path) -> Any:
        path.parent.mkdir(parents=True, exist_ok=True)
        if fmt == 'mcap':
            # the bridge's own channels (display rate) through the SDK's MCAP writer
            return foxglove.open_mcap(str(path), context=self._fox)
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        package, exe = self.param('recorder_package'), self.param('recorder_executable')
        try:
            program = Path(get_package_prefix(package)) / 'lib' / package / exe
        except PackageNotFoundError as exc:
            raise BridgeError(f'rosbag2 recording needs {package}/{exe}: {exc}') from exc
        ns = self.get_namespace()
        use_sim_time = 'true' if self.get_parameter('use_sim_time').value else 'false'
        log_path = path.with_name(path.name + '.recorder.log')
        with open(log_path, 'w') as log:  # the child keeps its own copy of the descriptor
            proc = subprocess.Popen(
                [str(program), '--ros-args', '-r', f'__ns:={ns}', '-p', f'output:={path}',
                 '-p', f'use_sim_time:={use_sim_time}'],
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        # answer once the recorder has opened its bag (it creates the folder then)
        deadline = time.monotonic() + RECORDER_START_TIMEOUT_S
        while proc.poll() is None and not path.exists():
            if time.monotonic() > deadline:
                proc.kill()
                proc.wait()
                raise BridgeError(f'{exe} did not open {path} within '
                                  f'{RECORDER_START_TIMEOUT_S:g} s')
            time.sleep(0.05)
        if proc.poll() is None:
            return proc
        err = log_path.read_text(errors='replace')[-500:]
        raise BridgeError(f'{exe} exited with {proc.returncode}: {err}')

    def _stop_recording(self, active: dict) -> dict:
        handle = active['handle']
        if active['format'] == 'mcap':
            handle.close()
            return {'bytes': Path(active['path']).stat().st_size}
        handle.send_signal(signal.SIGINT)
        try:
            handle.wait(20.0)
        except subprocess.TimeoutExpired:
            handle.kill()
            handle.wait()
            raise BridgeError('the recorder did not stop within 20 s (killed; the bag may be '
                              'incomplete)') from None
        summary_file = Path(active['path']) / 'recording_summary.yaml'
        if summary_file.is_file():
            from haptic_common import yaml_text

            return yaml_text.safe_load(summary_file.read_text()) or {}
        return {'returncode': handle.returncode}

    # -- ROS callbacks ---------------------------------------------------------------------

    def _take_newest(self, topic: str) -> bytes | None:
        """The newest sample of a sampled topic not sent yet (raw CDR), or None."""
        sub = self._sampled[topic]
        newest = None
        with sub.handle:
            while True:  # depth 1: at most one, but take until empty
                taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                newest = taken[0]
        return newest

    def _on_scene(self, data: bytes) -> None:
        began = time.perf_counter()
        try:
            # raw in, deserialised here: a 20k-triangle mesh is 61 440 Points, ~0.4 s of
            # rclpy conversion, which the log line reports
            msg = deserialize_message(data, MarkerArray)
            objects = marker_objects(msg)
        except ValueError as exc:
            self.get_logger().error(f'scene markers unusable: {exc}')
            return
        self.scene_version += 1
        self._scene_objects = objects
        self._scene_message = entities.scene_update(objects, self.scene_version,
                                                    time.time_ns(), self.frame_id)
        self._channels['/scene'].log(self._scene_message)
        # a new scene (or tool) in virtual_env: its tooth, if any, follows from scratch; the
        # chunks may have come before these markers, so ask for them again
        self.tooth.clear()
        self._request_tooth_mesh()
        self.get_logger().info(f'scene version {self.scene_version}: {len(objects)} objects '
                               f'({time.perf_counter() - began:.2f} s to convert)')

    def _on_tooth_mesh(self, data: bytes) -> None:
        """Keep the newest mesh of each chunk; the display timer sends the changes."""
        refused = self.tooth.counters['refused']
        try:
            self.tooth.apply(read_marker_array(data))
        except MarkerCdrError as exc:
            self.tooth.counters['refused'] += 1
            self.tooth.last_error = str(exc)
        if self.tooth.counters['refused'] > refused:
            self._error('tooth_mesh', f'tooth_mesh: {self.tooth.last_error}')

    def _request_tooth_mesh(self) -> None:
        """Ask virtual_env for every chunk of its tooth (tooth_mesh is volatile), and again
        from :meth:`_probe` until it has answered: a request not sent (its service not ready)
        or not answered left the view with the chunks meshed after the scene change only
        (79 of 148 in a CI run)."""
        self._tooth_wanted = True
        self._forget_tooth_call()  # a newer scene or start: the answer to an older one is moot
        self._send_tooth_request()

    def _forget_tooth_call(self) -> None:
        """Drop the request in flight (its answer, if any, is ignored; rclpy's client no
        longer keeps it pending)."""
        if self._tooth_call is not None:
            self._resend_tooth.remove_pending_request(self._tooth_call[1])
            self._tooth_call = None

    def _send_tooth_request(self) -> None:
        if not self._tooth_wanted:
            return
        now = time.monotonic()
        if self._tooth_call is not None:
            if now - self._tooth_call[0] < TOOTH_REQUEST_TIMEOUT_S:
                return  # in flight
            self._forget_tooth_call()  # unanswered: asked again
        if not self._resend_tooth.service_is_ready():
            return
        future = self._resend_tooth.call_async(Trigger.Request())
        self._tooth_call = (now, future)
        future.add_done_callback(self._tooth_answered)

    def _tooth_answered(self, future) -> None:
        if self._tooth_call is None or self._tooth_call[1] is not future:
            return  # superseded
        self._tooth_call = None
        try:
            future.result()
        except Exception:  # noqa: BLE001 - any failure: asked again from _probe
            return
        self._tooth_wanted = False  # every chunk follows on tooth_mesh (or there is no tooth)

    def _on_contacts(self, msg: MarkerArray) -> None:
        self._contacts = msg
        self._contacts_new = True
        for m in msg.markers:
            if m.ns == 'proxy' and m.action == Marker.ADD:
                p = m.pose.position
                self._proxy = (p.x, p.y, p.z)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for s in msg.status:
            self._book.update(s.name, int.from_bytes(s.level, 'little')
                              if isinstance(s.level, bytes) else s.level, s.message,
                              s.hardware_id, {kv.key: kv.value for kv in s.values}, now)

    def _on_parameter_event(self, msg: ParameterEvent) -> None:
        for key, node in self._nodes.items():
            if msg.node != node:
                continue
            for p in [*msg.new_parameters, *msg.changed_parameters]:
                self._remember(key, p.name, parameter_value_to_python(p.value))

    def _remember(self, node: str, name: str, value: Any) -> None:
        if node == 'control' and name == 'strategy':
            self.remote['strategy'] = value
        elif node == 'virtual_env':
            if name in ('scene', *TOOL_DEFAULTS):
                self.remote[name] = value
            elif name == self._drill_names[0]:
                self.remote['drill_enabled'] = value
                self.remote['drill_available'] = True
            elif name == self._drill_names[1]:
                self.remote['burr_speed_rpm'] = float(value) / RAD_S_PER_RPM

    def _probe(self) -> None:
        """Read the parameters the view shows once a node's services appear (and again after
        it restarted); later changes come with /parameter_events. One request per group:
        rclpy answers a request naming an undeclared parameter with no values at all.
        Also repeats an unanswered request for virtual_env's whole tooth."""
        self._send_tooth_request()
        wanted = {'control': [['strategy']],
                  'virtual_env': [['scene', *TOOL_DEFAULTS], list(self._drill_names)]}
        for node, client in self._get_clients.items():
            if not client.service_is_ready():
                self._probed[node] = False
                continue
            if self._probed[node]:
                continue
            self._probed[node] = True
            if node == 'virtual_env':
                self._request_tooth_mesh()  # started after virtual_env, or it restarted
            for names in wanted[node]:
                request = GetParameters.Request(names=names)
                client.call_async(request).add_done_callback(
                    lambda f, node=node, names=names: self._probed_values(node, names, f))

    def _probed_values(self, node: str, names: list[str], future) -> None:
        try:
            values = future.result().values
        except Exception:  # noqa: BLE001 - probe again later
            self._probed[node] = False
            return
        if not values and names == list(self._drill_names):
            self.remote['drill_available'] = False
            return
        for name, value in zip(names, values, strict=False):
            if value.type != ParameterType.PARAMETER_NOT_SET:
                self._remember(node, name, parameter_value_to_python(value))

    # -- timers ------------------------------------------------------------------------------

    def _display(self) -> None:
        """Newest sample of each 1 kHz topic to its channel (if it changed), the tool and
        the contacts; the scene again for a client that just subscribed."""
        with self._lock:
            resend, self._scene_resend = self._scene_resend, False
        if resend and self._scene_message is not None:
            self._channels['/scene'].log(self._scene_message)
        now_ns = time.time_ns()
        with self._lock:
            tooth_resend, self._tooth_resend = self._tooth_resend, False
        tooth = (self.tooth.snapshot(now_ns, self.frame_id) if tooth_resend
                 else self.tooth.take_update(now_ns, self.frame_id))
        if tooth is not None:
            self._channels['/tooth_mesh'].log(tooth, log_time=now_ns)
        if not self.flow.may_send(time.monotonic()):
            return  # a client is behind: the newest samples wait in their queues (depth 1)
        sent = False
        for topic, (msg_type, channel) in SAMPLED.items():
            data = self._take_newest(topic)
            if data is None:
                continue
            sent = True
            # the fields straight from the CDR bytes: rclpy's conversion to message objects
            # was the largest cost of a display tick (4 messages, 60 Hz)
            try:
                sec, nanosec, frame, values = (parse_pose_stamped(data)
                                               if msg_type is PoseStamped
                                               else parse_wrench_stamped(data))
            except CdrError as exc:
                self.counters['samples_rejected'] += 1
                self._last_error = f'{topic}: {exc}'
                continue
            stamp_ns = sec * _NS + nanosec
            self._last_stamp[topic] = stamp_ns
            if msg_type is PoseStamped:
                position, orientation = values[:3], values[3:]
                self._channels[channel].log(
                    entities.pose_in_frame(position, orientation, stamp_ns, self.frame_id),
                    log_time=now_ns)
                r = self.remote
                self._channels['/tool'].log(entities.tool_update(
                    position, orientation, r['burr_radius'], r['shaft_radius'],
                    r['shaft_length'], self._proxy, stamp_ns, self.frame_id), log_time=now_ns)
                self.counters['poses_sent'] += 1
                self._pose_latency_s = now_ns / _NS - stamp_ns / _NS
            else:
                self._channels[channel].log(entities.wrench_json(
                    stamp_ns, frame.decode(errors='replace'), values), log_time=now_ns)
                if topic == contract.SERVO_CF:
                    f = values
                    self._servo_force = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        if self._contacts_new and self._contacts is not None:
            self._contacts_new = False
            points, normals, depths = [], [], []
            for m in self._contacts.markers:
                if m.ns == 'normals' and m.action == Marker.ADD and len(m.points) == 2:
                    a, b = m.points
                    n = (b.x - a.x, b.y - a.y, b.z - a.z)
                    length = math.sqrt(sum(v * v for v in n))
                    points.append((a.x, a.y, a.z))
                    normals.append(n)
                    depths.append(max(0.0, (length - 0.005) / 5.0))  # virtual_env's scaling
            self._channels['/contacts'].log(entities.contacts_update(
                points, normals, depths, getattr(self, '_servo_force', 0.0),
                float(self.param('force_arrow_scale')), now_ns, self.frame_id),
                log_time=now_ns)
            sent = True
        if sent:
            self.flow.sent(now_ns / _NS)

    def _publish_state(self) -> None:
        self._probe()
        now = time.monotonic()
        start, poses = self._rate_window
        if now - start >= 1.0:
            self.rates = {'display_hz': (self.counters['poses_sent'] - poses) / (now - start)}
            self._rate_window = (now, self.counters['poses_sent'])
        with self._lock:
            counters = dict(self.counters)
            clients = len(set().union(*self._subscribers.values())) if self._subscribers \
                else 0
            recording = None if self._recording is None else {
                k: v for k, v in self._recording.items() if k != 'handle'}
            target, orientation, grip = self._hand_target
            last_error = self._last_error
        summary = state.summary(self._book, now)
        summary['rates'].update({'bridge': self.rates})
        summary['latency']['bridge_pose_ms'] = 1e3 * getattr(self, '_pose_latency_s', math.nan)
        r = self.remote
        message = {
            'stamp': time.time(),
            'scene': {'name': r['scene'], 'version': self.scene_version,
                      'objects': [o.name for o in self._scene_objects]},
            'strategy': r['strategy'],
            'tool': {k: r[k] for k in TOOL_DEFAULTS},
            'drill': {'available': r['drill_available'], 'enabled': r['drill_enabled'],
                      'burr_speed_rpm': r['burr_speed_rpm']},
            'tooth_mesh': {'chunks': len(self.tooth), 'triangles': self.tooth.triangles,
                           'sequence': self.tooth.sequence, **self.tooth.counters,
                           'last_error': self.tooth.last_error},
            'recording': recording,
            'hand': {'position': target, 'orientation': orientation, 'grip': grip},
            'home': {'position': list(self._home[0]), 'orientation': list(self._home[1])},
            'clients': clients,
            'bridge': {**counters, 'last_error': last_error,
                       'display_ticks_held': self.flow.ticks_held,
                       'acknowledging_clients': self.flow.clients(now),
                       'display_behind_ms': 1e3 * self.flow.behind_s(now)},
            **summary,
            'diagnostics': state.all_values(self._book),
        }
        self._channels['/frontend/state'].log(_finite(message))

    # -- shutdown ------------------------------------------------------------------------------

    def close(self) -> None:
        with self._lock:
            active, self._recording = self._recording, None
        if active is not None and active.get('handle') is not None:
            try:
                self._stop_recording(active)
            except BridgeError as exc:
                self.get_logger().error(str(exc))
        self.server.stop()
        if self.web is not None:
            self.web.stop()
        self._sampler.destroy_node()


def _finite(value: Any) -> Any:
    """JSON has no NaN: unknown numbers become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _renice(increment: int) -> None:
    """Lower the priority of every thread of the process (the SDK's included: Linux keeps a
    nice value per thread), so the real-time graph keeps the cores."""
    if increment <= 0:
        return
    for task in os.listdir('/proc/self/task'):
        tid = int(task)
        try:
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid)
                           + increment)
        except OSError:
            pass  # a thread that just ended


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = FrontendBridge()
        # The modules and the model stay for the whole run: out of the collector's way, so a
        # full collection (which stalls the display timer) walks only what the run allocates
        gc.freeze()
        _renice(int(node.param('nice')))
        # SingleThreadedExecutor: the bridge spins nothing at 1 kHz, and rclpy's
        # EventsExecutor answered service calls of fresh clients only after seconds here
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - reported, then a non-zero exit
        # Ctrl-C under a running callback: rclpy shuts the context down, or a C++ call turns
        # the KeyboardInterrupt into another error (its cause)
        # (also while the node is still being built: then there is no node to ask)
        if isinstance(exc.__cause__, KeyboardInterrupt) or not rclpy.ok():
            return 0
        rclpy.logging.get_logger('frontend_bridge').fatal(f'cannot run: {exc}')
        return 1
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        try_shutdown()
        # Everything is closed: the interpreter's last full collection would only free memory
        # the process gives back anyway, and on a loaded machine it took seconds of the stop
        gc.freeze()
    return 0


if __name__ == '__main__':
    sys.exit(main())
