"""System test of the front end: the real-time graph on the simulated device + frontend_bridge.

One graph for the module (``haptic_bringup.sim.start``, what ``make sim`` runs: virtual_env
with the tooth, control, the real-time sim driver whose hand follows ``sim/hand_target``, the
bridge), then

* the protocol with a plain WebSocket client (``websockets``, subprotocol
  ``foxglove.sdk.v1``): channels and schemas, poses at the display rate while the driver runs
  at 1 kHz, every service and its effect on the ROS side (checked with rclpy), bad requests
  answered with an error while the bridge keeps going, the hand target moving the tool;
* the page in headless Chromium (Debian's, driven by Playwright): it connects, draws the
  tooth, the tool follows the keyboard and the mouse drag, a click on the scene control
  changes virtual_env's scene, no request leaves loopback, and the driver keeps its rate and
  latency while the browser drags.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import math
import os
from pathlib import Path
import shutil
import socket
import struct
import time

import pytest

pytestmark = pytest.mark.system

REPO = Path(__file__).resolve().parents[1]
BRIDGE = REPO / 'ros_ws/install/haptic_frontend/lib/haptic_frontend/frontend_bridge'
CHROMIUM = shutil.which('chromium') or '/usr/bin/chromium'
CHROMIUM_FLAGS = ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--headless',
                  '--no-sandbox', '--disable-gpu-sandbox', '--no-first-run', '--disable-quic',
                  '--disable-background-networking', '--disable-component-update',
                  '--disable-sync', '--disable-default-apps']
SUBPROTOCOL = 'foxglove.sdk.v1'
CHANNELS = {'/scene': 'foxglove.SceneUpdate', '/tool': 'foxglove.SceneUpdate',
            '/contacts': 'foxglove.SceneUpdate', '/tooth_mesh': 'foxglove.SceneUpdate',
            '/measured_cp': 'foxglove.PoseInFrame',
            '/servo_cf': 'geometry_msgs/msg/WrenchStamped',
            '/measured_cf': 'geometry_msgs/msg/WrenchStamped',
            '/sim/interaction_wrench': 'geometry_msgs/msg/WrenchStamped',
            '/frontend/state': 'haptic_frontend.State'}
SERVICES = {'select_scene', 'set_strategy', 'reset', 'recording', 'drill'}

if not BRIDGE.exists():
    pytest.skip('haptic_frontend not installed (make setup)', allow_module_level=True)
websockets = pytest.importorskip('websockets')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


# -- a minimal Foxglove WebSocket client (protocol v1 framing) ----------------------------------

_OPEN: list[FoxgloveClient] = []  # closed when the test's coroutine ends, also on a failure


class FoxgloveClient:
    """Enough of the protocol for the test: channels, subscribe, decode, services, publish."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.services: dict[str, dict] = {}
        self.statuses: list[dict] = []
        self._decoders: dict[int, object] = {}
        self._subs: dict[int, str] = {}
        self._call = 0
        self._kept: list[tuple[str, bytes]] = []  # data that arrived while waiting for a call
        self.newest_log_time_ns = 0  # of the data messages received

    @classmethod
    async def connect(cls, port: int) -> FoxgloveClient:
        ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                      max_size=None)
        client = cls(ws)
        _OPEN.append(client)
        assert ws.subprotocol == SUBPROTOCOL
        deadline = time.monotonic() + 10
        while not (client.server_info and len(client.channels) >= len(CHANNELS)
                   and client.services):
            assert time.monotonic() < deadline, 'no serverInfo/advertise/advertiseServices'
            await client.receive(timeout=5.0)
        return client

    async def receive(self, timeout: float = 5.0):
        """One message: a JSON op is filed; binary data returns (topic, payload) or
        ('service', call id, payload)."""
        raw = await asyncio.wait_for(self.ws.recv(), timeout)
        if isinstance(raw, str):
            msg = json.loads(raw)
            op = msg['op']
            if op == 'serverInfo':
                self.server_info = msg
            elif op == 'advertise':
                for ch in msg['channels']:
                    self.channels[ch['topic']] = ch
            elif op == 'advertiseServices':
                for s in msg['services']:
                    self.services[s['name']] = s
            elif op == 'status':
                self.statuses.append(msg)
            return msg
        if raw[0] == 1:  # message data: sub id, log time, payload
            sub_id, log_time_ns = struct.unpack_from('<IQ', raw, 1)
            self.newest_log_time_ns = max(self.newest_log_time_ns, log_time_ns)
            return ('data', self._subs.get(sub_id), raw[13:])
        if raw[0] == 3:  # service call response
            _, call_id, n = struct.unpack_from('<III', raw, 1)
            return ('service', call_id, raw[13 + n:])
        return ('other', raw[0], raw)

    async def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = topic
            subs.append({'id': sub_id, 'channelId': self.channels[topic]['id']})
        await self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))

    def decode(self, topic: str, payload: bytes):
        ch = self.channels[topic]
        if ch['encoding'] == 'json':
            return json.loads(payload)
        if topic not in self._decoders:
            from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

            fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch['schema']))
            pool = descriptor_pool.DescriptorPool()
            for f in fds.file:
                pool.Add(f)
            self._decoders[topic] = message_factory.GetMessageClass(
                pool.FindMessageTypeByName(ch['schemaName']))
        return self._decoders[topic].FromString(payload)

    async def next(self, topic: str, timeout: float = 10.0, where=None):
        """The next decoded message on ``topic`` (matching ``where``)."""
        while self._kept:
            kept_topic, payload = self._kept.pop(0)
            if kept_topic == topic:
                decoded = self.decode(topic, payload)
                if where is None or where(decoded):
                    return decoded
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            assert remaining > 0, f'no message on {topic} in {timeout} s'
            msg = await self.receive(remaining)
            if isinstance(msg, tuple) and msg[0] == 'data' and msg[1] == topic:
                decoded = self.decode(topic, msg[2])
                if where is None or where(decoded):
                    return decoded

    async def call(self, service: str, request, timeout: float = 45.0):
        """(True, response dict) or (False, failure message)."""
        self._call += 1
        call_id = self._call
        payload = request if isinstance(request, bytes) else json.dumps(request).encode()
        await self.ws.send(struct.pack('<BIII', 2, self.services[service]['id'], call_id, 4)
                           + b'json' + payload)
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            assert remaining > 0, f'{service}: no answer in {timeout} s'
            msg = await self.receive(remaining)
            if isinstance(msg, tuple) and msg[0] == 'data' and msg[1] in ('/scene',
                                                                          '/tooth_mesh'):
                self._kept.append(msg[1:])  # a scene change arrives before the answer
            if isinstance(msg, tuple) and msg[0] == 'service' and msg[1] == call_id:
                return True, json.loads(msg[2])
            if isinstance(msg, dict) and msg['op'] == 'serviceCallFailure' \
                    and msg['callId'] == call_id:
                return False, msg['message']

    async def advertise(self, channel_id: int, topic: str, schema_name: str) -> None:
        await self.ws.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': channel_id, 'topic': topic, 'encoding': 'json', 'schemaName': schema_name}]}))

    async def publish(self, channel_id: int, message: dict) -> None:
        await self.ws.send(struct.pack('<BI', 1, channel_id) + json.dumps(message).encode())


