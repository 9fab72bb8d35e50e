"""The node in-process, with its own rclpy Context: pose in, wrench out, parameters, markers."""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray

from haptic_common.node import wait_until
from haptic_common.qos import LATCHED_QOS
from virtual_env.virtual_env_node import VirtualEnvNode

HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276


@pytest.fixture
def ros(ros_context):
    ctx = ros_context
    node = VirtualEnvNode(context=ctx)
    node.start_input_thread()  # the 1 kHz inputs: taken as the installed node does
    peer = rclpy.create_node('peer', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    yield ctx, node, peer, ex
    ex.shutdown()
    peer.destroy_node()
    node.destroy_node()


def spin_until(ex, cond, timeout=10.0):
    return wait_until(ex, cond, timeout, 0.02)


def pose(z, x=0.0, sec=1, nanosec=0):
    m = PoseStamped()
    m.header.frame_id = 'base'
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
    m.pose.position.x, m.pose.position.z = x, z
    m.pose.orientation.w = 1.0
    return m


def test_pose_in_wrench_out(ros):
    ctx, node, peer, ex = ros
    got = []
    peer.create_subscription(WrenchStamped, 'servo_cf', got.append, 10)
    pub = peer.create_publisher(PoseStamped, 'measured_cp', 10)
    assert spin_until(ex, lambda: pub.get_subscription_count() > 0)
    rb = node.renderer.tool.burr_radius
    zs = [HOME_Z - 0.001 * k for k in range(10)] + [WALL_Z + rb - 0.001] * 3
    for i, z in enumerate(zs):
        pub.publish(pose(z, nanosec=i * 1000000))
        assert spin_until(ex, lambda n=i: len(got) > n)
    assert len(got) == len(zs)  # one wrench per pose
    last = got[-1]
    assert last.header.frame_id == 'base'
    assert last.header.stamp.nanosec == (len(zs) - 1) * 1000000
    assert last.wrench.force.z == pytest.approx(50.0, abs=0.05)
    assert got[0].wrench.force.z == 0.0
    # non-finite poses are ignored (no output) and counted
    pub.publish(pose(math.nan))
    spin_until(ex, lambda: node.rejected > 0, timeout=2.0)
    assert node.rejected == 1
    pub.publish(pose(float('inf')))
    pub.publish(pose(WALL_Z + rb - 0.001, nanosec=len(zs) * 1000000))
    assert spin_until(ex, lambda: len(got) > len(zs))
    assert node.rejected == 2
    assert all(math.isfinite(w.wrench.force.z) for w in got)
    assert got[-1].wrench.force.z == pytest.approx(50.0, abs=0.05)


def test_scene_markers_latched_and_diagnostics(ros):
    ctx, node, peer, ex = ros
    scenes, diags = [], []
    # a late joiner, with the latched QoS of the contract
    peer.create_subscription(MarkerArray, 'scene_markers', scenes.append, LATCHED_QOS)
    peer.create_subscription(DiagnosticArray, '/diagnostics', diags.append, 10)
    assert spin_until(ex, lambda: scenes and diags, timeout=5.0)
    assert any(m.ns == 'wall' for m in scenes[0].markers)
    keys = {kv.key for kv in diags[0].status[0].values}
    assert {'query_time_mean_us', 'contacts', 'penetration_depth_m', 'rejected_inputs'} <= keys


def test_bad_scene_at_run_time_is_refused(ros, tmp_path):
    ctx, node, peer, ex = ros
    res = node.set_parameters([Parameter('scene', value='no_such_scene')])[0]
    assert not res.successful and 'unknown scene' in res.reason
    assert node.renderer.scene.name == 'wall'
    bad = tmp_path / 'bad.yaml'
    bad.write_text('objects: [{type: mesh, file: missing.stl, stiffness: 1, damping: 0}]')
    res = node.set_parameters([Parameter('scene', value=str(bad))])[0]
    assert not res.successful and 'missing.stl' in res.reason
    assert node.renderer.scene.name == 'wall'
    res = node.set_parameters([Parameter('scene', value='tooth')])[0]
    assert res.successful and node.renderer.scene.name == 'tooth'
    res = node.set_parameters([Parameter('burr_radius', value=0.0004)])[0]
    assert not res.successful  # below the shaft radius
    res = node.set_parameters([Parameter('burr_radius', value=0.0015)])[0]
    assert res.successful and node.renderer.tool.burr_radius == 0.0015
    assert node.renderer.scene.name == 'tooth'


def test_parameters_have_descriptions_and_ranges(ros):
    ctx, node, peer, ex = ros
    desc = node.describe_parameters(['burr_radius', 'scene', 'max_force'])
    assert all(d.description for d in desc)
    assert desc[0].floating_point_range[0].from_value == pytest.approx(1e-4)


def test_bad_scene_at_start_raises_naming_it(ros_context):
    from virtual_env.scene import SceneError

    with pytest.raises(SceneError, match='no_such_scene'):
        VirtualEnvNode(context=ros_context,
                       parameter_overrides=[Parameter('scene', value='no_such_scene')])


def test_reset_proxy_service_forgets_the_proxy(ros):
    from std_srvs.srv import Trigger

    ctx, node, peer, ex = ros
    got = []
    peer.create_subscription(WrenchStamped, 'servo_cf', got.append, 10)
    pub = peer.create_publisher(PoseStamped, 'measured_cp', 10)
    assert spin_until(ex, lambda: pub.get_subscription_count() > 0)
    pub.publish(pose(HOME_Z))
    assert spin_until(ex, lambda: len(got) == 1)
    assert node.renderer.initialised
    client = peer.create_client(Trigger, '/virtual_env_node/reset_proxy')
    assert spin_until(ex, client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert spin_until(ex, future.done)
    assert future.result().success and 'proxy' in future.result().message
    assert not node.renderer.initialised


def test_contact_markers_are_a_marker_array_of_the_proxy_and_each_contact(ros):
    """contact_markers are written as raw CDR (haptic_common.marker_cdr): rclpy reads them as
    the MarkerArray the node used to build from Marker objects."""
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import Marker

    ctx, node, peer, ex = ros
    rb = node.renderer.tool.burr_radius
    zs = [HOME_Z - 0.001 * k for k in range(10)] + [WALL_Z + rb - 0.0005] * 3
    for i, z in enumerate(zs):
        node._on_pose(serialize_message(pose(z, nanosec=i * 1000000)))
    assert node.renderer.n_contacts == 1
    sent = []
    node.pub_contacts.publish = sent.append
    node._contact_markers()
    msg = deserialize_message(sent[0], MarkerArray)
    kinds = [(m.ns, m.type, m.action) for m in msg.markers]
    assert kinds == [('', Marker.ARROW, Marker.DELETEALL), ('proxy', Marker.SPHERE, Marker.ADD),
                     ('normals', Marker.ARROW, Marker.ADD), ('points', Marker.SPHERE, Marker.ADD),
                     ('depth', Marker.TEXT_VIEW_FACING, Marker.ADD)]
    proxy, arrow, point, text = msg.markers[1:]
    assert all(m.header.frame_id == 'base' for m in msg.markers[1:])
    assert proxy.pose.position.z == pytest.approx(node.renderer.proxy[2])
    assert proxy.scale.x == pytest.approx(2 * rb) and proxy.color.a == pytest.approx(0.6)
    c = node.renderer.contact_points[0]
    depth = float(node.renderer.contact_depths[0])
    assert depth == pytest.approx(0.0005, rel=1e-3)
    start, end = arrow.points
    assert (start.x, start.y, start.z) == pytest.approx(tuple(c))
    assert end.z - start.z == pytest.approx(0.005 + 5.0 * depth)  # the wall's normal is +z
    assert (arrow.color.r, arrow.color.g, arrow.color.a) == (1.0, 0.0, 1.0)
    assert arrow.pose.orientation.w == 1.0 and arrow.scale.y == pytest.approx(0.0008)
    assert point.pose.position.z == pytest.approx(c[2])
    assert point.color.g == pytest.approx(0.6) and point.scale.z == pytest.approx(0.0006)
    assert text.text == f'{depth * 1e3:.2f} mm' and text.scale.z == pytest.approx(0.002)
    assert text.pose.position.z == pytest.approx(end.z)


def test_stamps_are_judged_against_the_ros_clock_with_and_without_sim_time(ros_context):
    """The fast clock read of the hot path is the node's ROS clock: the system clock, or with
    use_sim_time the /clock time (0 before the first /clock message)."""
    from rclpy.serialization import serialize_message

    for sim, stamp_s, future in ((False, time.time() + 0.5, False),
                                 (False, time.time() + 5.0, True),
                                 (True, 0.5, False), (True, 5.0, True)):
        node = VirtualEnvNode(context=ros_context,
                              parameter_overrides=[Parameter('use_sim_time', value=sim)])
        try:
            sec = int(stamp_s)
            node._on_pose(serialize_message(pose(HOME_Z, sec=sec,
                                                 nanosec=int((stamp_s - sec) * 1e9))))
            assert node.rejections.count('measured_cp', 'future') == int(future), (sim, stamp_s)
            assert node.cycles == int(not future)
        finally:
            node.destroy_node()


def test_the_drivers_engagement_tells_the_renderer_whether_its_output_is_applied(ros):
    """engagement (latched String): not ``engaged`` = the device does not apply the output as
    rendered, so the passivity observer is credited (Renderer.set_output_applied); a state
    that is not one is refused and counted, and changes nothing."""
    from std_msgs.msg import String

    ctx, node, peer, ex = ros
    assert node.renderer.output_applied and node.engagement == 'unknown'
    pub = peer.create_publisher(String, 'engagement', LATCHED_QOS)
    pub.publish(String(data='fading'))
    assert spin_until(ex, lambda: node.engagement == 'fading')
    assert not node.renderer.output_applied
    pub.publish(String(data='sleeping'))
    assert spin_until(ex, lambda: node.rejected == 1)
    assert node.rejections.summary() == 'engagement.unknown_state=1'
    assert node.engagement == 'fading' and not node.renderer.output_applied
    pub.publish(String(data='engaged'))
    assert spin_until(ex, lambda: node.engagement == 'engaged')
    assert node.renderer.output_applied
    # a scene change hands the state over to the new renderer
    pub.publish(String(data='engaging'))
    assert spin_until(ex, lambda: node.engagement == 'engaging')
    old = node.renderer
    node.set_parameters([Parameter('scene', value='tooth')])
    assert node.renderer is not old and not node.renderer.output_applied


def test_a_pose_is_rendered_with_the_previous_samples_twist_in_either_order(ros_context):
    """The velocity a pose is rendered with does not depend on whether its own sample's twist
    was taken before or after it (the middleware hands the two streams over separately): it
    is the twist of the pose before. In contact with the wall's damping a different velocity
    is a different force, so the rendered wrench of the second pose must be the same both
    ways."""
    from geometry_msgs.msg import TwistStamped
    from rclpy.serialization import serialize_message

    def twist(vz, nanosec):
        m = TwistStamped()
        m.header.frame_id = 'base'
        m.header.stamp.sec, m.header.stamp.nanosec = 1, nanosec
        m.twist.linear.z = vz
        return serialize_message(m)

    wrenches = []
    for twist_first in (True, False):
        node = VirtualEnvNode(context=ros_context)
        try:
            touch = WALL_Z + node.renderer.tool.burr_radius
            # from 1 mm above the wall to 0.5 mm into it, a sample a millisecond; the twists
            # alternate in sign, so that the sample a pose is paired with shows in the force
            zs = np.linspace(touch + 0.001, touch - 0.0005, 30)
            for k, z in enumerate(zs):
                samples = [(node._on_twist, twist(0.05 * (-1) ** k, k * 1000000)),
                           (node._on_pose, serialize_message(pose(z, nanosec=k * 1000000)))]
                if k == len(zs) - 1 and not twist_first:
                    samples.reverse()  # the last sample's pose taken before its twist
                for handle, data in samples:
                    handle(data)
            assert node.cycles == len(zs) and node.rejected == 0
            wrenches.append(node.renderer.wrench.copy())
        finally:
            node.destroy_node()
    assert wrenches[0][2] > 1.0  # pressed: the wall pushes back
    assert np.array_equal(wrenches[0], wrenches[1]), wrenches
