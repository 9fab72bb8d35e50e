"""Recorder node: in-process round trip with its own rclpy Context, drop counting, signals."""

import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
from hypothesis import given
from hypothesis import strategies as st
import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
import yaml

from haptic_common.qos import STREAM_QOS
from haptic_tools import bag_io
from haptic_tools.recorder_node import (
    RECORDER_PARAMETERS,
    RecorderNode,
    SequenceGaps,
    resolve_reliability,
    spin_draining,
    stamp_gaps,
)

QOS = STREAM_QOS  # the graph's 1 kHz publishers
LEGS = [f'leg_{i}' for i in range(1, 7)]


def _context(domain: int) -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    return ctx


def _leg_state(k: int) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    m.name = LEGS
    m.position = [0.001 * k + 0.01 * j for j in range(6)]
    m.velocity = [0.5 + j for j in range(6)]
    m.effort = [-0.1 * j + 1e-6 * k for j in range(6)]
    return m


class _Session:
    """Recorder (own context, spun in a thread) + publisher node (second context)."""

    def __init__(self, tmp: Path, domain: int, topics=None, **params) -> None:
        self.domain = domain
        self.rctx = _context(self.domain)
        self.pctx = _context(self.domain)
        self.out = tmp / 'bag'
        overrides = [Parameter('output', value=str(self.out))]
        if topics is not None:
            overrides.append(Parameter('topics', value=topics))
        # every sample expected in these tests: reliable (auto is best effort in real time)
        params.setdefault('reliability', 'reliable')
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.rec = RecorderNode(context=self.rctx, parameter_overrides=overrides)
        self.ex = SingleThreadedExecutor(context=self.rctx)
        self.ex.add_node(self.rec)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.pub_node = Node('fake_graph', context=self.pctx)

    def _spin(self) -> None:
        try:
            spin_draining(self.rec, self.ex)
        except ExternalShutdownException:
            pass

    def publishers(self, spec: dict):
        pubs = {t: self.pub_node.create_publisher(cls, t, QOS) for t, cls in spec.items()}
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            subs = [s for s in self.rec._subs if s.topic_name.lstrip('/') in spec]
            if all(p.get_subscription_count() > 0 for p in pubs.values()) and all(
                    s.get_publisher_count() > 0 for s in subs):
                break
            time.sleep(0.02)
        else:
            raise AssertionError('recorder and publishers did not match')
        time.sleep(0.2)
        return pubs

    def wait_received(self, n: int, timeout: float = 15.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if sum(s.received for s in self.rec._stats.values()) >= n:
                return
            time.sleep(0.02)

    def stop(self):
        rclpy.try_shutdown(context=self.rctx)       # closes the bag via context.on_shutdown
        self.thread.join(5.0)
        self.ex.shutdown()
        self.pub_node.destroy_node()
        rclpy.try_shutdown(context=self.pctx)
        return self.rec.summary


def _publish_at(rate_hz: float, n: int, fn) -> float:
    t0 = time.perf_counter()
    for k in range(n):
        fn(k)
        wait = t0 + (k + 1) / rate_hz - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
    return time.perf_counter() - t0


def test_round_trip_1khz(tmp_path, ros_domain_id):
    n = 2000
    s = _Session(tmp_path, ros_domain_id)
    pubs = s.publishers({'leg_states': JointState, 'servo_cf': WrenchStamped,
                         'measured_cp': PoseStamped})
    sent = {}

    def publish(k):
        m = _leg_state(k)
        sent[k] = m
        pubs['leg_states'].publish(m)
        if k % 10 == 0:
            w = WrenchStamped()
            w.header.stamp = m.header.stamp
            w.header.frame_id = 'base'
            w.wrench.force.z = 0.01 * k
            pubs['servo_cf'].publish(w)
        if k % 100 == 0:
            p = PoseStamped()
            p.header.stamp = m.header.stamp
            p.pose.position.x = 1e-4 * k
            pubs['measured_cp'].publish(p)

    _publish_at(1000.0, n, publish)
    s.wait_received(n + n // 10 + n // 100)
    summary = s.stop()

    meta = bag_io.read_metadata(s.out)
    assert meta['storage_identifier'] == 'mcap'
    assert list(s.out.glob('*.mcap'))
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts['/leg_states'] == n
    assert counts['/servo_cf'] == n // 10
    assert counts['/measured_cp'] == n // 100
    assert summary['drops_total'] == 0
    assert summary['topics']['/leg_states']['stamp_gaps']['missing'] == 0
    assert summary['topics']['/leg_states']['written'] == n
    assert (s.out / 'recording_summary.yaml').is_file()
    assert 'recorder_summary' in bag_io.session_info(s.out)

    got = []
    for _topic, msgtype, _, raw in bag_io.iter_raw(s.out, ['/leg_states']):
        assert msgtype == 'sensor_msgs/msg/JointState'
        got.append((bag_io.deserialize(raw, msgtype), deserialize_message(raw, JointState)))
    assert len(got) == n
    for k, (rb, rc) in enumerate(got):
        ref = sent[k]
        assert rb.header.stamp.sec == ref.header.stamp.sec
        assert rb.header.stamp.nanosec == ref.header.stamp.nanosec
        assert list(rb.name) == LEGS
        assert list(rb.position) == list(ref.position)
        assert list(rb.velocity) == list(ref.velocity)
        assert list(rb.effort) == list(ref.effort)
        assert list(rc.position) == list(ref.position)   # rclpy reads the stored bytes too
        assert list(rc.effort) == list(ref.effort)
    series = bag_io.load_series(s.out)
    assert series['/servo_cf'].fields['force'][5, 2] == pytest.approx(0.5)
    assert series['/leg_states'].fields['velocity'].shape == (n, 6)


def test_drop_counting_stamp_gaps_and_empty_arrays(tmp_path, ros_domain_id):
    s = _Session(tmp_path, ros_domain_id, topics=['leg_states', 'current_command'])
    pubs = s.publishers({'leg_states': JointState, 'current_command': JointState})
    skipped = {100, 101, 102, 300, 450}
    n = 600

    def publish(k):
        if k not in skipped:
            pubs['leg_states'].publish(_leg_state(k))
        cmd = JointState()                        # effort only: empty position/velocity
        cmd.header.stamp = _leg_state(k).header.stamp
        cmd.name = LEGS
        cmd.effort = [0.1 * j for j in range(6)]
        pubs['current_command'].publish(cmd)

    _publish_at(1000.0, n, publish)
    s.wait_received(2 * n - len(skipped))
    summary = s.stop()
    leg = summary['topics']['/leg_states']
    assert leg['written'] == n - len(skipped)
    # Samples the device never sent are stamp gaps, not the recorder's drops: every message
    # published arrived (no gap in the publication sequence numbers).
    assert leg['stamp_gaps']['missing'] == len(skipped)
    assert leg['stamp_gaps']['gaps'] == 3
    assert leg['stamp_gaps']['period_s'] == pytest.approx(1e-3)
    assert leg['sequence'] == {'missing': 0, 'gaps': 0, 'writer_changes': 0,
                               'interleaved': False, 'unnumbered': 0}
    assert summary['drops_total'] == 0
    msgs = [m for _, _, _, m in bag_io.iter_messages(s.out, ['/current_command'])]
    assert len(msgs) == n
    assert len(msgs[0].position) == 0 and list(msgs[0].effort) == pytest.approx(
        [0.1 * j for j in range(6)])


@pytest.mark.parametrize('reliability', ['reliable', 'best_effort'])
def test_messages_lost_before_the_recorder_are_drops(tmp_path, ros_domain_id, reliability):
    # A keep-last-1 subscription that is not taken from while 50 messages arrive keeps only
    # the newest: the 49 others were published and never reached the bag.
    ctx_rec, ctx_pub = _context(ros_domain_id), _context(ros_domain_id)
    rec = RecorderNode(context=ctx_rec, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'bag')),
        Parameter('reliability', value=reliability),
        Parameter('topics', value=['leg_states']), Parameter('queue_depth', value=1)])
    node = Node('fake_graph', context=ctx_pub)
    try:
        pub = node.create_publisher(JointState, 'leg_states', QOS)
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() == 0 or rec._subs[0].get_publisher_count() == 0:
            assert time.monotonic() < deadline, 'no match'
            time.sleep(0.02)

        def take_until(received):
            deadline = time.monotonic() + 10.0
            while rec._stats['/leg_states'].received < received:
                assert time.monotonic() < deadline, rec._stats['/leg_states'].received
                rec.drain()
                time.sleep(0.01)

        for k in range(10):                     # taken one by one
            pub.publish(_leg_state(k))
            take_until(k + 1)
        for k in range(10, 60):                 # none taken meanwhile
            pub.publish(_leg_state(k))
        time.sleep(0.5)
        take_until(11)
        time.sleep(0.2)
        rec.drain()
        summary = rec.close()
    finally:
        rec.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx_rec)
        rclpy.try_shutdown(context=ctx_pub)
    leg = summary['topics']['/leg_states']
    assert leg['received'] == 11
    assert leg['sequence']['missing'] == 49 and leg['sequence']['gaps'] == 1
    assert leg['drops'] == 49 and summary['drops_total'] == 49
    assert leg['received'] + leg['drops'] == 60          # every published message accounted