# -- the graph -----------------------------------------------------------------------------

class RosPeer:
    """The test's own rclpy node: reads the nodes' parameters, listens to topics."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('frontend_system_test', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout: float) -> bool:
        from haptic_common.node import wait_until

        return wait_until(self.executor, condition, timeout, 0.02)

    def parameter(self, node: str, name: str):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f'/{node}/get_parameters')
        try:
            assert self.spin_until(client.service_is_ready, 30.0), f'{node} not up'
            future = client.call_async(GetParameters.Request(names=[name]))
            assert self.spin_until(future.done, 30.0)
            return parameter_value_to_python(future.result().values[0])
        finally:
            self.node.destroy_client(client)

    def driver_counters(self, timeout: float = 30.0) -> tuple[int, float, int]:
        """(cycles, sample time [s], pacer skipped cycles) of the driver's next /diagnostics."""
        from diagnostic_msgs.msg import DiagnosticArray

        got = []

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in msg.status:
                values = {kv.key: kv.value for kv in status.values}
                if status.name.startswith('/driver_node') and 'cycles' in values:
                    got.append((int(values['cycles']), float(values['sample_time_s']),
                                int(values.get('pacer.skipped_cycles', 0))))

        sub = self.node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)
        try:
            assert self.spin_until(lambda: got, timeout), 'no driver diagnostics'
            return got[0]
        finally:
            self.node.destroy_subscription(sub)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def sim(tmp_path_factory):
    from haptic_bringup.sim import SimConfig, start
    from haptic_common.domain import reserve_domain_id

    logs = tmp_path_factory.mktemp('sim')
    domain = reserve_domain_id()
    config = SimConfig(scene='tooth', port=free_port(), http_port=free_port(), logs=logs,
                       domain_id=domain.domain_id)
    graph = start(config)
    peer = RosPeer(config.domain_id)
    try:
        yield config, graph, peer
    finally:
        peer.close()
        codes = graph.stop()
        domain.release()
        for name in ('frontend_bridge', 'driver', 'control', 'virtual_env'):
            log = logs / f'{name}.log'
            if codes.get(name) not in (0, -2):
                print(log.read_text()[-3000:] if log.exists() else f'{name}: no log')
        assert all(code in (0, -2) for code in codes.values()), codes


