"""run_node: the exit status of each way a node's run ends, node destroyed and rclpy shut down."""

import os
import signal
import subprocess
import sys

import pytest
import rclpy
from rclpy.node import Node
from std_msgs.msg import UInt32

from haptic_common.node import make_executor, run_node


class _Probe(Node):
    destroyed = 0

    def __init__(self):
        super().__init__('run_node_probe')

    def destroy_node(self):
        type(self).destroyed += 1
        super().destroy_node()


@pytest.fixture(autouse=True)
def _count():
    _Probe.destroyed = 0
    yield
    assert not rclpy.ok()  # every run shuts rclpy down


def test_spin_status_is_the_exit_status():
    assert run_node(_Probe, args=[], spin=lambda node, ex: 3) == 3
    assert _Probe.destroyed == 1


def test_ctrl_c_is_a_clean_exit():
    def interrupted(node, ex):
        raise KeyboardInterrupt

    assert run_node(_Probe, args=[], spin=interrupted) == 0
    assert _Probe.destroyed == 1


def test_an_error_while_running_is_status_1(caplog):
    def broken(node, ex):
        raise RuntimeError('sensor on fire')

    assert run_node(_Probe, args=[], spin=broken, executor='single_threaded') == 1
    assert _Probe.destroyed == 1


def test_an_error_after_shutdown_is_not_a_failure():
    def cut_short(node, ex):
        rclpy.shutdown()
        raise RuntimeError('callback cut short')

    assert run_node(_Probe, args=[], spin=cut_short) == 0


def test_startup_errors_map_to_their_status():
    def refuse():
        raise ValueError('bad scene')

    assert run_node(refuse, args=[], startup_errors={ValueError: 4}) == 4


def test_default_spin_ends_with_the_context():
    def create():
        node = _Probe()
        node.create_timer(0.01, rclpy.shutdown)
        return node

    assert run_node(create, args=[]) == 0
    assert _Probe.destroyed == 1


def test_unknown_executor_is_named():
    with pytest.raises(ValueError, match="unknown executor 'warp'"):
        make_executor('warp')


