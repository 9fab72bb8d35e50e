"""The node's drilling interface in-process (own rclpy Context): drill service and
parameters, removal events as PointCloud2, tooth meshes, reset/save/load services, errors."""

import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from haptic_common.node import wait_until
from virtual_env.drilling import parse_removal_cloud
from virtual_env.virtual_env_node import VirtualEnvNode

HOME_Z = 0.20881468525362276


@pytest.fixture
def ros(tmp_path, request):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=200 + (int(time.time() * 1000) % 30))
    meshes = 'meshes' in request.node.name  # the whole tooth's markers take a second or two
    node = VirtualEnvNode(context=ctx, parameter_overrides=[
        Parameter('scene', value='drill_tooth'),
        Parameter('tooth_state_file', value=str(tmp_path / 'state.npz')),
        Parameter('mesh_rate', value=30.0 if meshes else 0.0),
    ])  # fmt: skip
    node.start_input_thread()  # the 1 kHz inputs: taken as the installed node does
    peer = rclpy.create_node('peer', context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    yield node, peer, ex
    ex.shutdown()
    peer.destroy_node()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, cond, timeout=10.0):
    return wait_until(ex, cond, timeout, 0.02)


def call(ex, client, request):
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(request)
    assert spin_until(ex, future.done)
    return future.result()


_STAMP_MS = [0]  # stamps keep increasing across calls: virtual_env refuses out-of-order poses


def drill_down(node):
    """Poses 1 ms apart (the pose callback called directly): down from home to 0.2 mm above
    the fossa in 0.5 s, then on at 1 mm/s for 1 s."""
    msg = PoseStamped()
    msg.pose.orientation.w = 1.0
    zs = np.concatenate([np.linspace(HOME_Z, HOME_Z - 3.3e-3, 500),
                         HOME_Z - 3.3e-3 - 1e-6 * np.arange(1, 1001)])  # fmt: skip
    for z in zs:
        _STAMP_MS[0] += 1
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(_STAMP_MS[0] * 1_000_000,
                                                                1_000_000_000)
        msg.pose.position.z = float(z)
        node._on_pose(serialize_message(msg))


def test_drill_service_events_and_meshes(ros):
    node, peer, ex = ros
    clouds, meshes = [], []
    peer.create_subscription(PointCloud2, 'removal_events', clouds.append, 100)
    peer.create_subscription(MarkerArray, 'tooth_mesh', meshes.append, 100)
    drill = peer.create_client(SetBool, 'drill')
    drill_down(node)
    assert node.renderer.tooth.removed.sum() == 0  # drill off by default
    res = call(ex, drill, SetBool.Request(data=True))
    assert res.success and node.get_parameter('drill').value is True
    assert node.renderer.tooth.drill_on
    drill_down(node)
    removed = int(node.renderer.tooth.removed.sum())
    assert removed > 0
    assert spin_until(ex, lambda: sum(c.width for c in clouds) >= removed and meshes)
    pts = np.vstack([parse_removal_cloud(c.data)[0] for c in clouds])
    labels = np.concatenate([parse_removal_cloud(c.data)[1] for c in clouds])
    assert len(pts) == removed and clouds[0].header.frame_id == 'base'
    assert [f.name for f in clouds[0].fields] == ['x', 'y', 'z', 'tissue']
    assert set(np.unique(labels)) <= {1, 2, 3, 4}
    assert np.all(np.abs(pts[:, :2]) < 0.003)  # around the fossa
    tri = [m for a in meshes for m in a.markers if m.type == m.TRIANGLE_LIST]
    assert tri and all(len(m.points) % 3 == 0 and len(m.colors) == len(m.points) for m in tri)
    res = call(ex, drill, SetBool.Request(data=False))
    assert res.success and not node.renderer.tooth.drill_on


def test_reset_save_load_services(ros):
    node, peer, ex = ros
    tooth = node.renderer.tooth
    node.set_parameters([Parameter('drill', value=True)])
    drill_down(node)
    carved = tooth.labels.copy()
    assert np.any(carved != tooth.volume.labels)
    save = peer.create_client(Trigger, 'save_tooth')
    load = peer.create_client(Trigger, 'load_tooth')
    reset = peer.create_client(Trigger, 'reset_tooth')
    assert call(ex, save, Trigger.Request()).success
    assert call(ex, reset, Trigger.Request()).success
    assert np.array_equal(node.renderer.tooth.labels, tooth.volume.labels)
    assert call(ex, load, Trigger.Request()).success
    assert np.array_equal(node.renderer.tooth.labels, carved)
    # a bad state file is refused, the tooth kept
    node.set_parameters([Parameter('tooth_state_file', value='/nonexistent/x.npz')])
    res = call(ex, load, Trigger.Request())
    assert not res.success and 'does not exist' in res.message
    assert np.array_equal(node.renderer.tooth.labels, carved)
    # a new burr keeps the cavity (the renderer is rebuilt, the tooth state carried over)
    assert node.set_parameters([Parameter('burr_radius', value=0.0008)])[0].successful
    assert node.renderer.tool.burr_radius == 0.0008
    assert np.array_equal(node.renderer.tooth.labels, carved)
    assert node.renderer.tooth.drill_on