def run(coro):
    """Run a test body; its connections are closed even when it fails (a connection left
    open would outlive the test and slow the bridge's stop)."""
    async def closing():
        try:
            return await coro
        finally:
            while _OPEN:
                await _OPEN.pop().ws.close()

    return asyncio.run(closing())


async def _state(client, where=None, timeout=15.0):
    return await client.next('/frontend/state', timeout, where)


def test_channels_schemas_and_display_rate(sim):
    config, _, _ = sim

    async def body():
        client = await FoxgloveClient.connect(config.port)
        caps = set(client.server_info['capabilities'])
        assert {'services', 'clientPublish'} <= caps
        for topic, schema in CHANNELS.items():
            assert client.channels[topic]['schemaName'] == schema, topic
        assert SERVICES <= set(client.services)
        await client.subscribe('/scene', '/measured_cp', '/frontend/state')
        scene = await client.next('/scene', 90.0)
        kinds = {e.id.split('/')[-1]: e for e in scene.entities}
        assert set(kinds) == {'molar', 'jaw'}
        tri = kinds['molar'].triangles[0]
        assert len(tri.indices) == 3 * 20480 and 10000 < len(tri.points) < 11000
        assert int({kv.key: kv.value for kv in kinds['molar'].metadata}
                   ['scene_version']) >= 1
        # the graph is up and settles at 1 kHz: the driver's own rate from /diagnostics (1 s
        # windows), via the state channel; the windows of the start-up (JIT-compiled kernels
        # loading, the scene converted) may be off either way (1020 Hz catching up was seen)
        state = await _state(client, lambda s: abs((s['rates'].get('driver_hz') or 0)
                                                   - 1000.0) < 20.0, 60)
        assert abs(state['rates']['driver_hz'] - 1000.0) < 20.0, state['rates']
        await client.next('/measured_cp', 30.0)
        # 2 s windows: never above the display rate (the 1 kHz stream is throttled), and at
        # 60 +- 10 Hz once the start-up (scene conversion, first frames) has passed
        rates = []
        while not rates or not 50.0 <= rates[-1] <= 70.0:
            assert len(rates) < 10, f'poses at {rates} Hz in 2 s windows'
            start, stamps = time.monotonic(), []
            while time.monotonic() - start < 2.0:
                pose = await client.next('/measured_cp', 5.0)
                stamps.append(pose.timestamp.seconds + 1e-9 * pose.timestamp.nanos)
            rates.append(round((len(stamps) - 1) / (stamps[-1] - stamps[0]), 1))
            assert rates[-1] <= 70.0, f'poses at {rates} Hz in 2 s windows'
        assert pose.frame_id == 'base'
        assert abs(pose.pose.position.z - 0.2088) < 0.01  # near the home TCP
        q = pose.pose.orientation
        assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-6)
        await client.ws.close()

    run(body())