_PUBLISHING_NODE = """
import sys, time
import rclpy
from rclpy.node import Node
from std_msgs.msg import UInt32
from std_msgs.msg import Float64
from haptic_common.node import run_node

class Busy(Node):
    def __init__(self):
        super().__init__('busy_probe')
        self.pub = self.create_publisher(Float64, 'busy_probe', 10)
        self.create_timer(0.001, self.tick)
        self.ticks = 0

    def tick(self):
        self.ticks += 1
        if self.ticks == 50:
            print('spinning', flush=True)
        time.sleep(0.002)  # a callback that is often running when the signal comes
        self.pub.publish(Float64(data=float(self.ticks)))

    def destroy_node(self):
        print(f'destroyed after {self.ticks} ticks, context ok {self.context.ok()}', flush=True)
        super().destroy_node()

sys.exit(run_node(Busy, args=[], executor=sys.argv[1]))
"""


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_run_between_callbacks(executor, signum, tmp_path):
    """Ctrl-C under a publishing callback: exit 0, no error line, the node destroyed while
    its context was still up (rclpy's own handler shut the context down first, and the
    callback's publish failed with a FATAL line and a traceback)."""
    script = tmp_path / 'busy.py'
    script.write_text(_PUBLISHING_NODE)
    env = dict(os.environ, ROS_DOMAIN_ID=str(100 + os.getpid() % 100))
    proc = subprocess.Popen([sys.executable, str(script), executor], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == 'spinning'
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0, out
    assert 'context ok True' in out, out
    for bad in ('FATAL', 'Traceback', 'ERROR', 'context is invalid'):
        assert bad not in out, out


def test_an_early_participant_becomes_the_nodes_and_its_helper_goes():
    """start_participant (entry.run, before the node's modules import): run_node builds the
    node in that context (one DDS participant, discovery already under way) and destroys the
    hidden helper node before it spins; the graph then shows only the real node."""
    from haptic_common import node as node_module

    node_module.start_participant()
    assert rclpy.ok()
    helper = node_module._EARLY_NODE
    assert helper.get_name().startswith('_startup_')  # hidden from ros2 node list
    context = helper.context
    seen = {}

    def spin(node, ex):
        seen['context'] = node.context
        seen['names'] = node.get_node_names()
        return 4

    assert run_node(_Probe, spin=spin) == 4
    assert seen['context'] is context
    assert 'run_node_probe' in seen['names']
    assert not any(n.startswith('_startup_') for n in seen['names'])
    assert node_module._EARLY_NODE is None and _Probe.destroyed == 1


def test_an_early_participant_is_shut_down_when_the_node_cannot_start():
    from haptic_common import node as node_module

    def broken():
        raise ValueError('bad parameter')

    node_module.start_participant()
    assert run_node(broken, startup_errors={ValueError: 2}) == 2
    assert node_module._EARLY_NODE is None


def test_stop_participant_undoes_it():
    from haptic_common import node as node_module

    node_module.start_participant()
    node_module.stop_participant()
    assert node_module._EARLY_NODE is None and not rclpy.ok()


def test_wait_until_spins_until_the_condition_or_the_timeout(ros_context):
    from rclpy.executors import SingleThreadedExecutor

    from haptic_common.node import wait_until

    node = rclpy.create_node('wait_until_probe', context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    ticks = []
    node.create_timer(0.01, lambda: ticks.append(1))
    try:
        assert wait_until(executor, lambda: len(ticks) >= 3, 5.0)  # the timer's callbacks ran
        assert not wait_until(executor, lambda: False, 0.05)
        assert wait_until(executor, lambda: True, 0.0)  # checked at least once
    finally:
        executor.shutdown()
        node.destroy_node()


def test_try_shutdown_survives_the_signal_handlers_shutdown(monkeypatch):
    """rclpy's SIGINT handler shut the context down between try_shutdown's check and its call
    (seen as a traceback when Ctrl-C came during frontend_bridge's start): no error; an
    RCLError while the context is still up is not hidden."""
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

    from haptic_common.node import try_shutdown

    rclpy.init()
    real = rclpy.try_shutdown

    def raced() -> None:
        real()  # the signal handler's shutdown ...
        raise _rclpy.RCLError('failed to shutdown: rcl_shutdown already called')  # ... then ours

    monkeypatch.setattr(rclpy, 'try_shutdown', raced)
    try_shutdown()
    assert not rclpy.ok()

    rclpy.init()

    def failing() -> None:
        raise _rclpy.RCLError('another failure')

    monkeypatch.setattr(rclpy, 'try_shutdown', failing)
    try:
        with pytest.raises(_rclpy.RCLError):
            try_shutdown()
    finally:
        real()


def test_a_stopping_node_lets_its_reliable_subscribers_have_its_samples_first(monkeypatch):
    import haptic_common.node as node_module

    calls = []

    def deliver(publishers, timeout_s, logger=None):
        calls.append(([p.topic_name for p in publishers], timeout_s, _Probe.destroyed))
        return []

    class Publishing(_Probe):
        def __init__(self):
            super().__init__()
            self.create_publisher(UInt32, 'run_node_probe_out', 10)

    monkeypatch.setattr(node_module, 'deliver_published', deliver)
    assert run_node(Publishing, args=[], spin=lambda node, ex: 0) == 0
    # before the node was destroyed, with the node's publishers and the default bound
    ((topics, timeout_s, destroyed),) = calls
    assert '/run_node_probe_out' in topics
    assert timeout_s == node_module.DELIVER_ON_STOP_S and destroyed == 0
    calls.clear()
    assert run_node(Publishing, args=[], spin=lambda node, ex: 0, deliver_s=0.0) == 0
    assert calls == []  # the driver's way: it delivers itself, once the device is safe