def test_sequence_gaps_count_what_is_missing_between_the_first_and_last():
    g = SequenceGaps()
    for seq in [5, 6, 8, 9, 13]:                # before 5: subscribed later, not counted
        g.add(seq)
    assert g.summary() == {'missing': 4, 'gaps': 2, 'writer_changes': 0,
                           'interleaved': False, 'unnumbered': 0}
    for seq in [1, 2, 3]:                       # a restarted publisher starts again at 1
        g.add(seq)
    assert g.summary()['missing'] == 4 and g.summary()['writer_changes'] == 1
    g.add(None)
    assert g.summary()['unnumbered'] == 1


@given(st.lists(st.booleans(), min_size=1, max_size=300))
def test_sequence_gaps_received_plus_missing_is_what_was_published(kept):
    g = SequenceGaps()
    seqs = [1] + [k + 2 for k, keep in enumerate(kept) if keep]   # the first one arrives
    for seq in seqs:
        g.add(seq)
    assert g.seen + g.summary()['missing'] == seqs[-1]


def test_sequence_gaps_of_interleaved_writers_are_not_counted():
    g = SequenceGaps()
    for k in range(1, 50):                      # two publishers of /diagnostics at once
        g.add(k)
        g.add(100 + k)
    s = g.summary()
    assert s['interleaved'] and s['missing'] is None