def test_the_display_waits_for_a_client_that_is_behind(sim):
    """A client that acknowledges on frontend/ack (as the browser view does) but is behind
    holds the display channels back, counted; they flow again once it has caught up
    (haptic_frontend.flow: else a slow page's delay grew in the socket buffers, to 76 s)."""
    config, _, _ = sim

    async def acknowledge(client, log_time_s, seconds: float):
        """Acknowledge ``log_time_s()`` ten times a second for ``seconds``; the poses received
        after the first 0.5 s (the ones on the way by then have come) and the last state."""
        poses, state = 0, None
        start = time.monotonic()
        next_ack = start
        while (now := time.monotonic()) < start + seconds:
            if now >= next_ack:
                await client.publish(7, {'log_time_s': log_time_s()})
                next_ack = now + 0.1
            try:
                msg = await client.receive(0.05)
            except asyncio.TimeoutError:
                continue
            if isinstance(msg, tuple) and msg[0] == 'data':
                if msg[1] == '/measured_cp' and now > start + 0.5:
                    poses += 1
                elif msg[1] == '/frontend/state':
                    state = client.decode('/frontend/state', msg[2])
        return poses, state

    async def body():
        client = await FoxgloveClient.connect(config.port)
        await client.subscribe('/measured_cp', '/frontend/state')
        await client.next('/measured_cp', 60.0)
        await client.advertise(7, 'frontend/ack', '')
        behind_s = time.time() - 10.0  # as if it had handled nothing for 10 s
        held, state = await acknowledge(client, lambda: behind_s, 2.5)
        assert held == 0, held
        assert state is not None and state['bridge']['acknowledging_clients'] == 1, state
        assert state['bridge']['display_ticks_held'] > 0, state['bridge']
        assert state['bridge']['display_behind_ms'] > 9000.0, state['bridge']
        # caught up: it acknowledges the newest it has
        flowing, state = await acknowledge(client, lambda: client.newest_log_time_ns / 1e9, 3.0)
        assert flowing >= 10, (flowing, state and state['bridge'])
        assert state['bridge']['display_behind_ms'] < 1000.0, state['bridge']
        # what is no acknowledgement is refused with its reason, counted, and changes nothing
        before = state['bridge']['client_messages_rejected']
        await client.publish(7, {'log_time_s': 'soon'})
        state = await _state(client, lambda s: s['bridge']['client_messages_rejected'] > before)
        assert 'frontend/ack' in state['bridge']['last_error'], state['bridge']
        await client.ws.close()

    run(body())


def test_services_act_on_the_ros_side_and_bad_requests_fail(sim, tmp_path):
    config, _, peer = sim

    async def body():
        client = await FoxgloveClient.connect(config.port)
        await client.subscribe('/scene', '/measured_cp')
        first = await client.next('/scene', 90.0)
        version = int(first.entities[0].metadata[0].value)

        ok, answer = await client.call('set_strategy', {'strategy': 'computed_torque'})
        assert ok, answer
        assert peer.parameter('control_node', 'strategy') == 'computed_torque'
        ok, answer = await client.call('set_strategy', {'strategy': 'computed_torque_pi'})
        assert ok and peer.parameter('control_node', 'strategy') == 'computed_torque_pi'

        ok, answer = await client.call('select_scene', {'scene': 'wall'})
        assert ok, answer
        assert peer.parameter('virtual_env_node', 'scene') == 'wall'
        wall = await client.next('/scene', 20.0, lambda s: int(
            s.entities[0].metadata[0].value) > version)
        assert len(wall.entities) == 1 and wall.entities[0].cubes

        ok, answer = await client.call('reset', {'target': 'proxy'})
        assert ok and 'proxy' in answer['message'], answer
        ok, answer = await client.call('reset', {'target': 'tool'})
        assert ok, answer

        for fmt, name in (('mcap', 'view_test'), ('rosbag2', 'bag_test')):
            ok, answer = await client.call('recording', {'action': 'start', 'format': fmt,
                                                         'name': name})
            assert ok, answer
            path = Path(answer['path'])
            ok, again = await client.call('recording', {'action': 'start'})
            assert not ok and 'already recording' in again
            await asyncio.sleep(1.5)
            ok, answer = await client.call('recording', {'action': 'stop'})
            assert ok, answer
            if fmt == 'mcap':
                assert path.is_file() and path.read_bytes()[:8] == b'\x89MCAP0\r\n'
            else:
                assert (path / 'metadata.yaml').is_file()
                assert answer['summary'], answer

        # bad requests: each a clear error; the bridge goes on
        bad = [
            ('set_strategy', {'strategy': 'pid'}, 'one of open_loop'),
            ('set_strategy', b'not json', 'JSON'),
            ('select_scene', {'scene': 'no_such_scene'}, 'refused'),
            ('select_scene', {'scene': 3}, 'non-empty string'),
            ('reset', {'target': 'everything'}, "'target' must be one of"),
            ('recording', {'action': 'stop'}, 'not recording'),
            ('recording', {'action': 'start', 'name': '../escape'}, 'not a path'),
            ('drill', {'enabled': True}, 'no voxel tooth'),
            ('drill', {'burr_speed_rpm': -5}, 'burr_speed_rpm'),
        ]
        for service, request, expected in bad:
            ok, message = await client.call(service, request)
            assert not ok and expected in message, (service, request, message)
        assert peer.parameter('virtual_env_node', 'scene') == 'wall'
        await client.next('/measured_cp', 5.0)  # still serving
        # the drill on the voxel tooth (virtual_env's drill / burr_speed [rad/s])
        ok, answer = await client.call('select_scene', {'scene': 'drill_tooth'})
        assert ok, answer
        ok, answer = await client.call('drill', {'enabled': True, 'burr_speed_rpm': 150000})
        assert ok, answer
        assert peer.parameter('virtual_env_node', 'drill') is True
        assert peer.parameter('virtual_env_node', 'burr_speed') == pytest.approx(
            150000 * 2 * math.pi / 60)
        ok, answer = await client.call('drill', {'enabled': False})
        assert ok and peer.parameter('virtual_env_node', 'drill') is False, answer
        ok, answer = await client.call('select_scene', {'scene': 'tooth'})
        assert ok, answer
        await client.ws.close()

    run(body())


