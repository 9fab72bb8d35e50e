"""ROS 2 node: measured TCP pose/twist in, reference wrench (servo_cf) out.

Thin layer over :class:`virtual_env.renderer.Renderer`: it translates messages, parameters and
timing; all geometry and force computation is ROS-free.
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from visualization_msgs.msg import Marker, MarkerArray

from haptic_common import contract
from haptic_common.node import run_node
from haptic_common.parameters import ParameterBinding
from haptic_common.qos import (
    INPUT_QOS,
    LATCHED_QOS,
    STREAM_INPUT_OVERRIDES,
    STREAM_QOS,
    stream_input_qos,
)
from haptic_common.rotations import matrix_from_quaternion, quaternion_from_matrix
from haptic_common.validation import (
    STAMP_TOLERANCE_S,
    Rejections,
    quaternion_problem,
    stamp_problem,
    stamp_seconds,
    values_problem,
)

from .renderer import VIRTUAL_ENV_NODE_PARAMETERS, Renderer, RenderSettings, Tool
from .scene import (
    Box,
    HalfSpace,
    Mesh,
    Scene,
    SceneError,
    Sphere,
    resolve_scene,
)

MAX_DISTANCE_M = 1.0
"""A TCP position further than this from the base is no measurement of the device."""
MAX_SPEED_M_S = 10.0
"""A TCP speed above this (per axis) is no measurement of a hand-held tool."""

TOOL_PARAMS = ('burr_radius', 'shaft_radius', 'shaft_length')
SETTING_PARAMS = ('max_force', 'max_torque', 'passivity', 'max_passivity_damping')


class VirtualEnvNode(Node):
    """Renders the contact wrench of the dental drill against the selected scene."""

    def __init__(self, **kwargs):
        super().__init__('virtual_env_node', **kwargs)
        self._candidate: Renderer | None = None
        self.renderer: Renderer | None = None  # built below, from the start values
        self.parameters = ParameterBinding(self, VIRTUAL_ENV_NODE_PARAMETERS,
                                           validate=self._validate_parameters,
                                           apply=self._apply_parameters)
        values = self.parameters.values
        self.frame_id = values['frame_id']
        self.twist_timeout = values['twist_timeout']
        self.renderer = self._make_renderer(values['scene'], values)
        self.pub_wrench = self.create_publisher(WrenchStamped, contract.SERVO_CF, STREAM_QOS)
        self.pub_scene = self.create_publisher(MarkerArray, contract.SCENE_MARKERS, LATCHED_QOS)
        self.pub_contacts = self.create_publisher(MarkerArray, contract.CONTACT_MARKERS,
                                                  INPUT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, INPUT_QOS)
        # Best effort (haptic_common.qos): reliable and best-effort publishers are both heard.
        self.create_subscription(PoseStamped, contract.MEASURED_CP, self._on_pose,
                                 stream_input_qos(), qos_overriding_options=STREAM_INPUT_OVERRIDES)
        self.create_subscription(TwistStamped, contract.MEASURED_CV, self._on_twist,
                                 stream_input_qos(), qos_overriding_options=STREAM_INPUT_OVERRIDES)
        self._velocity = np.zeros(3)
        self._twist_time = -math.inf
        self._last_pos = None
        self._last_stamp = None
        self._position = np.zeros(3)
        self._rotation = np.eye(3)
        self._msg = WrenchStamped()
        self._msg.header.frame_id = self.frame_id
        self.cycles = 0
        self.rejected = 0
        self.rejections = Rejections()
        self._reset_window()
        self.create_timer(1.0 / values['diagnostics_rate'], self._diagnostics)
        self.create_timer(1.0 / values['marker_rate'], self._contact_markers)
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
        )
        return Renderer(scene if scene is not None else resolve_scene(scene_name), tool, settings)

    def _validate_parameters(self, values: dict, changed: dict) -> str | None:
        """On-set: a new scene, tool or setting must give a renderer (the scene file loads,
        the tool is consistent); it is built here and put in place by the post-set."""
        if self.renderer is None:
            return None  # the start values: __init__ builds the renderer (a bad scene: exit 1)
        if not set(changed) & ({'scene'} | set(TOOL_PARAMS) | set(SETTING_PARAMS)):
            return None
        keep = None if 'scene' in changed else self.renderer.scene
        try:
            self._candidate = self._make_renderer(values['scene'], values, keep)
        except (SceneError, ValueError) as exc:
            self.get_logger().error(
                f'parameter change refused, keeping scene {self.renderer.scene.name!r}: {exc}'
            )
            return str(exc)
        return None

    def _apply_parameters(self, changed: dict) -> None:
        if 'twist_timeout' in changed:
            self.twist_timeout = changed['twist_timeout']
        renderer, self._candidate = self._candidate, None
        if renderer is not None:
            self.renderer = renderer
            self._publish_scene()
            self.get_logger().info(f'scene {renderer.scene.name!r} loaded')

    # ------------------------------------------------------------------ hot path
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject(self, topic: str, reason: str) -> None:
        self.rejected += 1
        self.rejections.reject(topic, reason)

    def _on_twist(self, msg: TwistStamped) -> None:
        # Checked before any state changes (haptic_common.validation).
        frame = msg.header.frame_id
        v = msg.twist.linear
        reason = 'wrong_frame' if frame and frame != self.frame_id else None
        if reason is None:
            stamp = msg.header.stamp
            reason = stamp_problem(stamp.sec, stamp.nanosec, self._now(), STAMP_TOLERANCE_S)
        if reason is None:
            reason = values_problem((v.x, v.y, v.z), MAX_SPEED_M_S)
        if reason is not None:
            self._reject('measured_cv', reason)
            return
        self._velocity[0], self._velocity[1], self._velocity[2] = v.x, v.y, v.z
        self._twist_time = time.monotonic()

    def _pose_problem(self, msg: PoseStamped) -> str | None:
        frame = msg.header.frame_id
        if frame and frame != self.frame_id:
            return 'wrong_frame'
        stamp = msg.header.stamp
        reason = stamp_problem(stamp.sec, stamp.nanosec, self._now(), STAMP_TOLERANCE_S)
        if reason is not None:
            return reason
        if self._last_stamp is not None and stamp_seconds(stamp.sec, stamp.nanosec) < (
                self._last_stamp):
            return 'out_of_order'
        p, q = msg.pose.position, msg.pose.orientation
        return (values_problem((p.x, p.y, p.z), MAX_DISTANCE_M)
                or quaternion_problem(q.x, q.y, q.z, q.w))

    def _on_pose(self, msg: PoseStamped) -> None:
        reason = self._pose_problem(msg)
        if reason is not None:
            self._reject('measured_cp', reason)
            return
        p = msg.pose.position
        q = msg.pose.orientation
        t0 = time.perf_counter()
        pos = self._position
        pos[0], pos[1], pos[2] = p.x, p.y, p.z
        rot = matrix_from_quaternion(q.x, q.y, q.z, q.w)
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        dt = 0.001
        if self._last_stamp is not None and 0.0 < stamp - self._last_stamp < 0.1:
            dt = stamp - self._last_stamp
        if time.monotonic() - self._twist_time <= self.twist_timeout:
            vel = self._velocity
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
        m = self._msg
        m.header.stamp = msg.header.stamp
        f = m.wrench.force
        t = m.wrench.torque
        f.x, f.y, f.z = float(w[0]), float(w[1]), float(w[2])
        t.x, t.y, t.z = float(w[3]), float(w[4]), float(w[5])
        self.pub_wrench.publish(m)
        dt_us = (time.perf_counter() - t0) * 1e6
        self.cycles += 1
        self._win_n += 1
        self._win_sum += dt_us
        if dt_us > self._win_max:
            self._win_max = dt_us
        if r.penetration_depth > self._win_depth:
            self._win_depth = r.penetration_depth
        if r.n_contacts > self._win_contacts:
            self._win_contacts = r.n_contacts

    # ------------------------------------------------------------------ periodic output
    def _reset_window(self) -> None:
        self._win_n = 0
        self._win_sum = 0.0
        self._win_max = 0.0
        self._win_depth = 0.0
        self._win_contacts = 0

    def _diagnostics(self) -> None:
        r = self.renderer
        st = DiagnosticStatus(name='virtual_env: renderer', hardware_id='virtual_env')
        mean = self._win_sum / self._win_n if self._win_n else 0.0
        if r.waiting_free:
            st.level = DiagnosticStatus.WARN
            st.message = 'tool started inside an object: no force until it is free'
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
        }
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(msg)
        self._reset_window()

    def _contact_markers(self) -> None:
        r = self.renderer
        stamp = self.get_clock().now().to_msg()
        markers = [Marker(action=Marker.DELETEALL)]
        proxy = Marker(ns='proxy', id=0, type=Marker.SPHERE, action=Marker.ADD)
        proxy.header.frame_id = self.frame_id
        proxy.header.stamp = stamp
        proxy.pose.position = Point(x=float(r.proxy[0]), y=float(r.proxy[1]), z=float(r.proxy[2]))
        proxy.pose.orientation.w = 1.0
        d = 2.0 * r.tool.burr_radius
        proxy.scale.x = proxy.scale.y = proxy.scale.z = d
        proxy.color.r, proxy.color.g, proxy.color.b, proxy.color.a = 0.2, 0.8, 0.2, 0.6
        markers.append(proxy)
        for i in range(r.n_contacts):
            c = r.contact_points[i]
            n = r.contact_normals[i]
            depth = float(r.contact_depths[i])
            length = 0.005 + 5.0 * depth
            arrow = Marker(ns='normals', id=i, type=Marker.ARROW, action=Marker.ADD)
            arrow.header.frame_id = self.frame_id
            arrow.header.stamp = stamp
            start = Point(x=float(c[0]), y=float(c[1]), z=float(c[2]))
            end = Point(
                x=float(c[0] + length * n[0]),
                y=float(c[1] + length * n[1]),
                z=float(c[2] + length * n[2]),
            )
            arrow.points = [start, end]
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.0004, 0.0008, 0.001
            arrow.color.r, arrow.color.a = 1.0, 1.0
            arrow.pose.orientation.w = 1.0
            pt = Marker(ns='points', id=i, type=Marker.SPHERE, action=Marker.ADD)
            pt.header = arrow.header
            pt.pose.position = start
            pt.pose.orientation.w = 1.0
            pt.scale.x = pt.scale.y = pt.scale.z = 0.0006
            pt.color.r, pt.color.g, pt.color.a = 1.0, 0.6, 1.0
            text = Marker(ns='depth', id=i, type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
            text.header = arrow.header
            text.pose.position = end
            text.pose.orientation.w = 1.0
            text.scale.z = 0.002
            text.color.r = text.color.g = text.color.b = text.color.a = 1.0
            text.text = f'{depth * 1e3:.2f} mm'
            markers += [arrow, pt, text]
        self.pub_contacts.publish(MarkerArray(markers=markers))

    def _publish_scene(self) -> None:
        self.pub_scene.publish(
            scene_markers(self.renderer.scene, self.frame_id, self.get_clock().now().to_msg())
        )


def scene_markers(scene: Scene, frame_id: str, stamp) -> MarkerArray:
    """Markers of the scene objects (meshes as triangle lists)."""
    markers = [Marker(action=Marker.DELETEALL)]
    for i, o in enumerate(scene.objects):
        m = Marker(ns=o.name, id=i, action=Marker.ADD)
        m.header.frame_id = frame_id
        m.header.stamp = stamp
        m.color.r, m.color.g, m.color.b, m.color.a = o.color
        m.pose.orientation.w = 1.0
        if isinstance(o, HalfSpace):
            m.type = Marker.CUBE
            # a 0.3 m square slab, 2 mm thick, its top face on the surface
            p = o.normal * (o.offset - 0.001)
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            _set_orientation_z_to(m, o.normal)
            m.scale.x, m.scale.y, m.scale.z = 0.3, 0.3, 0.002
        elif isinstance(o, Box):
            m.type = Marker.CUBE
            p = o.pose.position
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            _set_orientation(m, o.pose.rotation)
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in o.size)
        elif isinstance(o, Sphere):
            m.type = Marker.SPHERE
            p = o.center
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            m.scale.x = m.scale.y = m.scale.z = 2.0 * o.radius
        elif isinstance(o, Mesh):
            m.type = Marker.TRIANGLE_LIST
            m.scale.x = m.scale.y = m.scale.z = 1.0
            v = o.vertices[o.faces].reshape(-1, 3).tolist()
            m.points = [Point(x=a, y=b, z=c) for a, b, c in v]
        markers.append(m)
    return MarkerArray(markers=markers)


def _set_orientation(m: Marker, R: np.ndarray) -> None:
    x, y, z, w = quaternion_from_matrix(R).tolist()
    m.pose.orientation.x, m.pose.orientation.y = x, y
    m.pose.orientation.z, m.pose.orientation.w = z, w


def _set_orientation_z_to(m: Marker, n: np.ndarray) -> None:
    """Orientation whose z axis is ``n`` (shortest rotation from +z)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, n)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(z, n))
    if s < 1e-12:
        m.pose.orientation.w = 1.0 if c > 0 else 0.0
        m.pose.orientation.x = 0.0 if c > 0 else 1.0
        return
    angle = math.atan2(s, c)
    axis /= s
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z = (
        float(v) * math.sin(angle / 2) for v in axis
    )
    m.pose.orientation.w = math.cos(angle / 2)


def main(args=None) -> int:
    # EventsExecutor: two 1 kHz subscriptions cost the SingleThreadedExecutor of rclpy.spin()
    # most of a core here.
    return run_node(VirtualEnvNode, args=args, name='virtual_env', executor='events',
                    startup_errors={SceneError: 1, ValueError: 1})


if __name__ == '__main__':
    sys.exit(main())
