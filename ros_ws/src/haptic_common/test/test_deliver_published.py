"""deliver_published: a stopping node's reliable subscribers get all it published before its
publishers go; best-effort publishers are not waited for; a subscriber that does not answer
costs at most the timeout, and is named."""

import os
import signal
import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32

from haptic_common.node import deliver_published

TOPIC = 'deliver_probe'
SUBSCRIBER = f"""
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt32
rclpy.init()
node = rclpy.create_node('deliver_probe_sub')
got = []
node.create_subscription(UInt32, '{TOPIC}', lambda m: got.append(m.data),
                         QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end and len(got) < int(sys.argv[2]):
    rclpy.spin_once(node, timeout_sec=0.05)
print(len(got), sorted(set(got)) == list(range(int(sys.argv[2]))), flush=True)
"""


@pytest.fixture
def publisher_node(ros_context):
    node = rclpy.create_node('deliver_probe_pub', context=ros_context)
    yield node
    node.destroy_node()


def _subscriber(ros_domain_id: int, seconds: float, count: int) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain_id))
    return subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(seconds), str(count)],
                            env=env, stdout=subprocess.PIPE, text=True)


def _matched(publisher, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < 1:
        assert time.monotonic() < deadline, 'the subscriber never matched'
        time.sleep(0.02)


def _qos(reliability):
    return QoSProfile(depth=5000, reliability=reliability)


def test_a_reliable_subscriber_has_every_sample_when_it_returns(publisher_node, ros_domain_id):
    count = 2000
    subscriber = _subscriber(ros_domain_id, 60.0, count)
    try:
        publisher = publisher_node.create_publisher(UInt32, TOPIC,
                                                    _qos(ReliabilityPolicy.RELIABLE))
        _matched(publisher)
        time.sleep(0.3)  # the subscriber's side of the match too
        for i in range(count):
            publisher.publish(UInt32(data=i))
        assert deliver_published([publisher], 10.0) == []
        publisher_node.destroy_publisher(publisher)  # what a stopping node does next
        out, _ = subscriber.communicate(timeout=60)
        assert out.split() == [str(count), 'True']
    finally:
        subscriber.kill()
        subscriber.wait()


def test_a_subscriber_that_does_not_answer_costs_the_timeout_and_is_named(
        publisher_node, ros_domain_id):
    subscriber = _subscriber(ros_domain_id, 60.0, 10**9)
    try:
        reliable = publisher_node.create_publisher(UInt32, TOPIC,
                                                   _qos(ReliabilityPolicy.RELIABLE))
        best_effort = publisher_node.create_publisher(UInt32, TOPIC + '_be',
                                                      _qos(ReliabilityPolicy.BEST_EFFORT))
        _matched(reliable)
        time.sleep(0.3)
        os.kill(subscriber.pid, signal.SIGSTOP)  # its DDS threads acknowledge nothing now
        for i in range(500):
            reliable.publish(UInt32(data=i))
            best_effort.publish(UInt32(data=i))
        warnings = []

        class Logger:
            def warning(self, text):
                warnings.append(text)

        started = time.monotonic()
        waiting = deliver_published([best_effort, reliable], 0.3, Logger())
        waited = time.monotonic() - started
        assert waiting == [reliable.topic_name]
        assert 0.25 <= waited < 3.0
        assert len(warnings) == 1 and reliable.topic_name in warnings[0]
    finally:
        os.kill(subscriber.pid, signal.SIGCONT)
        subscriber.kill()
        subscriber.wait()
