"""System test: the INSTALLED virtual_env_node as a separate process, fed poses over DDS."""

import signal

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from haptic_common.node import wait_until

HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276
BURR = 0.001

pytestmark = pytest.mark.system


@pytest.fixture
def virtual_env(start_node):
    """Starts the installed virtual_env_node (no namespace) with these ROS arguments."""
    return lambda *ros_args: start_node('virtual_env', 'virtual_env_node', *ros_args,
                                        namespace=None)


@pytest.fixture
def client(ros_context):
    ctx = ros_context
    node = rclpy.create_node('system_test_client', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()


def spin_until(ex, cond, timeout):
    return wait_until(ex, cond, timeout, 0.02)


def test_installed_node_renders_wall(virtual_env, client):
    node, ex = client
    proc = virtual_env('-p', 'scene:=wall')
    try:
        got, primed = [], []  # answers to the run (stamp sec 100) and to the priming pose
        sub = node.create_subscription(
            WrenchStamped, 'servo_cf',
            lambda m: (got if m.header.stamp.sec == 100 else primed).append(m), 50)
        pub = node.create_publisher(PoseStamped, 'measured_cp', 50)
        twist = node.create_publisher(TwistStamped, 'measured_cv', 50)
        # matched both ways: a first answer sent before its publisher matched is lost
        assert spin_until(ex, lambda: pub.get_subscription_count() > 0
                          and twist.get_subscription_count() > 0
                          and sub.get_publisher_count() > 0, 60.0), 'node not up'
        # ...and the node's best-effort reader may match the test's writer a moment after the
        # writer matched it (a sample sent in between is dropped): one home pose, stamped
        # before the run, is sent until it is answered
        prime = PoseStamped()
        prime.header.frame_id = 'base'
        prime.header.stamp.sec = 99
        prime.pose.position.z = HOME_Z
        prime.pose.orientation.w = 1.0
        for _ in range(50):
            pub.publish(prime)
            if spin_until(ex, lambda: primed, 0.2):
                break
        assert primed, f'no answer to the home pose; node log:\n{proc.log[-3000:]}'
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
            assert spin_until(ex, lambda n=sent: len(got) >= n, 10.0), \
                f'{len(got)} answers to {sent} poses; node log:\n{proc.log[-3000:]}'
        assert len(got) == len(zs)
        last = got[-1]
        assert last.header.frame_id == 'base'
        assert (last.header.stamp.sec, last.header.stamp.nanosec) == (100, (len(zs) - 1) * 1000000)
        assert last.wrench.force.z == pytest.approx(50.0, abs=0.1)
        assert got[0].wrench.force.z == 0.0
        bad = PoseStamped()
        bad.pose.position.x = float('nan')
        n_primed = len(primed)
        pub.publish(bad)
        spin_until(ex, lambda: False, 0.3)
        assert len(got) == len(zs) and len(primed) == n_primed  # the NaN pose: no wrench
        assert proc.running()
    finally:
        code = proc.stop()
    assert code in (0, -signal.SIGINT), proc.log


@pytest.mark.parametrize('scene', ['no_such_scene', '/nonexistent/scene.yaml'])
def test_installed_node_exits_nonzero_on_bad_scene(virtual_env, scene):
    proc = virtual_env('-p', f'scene:={scene}')
    try:
        proc.wait(timeout=60)
    finally:
        proc.stop()
    assert proc.returncode == 1, proc.log
    assert scene in proc.log


def _thread_policies(pid: int) -> dict[str, list[tuple[int, int]]]:
    """Thread name -> [(scheduling policy, real-time priority)] of a process (/proc)."""
    from pathlib import Path

    out: dict[str, list[tuple[int, int]]] = {}
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            name = (task / 'comm').read_text().strip()
            fields = (task / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue  # the thread ended meanwhile
        # after the name: state is field 3 of stat; rt_priority 40, policy 41
        out.setdefault(name if task.name != str(pid) else '<main>', []).append(
            (int(fields[38]), int(fields[37])))
    return out


def _fifo_permitted() -> bool:
    import os
    import resource

    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] > 0


@pytest.mark.skipif(not _fifo_permitted(), reason='SCHED_FIFO not permitted here')
@pytest.mark.parametrize('real_time', [True, False])
def test_the_render_path_runs_sched_fifo_and_the_rest_normally(virtual_env, client,
                                                              real_time):
    """Real time: the input thread that renders and the DDS threads at realtime_priority
    (SCHED_FIFO 1), the executor's thread and the mesher normally scheduled; sim time: all
    normal."""
    import os
    import time

    args = ['-p', 'scene:=drill_tooth'] + ([] if real_time else ['-p', 'use_sim_time:=true'])
    proc = virtual_env(*args)
    try:
        pid = proc.proc.pid
        assert spin_until(client[1], lambda: {'ve_inputs', 'tooth_mesher'}
                          <= set(_thread_policies(pid)), 60.0), (
            _thread_policies(pid), proc.log_path.read_text()[-2000:])
        time.sleep(0.5)  # the input thread raises itself right after naming itself
        policies = _thread_policies(pid)
    finally:
        proc.stop()
    expected = (os.SCHED_FIFO, 1) if real_time else (os.SCHED_OTHER, 0)
    dds = [p for name, ps in policies.items() if name.startswith('dds.shm') for p in ps]
    assert dds and all(p == expected for p in dds), policies
    assert policies['ve_inputs'] == [expected], policies
    assert policies['<main>'] == [(os.SCHED_OTHER, 0)], policies
    assert policies['tooth_mesher'] == [(os.SCHED_OTHER, 0)], policies
