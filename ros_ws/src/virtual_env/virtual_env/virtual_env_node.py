"""ROS 2 node: measured TCP pose/twist in, reference wrench (servo_cf) out.

Thin layer over :class:`virtual_env.renderer.Renderer`: it translates messages, parameters and
timing; all geometry and force computation is ROS-free.

With a voxel tooth in the scene (``drill_tooth``) it also runs the drill: the ``drill`` and
``burr_speed`` parameters and the ``drill`` service (std_srvs/SetBool) switch it,
``reset_tooth``/``save_tooth``/``load_tooth`` (std_srvs/Trigger, the file is the
``tooth_state_file`` parameter) manage the carved state, ``removal_events``
(sensor_msgs/PointCloud2) carries the removed voxels at a bounded rate, ``tooth_mesh``
(visualization_msgs/MarkerArray) the re-meshed chunks, and /diagnostics the trainee's score.

The two 1 kHz inputs (``measured_cp``, ``measured_cv``) are taken raw by the node's input thread
(``ve_inputs``; :mod:`haptic_common.raw_intake`, helper node ``<name>_intake``), not by the
executor: the executor's dispatch per message cost the process more CPU than the rendering
(README, "CPU budget per process and thread"). The executor (main thread) serves the rest:
parameters, services, diagnostics and markers; ``_lock`` keeps the two threads off the
renderer's state at the same time. In-process, a caller that spins the executor itself starts
the thread (:meth:`VirtualEnvNode.start_input_thread`) or takes the inputs with
:meth:`VirtualEnvNode.poll`.
"""

from __future__ import annotations

import copy
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from std_msgs.msg import String as StringMsg
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from haptic_common import contract, engagement
from haptic_common.cdr import CdrError, RawTemplate, parse_pose_stamped, parse_twist_stamped
from haptic_common.gc_pauses import freeze_heap, process_gc_pauses
from haptic_common.log_throttle import ThrottledLog
from haptic_common.marker_cdr import ADD, DELETE, DELETEALL, MarkerData, marker_array_cdr
from haptic_common.node import run_node, running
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
from haptic_common.realtime import set_thread_name, try_fifo_priority
from haptic_common.rotations import matrix_from_quaternion_into, quaternion_from_matrix
from haptic_common.validation import (
    STAMP_TOLERANCE_S,
    Rejections,
    quaternion_problem,
    stamp_problem,
    stamp_seconds,
    values_problem,
)

from .drilling import RPM, CuttingModel, removal_cloud_data
from .node_parameters import VIRTUAL_ENV_NODE_PARAMETERS
from .renderer import ENGAGING, RELEASED, Renderer, RenderSettings, Tool
from .scene import (
    Box,
    HalfSpace,
    Mesh,
    Scene,
    SceneError,
    Sphere,
    resolve_scene,
)
from .score import TISSUE_COLORS, drilling_score
from .surface_mesh import BackgroundMesher, SurfaceMesher
from .tissue import VolumeError, VolumeObject
from .twist_history import TwistHistory

MAX_DISTANCE_M = 1.0
"""A TCP position further than this from the base is no measurement of the device."""
MAX_SPEED_M_S = 10.0
"""A TCP speed above this (per axis) is no measurement of a hand-held tool."""
MAX_ANGULAR_SPEED_RAD_S = 100.0
"""An angular speed above this (per axis, 16 turns a second) is no measurement either."""

TOOL_PARAMS = ('burr_radius', 'shaft_radius', 'shaft_length')
SETTING_PARAMS = ('max_force', 'max_torque', 'passivity', 'max_passivity_damping',
                  'reacquire_max_depth', 'engage_force_rate')
CUTTING_PARAMS = ('vibration_amplitude',)  # drilling: CuttingModel fields set at run time
# parameters whose change builds a new renderer (the carved tooth is kept when the scene is)
REBUILD_PARAMS = {'scene', *TOOL_PARAMS, *SETTING_PARAMS, *CUTTING_PARAMS}
# Re-meshed chunks per tooth_mesh message (a 1 mm^3 cut changes 4-8; ~1-2 ms a chunk, in the
# mesher's own thread, never in the executor that runs the 1 kHz pose callback)
MESH_CHUNKS_PER_UPDATE = 4
# GIL switch interval of the node's process [s]: a thread that wants the GIL (the executor
# with a pose) waits at most about this long for the mesher's Python (CPython's default: 5 ms)
GIL_SWITCH_INTERVAL = 0.0005


