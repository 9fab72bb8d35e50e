"""The bridge asks virtual_env for its whole tooth until it has an answer (node test, own
context): a request that could not be sent (the service not there yet) is sent once it is,
and a request nobody answers is sent again after TOOTH_REQUEST_TIMEOUT_S. Before, a request
not sent was lost, and the view kept only the chunks meshed after the scene change."""

from __future__ import annotations

import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from haptic_common.node import wait_until
from haptic_frontend import bridge_node
from haptic_frontend.bridge_node import FrontendBridge

NS = '/haptic'


@pytest.fixture
def graph(ros_context):
    bridge = FrontendBridge(context=ros_context, namespace=NS, parameter_overrides=[
        Parameter('port', value=0), Parameter('http_port', value=-1)])
    # virtual_env's name, without parameter services: the bridge's probe (which also asks for
    # the tooth when virtual_env's parameter services appear) stays out of it
    fake = rclpy.create_node('virtual_env_node', namespace=NS, context=ros_context,
                             start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(bridge)
    executor.add_node(fake)
    yield bridge, fake, executor
    executor.shutdown()
    bridge.close()
    bridge.destroy_node()
    fake.destroy_node()


def serve_resend(fake, calls: list) -> None:
    """virtual_env's resend_tooth_mesh on the fake node; the time of each request into
    ``calls``."""
    def answer(request, response):
        calls.append(time.monotonic())
        response.success, response.message = True, 'every chunk follows'
        return response

    fake.create_service(Trigger, 'resend_tooth_mesh', answer)


def test_a_request_made_before_the_service_exists_is_sent_when_it_does(graph):
    bridge, fake, executor = graph
    bridge._request_tooth_mesh()  # e.g. a scene change seen before the service is matched
    wait_until(executor, lambda: False, 0.3)
    calls = []
    serve_resend(fake, calls)
    assert wait_until(executor, lambda: calls and not bridge._tooth_wanted, 10.0), calls
    wait_until(executor, lambda: False, 0.5)
    assert len(calls) == 1  # answered: not asked again


def test_an_unanswered_request_is_sent_again(graph, monkeypatch):
    bridge, fake, executor = graph
    executor.remove_node(fake)  # virtual_env does not answer (yet): its executor is stalled
    stalled = SingleThreadedExecutor(context=fake.context)  # never spun
    stalled.add_node(fake)
    monkeypatch.setattr(bridge_node, 'TOOTH_REQUEST_TIMEOUT_S', 0.3)
    calls = []
    serve_resend(fake, calls)
    assert wait_until(executor, lambda: bridge._resend_tooth.service_is_ready(), 10.0)
    bridge._request_tooth_mesh()
    wait_until(executor, lambda: False, 1.0)  # > TOOTH_REQUEST_TIMEOUT_S: asked again
    assert bridge._tooth_wanted
    # virtual_env catches up: it answers every request queued meanwhile, and the newest
    # answer ends the asking (the superseded ones are ignored)
    stalled.remove_node(fake)
    stalled.shutdown()
    executor.add_node(fake)
    assert wait_until(executor, lambda: not bridge._tooth_wanted, 5.0), calls
    assert len(calls) >= 2, calls


def test_a_newer_request_supersedes_the_one_in_flight(graph):
    bridge, fake, executor = graph
    calls = []
    serve_resend(fake, calls)
    assert wait_until(executor, lambda: bridge._resend_tooth.service_is_ready(), 10.0)
    bridge._request_tooth_mesh()
    bridge._request_tooth_mesh()  # a second scene change before the first answer
    assert wait_until(executor, lambda: len(calls) >= 2 and not bridge._tooth_wanted, 10.0)
