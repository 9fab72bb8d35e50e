"""Fuzzing control_node's inputs in-process (issue 13): hypothesis-made leg_states and servo_cf
(random values incl. NaN, infinities and 1e308, random stamps incl. negative seconds, random
bytes): the node never crashes, never publishes a non-finite command, counts every rejection
with its reason, and answers a good sample afterwards as before (nothing latched)."""

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from haptic_common.contract import LEG_NAMES
from haptic_common.domain import reserve_domain_id
from haptic_control.control_node import ControlNode
from haptic_model import DeviceModel, default_config_path


@pytest.fixture(scope='module')
def node():
    domain = reserve_domain_id()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    n = ControlNode(context=ctx)
    published = []
    # the node's publishers are called directly (no DDS round trip): fast and exact
    n._cmd_pub.publish = published.append
    n.published = published
    yield n
    n.destroy_node()
    rclpy.shutdown(context=ctx)
    domain.release()


DEVICE = DeviceModel.from_yaml(default_config_path('device.yaml'))
values = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([1e308, -1e308, 0.0, 0.065, 0.1]))
stamps = st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))


class Clock:
    ns = 1_000_000_000


def good(n):
    # 1 ms after the newest sample the node took: an accepted fuzzed sample may have moved its
    # time on, and an older stamp is out of order until a new time base has lasted
    # TIME_BASE_RESET_S of wall time (which made the answer depend on the test's speed)
    taken_ns = round(n._sample_time * 1e9) if math.isfinite(n._sample_time) else 0
    Clock.ns = max(Clock.ns, taken_ns) + 1_000_000
    msg = JointState(name=list(LEG_NAMES), position=list(DEVICE.home_legs),
                     velocity=[0.0] * 6, effort=[0.0] * 6)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(Clock.ns, 1_000_000_000)
    return serialize_message(msg)


def command_of(raw: bytes) -> np.ndarray:
    from rclpy.serialization import deserialize_message

    return np.array(deserialize_message(raw, JointState).effort)


def check_answered(node, data):
    before = len(node.published)
    node._on_leg_states(data)
    assert len(node.published) == before + 1
    effort = command_of(node.published[-1])
    assert np.all(np.isfinite(effort))
    return effort


def settled_answer(node, tolerance_a: float = 0.05, most: int = 1000) -> np.ndarray:
    """The answer to good samples once two in a row agree within ``tolerance_a``: a valid
    fuzzed sample accepted earlier (a pose far from home) leaves the estimates a transient of
    some samples, which an answer taken in it (-6 A, current-limited, in one CI run) would
    carry into the comparison."""
    previous = check_answered(node, good(node))
    for _ in range(most):
        answer = check_answered(node, good(node))
        if np.allclose(answer, previous, atol=tolerance_a):
            return answer
        previous = answer
    raise AssertionError(f'the answers to good samples never settled: {previous}')


@settings(max_examples=400, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(positions=st.lists(values, min_size=0, max_size=8),
       efforts=st.lists(values, min_size=0, max_size=8), stamp=stamps,
       names=st.sampled_from(['legs', 'none', 'wrong']))
def test_fuzzed_leg_states(node, positions, efforts, stamp, names):
    reference = settled_answer(node)
    msg = JointState()
    msg.name = {'legs': list(LEG_NAMES), 'none': [], 'wrong': ['x'] * len(positions)}[names]
    msg.position, msg.effort = positions, efforts
    sec, nanosec = stamp
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, min(nanosec, 2**32 - 1)
    rejected = node._rejected_legs
    count = sum(node.controller.stats.rejected.values())
    n = len(node.published)
    node._on_leg_states(serialize_message(msg))
    for raw in node.published[n:]:
        assert np.all(np.isfinite(command_of(raw)))
    if len(node.published) == n:  # not answered: rejected, counted with a reason
        assert node._rejected_legs == rejected + 1
        assert sum(node.controller.stats.rejected.values()) == count + 1
        # a rejected sample changed nothing: the very next good sample is answered as before
        after = check_answered(node, good(node))
    else:
        # an accepted one is a measurement (it moved time and the estimates on): the answers
        # come back to the same once its transient has passed, nothing latched
        after = settled_answer(node)
    assert np.allclose(after, reference, atol=0.5), (after, reference)


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(min_size=0, max_size=300))
def test_random_bytes(node, data):
    node._on_leg_states(data)
    node._on_servo_cf(data)
    check_answered(node, good(node))


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(wrench=st.lists(values, min_size=6, max_size=6), stamp=stamps,
       frame=st.sampled_from(['base', '', 'map']))
def test_fuzzed_servo_cf(node, wrench, stamp, frame):
    from geometry_msgs.msg import WrenchStamped

    msg = WrenchStamped()
    msg.header.frame_id = frame
    sec, nanosec = stamp
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z, msg.wrench.torque.x,
     msg.wrench.torque.y, msg.wrench.torque.z) = wrench
    before = node.controller.reference.copy()
    rejected = node._rejected_servo
    node._on_servo_cf(serialize_message(msg))
    assert np.all(np.isfinite(node.controller.reference))
    if node._rejected_servo == rejected + 1:
        np.testing.assert_array_equal(node.controller.reference, before)
    effort = check_answered(node, good(node))
    assert np.abs(effort).max() <= node.controller.config.max_current + 1e-9
    assert math.isfinite(float(effort.sum()))
