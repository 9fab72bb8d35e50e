"""The node's safe start in-process (issue 13): a start in contact with the wall re-acquires it
and ramps the force in, a scene or tool change while pushing never steps the output, and
/diagnostics names the start state, its reason and the counts."""

import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message

from virtual_env.renderer import ENGAGING, REACQUIRED, RELEASED, TRACKING
from virtual_env.virtual_env_node import VirtualEnvNode

HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276
RATE = 50.0  # N/s, engage_force_rate's default


@pytest.fixture
def node(ros_context):
    n = VirtualEnvNode(context=ros_context)
    n.sent, n.diags = [], []
    # servo_cf leaves as CDR bytes (a byte template): read the force back from them
    n.pub_wrench.publish = lambda data: n.sent.append(
        deserialize_message(data, WrenchStamped).wrench.force.z)
    n.pub_diag.publish = n.diags.append
    yield n
    n.destroy_node()


def feed(node, z, cycles):
    """Poses at 1 kHz (stamps 1 ms apart from the node's clock at the first)."""
    from geometry_msgs.msg import PoseStamped

    if not hasattr(node, 'stamp_ns'):
        node.stamp_ns = node.get_clock().now().nanoseconds
    for _ in range(cycles):
        m = PoseStamped()
        m.header.frame_id = 'base'
        node.stamp_ns += 1_000_000
        t = node.stamp_ns
        # fed faster than 1 kHz, the stamps would run ahead of the node's clock, and beyond
        # its stamp tolerance (1 s) it rejects them as from the future: wait for the clock
        ahead_s = (t - node.get_clock().now().nanoseconds) * 1e-9
        if ahead_s > 0.5:
            time.sleep(ahead_s - 0.5)
        m.header.stamp.sec, m.header.stamp.nanosec = t // 1_000_000_000, t % 1_000_000_000
        m.pose.position.z = z
        m.pose.orientation.w = 1.0
        node._on_pose(serialize_message(m))  # the node subscribes raw


def diagnostics(node):
    node._diagnostics()
    st = node.diags[-1].status[0]
    return st, {kv.key: kv.value for kv in st.values}


def test_start_pushing_on_the_wall_ramps_the_wall_in(node):
    z = WALL_Z + 0.001 - 0.0002  # 0.2 mm into the 50 N/mm wall: 10 N
    feed(node, z, 50)
    st, values = diagnostics(node)
    assert values['start_state'] == ENGAGING and values['start_reason'] == REACQUIRED
    assert 'force ramping in' in st.message
    feed(node, z, 250)
    f = np.array(node.sent)
    assert np.abs(np.diff(np.r_[0.0, f])).max() <= RATE * 0.001 * 1.001  # dt from float stamps
    assert f[-1] == pytest.approx(10.0) and node.renderer.start_state == TRACKING
    _, values = diagnostics(node)
    assert values['start_events'] == f'{REACQUIRED}: 1'


def test_parameter_and_scene_changes_while_pushing_never_step(node):
    z = WALL_Z + 0.001 - 0.0002
    for zk in np.linspace(z + 0.001, z, 400):  # a normal approach from free space: 10 N
        feed(node, zk, 1)
    feed(node, z, 50)
    assert node.sent[-1] == pytest.approx(10.0)
    first = len(node.sent) - 1
    # a tool change: the new renderer re-acquires the wall, the old force fades meanwhile
    assert node.set_parameters([Parameter('burr_radius', value=0.0012)])[0].successful
    feed(node, z, 400)
    assert node.sent[-1] == pytest.approx(20.0)  # 0.4 mm into the wall with the bigger burr
    # the scene becomes the tooth with the tool in its jaw: released, the 20 N fade out
    assert node.set_parameters([Parameter('scene', value='tooth')])[0].successful
    feed(node, z, 500)
    f = np.array(node.sent[first:])
    assert np.abs(np.diff(f)).max() <= 2 * RATE * 0.001 + 1e-9
    assert f[-1] == 0.0
    st, values = diagnostics(node)
    assert values['start_state'] == RELEASED and 'no force until it has left it' in st.message
    assert 'handed_over: 2' in values['start_events']