class VirtualEnvNode(Node):
    """Renders the contact wrench of the dental drill against the selected scene."""

    def __init__(self, **kwargs):
        super().__init__('virtual_env_node', **kwargs)
        self._candidate: Renderer | None = None
        self.renderer: Renderer | None = None  # built below, from the start values
        self._input_priority = 0  # SCHED_FIFO of the input thread (raise_render_path)
        self._mesh_error = ThrottledLog(self.get_logger().error, 5.0)  # the mesher's failures
        self.parameters = ParameterBinding(self, VIRTUAL_ENV_NODE_PARAMETERS,
                                           validate=self._validate_parameters,
                                           apply=self._apply_parameters)
        values = self.parameters.values
        self.frame_id = values['frame_id']
        self.twist_timeout = values['twist_timeout']
        self.renderer = self._make_renderer(values['scene'], values)
        # with sim time a deeper history (haptic_common.qos: a lockstep recorder's repairs)
        self.pub_wrench = self.create_publisher(
            WrenchStamped, contract.SERVO_CF,
            stream_qos(bool(self.get_parameter('use_sim_time').value)))
        self.pub_scene = self.create_publisher(MarkerArray, contract.SCENE_MARKERS, LATCHED_QOS)
        self.pub_contacts = self.create_publisher(MarkerArray, contract.CONTACT_MARKERS,
                                                  INPUT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, INPUT_QOS)
        # Best effort (haptic_common.qos): reliable and best-effort publishers are both heard.
        # Raw: the 1 kHz inputs are read in place and servo_cf leaves from a byte template
        # (haptic_common.cdr); rclpy's message conversions cost more than the rendering.
        # Taken by the input thread (module doc), a sample's pose then its twist as they came.
        self._lock = threading.RLock()
        self._input_thread: threading.Thread | None = None
        self._inputs_stop = threading.Event()
        self.input_failure: BaseException | None = None
        self._intake = RawIntake(self, 'intake', interleave=True)
        # The driver's engagement (latched), first: taken before the poses queued with it.
        # Until the driver says otherwise the output counts as applied (a driver that never
        # publishes it keeps the passivity observer as it always was).
        self.engagement = 'unknown'
        self._intake.subscribe(StringMsg, contract.ENGAGEMENT, copy.copy(LATCHED_QOS),
                               self._on_engagement, DEPTH_OVERRIDES)
        # the twist before the pose in each round of the drain: a sample's twist is then taken
        # before the next sample's pose, which is rendered with it (twist_history)
        self._intake.subscribe(TwistStamped, contract.MEASURED_CV, stream_input_qos(),
                               self._on_twist, STREAM_INPUT_OVERRIDES)
        self._intake.subscribe(PoseStamped, contract.MEASURED_CP, stream_input_qos(),
                               self._on_pose, STREAM_INPUT_OVERRIDES)
        self._twists = TwistHistory()
        self._velocity = np.zeros(3)
        self._twist_time = -math.inf
        self._last_pos = None
        self._last_stamp = None
        self._position = np.zeros(3)
        self._rotation = np.eye(3)
        self._frame_bytes = self.frame_id.encode()
        self._clock_handle = self.get_clock().handle
        self._sim_time = self.get_clock().ros_time_is_active
        self._wrench_raw = RawTemplate(
            WrenchStamped(header=Header(frame_id=self.frame_id)),
            [f'wrench.force.{a}' for a in 'xyz'] + [f'wrench.torque.{a}' for a in 'xyz'])
        self.cycles = 0
        self.rejected = 0
        self.rejections = Rejections()
        self._reset_window()
        # a front end's 'reset proxy' (frontend_bridge): forget a proxy that got stuck
        self.create_service(Trigger, '~/reset_proxy', self._on_reset_proxy)
        self.create_timer(1.0 / values['diagnostics_rate'], self._diagnostics)
        self.create_timer(1.0 / values['marker_rate'], self._contact_markers)
        self._init_drilling(values)
        self._publish_scene()
        self.get_logger().info(
            f'scene {self.renderer.scene.name!r} '
            f'({self.renderer.scene.source}), '
            f'{len(self.renderer.scene.objects)} objects'
        )

    # ------------------------------------------------------------------ parameters
    @staticmethod
    def _make_renderer(scene_name: str, values: dict, scene: Scene | None = None) -> Renderer:
        tool = Tool(**{k: float(values[k]) for k in TOOL_PARAMS})
        settings = RenderSettings(
            max_force=float(values['max_force']),
            max_torque=float(values['max_torque']),
            passivity=bool(values['passivity']),
            max_passivity_damping=float(values['max_passivity_damping']),
            reacquire_max_depth=float(values['reacquire_max_depth']),
            engage_force_rate=float(values['engage_force_rate']),
        )
        cutting = CuttingModel(vibration_amplitude=float(values['vibration_amplitude']))
        return Renderer(scene if scene is not None else resolve_scene(scene_name), tool, settings,
                        cutting)  # fmt: skip

    def _validate_parameters(self, values: dict, changed: dict) -> str | None:
        """On-set: a new scene, tool, setting or cutting model must give a renderer (the scene
        file loads, the tool is consistent); it is built here and put in place by the post-set.
        drill and burr_speed need only their spec's rules."""
        self._candidate = None
        if self.renderer is None:
            return None  # the start values: __init__ builds the renderer (a bad scene: exit 1)
        if set(changed) & REBUILD_PARAMS:
            keep = None if 'scene' in changed else self.renderer.scene
            try:
                self._candidate = self._make_renderer(values['scene'], values, keep)
            except (SceneError, ValueError) as exc:
                self.get_logger().error(
                    f'parameter change refused, keeping scene {self.renderer.scene.name!r}: '
                    f'{exc}')
                return str(exc)
        after = self._candidate if self._candidate is not None else self.renderer
        if changed.get('drill') is True and after.tooth is None:
            # switching the drill on where nothing can be cut is a mistake worth naming
            self._candidate = None
            return f'scene {after.scene.name!r} has no voxel tooth to drill (use drill_tooth)'
        return None

    def _apply_parameters(self, changed: dict) -> None:
        with self._lock:
            self._apply_parameters_locked(changed)

    def _apply_parameters_locked(self, changed: dict) -> None:
        if 'twist_timeout' in changed:
            self.twist_timeout = changed['twist_timeout']
        renderer, self._candidate = self._candidate, None
        if renderer is not None:
            old = self.renderer
            if 'scene' not in changed and old.tooth is not None and renderer.tooth is not None:
                renderer.tooth.adopt(old.tooth)  # same scene, new burr or settings: keep cavity
            renderer.hand_over_from(old)  # the old output fades out: no step
            self.renderer = renderer
            self._new_mesher()
            self._publish_scene()
            del old
            freeze_heap()  # the new scene's model: out of the collector's reach (gc_pauses)
            self.get_logger().info(f'scene {renderer.scene.name!r} loaded')
        tooth = self.renderer.tooth
        if tooth is not None and (renderer is not None or {'drill', 'burr_speed'} & set(changed)):
            tooth.set_drill(bool(self.parameters['drill']), float(self.parameters['burr_speed']))

    def _on_reset_proxy(self, request: Trigger.Request, response: Trigger.Response
                        ) -> Trigger.Response:
        with self._lock:
            self.renderer.reset(keep_output=True)
            self._last_pos = None
        response.success = True
        response.message = ('proxy forgotten; the next pose places it again (safe start: '
                            'on the surface, or released until the tool is free)')
        self.get_logger().info('proxy reset')
        return response

    # ------------------------------------------------------------------ hot path
    def _now(self) -> float:
        """The node's ROS clock [s], twice a cycle: Clock.now() builds a Time object (~10 µs
        of CPU in the loaded graph); without sim time the ROS clock is the system clock, read
        here directly (``_sim_time`` follows use_sim_time, refreshed with the diagnostics)."""
        if not self._sim_time:
            return time.time()
        clock = self._clock_handle
        with clock:
            return clock.get_now().nanoseconds * 1e-9

    def _reject(self, topic: str, reason: str) -> None:
        self.rejected += 1
        self.rejections.reject(topic, reason)

    def _on_engagement(self, data: bytes, _received_s: float = 0.0) -> None:
        """engagement (raw String): whether the device applies the output as rendered
        (:meth:`Renderer.set_output_applied`: the passivity observer while it does not)."""
        try:
            state = deserialize_message(data, StringMsg).data
        except Exception:  # noqa: BLE001 - rclpy raises several types for bad bytes
            with self._lock:
                self._reject('engagement', 'malformed')
            return
        with self._lock:
            if state not in engagement.STATES:
                self._reject('engagement', 'unknown_state')
                return
            self.engagement = state
            self.renderer.set_output_applied(state == engagement.ENGAGED)

    def _on_twist(self, data: bytes, _received_s: float = 0.0) -> None:
        """measured_cv (raw TwistStamped); checked before any state changes
        (haptic_common.validation)."""
        with self._lock:  # the executor thread changes the renderer under it
            try:
                sec, nanosec, frame, twist = parse_twist_stamped(data)
            except CdrError:
                self._reject('measured_cv', 'malformed')
                return
            reason = 'wrong_frame' if frame and frame != self._frame_bytes else None
            if reason is None:
                reason = stamp_problem(sec, nanosec, self._now(), STAMP_TOLERANCE_S)
            if reason is None:
                # the angular part is not rendered, but a twist with a bad one is no measurement
                reason = (values_problem(twist[:3], MAX_SPEED_M_S)
                          or values_problem(twist[3:], MAX_ANGULAR_SPEED_RAD_S))
            if reason is not None:
                self._reject('measured_cv', reason)
                return
            self._velocity[0], self._velocity[1], self._velocity[2] = twist[0], twist[1], twist[2]
            self._twists.add(sec + 1e-9 * nanosec, twist[0], twist[1], twist[2])
            self._twist_time = time.monotonic()

    def _pose_problem(self, sec: int, nanosec: int, frame: bytes,
                      pose: tuple[float, ...]) -> str | None:
        if frame and frame != self._frame_bytes:
            return 'wrong_frame'
        reason = stamp_problem(sec, nanosec, self._now(), STAMP_TOLERANCE_S)
        if reason is not None:
            return reason
        if self._last_stamp is not None and stamp_seconds(sec, nanosec) < self._last_stamp:
            return 'out_of_order'
        return values_problem(pose[:3], MAX_DISTANCE_M) or quaternion_problem(*pose[3:])

    def _on_pose(self, data: bytes, _received_s: float = 0.0) -> None:
        """measured_cp (raw PoseStamped): render, answer on servo_cf with the same stamp."""
        with self._lock:  # the executor thread changes the renderer under it
            try:
                sec, nanosec, frame, pose = parse_pose_stamped(data)
            except CdrError:
                self._reject('measured_cp', 'malformed')
                return
            reason = self._pose_problem(sec, nanosec, frame, pose)
            if reason is not None:
                self._reject('measured_cp', reason)
                return
            t0 = time.perf_counter()
            pos = self._position
            pos[0], pos[1], pos[2] = pose[0], pose[1], pose[2]
            rot = self._rotation  # filled in place: no new array a cycle
            matrix_from_quaternion_into(pose[3], pose[4], pose[5], pose[6], rot)
            stamp = sec + 1e-9 * nanosec
            dt = 0.001
            if self._last_stamp is not None and 0.0 < stamp - self._last_stamp < 0.1:
                dt = stamp - self._last_stamp
            if time.monotonic() - self._twist_time <= self.twist_timeout:
                # the twist of the pose before this one (twist_history: the same whichever
                # stream was taken first), else the newest
                paired = (self._twists.at(self._last_stamp) if self._last_stamp is not None
                          else None)
                vel = paired if paired is not None else self._velocity
            elif self._last_pos is not None:
                vel = (pos - self._last_pos) / dt
            else:
                vel = np.zeros(3)
            self._last_pos = pos.copy()
            self._last_stamp = stamp
            r = self.renderer
            w = r.render(pos, rot, vel, dt)
            if w is None:
                self._reject('measured_cp', 'not_rendered')
                return
            self.pub_wrench.publish(self._wrench_raw.fill(sec, nanosec, w.tolist()))
            dt_us = (time.perf_counter() - t0) * 1e6
            self.cycles += 1
            self._win_n += 1
            self._win_sum += dt_us
            if dt_us > self._win_max:
                self._win_max = dt_us
            depth, contacts = r.penetration_depth, r.n_contacts
            if depth > self._win_depth:
                self._win_depth = depth
            if contacts > self._win_contacts:
                self._win_contacts = contacts

    # ------------------------------------------------------------------ the input thread
    @property
    def input_subscriptions(self) -> list:
        """The raw subscriptions of measured_cp and measured_cv (on the intake's node)."""
        return self._intake.subscriptions

    def poll(self) -> int:
        """Take the queued inputs now, without waiting (in-process callers that spin the
        executor themselves); how many."""
        return self._intake.drain()

    def start_input_thread(self) -> None:
        """Start the input thread (``ve_inputs``): it waits for measured_cp/measured_cv (the
        GIL released) and handles them, until :meth:`stop_input_thread` or the shutdown; an
        error of a handler ends it and is kept in ``input_failure``."""
        if self._input_thread is not None:
            return
        self._inputs_stop.clear()
        priority = self._input_priority

        def inputs() -> None:
            set_thread_name('ve_inputs')
            try_fifo_priority(priority, self.get_logger(), what='the render thread')
            try:
                while not self._inputs_stop.is_set() and running(self.context):
                    # a sample's pose then its twist; a queue of samples in turn, as they came
                    self._intake.wait_ready(0.05)
            except BaseException as exc:  # noqa: BLE001 - handed to the spinning thread
                self.input_failure = exc

        self._input_thread = threading.Thread(target=inputs, name='ve_inputs', daemon=True)
        self._input_thread.start()

    @property
    def render_priority(self) -> int:
        """SCHED_FIFO priority of the render path: ``realtime_priority``, 0 with sim time."""
        if self.get_parameter('use_sim_time').value:
            return 0
        return int(self.parameters['realtime_priority'])

    def raise_render_path(self) -> bool:
        """SCHED_FIFO :attr:`render_priority` for the process's threads but this one (the
        executor's) and the mesher's: the DDS threads that deliver measured_cp/cv to the
        input thread, which raises itself when :meth:`start_input_thread` starts it after this
        call. True when set."""
        keep_normal = {threading.get_native_id()}
        if self.mesh_worker is not None and self.mesh_worker.native_id is not None:
            keep_normal.add(self.mesh_worker.native_id)
        priority = self.render_priority
        raised = try_fifo_priority(priority, self.get_logger(), whole_process=True,
                                   what="virtual_env's render path",
                                   except_threads=frozenset(keep_normal))
        self._input_priority = priority if raised else 0
        return raised

    def stop_input_thread(self, timeout_s: float = 1.0) -> None:
        thread, self._input_thread = self._input_thread, None
        if thread is not None:
            self._inputs_stop.set()
            thread.join(timeout=timeout_s)

    # ------------------------------------------------------------------ periodic output
    def _reset_window(self) -> None:
        self._win_n = 0
        self._win_sum = 0.0
        self._win_max = 0.0
        self._win_depth = 0.0
        self._win_contacts = 0

    def _diagnostics(self) -> None:
        self._sim_time = self.get_clock().ros_time_is_active  # use_sim_time set at run time
        with self._lock:
            msg = self._diagnostics_message()
        self.pub_diag.publish(msg)

    def _diagnostics_message(self) -> DiagnosticArray:
        r = self.renderer
        st = DiagnosticStatus(name='virtual_env: renderer', hardware_id='virtual_env')
        mean = self._win_sum / self._win_n if self._win_n else 0.0
        start = r.start_state
        if start == RELEASED:
            st.level = DiagnosticStatus.WARN
            st.message = (f'tool found inside an object ({r.start_reason}): no force until it '
                          'has left it')
        elif start == ENGAGING:
            st.level = DiagnosticStatus.OK
            st.message = f'force ramping in ({r.start_reason or "engaging"})'
        elif self.rejected:
            st.level = DiagnosticStatus.WARN
            st.message = f'{self.rejected} inputs rejected'
        else:
            st.level = DiagnosticStatus.OK
            st.message = 'in contact' if r.in_contact else 'free'
        values = {
            'scene': r.scene.name,
            'cycles': str(self.cycles),
            'cycles_in_window': str(self._win_n),
            'query_time_mean_us': f'{mean:.1f}',
            'query_time_max_us': f'{self._win_max:.1f}',
            'contacts': str(r.n_contacts),
            'contacts_max_in_window': str(self._win_contacts),
            'penetration_depth_m': f'{r.penetration_depth:.6g}',
            'penetration_depth_max_in_window_m': f'{self._win_depth:.6g}',
            'rejected_inputs': str(self.rejected),
            'rejected_by_reason': self.rejections.summary(),
            'passivity_damping': f'{r.passivity_damping:.3g}',
            'driver_engagement': self.engagement,
            'passivity_observer': 'observing' if r.output_applied else 'credited',
            'start_state': start,
            'start_reason': r.start_reason or 'none',
            'start_events': ', '.join(f'{k}: {v}' for k, v in sorted(r.start_events.items()))
            or 'none',
        }
        values.update({k: format(v, '.6g') if isinstance(v, float) else str(v)
                       for k, v in process_gc_pauses().statistics().items()})
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[st] + self._drilling_status())
        msg.header.stamp = self.get_clock().now().to_msg()
        self._reset_window()
        return msg

    def _contact_markers(self) -> None:
        """The proxy and, per contact, its normal, point and depth, serialised here from the
        renderer's arrays (haptic_common.marker_cdr): rclpy's Marker objects cost ~0.5 ms of
        the 1 kHz process's CPU per message."""
        with self._lock:
            r = self.renderer
            n_contacts = r.n_contacts
            p = r.proxy.tolist()
            points = r.contact_points[:n_contacts].tolist()
            normals = r.contact_normals[:n_contacts].tolist()
            depths = r.contact_depths[:n_contacts].tolist()
        t = self.get_clock().now().to_msg()
        common = {'frame_id': self.frame_id, 'stamp': (t.sec, t.nanosec), 'action': ADD}
        # the fields of a default-constructed Marker(action=DELETEALL)
        markers = [MarkerData(ns='', id=0, type=Marker.ARROW, action=DELETEALL,
                              scale=(0.0, 0.0, 0.0), color=(0.0, 0.0, 0.0, 0.0))]
        d = 2.0 * r.tool.burr_radius
        markers.append(MarkerData(ns='proxy', id=0, type=Marker.SPHERE, **common,
                                  position=(p[0], p[1], p[2]), scale=(d, d, d),
                                  color=(0.2, 0.8, 0.2, 0.6)))
        for i in range(n_contacts):
            c, n, depth = points[i], normals[i], depths[i]
            length = 0.005 + 5.0 * depth
            start = (c[0], c[1], c[2])
            end = (c[0] + length * n[0], c[1] + length * n[1], c[2] + length * n[2])
            markers += [
                MarkerData(ns='normals', id=i, type=Marker.ARROW, **common,
                           points=np.array([start, end]), scale=(0.0004, 0.0008, 0.001),
                           color=(1.0, 0.0, 0.0, 1.0)),
                MarkerData(ns='points', id=i, type=Marker.SPHERE, **common, position=start,
                           scale=(0.0006, 0.0006, 0.0006), color=(1.0, 0.6, 0.0, 1.0)),
                MarkerData(ns='depth', id=i, type=Marker.TEXT_VIEW_FACING, **common,
                           position=end, scale=(0.0, 0.0, 0.002), color=(1.0, 1.0, 1.0, 1.0),
                           text=f'{depth * 1e3:.2f} mm'),
            ]
        self.pub_contacts.publish(marker_array_cdr(markers))

    def _publish_scene(self) -> None:
        t = self.get_clock().now().to_msg()
        self.pub_scene.publish(marker_array_cdr(
            scene_markers(self.renderer.scene, self.frame_id, (t.sec, t.nanosec))))

    # ------------------------------------------------------------------ drilling
    # Everything of the drill lives below and in _init_drilling; the renderer does the work
    # (virtual_env.drilling, _drill_kernels), this only translates.
    def _init_drilling(self, values: dict) -> None:
        self.events_max = int(values['removal_events_max_points'])
        self.events_published = 0
        self.pub_events = self.create_publisher(
            PointCloud2, contract.REMOVAL_EVENTS, QoSProfile(depth=100)
        )
        self.pub_mesh = self.create_publisher(MarkerArray, contract.TOOTH_MESH,
                                              QoSProfile(depth=100))  # fmt: skip
        # the services change or read the tooth the input thread renders against: locked
        self.create_service(SetBool, 'drill', self._locked(self._on_drill))
        self.create_service(Trigger, 'reset_tooth', self._locked(self._on_reset_tooth))
        self.create_service(Trigger, 'save_tooth', self._locked(self._on_save_tooth))
        self.create_service(Trigger, 'load_tooth', self._locked(self._on_load_tooth))
        self.create_service(Trigger, 'resend_tooth_mesh', self._locked(self._on_resend_mesh))
        self.create_timer(1.0 / values['removal_events_rate'],
                          self._publish_removal_events)  # fmt: skip
        self._mesh_rate = float(values['mesh_rate'])
        self._mesher = None
        self.mesh_worker = None
        if self._mesh_rate > 0.0:
            self.mesh_worker = BackgroundMesher(1.0 / self._mesh_rate, MESH_CHUNKS_PER_UPDATE,
                                                self._publish_mesh_updates,
                                                self._on_mesh_error)  # fmt: skip
            self.mesh_worker.start()
        tooth = self.renderer.tooth
        if tooth is not None:
            tooth.set_drill(bool(values['drill']), float(values['burr_speed']))
        self._new_mesher()

    def _locked(self, handler):
        """``handler`` (a service's) run under ``_lock``."""
        def call(request, response):
            with self._lock:
                return handler(request, response)
        return call

    def _new_mesher(self) -> None:
        tooth = self.renderer.tooth
        # every chunk starts dirty: the whole tooth goes out on tooth_mesh, MESH_CHUNKS_PER_UPDATE
        # chunks per update (a second or so), then only what the drill changes
        self._mesher = SurfaceMesher(tooth) if tooth is not None and self._mesh_rate > 0 else None
        if self.mesh_worker is not None:
            self.mesh_worker.replace(self._mesher)

    def destroy_node(self) -> None:
        self.stop_input_thread()
        if getattr(self, 'mesh_worker', None) is not None:
            self.mesh_worker.stop()  # before the publisher goes
        if getattr(self, '_intake', None) is not None:
            self._intake.destroy()
            self._intake = None
        super().destroy_node()

    def _no_tooth(self) -> str | None:
        if self.renderer.tooth is None:
            return f'scene {self.renderer.scene.name!r} has no voxel tooth (use drill_tooth)'
        return None

    def _on_drill(self, request: SetBool.Request, response: SetBool.Response):
        problem = self._no_tooth()
        if problem:
            response.success, response.message = False, problem
            return response
        result = self.set_parameters([Parameter('drill', value=bool(request.data))])[0]
        response.success = result.successful
        response.message = f'drill {"on" if request.data else "off"}' if result.successful \
            else result.reason
        return response

    def _on_reset_tooth(self, request: Trigger.Request, response: Trigger.Response):
        problem = self._no_tooth()
        if problem:
            response.success, response.message = False, problem
            return response
        self.renderer.tooth.reset()
        self.renderer.reset(keep_output=True)
        self._after_tooth_replaced()
        response.success, response.message = True, 'tooth restored to its original volume'
        return response

    def _on_save_tooth(self, request: Trigger.Request, response: Trigger.Response):
        problem = self._no_tooth()
        path = str(self.parameters['tooth_state_file'])
        if not problem:
            try:
                self.renderer.tooth.save(path)
            except VolumeError as exc:
                problem = str(exc)
        response.success = problem is None
        response.message = problem or f'tooth state saved to {path}'
        return response

    def _on_load_tooth(self, request: Trigger.Request, response: Trigger.Response):
        problem = self._no_tooth()
        path = str(self.parameters['tooth_state_file'])
        if not problem:
            try:
                self.renderer.tooth.load(path)  # keeps the current state on any error
            except VolumeError as exc:
                problem = str(exc)
        if problem:
            self.get_logger().error(f'load_tooth refused, tooth kept: {problem}')
        else:
            self.renderer.reset(keep_output=True)
            self._after_tooth_replaced()
        response.success = problem is None
        response.message = problem or f'tooth state loaded from {path}'
        return response

    def _on_resend_mesh(self, request: Trigger.Request, response: Trigger.Response):
        """A late joiner of tooth_mesh (volatile) asks for the whole tooth again."""
        problem = self._no_tooth() or (None if self._mesher else 'tooth meshes are off')
        if not problem:
            self.renderer.tooth.dirty[...] = 1
        response.success = problem is None
        response.message = problem or 'every chunk of the tooth follows on tooth_mesh'
        return response

    def _after_tooth_replaced(self) -> None:
        # events of the replaced state are not removals of this one; the state's chunks are
        # all dirty again (ToothState marks them), so the whole tooth follows on tooth_mesh
        self.renderer.tooth.drain_events()

    def _publish_removal_events(self) -> None:
        with self._lock:
            tooth = self.renderer.tooth
            if tooth is None or tooth.events_pending == 0:
                return
            points, labels = tooth.drain_events(self.events_max)
        msg = PointCloud2()
        msg.header.frame_id = self.frame_id
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.height, msg.width = 1, len(points)
        msg.fields = [
            PointField(name='x', offset=0, datatype=PointField.FLOAT32, count=1),
            PointField(name='y', offset=4, datatype=PointField.FLOAT32, count=1),
            PointField(name='z', offset=8, datatype=PointField.FLOAT32, count=1),
            PointField(name='tissue', offset=12, datatype=PointField.UINT8, count=1),
        ]
        msg.is_bigendian = False
        msg.point_step = 16
        msg.row_step = 16 * len(points)
        msg.is_dense = True
        msg.data = removal_cloud_data(points, labels)
        self.pub_events.publish(msg)
        self.events_published += len(points)

    def _publish_mesh_updates(self, mesher: SurfaceMesher, meshes) -> None:
        """The mesher thread's batch as one tooth_mesh message (serialised here from the
        arrays: rclpy's Point objects would cost ~1 ms per 100 triangles)."""
        self.pub_mesh.publish(marker_array_cdr(self._chunk_markers(mesher, meshes, ns='tooth')))

    def _on_mesh_error(self, exc: Exception) -> None:
        self._mesh_error('tooth_mesh', f'tooth mesh update failed: {type(exc).__name__}: {exc}')

    def _chunk_markers(self, mesher: SurfaceMesher, meshes, ns: str) -> list[MarkerData]:
        """One TRIANGLE_LIST marker per chunk (id = the chunk's linear index), coloured per
        vertex by tissue; an empty chunk becomes a DELETE of its marker."""
        shape = mesher.tooth.chunks_shape
        t = self.get_clock().now().to_msg()
        stamp = (t.sec, t.nanosec)
        out = []
        for m in meshes:
            mid = int(np.ravel_multi_index(m.chunk_id, shape))
            if m.empty:
                out.append(MarkerData(ns=ns, id=mid, action=DELETE, frame_id=self.frame_id,
                                      stamp=stamp))  # fmt: skip
                continue
            tri = m.triangles.ravel()
            out.append(MarkerData(ns=ns, id=mid, frame_id=self.frame_id, stamp=stamp,
                                  points=m.vertices[tri], colors=_TISSUE_RGBA[m.tissue[tri]]))
        return out

    def _drilling_status(self) -> list[DiagnosticStatus]:
        tooth = self.renderer.tooth
        if tooth is None:
            return []
        score = drilling_score(tooth)
        st = DiagnosticStatus(name='virtual_env: drilling', hardware_id='virtual_env')
        st.level = DiagnosticStatus.WARN if score['pulp_exposed'] else DiagnosticStatus.OK
        st.message = ('PULP EXPOSED' if score['pulp_exposed'] else
                      ('cutting' if tooth.cutting else ('drill on' if tooth.drill_on
                                                        else 'drill off')))  # fmt: skip
        values = {
            'drill_on': str(tooth.drill_on),
            'burr_speed_rpm': f'{tooth.burr_speed / RPM:.0f}',
            'touched_tissue': tooth.touched_tissue or 'none',
            'removal_events_published': str(self.events_published),
            'removal_events_dropped': str(tooth.events_dropped),
        }
        for k, v in score.items():
            if isinstance(v, dict):
                values.update({f'{k}.{t}': f'{x:.4g}' for t, x in v.items()})
            elif isinstance(v, float):
                values[k] = f'{v:.6g}'
            else:
                values[k] = str(v)
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        return [st]


