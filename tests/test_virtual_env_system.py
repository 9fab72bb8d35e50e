"""System test: the INSTALLED virtual_env_node as a separate process, fed poses over DDS."""

import os
from pathlib import Path
import random
import signal
import subprocess
import time

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

ROOT = Path(__file__).resolve().parent.parent
EXE = ROOT / 'ros_ws' / 'install' / 'virtual_env' / 'lib' / 'virtual_env' / 'virtual_env_node'
HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276
BURR = 0.001

pytestmark = pytest.mark.system


def start_node(domain, *ros_args):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    cmd = [str(EXE), '--ros-args', *ros_args]
    return subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def stop_node(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.stdout.read()


@pytest.fixture
def domain():
    return random.randint(1, 100)


@pytest.fixture
def client(domain):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('system_test_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.02)
    return cond()


@pytest.mark.skipif(not EXE.exists(), reason='workspace not built (make setup)')
def test_installed_node_renders_wall(domain, client):
    node, ex = client
    proc = start_node(domain, '-p', 'scene:=wall')
    try:
        got = []
        node.create_subscription(WrenchStamped, 'servo_cf', got.append, 50)
        pub = node.create_publisher(PoseStamped, 'measured_cp', 50)
        twist = node.create_publisher(TwistStamped, 'measured_cv', 50)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 60.0), 'node not up'
        zs = [HOME_Z - 0.0005 * k for k in range(21)] + [WALL_Z + BURR - 0.001] * 5
        sent = 0
        for i, z in enumerate(zs):
            msg = PoseStamped()
            msg.header.frame_id = 'base'
            msg.header.stamp.sec = 100
            msg.header.stamp.nanosec = i * 1000000
            msg.pose.position.z = z
            msg.pose.orientation.w = 1.0
            twist.publish(TwistStamped())
            pub.publish(msg)
            sent += 1
            assert spin_until(ex, lambda n=sent: len(got) >= n, 10.0)
        assert len(got) == len(zs)
        last = got[-1]
        assert last.header.frame_id == 'base'
        assert (last.header.stamp.sec, last.header.stamp.nanosec) == (100, (len(zs) - 1) * 1000000)
        assert last.wrench.force.z == pytest.approx(50.0, abs=0.1)
        assert got[0].wrench.force.z == 0.0
        bad = PoseStamped()
        bad.pose.position.x = float('nan')
        pub.publish(bad)
        spin_until(ex, lambda: False, 0.3)
        assert len(got) == len(zs)  # the NaN pose produced no wrench
        assert proc.poll() is None
    finally:
        out = stop_node(proc)
    assert proc.returncode in (0, -signal.SIGINT), out


@pytest.mark.skipif(not EXE.exists(), reason='workspace not built (make setup)')
@pytest.mark.parametrize('scene', ['no_such_scene', '/nonexistent/scene.yaml'])
def test_installed_node_exits_nonzero_on_bad_scene(domain, scene):
    proc = start_node(domain, '-p', f'scene:={scene}')
    try:
        proc.wait(timeout=60)
    finally:
        out = stop_node(proc)
    assert proc.returncode == 1, out
    assert scene in out
