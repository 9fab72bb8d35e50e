"""In-process tests of the driver node, each with its own rclpy Context and domain id.

Most tests drive the node with a small deterministic in-test backend (:class:`ToyBackend`:
each leg integrates its current), so they test the node and not the simulator; one test runs
the UDP backend against the in-process fake board, and one the simulated device when the sim
backend is installed. Real-time tests run at 200 Hz with generous timeouts so they stay robust
on a loaded 2-core machine; no test asserts tight timing.
"""

import math
import threading
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from haptic_common.domain import reserve_domain_id
from haptic_common.node import wait_until
from haptic_common.parameter_spec import InvalidParameterError
from haptic_driver.backend import DeviceBackend, LegSample
from haptic_driver.driver_config import DRIVER_NODE_PARAMETERS
from haptic_driver.driver_node import DriverNode

LEGS = [f'leg_{i + 1}' for i in range(6)]


class ToyBackend(DeviceBackend):
    """Each leg integrates its current: x += 1e-4 m/A per exchange; records every call."""

    def __init__(self, period_s):
        self.period_s = period_s
        self.k = 0
        self.x = np.full(6, 0.065)
        self.calls = []
        self.lock = threading.Lock()
        self.started = self.closed = False

    def start(self):
        self.started = True

    def close(self):
        self.closed = True

    def exchange(self, current_setpoints_a, enabled):
        sp = np.array(current_setpoints_a, dtype=float)
        with self.lock:
            self.calls.append((sp, bool(enabled)))
        current = sp if enabled else np.zeros(6)
        self.x = self.x + 1e-4 * current
        self.k += 1
        return LegSample(self.k * self.period_s, self.x, 0.1 * current, current, self.k)

    def statistics(self):
        return {'exchanges': self.k}

    def last_calls(self, n):
        with self.lock:
            return list(self.calls[-n:])


class Harness:
    """A context, the driver node, a peer node and an executor spinning both."""

    def __init__(self, overrides=None, backend=ToyBackend, autostart=True):
        self.ctx = rclpy.context.Context()
        self._domain = reserve_domain_id()
        rclpy.init(context=self.ctx, domain_id=self._domain.domain_id)
        self.backends = []

        def factory(config):
            b = backend(config.period_s)
            self.backends.append(b)
            return b

        # These tests check what is applied when: no engagement ramp unless a test sets one
        # (test_safety and test_device_loop test the ramp), and the toy backends are no
        # device, so the TCP guard (test_tcp_guard) stays out of the way.
        overrides = {'engagement_ramp_time': 0.0, 'max_tcp_force': 1000.0,
                     'max_tcp_torque': 100.0, 'max_tcp_speed': 20.0, **(overrides or {})}
        params = [Parameter(k, value=v) for k, v in overrides.items()]
        self.node = DriverNode(context=self.ctx, parameter_overrides=params,
                               backend_factory=factory if backend else None)
        self.peer = rclpy.create_node('peer', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        self.states = []
        self.diagnostics = []
        self.clock = []
        self.peer.create_subscription(JointState, 'leg_states', self.states.append, 100)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diagnostics.append,
                                      10)
        self.peer.create_subscription(Clock, '/clock', self.clock.append, 100)
        self.command_pub = self.peer.create_publisher(JointState, 'current_command', 100)
        if autostart:
            assert self.node.start()

    @property
    def backend(self):
        return self.backends[-1]

    def spin_until(self, condition, timeout: float = 10.0) -> bool:
        return wait_until(self.executor, condition, timeout, 0.01)

    def spin_for(self, seconds):
        self.spin_until(lambda: False, timeout=seconds)

    def command(self, efforts, stamp, names=LEGS):
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(names)
        msg.effort = [float(e) for e in efforts]
        self.command_pub.publish(msg)

    def diag_values(self):
        status = self.diagnostics[-1].status[0]
        return {kv.key: kv.value for kv in status.values}

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self._domain.release()


@pytest.fixture
def harness_factory():
    made = []

    def make(*args, **kwargs):
        h = Harness(*args, **kwargs)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


REALTIME = {'rate_hz': 200.0, 'command_timeout': 0.05, 'fade_time': 0.05,
            'diagnostics_period': 0.2, 'realtime_priority': 0}


