"""virtual_env_node's inputs are validated (issue 13): every malformed, non-finite,
non-unit-quaternion, wrong-frame, future or out-of-order pose or twist is rejected and counted
with its reason, changes nothing, and never produces a non-finite wrench."""

import math
import time

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from virtual_env.virtual_env_node import VirtualEnvNode

HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276


@pytest.fixture(scope='module')
def ros():
    from haptic_common.domain import reserve_domain_id

    domain = reserve_domain_id()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    node = VirtualEnvNode(context=ctx)
    node.start_input_thread()  # the 1 kHz inputs: taken as the installed node does
    peer = rclpy.create_node('peer', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    got: list[WrenchStamped] = []
    peer.create_subscription(WrenchStamped, 'servo_cf', got.append, 1000)
    poses = peer.create_publisher(PoseStamped, 'measured_cp', 1000)
    twists = peer.create_publisher(TwistStamped, 'measured_cv', 1000)
    end = time.monotonic() + 10
    while time.monotonic() < end and poses.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.02)
    yield node, ex, poses, twists, got
    ex.shutdown()
    peer.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    domain.release()


class Clock:
    sec = 1  # stamps grow over the whole module: no pose is out of order by accident
    nanosec = 0

    @classmethod
    def next(cls):
        cls.nanosec += 1_000_000
        if cls.nanosec >= 1_000_000_000:
            cls.sec, cls.nanosec = cls.sec + 1, 0
        return cls.sec, cls.nanosec


def pose(z=HOME_Z, x=0.0, q=(0.0, 0.0, 0.0, 1.0), frame='base', stamp=None):
    m = PoseStamped()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = stamp if stamp is not None else Clock.next()
    m.pose.position.x, m.pose.position.z = x, z
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
     m.pose.orientation.w) = q
    return m


def settle(ex, cond=lambda: False, timeout=0.3):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.01)
    return cond()


@pytest.mark.parametrize(('bad', 'reason'), [
    (lambda: pose(x=math.nan), 'non_finite'),
    (lambda: pose(z=math.inf), 'non_finite'),
    (lambda: pose(x=1e200), 'out_of_range'),
    (lambda: pose(q=(1e200, 0.0, 0.0, 1.0)), 'not_unit_quaternion'),  # was read as identity
    (lambda: pose(q=(0.0, 0.0, 0.0, 0.0)), 'not_unit_quaternion'),
    (lambda: pose(q=(0.0, 0.0, 0.0, 2.0)), 'not_unit_quaternion'),
    (lambda: pose(frame='tool0'), 'wrong_frame'),
    (lambda: pose(stamp=(2_000_000_000, 0)), 'future'),
    (lambda: pose(stamp=(0, 0)), 'out_of_order'),
])
def test_bad_pose_is_rejected_with_its_reason_and_not_answered(ros, bad, reason):
    node, ex, poses, _twists, got = ros
    before = node.rejections.count('measured_cp', reason)
    n = len(got)
    poses.publish(bad())
    assert settle(ex, lambda: node.rejections.count('measured_cp', reason) > before, 5.0)
    settle(ex, timeout=0.1)
    assert len(got) == n
    # then down from home onto the wall, 1 mm in: the wall is felt, nothing latched
    target = WALL_Z + node.renderer.tool.burr_radius - 0.001
    for k, z in enumerate([HOME_Z - 0.001 * i for i in range(11)] + [target]):
        poses.publish(pose(z=max(z, target)))
        assert settle(ex, lambda k=k: len(got) > n + k, 5.0)
    assert got[-1].wrench.force.z == pytest.approx(50.0, abs=0.1)
    poses.publish(pose())  # lift off again
    settle(ex, lambda: len(got) > n + 12, 5.0)


def test_bad_twist_is_rejected(ros):
    node, ex, _poses, twists, _got = ros
    for values, reason in (((math.nan, 0.0, 0.0), 'non_finite'),
                           ((1e6, 0.0, 0.0), 'out_of_range'),
                           # the angular part too (it was not checked)
                           ((0.0, 0.0, 0.0, 0.0, math.inf, 0.0), 'non_finite'),
                           ((0.0, 0.0, 0.0, 0.0, 0.0, -1e200), 'out_of_range')):
        before = node.rejections.count('measured_cv', reason)
        m = TwistStamped()
        m.header.frame_id = 'base'
        m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = values[:3]
        if len(values) == 6:
            m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = values[3:]
        twists.publish(m)
        assert settle(ex, lambda r=reason, b=before: node.rejections.count(
            'measured_cv', r) > b, 5.0)
    assert all(math.isfinite(v) for v in node._velocity)


finite = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=finite, y=finite, z=finite, qx=finite, qy=finite, qz=finite, qw=finite,
       frame=st.sampled_from(['base', '', 'map', 'base ']))
def test_fuzzed_poses_never_crash_latch_or_give_non_finite_wrenches(ros, x, y, z, qx, qy, qz,
                                                                     qw, frame):
    node, ex, poses, _twists, got = ros
    m = pose(frame=frame)
    m.pose.position.x, m.pose.position.y, m.pose.position.z = x, y, z
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
     m.pose.orientation.w) = qx, qy, qz, qw
    n, rejected = len(got), node.rejected
    poses.publish(m)
    assert settle(ex, lambda: len(got) > n or node.rejected > rejected, 5.0)
    for w in got[n:]:
        f, t = w.wrench.force, w.wrench.torque
        assert all(math.isfinite(v) for v in (f.x, f.y, f.z, t.x, t.y, t.z))
        assert math.hypot(f.x, f.y, f.z) <= node.renderer.settings.max_force + 1e-9


def test_random_bytes_as_a_mesh_give_one_clear_line(tmp_path):
    """Issue 13: random bytes as a mesh reported "No module named 'charset_normalizer'"."""
    import numpy as np

    from virtual_env.scene import MeshFileError, load_mesh_file

    path = tmp_path / 'junk.stl'
    path.write_bytes(np.random.default_rng(1).bytes(3000))
    with pytest.raises(MeshFileError, match='not a valid STL file|cannot read mesh') as info:
        load_mesh_file(path)
    assert 'charset_normalizer' not in str(info.value)
    assert '\n' not in str(info.value)


def test_stream_subscriptions_are_best_effort_and_overridable():
    """Issue 16: best effort hears reliable and best-effort publishers; a user may make one
    reliable with QoSOverridingOptions, without changing the shared profile."""
    from rclpy.parameter import Parameter
    from rclpy.qos import ReliabilityPolicy

    from haptic_common.domain import reserve_domain_id
    from haptic_common.qos import STREAM_INPUT_QOS

    domain = reserve_domain_id()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    try:
        node = VirtualEnvNode(context=ctx, parameter_overrides=[Parameter(
            'qos_overrides./measured_cp.subscription.reliability', value='reliable')])
        qos = {s.topic_name: s.qos_profile.reliability for s in node.input_subscriptions}
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        domain.release()
    assert qos['/measured_cp'] == ReliabilityPolicy.RELIABLE
    assert qos['/measured_cv'] == ReliabilityPolicy.BEST_EFFORT
    assert STREAM_INPUT_QOS.reliability == ReliabilityPolicy.BEST_EFFORT