# per-vertex colour of each tissue label of the tooth meshes (grey for an unknown one)
_TISSUE_RGBA = np.tile(np.array([0.7, 0.7, 0.7, 1.0], np.float32), (256, 1))
for _label, _rgb in TISSUE_COLORS.items():
    _TISSUE_RGBA[_label, :3] = _rgb


def scene_markers(scene: Scene, frame_id: str, stamp: tuple[int, int]) -> list[MarkerData]:
    """Markers of the scene objects (meshes as triangle lists), first a DELETEALL; published
    as raw CDR (:func:`haptic_common.marker_cdr.marker_array_cdr`): the shipped molar's 61 440
    points as rclpy Point objects cost every start (and scene change) ~0.2 s."""
    # the fields of a default-constructed Marker(action=DELETEALL)
    markers = [MarkerData(ns='', id=0, type=Marker.ARROW, action=Marker.DELETEALL,
                          scale=(0.0, 0.0, 0.0), color=(0.0, 0.0, 0.0, 0.0))]
    for i, o in enumerate(scene.objects):
        common = {'ns': o.name, 'id': i, 'action': Marker.ADD, 'frame_id': frame_id,
                  'stamp': stamp, 'color': tuple(o.color)}
        if isinstance(o, HalfSpace):
            # a 0.3 m square slab, 2 mm thick, its top face on the surface
            p = o.normal * (o.offset - 0.001)
            markers.append(MarkerData(**common, type=Marker.CUBE, position=_xyz(p),
                                      orientation=_orientation_z_to(o.normal),
                                      scale=(0.3, 0.3, 0.002)))
        elif isinstance(o, Box):
            markers.append(MarkerData(**common, type=Marker.CUBE, position=_xyz(o.pose.position),
                                      orientation=tuple(quaternion_from_matrix(
                                          o.pose.rotation).tolist()),
                                      scale=_xyz(o.size)))
        elif isinstance(o, Sphere):
            d = 2.0 * o.radius
            markers.append(MarkerData(**common, type=Marker.SPHERE, position=_xyz(o.center),
                                      scale=(d, d, d)))
        elif isinstance(o, VolumeObject):
            continue  # the node adds the voxel tooth's chunk meshes (ns 'tooth')
        elif isinstance(o, Mesh):
            markers.append(MarkerData(**common, type=Marker.TRIANGLE_LIST,
                                      points=o.vertices[o.faces].reshape(-1, 3)))
    return markers


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _orientation_z_to(n: np.ndarray) -> tuple[float, float, float, float]:
    """Orientation (x, y, z, w) whose z axis is ``n`` (shortest rotation from +z)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(z, n))
    if s < 1e-12:
        return (0.0, 0.0, 0.0, 1.0) if c > 0 else (1.0, 0.0, 0.0, 0.0)
    angle = math.atan2(s, c)
    axis /= s
    x, y, z = (float(v) * math.sin(angle / 2) for v in axis)
    return x, y, z, math.cos(angle / 2)


def spin(node: VirtualEnvNode, executor, until=None) -> None:
    """The inputs on the node's input thread, the executor on this one, until ``until()`` or
    the stop; an error of the input thread is raised here. In real time the render path runs
    SCHED_FIFO (``realtime_priority``): rendered before the normally scheduled processes."""
    node.raise_render_path()
    node.start_input_thread()
    try:
        while (running(node.context) and (until is None or not until())
               and node.input_failure is None):
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.stop_input_thread()
    if node.input_failure is not None:
        raise node.input_failure


def main(args=None) -> int:
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)  # the mesher thread yields the GIL sooner
    # EventsExecutor for what is left on the executor (the 1 kHz inputs have their thread)
    return run_node(VirtualEnvNode, args=args, name='virtual_env', executor='events',
                    spin=spin, startup_errors={SceneError: 1, ValueError: 1})


if __name__ == '__main__':
    sys.exit(main())