def test_parameters_declared_with_descriptions_and_ranges(harness_factory):
    h = harness_factory(autostart=False)
    names = list(DRIVER_NODE_PARAMETERS)
    descriptors = h.node.describe_parameters(names)
    by_name = dict(zip(names, descriptors, strict=True))
    for name, d in by_name.items():
        assert d.description, name
    rate = by_name['rate_hz'].floating_point_range[0]
    assert (rate.from_value, rate.to_value) == (1.0, 10000.0)
    assert by_name['seed'].integer_range[0].to_value == 2**31 - 1
    assert by_name['backend'].additional_constraints == 'one of: sim, udp'
    assert h.node.param('max_current') == pytest.approx(8.0)  # device.yaml amplifier
    assert h.node.param('command_timeout') == pytest.approx(0.010)
    assert h.node.param('autostart') is True
    assert h.node.lifecycle_state == 'unconfigured'
    # Out of range is refused.
    result = h.node.set_parameters([Parameter('rate_hz', value=0.0)])[0]
    assert not result.successful


def test_leg_states_published_and_inactive_sends_zeros(harness_factory):
    h = harness_factory(REALTIME, autostart=False)
    assert h.node.trigger_configure().name == 'SUCCESS'
    assert h.node.lifecycle_state == 'inactive'
    assert h.spin_until(lambda: len(h.states) >= 5)
    msg = h.states[-1]
    assert list(msg.name) == LEGS
    assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 6
    assert msg.position[0] == pytest.approx(0.065)
    assert msg.header.stamp.sec > 1_000_000_000  # realtime: the system clock
    # Inactive: commands ignored, zeros with enabled=False.
    stamp = msg.header.stamp
    h.command([1.0] * 6, stamp)
    h.spin_for(0.1)
    assert all(not en and not sp.any() for sp, en in h.backend.last_calls(10))
    # Parameters are locked while configured.
    assert not h.node.set_parameters([Parameter('rate_hz', value=100.0)])[0].successful
    assert h.node.trigger_activate().name == 'SUCCESS'
    assert h.node.lifecycle_state == 'active'
    h.spin_for(0.05)
    assert all(en for _, en in h.backend.last_calls(3))
    assert h.node.trigger_deactivate().name == 'SUCCESS'
    h.spin_for(0.05)
    assert not any(en for _, en in h.backend.last_calls(3))
    assert h.node.trigger_cleanup().name == 'SUCCESS'
    assert h.backend.closed


def _answer_every_state(h, efforts):
    """Peer answers every leg_states with ``efforts`` (stamp = the state's stamp)."""
    def answer(msg):
        h.command(efforts, msg.header.stamp)
    h.peer.create_subscription(JointState, 'leg_states', answer, 100)


def test_commands_applied_clamped_and_watchdog_fades(harness_factory):
    h = harness_factory(REALTIME)
    _answer_every_state(h, [1.0, -2.0, 3.0, 0.0, 20.0, -20.0])
    expected = np.array([1.0, -2.0, 3.0, 0.0, 8.0, -8.0])
    assert h.spin_until(lambda: any(
        en and np.allclose(sp, expected) for sp, en in h.backend.last_calls(5)))
    assert h.spin_until(lambda: h.diagnostics and int(
        h.diag_values().get('commands_clamped', 0)) > 0)
    # Measured currents follow (the toy backend reports the applied current).
    assert h.spin_until(lambda: np.allclose(h.states[-1].effort, expected))
    # Stop commanding: the peer's answering subscription is removed.
    for sub in list(h.peer.subscriptions):
        if sub.topic_name.endswith('leg_states') and sub.callback.__name__ == 'answer':
            h.peer.destroy_subscription(sub)
    assert h.spin_until(lambda: not np.any(h.states[-1].effort), timeout=5.0)
    calls = [sp for sp, _ in h.backend.last_calls(200)]
    # The fade passes through intermediate values (a ramp, not a jump) at 200 Hz/50 ms.
    leg5 = [sp[4] for sp in calls]
    assert any(0.5 < v < 7.5 for v in leg5)
    assert h.spin_until(lambda: int(h.diag_values()['watchdog_trips']) >= 1)
    assert h.diag_values()['watchdog_state'] == 'zero'
    assert h.diagnostics[-1].status[0].level == DiagnosticStatus.WARN  # no commands