def test_stamp_gaps_unit():
    st = [k * 1_000_000 for k in range(100) if k not in (10, 50, 51)]
    g = stamp_gaps(st)
    assert g['missing'] == 3 and g['gaps'] == 2 and g['non_increasing'] == 0
    assert stamp_gaps([0, 1])['missing'] == 0


def test_destroy_node_closes_bag(tmp_path, ros_domain_id):
    ctx = _context(ros_domain_id)
    out = tmp_path / 'b'
    node = RecorderNode(context=ctx, parameter_overrides=[
        Parameter('output', value=str(out)), Parameter('strategy', value='open_loop')])
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    assert bag_io.read_metadata(out)['storage_identifier'] == 'mcap'
    assert bag_io.session_info(out)['strategy'] == 'open_loop'


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signal_closes_bag(tmp_path, sig, ros_domain_id):
    domain = ros_domain_id
    out = tmp_path / 'sigbag'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               PYTHONPATH=os.pathsep.join([str(Path(__file__).resolve().parents[1]),
                                           os.environ.get('PYTHONPATH', '')]))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'haptic_tools.recorder_node', '--ros-args',
         '-p', f'output:={out}', '-p', 'topics:=[leg_states]', '-p', 'reliability:=reliable'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = _context(domain)
    try:
        node = Node('pub', context=ctx)
        pub = node.create_publisher(JointState, 'leg_states', QOS)
        deadline = time.monotonic() + 15.0
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.get_subscription_count() > 0, 'recorder did not come up'
        time.sleep(0.3)
        _publish_at(1000.0, 300, lambda k: pub.publish(_leg_state(k)))
        time.sleep(0.5)
        proc.send_signal(sig)
        output, _ = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, output
    meta = bag_io.read_metadata(out)
    assert meta['message_count'] == 300, output
    summary = yaml.safe_load((out / 'recording_summary.yaml').read_text())
    assert summary['drops_total'] == 0
    assert sum(1 for _ in bag_io.iter_raw(out)) == 300


def test_declared_defaults_are_the_contract():
    from haptic_common.contract import RECORDED_TOPICS
    from haptic_tools.recorder_node import RECORDER_PARAMETERS

    assert RECORDER_PARAMETERS['topics'].default == tuple(RECORDED_TOPICS)
    assert RECORDER_PARAMETERS['storage'].choices == tuple(bag_io.STORAGES)


def test_parameters_are_described_and_read_only(tmp_path, ros_domain_id):
    ctx = _context(ros_domain_id)
    node = RecorderNode(context=ctx, parameter_overrides=[
        Parameter('output', value=str(tmp_path / 'd'))])
    try:
        desc = node.describe_parameter('queue_depth')
        assert desc.read_only and desc.description
        assert (desc.integer_range[0].from_value, desc.integer_range[0].to_value) == (1, 100000)
        assert node.describe_parameter('storage').additional_constraints == 'one of: mcap, sqlite3'
        assert not node.set_parameters([Parameter('queue_depth', value=5)])[0].successful
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize(('reliability', 'use_sim_time', 'expected'), [
    ('reliable', False, 'reliable'), ('best_effort', False, 'best_effort'),
    ('reliable', True, 'reliable'), ('best_effort', True, 'best_effort'),
    # the default: complete bags in lockstep, the loop first in real time
    ('auto', True, 'reliable'), ('auto', False, 'best_effort')])
def test_reliability_parameter_sets_the_subscriptions_qos(tmp_path, ros_domain_id, reliability,
                                                          use_sim_time, expected):
    from rclpy.qos import ReliabilityPolicy
    ctx = _context(ros_domain_id)
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter('output', value=str(tmp_path / 'bag')),
            Parameter('use_sim_time', value=use_sim_time),
            Parameter('reliability', value=reliability)])
        policies = {sub.qos_profile.reliability for sub in rec._subs}
        summary = rec.close()
        rec.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert policies == {ReliabilityPolicy.RELIABLE if expected == 'reliable'
                        else ReliabilityPolicy.BEST_EFFORT}
    assert summary['reliability'] == expected


def test_reliability_default_is_auto():
    assert RECORDER_PARAMETERS['reliability'].default == 'auto'
    assert RECORDER_PARAMETERS['reliability'].choices == ('auto', 'best_effort', 'reliable')


def test_resolve_reliability_rejects_an_unknown_choice():
    with pytest.raises(ValueError, match='reliability must be one of'):
        resolve_reliability('sometimes', False)