def test_bad_drilling_parameters_and_scenes_without_a_tooth(ros, tmp_path):
    node, peer, ex = ros
    tooth = node.renderer.tooth
    bad = tmp_path / 'bad_volume.yaml'
    np.save(tmp_path / 'labels.npy', np.full((4, 4, 4), 9, np.uint8))
    for text, match in (('file: missing.npz', 'does not exist'),
                        ('file: labels.npy, spacing: 1.0e-4, origin: [0, 0, 0]', 'label')):
        bad.write_text(f'objects:\n  - {{name: t, type: volume, {text}}}\n')
        res = node.set_parameters([Parameter('scene', value=str(bad))])[0]
        assert not res.successful and match in res.reason
        assert node.renderer.tooth is tooth  # the old tooth is kept
    res = node.set_parameters([Parameter('burr_speed', value=-5.0)])[0]
    assert not res.successful
    assert node.get_parameter('burr_speed').value == pytest.approx(20943.95, abs=0.01)
    res = node.set_parameters([Parameter('vibration_amplitude', value=50.0)])[0]
    assert not res.successful
    assert node.renderer.tooth is not None
    assert node.set_parameters([Parameter('scene', value='wall')])[0].successful
    res = node.set_parameters([Parameter('drill', value=True)])[0]
    assert not res.successful and 'no voxel tooth' in res.reason
    assert node.get_parameter('drill').value is False
    drill = peer.create_client(SetBool, 'drill')
    res = call(ex, drill, SetBool.Request(data=True))
    assert not res.success and 'no voxel tooth' in res.message
    res = call(ex, peer.create_client(Trigger, 'reset_tooth'), Trigger.Request())
    assert not res.success


def test_poses_answered_while_meshes_are_built(ros):
    """Meshing runs in the mesher's thread: the pose callback (executor) answers poses while
    a batch of chunk meshes is being built, and the whole tooth still goes out on tooth_mesh.
    (With the meshing in the executor, no pose could be answered during a batch.)"""
    node, peer, ex = ros
    worker = node.mesh_worker
    assert worker is not None and worker._thread.is_alive()
    meshes, answers = [], []
    peer.create_subscription(MarkerArray, 'tooth_mesh', meshes.append, 100)
    peer.create_subscription(WrenchStamped, 'servo_cf',
                             lambda _: answers.append(time.perf_counter()), 1000)  # fmt: skip
    pub = peer.create_publisher(PoseStamped, 'measured_cp', 1000)
    assert spin_until(ex, lambda: pub.get_subscription_count() > 0)
    msg = PoseStamped()
    msg.header.frame_id = 'base'
    msg.pose.orientation.w = 1.0
    msg.pose.position.z = HOME_Z
    during_batch = 0
    end = time.monotonic() + 60.0
    i = 0
    tooth = node.renderer.tooth
    while time.monotonic() < end and (during_batch < 20 or not meshes):
        if not tooth.dirty.any():
            tooth.dirty[...] = 1  # as resend_tooth_mesh: keeps the mesher busy
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        pub.publish(msg)
        n = len(answers)
        assert spin_until(ex, lambda n=n: len(answers) > n), f'pose {i} not answered'
        began = worker.busy_since
        if began is not None and began < answers[-1]:
            during_batch += 1  # answered after a batch began, and the batch still runs
        i += 1
    assert during_batch >= 20, f'{during_batch} of {i} poses answered during mesh batches'
    assert worker.batches > 0 and worker.errors == 0
    tri = [m for a in meshes for m in a.markers if m.action == m.ADD]
    assert tri and all(m.type == m.TRIANGLE_LIST and len(m.points) == len(m.colors) > 0
                       for m in tri)  # fmt: skip


def test_drilling_parameters_declared_from_the_spec(ros):
    """drill, burr_speed, ... come from virtual_env_node_parameters.yaml like every other
    parameter: description, range, read-only as the spec says."""
    from virtual_env.node_parameters import VIRTUAL_ENV_NODE_PARAMETERS as SPEC

    node, peer, ex = ros
    names = ['drill', 'burr_speed', 'vibration_amplitude', 'tooth_state_file',
             'removal_events_rate', 'removal_events_max_points', 'mesh_rate']
    for name, desc in zip(names, node.describe_parameters(names), strict=True):
        assert name in SPEC and desc.description == SPEC[name].description, name
        assert desc.read_only == SPEC[name].read_only, name
    read_only = {n for n in names if SPEC[n].read_only}
    assert read_only == {'removal_events_rate', 'removal_events_max_points', 'mesh_rate'}
    burr = node.describe_parameters(['burr_speed'])[0].floating_point_range[0]
    assert (burr.from_value, burr.to_value) == (0.0, 1e5)
    assert not node.set_parameters([Parameter('mesh_rate', value=5.0)])[0].successful
    assert not node.set_parameters([Parameter('tooth_state_file', value='')])[0].successful