def test_bad_commands_rejected_counted_never_applied(harness_factory):
    h = harness_factory(REALTIME)
    assert h.spin_until(lambda: len(h.states) >= 3)
    base = h.states[-1].header.stamp
    future = type(base)(sec=base.sec + 5, nanosec=base.nanosec)
    stale = type(base)(sec=base.sec - 5, nanosec=base.nanosec)
    h.command([math.nan] + [1.0] * 5, base)
    h.command([math.inf] * 6, base)
    h.command([1.0] * 5, base)
    h.command([1.0] * 6, base, names=['a', 'b', 'c', 'd', 'e', 'f'])
    h.command([1.0] * 6, future)
    h.command([1.0] * 6, stale)
    assert h.spin_until(lambda: h.diagnostics and int(
        h.diag_values()['commands_rejected']) == 6)
    values = h.diag_values()
    assert values['commands_rejected.non_finite'] == '2'
    assert values['commands_rejected.wrong_length'] == '1'
    assert values['commands_rejected.bad_names'] == '1'
    assert values['commands_rejected.future'] == '1'
    assert values['commands_rejected.stale'] == '1'
    assert values['commands_accepted'] == '0'
    assert all(not sp.any() for sp, _ in h.backend.calls)
    for key in ('rate_hz', 'period_jitter_std_s', 'watchdog_trips', 'current_clamps',
                'backend.exchanges'):
        assert key in values


def test_lockstep_advances_only_on_answer_and_exits(harness_factory):
    h = harness_factory({'mode': 'lockstep', 'max_steps': 50, 'lockstep_republish_period': 0.05,
                         'diagnostics_period': 0.2})
    # Nobody answers: the first step is re-published, the device does not advance.
    assert h.spin_until(lambda: len(h.states) >= 3)
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec) for m in h.states}
    assert stamps == {(0, 1_000_000)}  # step 1 at t = 1 ms of sim time
    assert len(h.backend.calls) == 1  # the initial sample only
    assert h.clock and h.clock[-1].clock.nanosec == 1_000_000
    _answer_every_state(h, [0.5] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=20.0)
    unique = sorted({(m.header.stamp.sec, m.header.stamp.nanosec) for m in h.states})
    assert unique == [(0, k * 1_000_000) for k in range(1, 51)]
    # Every advance applied the answer to the step before.
    applied = h.backend.calls[1:-1]
    assert len(applied) == 49
    assert all(en and np.allclose(sp, 0.5) for sp, en in applied)
    final_sp, final_enabled = h.backend.calls[-1]  # on exit: motors off
    assert not final_enabled and not final_sp.any()
    # Measured currents visible in the states: effort = applied current.
    last = max(h.states, key=lambda m: m.header.stamp.nanosec)
    assert np.allclose(last.effort, 0.5)
    assert h.node.diagnostics_values()['watchdog_trips'] == 0


def test_lockstep_duration_limit(harness_factory):
    h = harness_factory({'mode': 'lockstep', 'duration': 0.025})
    _answer_every_state(h, [0.0] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=20.0)
    last = max((m.header.stamp.sec, m.header.stamp.nanosec) for m in h.states)
    assert last == (0, 25_000_000)  # 25 steps of 1 ms
    assert h.clock[-1].clock.nanosec == 25_000_000


def test_lockstep_rejected_answer_advances_without_applying(harness_factory):
    h = harness_factory({'mode': 'lockstep', 'max_steps': 30, 'command_timeout': 0.005,
                         'fade_time': 0.002})
    _answer_every_state(h, [math.nan] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=20.0)
    assert all(not sp.any() for sp, _ in h.backend.calls)
    values = h.node.diagnostics_values()
    assert values['commands_rejected.non_finite'] >= 29


def test_bad_choice_refused_at_start(ros_context):
    with pytest.raises(InvalidParameterError, match="unknown backend 'nonsense'"):
        DriverNode(context=ros_context, parameter_overrides=[
            Parameter('backend', value='nonsense')])


def test_missing_files_fail_configure(harness_factory, tmp_path):
    h2 = harness_factory({'device_config': str(tmp_path / 'missing.yaml')}, autostart=False)
    assert not h2.node.start()
    h3 = harness_factory({'sim_config': str(tmp_path / 'missing.yaml')}, backend=None,
                         autostart=False)
    assert not h3.node.start()


