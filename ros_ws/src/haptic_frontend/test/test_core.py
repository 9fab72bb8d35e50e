"""The bridge's ROS-free parts: requests, Foxglove messages, the state summary, the web server."""

import base64
import json
import math
import urllib.error
import urllib.request

import numpy as np
import pytest

from haptic_frontend import entities, state
from haptic_frontend.requests import (
    PARSERS,
    REQUEST_SCHEMAS,
    Drill,
    Recording,
    RequestError,
    parse_hand_grip,
    parse_hand_target,
    parse_recording,
)
from haptic_frontend.web import WebRootError, WebServer


def _decode(message, schema_name):
    """Decode a foxglove message with its own schema (what a client does)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    schema = type(message).get_schema()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))
    return cls.FromString(message.encode())


# -- requests ------------------------------------------------------------------------------

@pytest.mark.parametrize(('service', 'payload', 'expected'), [
    ('select_scene', b'{"scene": " tooth "}', 'tooth'),
    ('set_strategy', b'{"strategy": "open_loop"}', 'open_loop'),
    ('reset', b'{"target": "proxy"}', 'proxy'),
])
def test_good_requests_parse(service, payload, expected):
    assert expected in vars(PARSERS[service](payload)).values()


@pytest.mark.parametrize(('service', 'payload', 'message'), [
    ('select_scene', b'', "'scene' must be a non-empty string"),
    ('select_scene', b'[1]', 'JSON object'),
    ('select_scene', b'{"scene": "x", "extra": 1}', "unknown field(s) ['extra']"),
    ('set_strategy', b'{"strategy": "pid"}', 'one of open_loop, computed_torque'),
    ('set_strategy', b'\xff', 'JSON object'),
    ('reset', b'{}', "missing 'target'"),
    ('recording', b'{"action": "start", "format": "bag"}', "'format' must be one of"),
    ('recording', b'{"action": "start", "name": "a/b"}', 'not a path'),
    ('drill', b'{}', "give 'enabled'"),
    ('drill', b'{"enabled": 1}', 'true or false'),
    ('drill', b'{"burr_speed_rpm": 1e9}', 'burr_speed_rpm'),
    ('drill', b'{"burr_speed_rpm": NaN}', 'finite number'),
])
def test_bad_requests_name_the_problem(service, payload, message):
    with pytest.raises(RequestError) as err:
        PARSERS[service](payload)
    assert message in str(err.value)


def test_recording_and_drill_defaults():
    assert parse_recording(b'{"action": "stop"}') == Recording('stop', 'mcap', '')
    assert PARSERS['drill'](b'{"burr_speed_rpm": 40000}') == Drill(None, 40000.0)
    assert set(REQUEST_SCHEMAS) == set(PARSERS)


def test_hand_target_in_both_json_forms():
    ros = parse_hand_target(json.dumps({'header': {'frame_id': 'base'}, 'pose': {
        'position': {'x': 0.01, 'y': 0, 'z': 0.2},
        'orientation': {'x': 0, 'y': 0, 'z': 0, 'w': 2}}}).encode())
    assert ros.position == (0.01, 0.0, 0.2) and ros.orientation == (0.0, 0.0, 0.0, 1.0)
    fox = parse_hand_target(b'{"frame_id": "", "pose": {"position": {"x": 1, "y": 2, "z": 3}}}')
    assert fox.orientation is None
    with pytest.raises(RequestError, match="frame_id must be 'base'"):
        parse_hand_target(b'{"header": {"frame_id": "world"}, "pose": {"position": '
                          b'{"x": 0, "y": 0, "z": 0}}}')
    with pytest.raises(RequestError, match='position.y'):
        parse_hand_target(b'{"pose": {"position": {"x": 0, "y": null, "z": 0}}}')
    with pytest.raises(RequestError, match='quaternion is zero'):
        parse_hand_target(b'{"pose": {"position": {"x": 0, "y": 0, "z": 0}, '
                          b'"orientation": {"x": 0, "y": 0, "z": 0, "w": 0}}}')
    assert parse_hand_grip(b'{"data": 0.25}') == 0.25
    with pytest.raises(RequestError, match=r'\[0, 1\]'):
        parse_hand_grip(b'{"data": 2}')


# -- Foxglove messages -------------------------------------------------------------------------

def test_indexed_mesh_rebuilds_every_triangle():
    rng = np.random.default_rng(1)
    corners = rng.random((40, 3))
    faces = rng.integers(0, 40, (100, 3))
    vertices = corners[faces].reshape(-1, 3)
    unique, indices = entities.indexed_mesh(vertices)
    assert len(unique) <= 40
    assert np.array_equal(unique[indices], vertices)
    with pytest.raises(ValueError, match='3k vertices'):
        entities.indexed_mesh(vertices[:4])


@pytest.mark.parametrize('direction', [(1, 0, 0), (-1, 0, 0), (0, 0, 1), (0.3, -2, 0.5)])
def test_arrow_orientation_points_x_along_the_direction(direction):
    q = entities.quaternion_x_to(direction)
    assert math.isclose(sum(v * v for v in q), 1.0)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    assert np.allclose(entities._rotate(q, (1.0, 0.0, 0.0)), d, atol=1e-12)


def test_contact_arrows_share_the_force_by_depth():
    lengths = entities.contact_arrow_lengths([1e-4, 3e-4], 20.0, 0.001)
    assert lengths == pytest.approx([0.005, 0.015])
    assert entities.contact_arrow_lengths([0.0], 0.0, 0.001) == [entities.MIN_ARROW_M]
    assert entities.contact_arrow_lengths([], 5.0, 0.001) == []


def test_scene_update_replaces_the_scene_and_carries_the_version():
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    objects = [entities.SceneObject('molar', 'triangles', vertices=tri),
               entities.SceneObject('jaw', 'cube', position=(0, 0, 0.19), size=(0.03, 0.01,
                                                                               0.01))]
    msg = _decode(entities.scene_update(objects, 7, 1_500_000_000), 'foxglove.SceneUpdate')
    assert len(msg.deletions) == 1 and msg.deletions[0].type == 1  # ALL
    molar, jaw = msg.entities
    assert molar.id.endswith('molar') and jaw.cubes[0].size.x == 0.03
    assert {kv.key: kv.value for kv in molar.metadata} == {'scene_version': '7'}
    t = molar.triangles[0]
    assert len(t.points) == 4 and list(t.indices) and len(t.indices) == 6
    assert molar.timestamp.seconds == 1 and molar.timestamp.nanos == 500_000_000
    with pytest.raises(ValueError, match='unknown kind'):
        entities.scene_update([entities.SceneObject('x', 'torus')], 1, 0)


def test_tool_update_puts_the_shaft_along_tool_z():
    half = math.sqrt(0.5)
    q = (half, 0.0, 0.0, half)  # 90 deg about x: tool z -> base -y
    msg = _decode(entities.tool_update((0.0, 0.0, 0.2), q, 0.001, 0.0005, 0.02,
                                       (0.0, 0.0, 0.201), 0), 'foxglove.SceneUpdate')
    ids = [e.id for e in msg.entities]
    assert ids == ['tool/burr', 'tool/shaft', 'tool/proxy']
    shaft = msg.entities[1].cylinders[0]
    assert shaft.pose.position.y == pytest.approx(-0.01) and shaft.size.z == 0.02
    assert msg.entities[0].spheres[0].size.x == pytest.approx(0.002)


def test_wrench_json_is_ros_shaped():
    w = entities.wrench_json(2_000_000_001, 'base', (1, 2, 3, 4, 5, 6))
    assert w['header'] == {'stamp': {'sec': 2, 'nanosec': 1}, 'frame_id': 'base'}
    assert w['wrench']['torque'] == {'x': 4.0, 'y': 5.0, 'z': 6.0}
    json.dumps(w)


# -- state ------------------------------------------------------------------------------------

def test_summary_of_diagnostics():
    book = state.DiagnosticsBook()
    book.update('/driver_node: device', 0, 'running', 'haptic_device (sim)', {
        'rate_hz': '999.8', 'command_latency_median_s': '0.00025', 'watchdog_state': 'ok',
        'command_latency_samples': '1000', 'command_latency_over_1ms': '7',
        'motor_output_enabled': 'true', 'commands_rejected': '3', 'hand_targets_clamped': '2'},
        now=100.0)
    book.update('control_node: control loop', 1, 'inputs rejected', 'haptic_device',
                {'loop_rate_hz': '1000', 'rejected_servo_cf': '5'}, now=100.0)
    s = state.summary(book, now=101.0)
    assert s['rates'] == {'driver_hz': 999.8, 'control_hz': 1000.0}
    assert s['latency']['command_median_ms'] == pytest.approx(0.25)
    assert s['latency']['command_p99_ms'] is None
    assert (s['latency']['command_samples'], s['latency']['command_over_1ms']) == (1000, 7)
    assert s['safety']['level'] == 'stale'  # virtual_env sends nothing
    assert 'virtual_env: no diagnostics' in s['safety']['messages']
    assert 'control: inputs rejected' in s['safety']['messages']
    assert s['safety']['motor_output_enabled'] is True
    assert s['counters']['driver'] == {'commands_rejected': 3, 'hand_targets_clamped': 2}
    book.update('virtual_env: renderer', 0, 'free', 'virtual_env', {'cycles_in_window': '990'},
                now=101.0)
    later = state.summary(book, now=110.0)  # the driver's and control's are 10 s old
    assert later['safety']['level'] == 'stale'
    assert 'driver: diagnostics stale' in later['safety']['messages']
    assert state.summary(book, now=101.5)['safety']['level'] == 'warn'


# -- web ----------------------------------------------------------------------------------------

def test_web_server_serves_the_page_and_nothing_else(tmp_path):
    (tmp_path / 'index.html').write_text('<html>view</html>')
    (tmp_path / 'sub').mkdir()
    with pytest.raises(WebRootError, match='make setup'):
        WebServer(tmp_path / 'sub', '127.0.0.1', 0, {})
    server = WebServer(tmp_path, '127.0.0.1', 0, {'ws_port': 1234})
    server.start()
    base = f'http://127.0.0.1:{server.port}'
    try:
        assert b'view' in urllib.request.urlopen(base + '/', timeout=5).read()
        config = json.loads(urllib.request.urlopen(base + '/config.json', timeout=5).read())
        assert config == {'ws_port': 1234}
        for path in ('/sub/', '/missing.js', '/../' + base64.b16encode(b'x').decode()):
            with pytest.raises(urllib.error.HTTPError) as err:
                urllib.request.urlopen(base + path, timeout=5)
            assert err.value.code == 404
    finally:
        server.stop()