def test_hand_target_moves_the_tool(sim):
    config, _, _ = sim

    async def body():
        client = await FoxgloveClient.connect(config.port)
        await client.subscribe('/measured_cp', '/frontend/state')
        await client.advertise(7, 'sim/hand_target', 'geometry_msgs/msg/PoseStamped')
        state = await _state(client)
        home = state['home']['position']
        start = (await client.next('/measured_cp', 10.0)).pose.position
        goal = [home[0] + 0.006, home[1] - 0.003, home[2] + 0.004]
        await client.publish(7, {'header': {'frame_id': 'base'}, 'pose': {
            'position': dict(zip('xyz', goal, strict=True))}})
        pose = await client.next('/measured_cp', 10.0, lambda p: abs(
            p.pose.position.x - goal[0]) < 1e-3 and abs(p.pose.position.y - goal[1]) < 1e-3)
        assert abs(pose.pose.position.x - start.x) > 4e-3
        # a bad target: refused (status to the client, counted), the tool stays
        await client.publish(7, {'pose': {'position': {'x': 'left', 'y': 0, 'z': 0}}})
        state = await _state(client, lambda s: s['bridge']['hand_targets_rejected'] >= 1)
        assert 'position.x' in state['bridge']['last_error']
        await client.publish(7, {'header': {'frame_id': 'base'}, 'pose': {
            'position': dict(zip('xyz', home, strict=True))}})
        await client.next('/measured_cp', 10.0, lambda p: abs(p.pose.position.x - home[0])
                          < 1e-3)
        await client.ws.close()

    run(body())


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason='no chromium (make browser)')
class ToothView:
    """What a client holds of /tooth_mesh: triangles per chunk entity, updated in place."""

    def __init__(self) -> None:
        self.chunks: dict[str, int] = {}
        self.updates: list[tuple[float, int, int]] = []  # (time, entities, deletions)
        self.cleared = 0
        self.sequence: list[int] = []  # the sync entity's numbers, as received

    def apply(self, update) -> None:
        for d in update.deletions:
            if d.type == 1:  # ALL
                self.chunks.clear()
                self.cleared += 1
            else:
                self.chunks.pop(d.id, None)
        sync = [e for e in update.entities if e.id == 'tooth/_sync']
        assert len(sync) == 1, [e.id for e in update.entities]
        meta = {kv.key: kv.value for kv in sync[0].metadata}
        self.sequence.append(int(meta['sequence']))
        entities = [e for e in update.entities if e.id != 'tooth/_sync']
        for e in entities:
            assert e.id.startswith('tooth/') and e.frame_id == 'base', e.id
            t = e.triangles[0]
            assert len(t.colors) == len(t.points) and len(t.indices) % 3 == 0
            self.chunks[e.id] = len(t.indices) // 3
        if meta['full'] == 'true':
            assert update.deletions and update.deletions[0].type == 1
        assert int(meta['chunks']) == len(self.chunks) or meta['full'] != 'true'
        self.updates.append((time.monotonic(), len(entities), len(update.deletions)))

    async def pump(self, client, seconds: float, until=None) -> bool:
        """Apply /tooth_mesh messages for up to ``seconds`` or until ``until()``."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if until is not None and until():
                return True
            while client._kept:
                topic, payload = client._kept.pop(0)
                if topic == '/tooth_mesh':
                    self.apply(client.decode(topic, payload))
            try:
                msg = await client.receive(min(0.5, max(0.01, deadline - time.monotonic())))
            except TimeoutError:
                continue
            if isinstance(msg, tuple) and msg[0] == 'data' and msg[1] == '/tooth_mesh':
                self.apply(client.decode('/tooth_mesh', msg[2]))
        return until is not None and until()


def test_tooth_mesh_follows_the_drill(sim):
    """drill_tooth: the client gets the tooth's chunks (every chunk on subscribing), then only
    the chunks the drill changed, their triangle counts changing, at most at display rate;
    a scene change deletes them."""
    config, _, peer = sim

    async def body():
        client = await FoxgloveClient.connect(config.port)
        ok, answer = await client.call('select_scene', {'scene': 'drill_tooth'})
        assert ok, answer
        ok, answer = await client.call('drill', {'enabled': True, 'burr_speed_rpm': 150000})
        assert ok, answer
        await client.subscribe('/frontend/state')
        home = (await _state(client))['home']['position']
        await client.subscribe('/tooth_mesh')  # from here on every message goes to the view
        tooth = ToothView()
        # the whole tooth: a snapshot on subscribing, the rest as virtual_env meshes it
        # (4 chunks per 0.1 s); done when nothing came for 2 s
        assert await tooth.pump(client, 90.0, lambda: tooth.chunks and
                                time.monotonic() - tooth.updates[-1][0] > 2.0), \
            'no tooth chunks on /tooth_mesh'
        assert tooth.cleared >= 1  # the snapshot replaces whatever the client held
        baseline = dict(tooth.chunks)
        assert len(baseline) >= 10 and sum(baseline.values()) > 5000, baseline
        first_cut = len(tooth.updates)

        # the hand pushes the running burr into the occlusal surface
        await client.advertise(9, 'sim/hand_target', 'geometry_msgs/msg/PoseStamped')

        def changed() -> list[str]:
            return [k for k, n in tooth.chunks.items() if baseline.get(k) != n]

        began = time.monotonic()
        for depth_mm in (5.0, 6.0, 7.0):
            await client.publish(9, {'header': {'frame_id': 'base'}, 'pose': {'position': {
                'x': home[0], 'y': home[1], 'z': home[2] - 1e-3 * depth_mm}}})
            if await tooth.pump(client, 15.0, lambda: len(changed()) >= 2):
                break
        assert changed(), 'the drill removed nothing visible on /tooth_mesh'
        await tooth.pump(client, 1.0)
        elapsed = time.monotonic() - began + 1.0
        cut_updates = tooth.updates[first_cut:]
        # dirty regions only: each update carries a few chunks, never the whole tooth
        assert cut_updates and max(n for _, n, _ in cut_updates) < len(baseline) / 2
        assert len(cut_updates) <= 65 * elapsed  # at most at display rate (60 Hz)
        assert sum(tooth.chunks.values()) != sum(baseline.values())

        await client.publish(9, {'header': {'frame_id': 'base'}, 'pose': {'position': dict(
            zip('xyz', home, strict=True))}})
        ok, answer = await client.call('drill', {'enabled': False})
        assert ok, answer
        # a scene without a voxel tooth: every chunk entity goes
        cleared = tooth.cleared
        ok, answer = await client.call('select_scene', {'scene': 'tooth'})
        assert ok, answer
        assert await tooth.pump(client, 20.0, lambda: tooth.cleared > cleared
                                and not tooth.chunks)
        assert peer.parameter('virtual_env_node', 'scene') == 'tooth'
        state = await _state(client)
        assert state['tooth_mesh']['refused'] == 0 and state['tooth_mesh']['sent'] > 0, \
            state['tooth_mesh']
        # every update numbered once, in order (a gap would tell this client it lost one)
        assert all(b > a for a, b in zip(tooth.sequence, tooth.sequence[1:], strict=False))
        assert state['tooth_mesh']['sequence'] >= tooth.sequence[-1]
        await client.ws.close()

    run(body())


def _open_view(pw, url: str, requests: list, errors: list):
    """(browser, page): the view in a fresh headless Chromium, connected, with the scene and
    poses in. Chromium closing under the page before it connected (seen once in CI with no page
    error; not reproduced in 15 launches here) gets one more browser; a second closure, a
    page error or a timeout fails the test."""
    from playwright.sync_api import Error
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for attempt in (1, 2):
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS,
                                     headless=True)
        page = browser.new_page(viewport={'width': 1280, 'height': 760})
        page.on('request', lambda r: requests.append(r.url))
        page.on('websocket', lambda ws: requests.append(ws.url))
        # an uncaught error in the page (its render loop, a handler) fails the test: the view
        # would stop drawing while the hooks below still answer
        page.on('pageerror', lambda exc: errors.append(str(exc)))
        try:
            page.goto(url, wait_until='commit', timeout=60000)
            page.wait_for_function('() => window.hapticView && window.hapticView.connected '
                                   '&& window.hapticView.sceneMeshes >= 2 '
                                   '&& window.hapticView.poses > 10', timeout=120000)
            return browser, page
        except PlaywrightTimeout:
            raise
        except Error as exc:
            if attempt == 2 or errors:
                raise
            print('Chromium closed before the page connected, a new browser:',
                  str(exc).splitlines()[0])
            with contextlib.suppress(Error):
                browser.close()
    raise AssertionError('unreachable')


def test_browser_view(sim, tmp_path):
    from playwright.sync_api import sync_playwright

    config, _, peer = sim
    url = f'http://127.0.0.1:{config.http_port}/'
    requests = []
    errors = []
    with sync_playwright() as pw:
        browser, page = _open_view(pw, url, requests, errors)
        # the page has caught up with the stream (a loaded machine delays the first frames)
        try:
            page.wait_for_function('() => Math.abs(window.hapticView.latencyMs) < 500',
                                   timeout=120000)
        except Exception:
            print('view:', page.evaluate('() => ({latency_ms: window.hapticView.latencyMs, '
                                         'poses: window.hapticView.poses, '
                                         'display_hz: window.hapticView.displayHz, '
                                         'frames: window.hapticView.frames})'), errors)
            raise
        # the page acknowledges what it handled (flow control: haptic_frontend.flow)
        page.wait_for_function('() => window.hapticConnection.acksSent > 3', timeout=30000)
        # the render loop runs: it draws a frame when something changed (the tool moves),
        # paced by the frames' cost (WebGL in software here: SwiftShader)
        gl = page.evaluate('() => [window.hapticView.glRenderer, '
                           'window.hapticView.softwareRendering]')
        assert gl[1] is True, gl
        frames = page.evaluate('() => window.hapticView.frames || 0')
        page.wait_for_function(f'() => window.hapticView.frames > {frames + 5}', timeout=30000)
        assert page.evaluate('() => window.hapticView.renderMs') > 0
        # the tooth is drawn: pixels inside the molar's projected box are not background
        box = page.evaluate("() => window.hapticView.box('molar')")
        assert box is not None
        lo, hi = box['min'], box['max']
        points = [(lo[0] + f * (hi[0] - lo[0]), 0.5 * (lo[1] + hi[1]), lo[2] + g * (hi[2] - lo[2]))
                  for f in (0.2, 0.35, 0.65, 0.8) for g in (0.3, 0.6)]
        pixels = page.evaluate('(ps) => ps.map(p => window.hapticView.project(...p))', points)
        # the canvas itself, rendered and read in the page: no wait for a compositor frame
        data = page.evaluate('() => window.hapticView.snapshot()')
        import io

        from PIL import Image

        image = Image.open(io.BytesIO(base64.b64decode(data.split(',', 1)[1]))).convert('RGB')
        origin = page.evaluate("() => { const r = document.querySelector('#viewport canvas')"
                               '.getBoundingClientRect(); return [r.left, r.top]; }')
        scale = image.width / page.evaluate(
            "() => document.querySelector('#viewport canvas').getBoundingClientRect().width")
        pixels = [((x - origin[0]) * scale, (y - origin[1]) * scale) for x, y in pixels]
        background = (0x20, 0x24, 0x2b)
        drawn = [image.getpixel((int(x), int(y))) for x, y in pixels]
        differs = [sum(abs(a - b) for a, b in zip(c, background, strict=True)) > 60
                   for c in drawn]
        assert sum(differs) >= 6, (drawn, pixels)

        # the tool moves when the hand target moves (keyboard, then a mouse drag)
        x0 = page.evaluate('() => window.hapticView.toolPosition[0]')
        page.check('#drag')
        for _ in range(10):
            page.keyboard.press('ArrowRight')  # +0.5 mm each
        page.wait_for_function(f'() => window.hapticView.toolPosition[0] > {x0 + 0.004}',
                               timeout=60000)
        canvas = page.locator('#viewport canvas').bounding_box()
        cx, cy = canvas['x'] + canvas['width'] / 2, canvas['y'] + canvas['height'] / 2
        target0 = page.evaluate('() => window.hapticView.target.toArray()')
        before = peer.driver_counters()
        page.mouse.move(cx, cy)
        page.mouse.down()
        states = []
        for k in range(40):  # drag for ~2 s while the graph runs
            page.mouse.move(cx - 2 * k, cy + k)
            page.wait_for_timeout(50)
            states.append(page.evaluate('() => window.hapticView.lastState'))
        page.mouse.up()
        target1 = page.evaluate('() => window.hapticView.target.toArray()')
        assert math.dist(target0, target1) > 0.002, (target0, target1)
        states.append(page.evaluate('() => window.hapticView.lastState'))
        page.wait_for_function(
            f'() => Math.hypot(window.hapticView.toolPosition[0] - {target1[0]}, '
            f'window.hapticView.toolPosition[1] - {target1[1]}) < 0.0015', timeout=60000)
        # while the browser dragged (and rendered in software on the same 2 cores), the driver
        # kept its rate: its own cycle counter against its own clock, over the whole drag (a
        # 1 s window is at the mercy of one stall: ~50 ms seen with Chromium's SwiftShader)
        after = peer.driver_counters()
        cycles, seconds = after[0] - before[0], after[1] - before[1]
        assert seconds > 1.0 and cycles >= 0.97 * 1000.0 * seconds, (before, after)
        # and its latency: the median of the 1 s windows' medians seen during the drag (one
        # window with a stall in it may exceed 1 ms: 1.02 ms was seen)
        medians = sorted({st['latency']['command_median_ms'] for st in states
                          if st and st['latency'].get('command_median_ms') is not None})
        assert medians and medians[len(medians) // 2] < 1.0, medians

        # a click on the scene control changes the ROS scene
        version = page.evaluate('() => window.hapticView.sceneVersion')
        page.select_option('#scene', 'wall')
        page.wait_for_function(f'() => window.hapticView.sceneVersion > {version}',
                               timeout=60000)
        assert peer.parameter('virtual_env_node', 'scene') == 'wall'

        # the carved tooth (drill_tooth, /tooth_mesh chunks) is drawn: the pixels inside its
        # chunks' projected box change when the chunks are hidden
        page.select_option('#scene', 'drill_tooth')
        page.uncheck('#drag')
        # the whole tooth (~150 chunks, 4 per 0.1 s from virtual_env), all the bridge holds: a
        # message the bridge's queue dropped for this slow page is asked for again
        # (stream_sync.js)
        try:
            page.wait_for_function('() => window.hapticView.toothChunks > 120 && '
                                   'window.hapticView.lastState && window.hapticView.toothChunks'
                                   ' === window.hapticView.lastState.tooth_mesh.chunks',
                                   timeout=90000)
        except Exception:
            print('view:', page.evaluate('() => ({chunks: window.hapticView.toothChunks, '
                                         'resyncs: window.hapticView.resyncs, '
                                         'state: window.hapticView.lastState})'))
            raise
        box = page.evaluate("() => window.hapticView.box('tooth/')")
        lo, hi = box['min'], box['max']
        points = [(lo[0] + f * (hi[0] - lo[0]), 0.5 * (lo[1] + hi[1]), lo[2] + g * (hi[2] - lo[2]))
                  for f in (0.2, 0.35, 0.65, 0.8) for g in (0.3, 0.6)]
        pixels = [((x - origin[0]) * scale, (y - origin[1]) * scale) for x, y in page.evaluate(
            '(ps) => ps.map(p => window.hapticView.project(...p))', points)]

        def grab(show: bool) -> list:
            shot = page.evaluate(f'() => {{ window.hapticView.showTooth({str(show).lower()}); '
                                 'return window.hapticView.snapshot(); }')
            im = Image.open(io.BytesIO(base64.b64decode(shot.split(',', 1)[1]))).convert('RGB')
            return [im.getpixel((int(x), int(y))) for x, y in pixels]

        with_tooth, without = grab(True), grab(False)
        page.evaluate('() => window.hapticView.showTooth(true)')
        moved = [sum(abs(a - b) for a, b in zip(c, d, strict=True)) > 30
                 for c, d in zip(with_tooth, without, strict=True)]
        assert sum(moved) >= 6, (with_tooth, without, pixels)
        browser.close()
    assert not errors, errors
    hosts = {r.split('/')[2].rsplit(':', 1)[0] for r in requests}
    assert hosts == {'127.0.0.1'}, sorted(set(requests))