def test_udp_backend_against_fake_board(harness_factory):
    from haptic_driver.fake_board import FakeBoard, FakeBoardConfig

    board = FakeBoard(FakeBoardConfig(port=0))
    board.start()
    try:
        port = board.address[1] if hasattr(board, 'address') else board.port
        h = harness_factory(dict(REALTIME, backend='udp', **{
            'udp.board_port': port, 'udp.local_port': 0, 'udp.timeout': 0.5}), backend=None)
        assert h.spin_until(lambda: len(h.states) >= 20)
        assert list(h.states[-1].name) == LEGS
        assert h.spin_until(lambda: h.diagnostics and 'backend.packets_received' in
                            h.diag_values())
    finally:
        board.stop()


def test_sim_backend_ground_truth(harness_factory):
    pytest.importorskip('haptic_driver.sim_backend')
    from geometry_msgs.msg import PoseStamped, WrenchStamped

    h = harness_factory({'mode': 'lockstep', 'max_steps': 20}, backend=None, autostart=False)
    poses, wrenches = [], []
    h.peer.create_subscription(PoseStamped, 'sim/true_pose', poses.append, 100)
    h.peer.create_subscription(WrenchStamped, 'sim/interaction_wrench', wrenches.append, 100)
    assert h.node.start()
    _answer_every_state(h, [0.0] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=30.0)
    assert h.spin_until(lambda: poses and wrenches)
    assert poses[-1].header.frame_id == 'base'
    assert 0.05 < poses[-1].pose.position.z < 0.4
    q = poses[-1].pose.orientation
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0, rel_tol=1e-6)
    assert 0.0 < h.states[-1].position[0] < 0.13


def test_sim_hand_follows_sim_hand_target(harness_factory):
    """sim/hand_target moves the simulated hand (FollowedTarget); bad ones are counted by
    topic and reason."""
    pytest.importorskip('haptic_driver.sim_backend')
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64

    h = harness_factory({'mode': 'lockstep', 'max_steps': 700, 'diagnostics_period': 0.1},
                        backend=None, autostart=False)
    poses = []
    h.peer.create_subscription(PoseStamped, 'sim/true_pose', poses.append, 1000)
    target_pub = h.peer.create_publisher(PoseStamped, 'sim/hand_target', 10)
    assert h.node.start()
    assert h.spin_until(lambda: target_pub.get_subscription_count() > 0)
    home = h.node._loop.backend.followed_target.home_position
    target = PoseStamped()
    target.header.frame_id = 'base'
    target.pose.position.x, target.pose.position.y = home[0] + 0.004, home[1]
    target.pose.position.z = home[2]
    target.pose.orientation.w = 1.0
    target_pub.publish(target)
    bad = PoseStamped()
    bad.header.frame_id = 'world'
    bad.pose.orientation.w = 1.0
    target_pub.publish(bad)
    # bytes that are no PoseStamped (were dropped by the middleware, uncounted: issue 13),
    # a quaternion whose norm overflows, a grip of NaN
    target_pub.publish(b'\x00\x01\x00\x00\xff\xff\xff\x7f')
    huge = PoseStamped()
    huge.pose.orientation.x, huge.pose.orientation.w = 1e200, 1.0
    target_pub.publish(huge)
    grip_pub = h.peer.create_publisher(Float64, 'sim/hand_grip', 10)
    assert h.spin_until(lambda: grip_pub.get_subscription_count() > 0)
    grip_pub.publish(Float64(data=math.nan))
    assert h.spin_until(lambda: h.node._loop.backend.followed_target.accepted == 1)
    _answer_every_state(h, [0.0] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=60.0)
    assert h.spin_until(lambda: len(poses) >= 600)
    # unpowered, the hand carries the device: it sags in z but follows the target in x
    assert poses[-1].pose.position.x - home[0] == pytest.approx(0.004, abs=5e-4)
    assert abs(poses[0].pose.position.x - home[0]) < 1e-4
    assert h.spin_until(lambda: h.diagnostics and h.diag_values().get(
        'hand_targets_rejected') == '4')
    assert h.diag_values()['hand_targets_accepted'] == '1'
    assert h.diag_values()['hand_targets_rejected_by_reason'] == (
        'sim/hand_grip.non_finite=1,sim/hand_target.bad_quaternion=1,'
        'sim/hand_target.malformed=1,sim/hand_target.wrong_frame=1')



