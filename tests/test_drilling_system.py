"""System test: the INSTALLED virtual_env_node with the drill_tooth scene as a separate
process: drill switched by its service, poses over DDS cut the tooth, removal events arrive as
PointCloud2, reset_tooth restores it."""

import os
from pathlib import Path
import random
import signal
import subprocess

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger

from haptic_common.node import wait_until
from virtual_env.drilling import parse_removal_cloud

ROOT = Path(__file__).resolve().parent.parent
EXE = ROOT / 'ros_ws' / 'install' / 'virtual_env' / 'lib' / 'virtual_env' / 'virtual_env_node'
HOME_Z = 0.20881468525362276

pytestmark = pytest.mark.system


def spin_until(ex, cond, timeout):
    return wait_until(ex, cond, timeout, 0.01)


def call(ex, client, request):
    assert client.wait_for_service(timeout_sec=30.0)
    future = client.call_async(request)
    assert spin_until(ex, future.done, 30.0)
    return future.result()


@pytest.mark.skipif(not EXE.exists(), reason='workspace not built (make setup)')
def test_installed_node_drills_the_tooth(tmp_path):
    domain = random.randint(101, 200)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [str(EXE), '--ros-args', '-p', 'scene:=drill_tooth', '-p', 'mesh_rate:=0.0'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('drill_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        wrenches, clouds = [], []
        node.create_subscription(WrenchStamped, 'servo_cf', wrenches.append, 100)
        node.create_subscription(PointCloud2, 'removal_events', clouds.append, 100)
        pub = node.create_publisher(PoseStamped, 'measured_cp', 100)
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0, 60.0), 'node not up'
        assert call(ex, node.create_client(SetBool, 'drill'), SetBool.Request(data=True)).success
        zs = np.concatenate([np.linspace(HOME_Z, HOME_Z - 3.3e-3, 300),
                             HOME_Z - 3.3e-3 - 2e-6 * np.arange(1, 701)])  # fmt: skip
        for i, z in enumerate(zs):
            msg = PoseStamped()
            msg.header.frame_id = 'base'
            msg.header.stamp.sec, msg.header.stamp.nanosec = 200, i * 1_000_000
            msg.pose.position.z = float(z)
            msg.pose.orientation.w = 1.0
            pub.publish(msg)
            assert spin_until(ex, lambda n=i + 1: len(wrenches) >= n, 10.0)  # lockstep
        assert max(w.wrench.force.z for w in wrenches) > 0.5  # the tooth resists
        assert spin_until(ex, lambda: clouds, 10.0), 'no removal events'
        spin_until(ex, lambda: False, 0.3)
        pts = np.vstack([parse_removal_cloud(c.data)[0] for c in clouds])
        assert len(pts) > 50 and np.all(np.abs(pts[:, :2]) < 0.003)
        res = call(ex, node.create_client(Trigger, 'reset_tooth'), Trigger.Request())
        assert res.success, res.message
        assert proc.poll() is None
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        out = proc.stdout.read()
    assert proc.returncode in (0, -signal.SIGINT), out
