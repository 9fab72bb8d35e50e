"""run_node: the exit status of each way a node's run ends, node destroyed and rclpy shut down."""

import pytest
import rclpy
from rclpy.node import Node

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