def test_a_flood_of_bad_hand_targets_is_counted_and_warned_once_a_second(harness_factory):
    """Every bad message is counted; the warnings are throttled before rclpy's logger is
    called (its own throttle inspects the caller on every call: ~0.8 ms, on the driver's
    SCHED_FIFO executor thread)."""
    pytest.importorskip('haptic_driver.sim_backend')
    from geometry_msgs.msg import PoseStamped

    from haptic_driver.hand_input import WARNING_PERIOD_S

    h = harness_factory({'mode': 'lockstep', 'max_steps': 100000}, backend=None,
                        autostart=False)
    target_pub = h.peer.create_publisher(PoseStamped, 'sim/hand_target', 500)
    assert h.node.start()
    assert h.spin_until(lambda: target_pub.get_subscription_count() > 0)
    hand = h.node._hand_input
    t0 = time.monotonic()
    for k in range(200):  # paced: the input keeps the newest 10 (its default depth)
        target_pub.publish(b'\x00\x01\x00\x00\xff\xff\xff\x7f' if k % 2 else b'\x00')
        assert h.spin_until(lambda k=k: hand.rejections.total == k + 1, timeout=10.0), \
            hand.rejections.summary()
    elapsed_s = time.monotonic() - t0
    assert hand.rejections.summary() == 'sim/hand_target.malformed=200'
    emitted = 200 - hand._warn.held_back
    assert 1 <= emitted <= 1 + elapsed_s / WARNING_PERIOD_S, (emitted, elapsed_s)

class PlantToyBackend(ToyBackend):
    """A ToyBackend that 'simulates' the coming period (like the simulator): the real-time
    driver waits for the answer and passes it as a mid-period update."""

    advances_plant = True

    def __init__(self, period_s):
        super().__init__(period_s)
        self.updates = []

    def exchange_with_update(self, current_setpoints_a, enabled, update_setpoints_a=None,
                             update_after_s=0.0):
        with self.lock:
            self.updates.append((None if update_setpoints_a is None
                                 else np.array(update_setpoints_a), update_after_s))
        return self.exchange(current_setpoints_a, enabled)


def test_realtime_simulated_period_takes_the_answer_on_arrival(harness_factory):
    # 200 Hz: the period is 5 ms; wait up to 4 ms for each answer (a loaded machine).
    h = harness_factory({**REALTIME, 'answer_wait': 0.004}, backend=PlantToyBackend)
    _answer_every_state(h, [0.5, 0.0, 0.0, 0.0, 0.0, -0.5])
    assert h.spin_until(lambda: sum(u is not None for u, _ in h.backend.updates) >= 20)
    with h.backend.lock:
        updates = list(h.backend.updates)
        calls = list(h.backend.calls)
    answered = [(u, after) for u, after in updates if u is not None]
    for u, after in answered:
        np.testing.assert_array_equal(u, [0.5, 0.0, 0.0, 0.0, 0.0, -0.5])
        assert 0.0 <= after <= 0.004 + 0.002  # arrival time into the period, before cut-off
    # once commands flow, the set-points held at a period's start are the previous answer's
    held_after_answers = [sp for (sp, en), (u, _) in zip(calls[-len(updates):], updates,
                                                         strict=True) if u is not None]
    assert any(np.allclose(sp, [0.5, 0, 0, 0, 0, -0.5]) for sp in held_after_answers[1:])
    assert h.spin_until(lambda: h.diagnostics and 'late_answers' in h.diag_values())


def test_realtime_simulated_period_without_answer_runs_after_the_wait(harness_factory):
    h = harness_factory({**REALTIME, 'answer_wait': 0.001}, backend=PlantToyBackend)
    assert h.spin_until(lambda: h.diagnostics and int(h.diag_values()['late_answers']) >= 5)
    assert h.backend.updates == []  # nobody answers: every period ran without an update
    assert len(h.backend.calls) >= 5


