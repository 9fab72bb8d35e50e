"""RawIntake in-process with its own rclpy Context: two raw subscriptions one thread takes."""

import time

import pytest

rclpy = pytest.importorskip('rclpy')

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from haptic_common.domain import reserve_domain_id  # noqa: E402
from haptic_common.qos import INPUT_QOS, STREAM_INPUT_OVERRIDES  # noqa: E402
from haptic_common.raw_intake import RawIntake  # noqa: E402


@pytest.fixture
def graph():
    domain = reserve_domain_id()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    node = rclpy.create_node('taker', context=ctx)
    peer = rclpy.create_node('peer', context=ctx)
    yield node, peer
    peer.destroy_node()
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    domain.release()


def test_wait_takes_each_topics_messages_raw_in_order(graph):
    node, peer = graph
    got = []
    intake = RawIntake(node, 'intake')
    intake.subscribe(JointState, 'legs', INPUT_QOS, lambda d, t: got.append(('legs', d, t)),
                     STREAM_INPUT_OVERRIDES)
    intake.subscribe(WrenchStamped, 'wrench', INPUT_QOS, lambda d, t: got.append(('w', d, t)))
    try:
        # the subscriptions live on a helper node; their QoS overrides on the node itself
        assert intake.topic_name(0) == '/legs'
        assert node.has_parameter('qos_overrides./legs.subscription.reliability')
        assert 'taker_intake' in node.get_node_names()
        legs = peer.create_publisher(JointState, 'legs', INPUT_QOS)
        wrench = peer.create_publisher(WrenchStamped, 'wrench', INPUT_QOS)
        deadline = time.monotonic() + 5.0
        while (legs.get_subscription_count() < 1 or wrench.get_subscription_count() < 1) \
                and time.monotonic() < deadline:
            time.sleep(0.01)
        assert intake.wait(0.0) == 0  # nothing queued, no wait
        t0 = time.monotonic()
        assert intake.wait(0.05) == 0  # nothing comes: waits about the timeout
        assert time.monotonic() - t0 >= 0.04 and intake.waits == 1
        for n in range(3):
            legs.publish(JointState(name=[f'leg{n}']))
        wrench.publish(WrenchStamped())
        taken = 0
        while taken < 4 and time.monotonic() < deadline:
            taken += intake.wait(0.5)
        assert taken == 4
        names = [deserialize_message(d, JointState).name[0] for k, d, _ in got if k == 'legs']
        assert names == ['leg0', 'leg1', 'leg2']
        # wait_ready: one message of each ready subscription per call, nothing when none came
        for n in (3, 4):
            legs.publish(JointState(name=[f'leg{n}']))
        wrench.publish(WrenchStamped())
        time.sleep(0.1)
        got.clear()
        t0 = time.monotonic()
        assert intake.wait_ready(5.0) == 2 and time.monotonic() - t0 < 2.0
        assert [k for k, _, _ in got] == ['legs', 'w']
        assert intake.wait_ready(5.0) == 1  # leg4, still queued: the wait returns at once
        assert deserialize_message(got[-1][1], JointState).name == ['leg4']
        waits = intake.waits
        assert intake.wait_ready(0.05) == 0 and intake.waits == waits + 1
        assert sum(k == 'w' for k, _, _ in got) == 1
        assert all(isinstance(d, bytes) and abs(t - time.time()) < 10 for _, d, t in got)
    finally:
        intake.destroy()
    assert 'taker_intake' not in node.get_node_names()


def test_interleaved_drain_takes_lock_step_streams_in_arrival_order(graph):
    """Two streams published in lock-step (a then b of each sample), several samples queued:
    interleaved, the handlers see a0 b0 a1 b1 a2 b2 (the default: a0 a1 a2 b0 b1 b2)."""
    node, peer = graph
    got = []
    qos = rclpy.qos.QoSProfile(depth=10)
    intake = RawIntake(node, 'intake', interleave=True)
    intake.subscribe(WrenchStamped, 'a', qos, lambda d, t: got.append(('a', d)))
    intake.subscribe(WrenchStamped, 'b', qos, lambda d, t: got.append(('b', d)))
    try:
        pubs = [peer.create_publisher(WrenchStamped, topic, qos) for topic in 'ab']
        deadline = time.monotonic() + 5.0
        while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < deadline:
            time.sleep(0.01)
        for n in range(3):
            for p in pubs:
                p.publish(WrenchStamped(header=Header(frame_id=str(n))))
        time.sleep(0.2)  # all six queued before the first take
        taken = 0
        while taken < 6 and time.monotonic() < deadline:
            taken += intake.wait(0.5)
        order = [f'{k}{deserialize_message(d, WrenchStamped).header.frame_id}' for k, d in got]
        assert order == ['a0', 'b0', 'a1', 'b1', 'a2', 'b2']
    finally:
        intake.destroy()


@pytest.mark.parametrize('interleave', [False, True])
def test_a_message_taken_late_keeps_the_time_it_arrived(graph, interleave):
    """received_s is the middleware's reception time: a message that waited 0.3 s in the queue
    (its thread busy) is not reported as received when it was taken."""
    node, peer = graph
    got = []
    intake = RawIntake(node, 'intake', interleave=interleave)
    intake.subscribe(WrenchStamped, 'late', INPUT_QOS, lambda d, t: got.append(t))
    try:
        pub = peer.create_publisher(WrenchStamped, 'late', INPUT_QOS)
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        sent = time.time()
        pub.publish(WrenchStamped())
        time.sleep(0.3)
        taken_at = time.time()
        while not got and time.monotonic() < deadline:
            intake.wait(0.5)
        assert len(got) == 1
        assert sent - 0.01 <= got[0] < sent + 0.15 < taken_at
    finally:
        intake.destroy()


def test_received_s_falls_back_to_now_without_a_reception_timestamp():
    from haptic_common.raw_intake import received_s
    assert received_s({'received_timestamp': 1_500_000_000_250_000_000}) == pytest.approx(
        1_500_000_000.25)
    for info in ({}, {'received_timestamp': 0}, {'received_timestamp': None}):
        assert abs(received_s(info) - time.time()) < 1.0