def test_malformed_and_reordered_commands_over_the_wire(harness_factory):
    h = harness_factory(REALTIME)
    raw_pub = h.peer.create_publisher(JointState, 'current_command', 10)
    # the first states arrive in a burst after discovery: wait for the stream to be current
    assert h.spin_until(lambda: len(h.states) >= 20)
    raw_pub.publish(b'\x00\x01\x00\x00garbage')  # not a JointState
    # legs named in another order: read the slow way and re-ordered
    stamp = h.states[-1].header.stamp
    sent_at = len(h.backend.last_calls(10**9))
    h.command([6.0, 5.0, 4.0, 3.0, 2.0, 1.0], stamp, names=list(reversed(LEGS)))
    assert h.spin_until(lambda: h.diagnostics and int(
        h.diag_values().get('commands_rejected.malformed', 0)) == 1)
    # applied re-ordered for command_timeout, then faded by the watchdog: look at every
    # exchange since it was sent, not only the latest ones (diagnostics come every 0.2 s)
    assert h.spin_until(lambda: any(
        np.allclose(sp, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
        for sp, _ in h.backend.last_calls(10**9)[sent_at:])
    )


def test_commands_without_a_valid_stamp_are_rejected_as_bad_stamp(harness_factory):
    """Issue 13: a stamp with nanosec >= 1e9 was read as a later time (accepted when that fell
    within the clock skew), a negative sec was called stale: neither is a time at all."""
    h = harness_factory(REALTIME)
    assert h.spin_until(lambda: len(h.states) >= 20)
    sample = h.states[-1].header.stamp
    h.command([1.0] * 6, TimeMsg(sec=sample.sec, nanosec=1_000_000_000))
    h.command([1.0] * 6, TimeMsg(sec=sample.sec - 1, nanosec=4_294_967_295))
    h.command([1.0] * 6, TimeMsg(sec=-1, nanosec=sample.nanosec))
    assert h.spin_until(lambda: h.diagnostics and int(
        h.diag_values().get('commands_rejected.bad_stamp', 0)) == 3), h.diag_values()
    values = h.diag_values()
    assert int(values['commands_accepted']) == 0
    assert all(not en or not np.any(sp) for sp, en in h.backend.last_calls(10**9))


def test_max_current_above_the_motor_rating_is_refused(harness_factory):
    """The device file's rating is a hard ceiling (issue 13: 50 A was accepted with a
    warning): configure fails with one line naming both values."""
    h = harness_factory({'max_current': 50.0}, autostart=False)
    assert not h.node.start()
    assert h.node.lifecycle_state != 'active'


def test_the_hand_inputs_take_a_depth_override(harness_factory):
    """sim/hand_target and sim/hand_grip may be deepened for a client that sends bursts
    (DEPTH_OVERRIDES); the shared profile keeps its depth."""
    pytest.importorskip('haptic_driver.sim_backend')
    from haptic_common.qos import INPUT_QOS

    h = harness_factory({'mode': 'lockstep', 'max_steps': 10,
                         'qos_overrides./sim/hand_grip.subscription.depth': 500},
                        backend=None, autostart=False)
    assert h.node.start()
    depths = {sub.topic_name: sub.qos_profile.depth for sub in h.node._hand_input._subs}
    assert depths == {'/sim/hand_target': INPUT_QOS.depth, '/sim/hand_grip': 500}
    assert INPUT_QOS.depth == 10


def test_on_stop_the_last_samples_are_delivered_once_the_device_is_safe(harness_factory,
                                                                         monkeypatch):
    # reliable subscribers (a lockstep recorder) get what was published before the publishers
    # go, but only after the loop stopped and the backend closed: waiting on a slow
    # subscriber never keeps the motors running
    import haptic_driver.driver_node as driver_node

    h = harness_factory({'mode': 'lockstep', 'max_steps': 5, 'diagnostics_period': 0.2})
    _answer_every_state(h, [0.0] * 6)
    assert h.spin_until(h.node.finished.is_set, timeout=20.0)
    seen = []

    def deliver(publishers, timeout_s, logger=None):
        seen.append((sorted(p.topic_name for p in publishers), timeout_s, h.backend.closed))
        return []

    monkeypatch.setattr(driver_node, 'deliver_published', deliver)
    h.node.destroy_node()
    ((topics, timeout_s, closed),) = seen
    assert '/leg_states' in topics and timeout_s == driver_node.DELIVER_ON_STOP_S
    assert closed
