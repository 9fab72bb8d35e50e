"""control_node in-process with its own rclpy Context: topics, bad input, timeout, parameters."""

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from haptic_common.contract import LEG_NAMES  # noqa: E402
from haptic_common.domain import reserve_domain_id  # noqa: E402
from haptic_common.node import make_executor  # noqa: E402
from haptic_common.qos import INPUT_QOS, LOCKSTEP_STREAM_DEPTH, STREAM_DEPTH  # noqa: E402
from haptic_control.control_node import ControlNode  # noqa: E402


class Graph:
    """A control node plus a fake driver/virtual_env node on one private context."""

    def __init__(self, device, parameters=None, executor='single'):
        self._domain = reserve_domain_id()
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=self._domain.domain_id)
        overrides = [Parameter(k, value=v) for k, v in (parameters or {}).items()]
        self.node = ControlNode(context=self.ctx, parameter_overrides=overrides)
        self.peer = Node('fake_peer', context=self.ctx)
        qos = INPUT_QOS
        self.legs_pub = self.peer.create_publisher(JointState, 'leg_states', qos)
        self.servo_pub = self.peer.create_publisher(WrenchStamped, 'servo_cf', qos)
        self.commands, self.poses, self.wrenches, self.diags = [], [], [], []
        self.peer.create_subscription(JointState, 'current_command', self.commands.append, qos)
        self.peer.create_subscription(PoseStamped, 'measured_cp', self.poses.append, qos)
        self.peer.create_subscription(WrenchStamped, 'measured_cf', self.wrenches.append, qos)
        self.peer.create_subscription(DiagnosticArray, '/diagnostics', self.diags.append, 10)
        self.executor = make_executor(executor, self.ctx)
        self.executor.add_node(self.node)
        self.executor.add_node(self.peer)
        self.device = device
        self.time_ns = 1_000_000_000
        self.spin_until(lambda: self.legs_pub.get_subscription_count() > 0
                        and self.peer.count_subscribers('servo_cf') > 0, 5.0)

    def spin_until(self, condition, timeout=2.0):
        import time

        end = time.monotonic() + timeout
        while not condition() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            self.node.poll()
        return condition()

    def legs_msg(self, legs=None, currents=None, names=None):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.time_ns, 1_000_000_000)
        msg.name = list(LEG_NAMES) if names is None else names
        msg.position = list(self.device.home_legs if legs is None else legs)
        msg.velocity = [0.0] * 6
        msg.effort = [0.0] * 6 if currents is None else list(currents)
        return msg

    def cycle(self, msg=None, servo=None):
        """Publish servo_cf (optional) then one leg_states; wait for its current_command."""
        if servo is not None:
            w = WrenchStamped()
            w.header.frame_id = 'base'
            # answers the previous sample (what virtual_env does)
            w.header.stamp.sec, w.header.stamp.nanosec = divmod(self.time_ns - 1_000_000,
                                                                1_000_000_000)
            w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = servo[:3]
            w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = servo[3:]
            before = self.node._rejected_servo
            self.servo_pub.publish(w)
            self.spin_until(lambda: self.node._rejected_servo > before
                            or self.node.controller._reference_time == self.node._sample_time,
                            1.0)
        msg = self.legs_msg() if msg is None else msg
        n = len(self.commands)
        self.legs_pub.publish(msg)
        assert self.spin_until(lambda: len(self.commands) > n, 30.0), 'no current_command'
        self.time_ns += 1_000_000
        return self.commands[-1]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self._domain.release()


@pytest.fixture
def graph(device, request):
    g = Graph(device, getattr(request, 'param', None))
    yield g
    g.close()


def effort(cmd):
    return np.array(cmd.effort)


@pytest.mark.parametrize(('graph', 'depth'), [({'use_sim_time': False}, STREAM_DEPTH),
                                              ({'use_sim_time': True}, LOCKSTEP_STREAM_DEPTH)],
                         indirect=['graph'])
def test_the_streams_keep_a_deeper_history_with_sim_time(graph, depth):
    # (haptic_common.qos: a lockstep recorder's missed samples are re-sent from it)
    pubs = (graph.node._cmd_pub, graph.node._cp_pub, graph.node._cv_pub, graph.node._cf_pub)
    assert [pub.qos_profile.depth for pub in pubs] == [depth] * 4


@pytest.mark.parametrize('graph', [{'strategy': 'open_loop'}], indirect=True)
def test_answers_each_leg_state_with_its_stamp(graph):
    for _ in range(5):
        msg = graph.legs_msg()
        cmd = graph.cycle(msg)
        assert (cmd.header.stamp.sec, cmd.header.stamp.nanosec) == (
            msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert list(cmd.name) == list(LEG_NAMES)
        assert len(cmd.position) == 0 and len(cmd.velocity) == 0
    graph.spin_until(lambda: len(graph.poses) >= 5)
    pose = graph.poses[-1]
    assert pose.header.frame_id == 'base'
    np.testing.assert_allclose([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z],
                               graph.device.home_tcp_position, atol=1e-9)
    assert pose.pose.orientation.w == pytest.approx(1.0)
    np.testing.assert_array_equal(effort(graph.commands[-1]), 0.0)  # open loop, no reference


@pytest.mark.parametrize('graph', [{'strategy': 'open_loop'}], indirect=True)
def test_the_input_thread_answers_while_the_executor_serves_the_rest(graph):
    """The production spin: leg_states and servo_cf taken by the node's own input thread
    (not the executor, not poll), parameters and diagnostics still served by the executor."""
    import threading

    from haptic_control.control_node import spin

    fe = [0.0, 0.0, 4.0, 0.0, 0.0, 0.0]
    done = threading.Event()
    answered = []

    def drive():
        for _ in range(80):  # the reference's 50 ms fade-in, then held
            n = len(graph.commands)
            w = WrenchStamped()
            w.header.frame_id = 'base'
            w.header.stamp.sec, w.header.stamp.nanosec = divmod(graph.time_ns - 1_000_000,
                                                                1_000_000_000)
            w.wrench.force.z = fe[2]
            graph.servo_pub.publish(w)
            time.sleep(0.002)
            graph.legs_pub.publish(graph.legs_msg())
            deadline = time.monotonic() + 5.0
            while len(graph.commands) == n and time.monotonic() < deadline:
                time.sleep(0.001)
            answered.append(len(graph.commands) > n)
            graph.time_ns += 1_000_000
        graph.node.set_parameters([Parameter('strategy', value='gravity_compensation')])
        done.set()

    driver = threading.Thread(target=drive)
    driver.start()
    spin(graph.node, graph.executor, until=lambda: done.is_set() and len(graph.diags) > 0)
    driver.join()
    assert all(answered) and len(answered) == 80
    assert graph.node._intake.waits > 0  # taken by the thread's rcl_wait, not by poll()
    assert graph.node.controller.config.strategy == 'gravity_compensation'
    cal = graph.node.calibration
    forces = effort(graph.commands[-1]) * cal.current_gain * cal.force_constant
    assert forces.sum() == pytest.approx(4.0, rel=1e-6)  # the reference reached the cycle


@pytest.mark.parametrize('graph', [{'strategy': 'open_loop'}], indirect=True)
def test_reference_is_applied_and_fades_when_stale(graph):
    fe = [0.0, 0.0, 4.0, 0.0, 0.0, 0.0]
    for _ in range(80):
        cmd = graph.cycle(servo=fe)
    cal = graph.node.calibration  # the force a set-point makes: gain x Kt/r, per leg
    forces = effort(cmd) * cal.current_gain * cal.force_constant
    assert forces.sum() == pytest.approx(4.0, rel=1e-6)  # vertical: J rows z = 1
    # No more servo_cf: within the 20 ms timeout nothing changes, then a 50 ms fade to zero.
    history = [np.abs(effort(graph.cycle())).max() for _ in range(100)]
    assert history[10] == pytest.approx(history[0])
    assert 0.0 < history[40] < history[0]
    assert history[-1] == 0.0


@pytest.mark.parametrize('graph', [{'strategy': 'computed_torque'}], indirect=True)
def test_bad_inputs_are_rejected_counted_and_change_nothing(graph):
    """A rejected leg_states is not answered and changes no state (the driver keeps its last
    command until its watchdog); a rejected servo_cf leaves the reference as it was."""
    for _ in range(20):
        cmd = graph.cycle()
    assert np.abs(effort(cmd)).max() > 0.3  # gravity compensation: 1.83 N / 4.98 N/A a leg
    legs = list(graph.device.home_legs)
    legs[1] = math.nan
    far = list(graph.device.home_legs)
    far[0] = 1e308
    past = graph.legs_msg()
    past.header.stamp.sec -= 1  # older than the last accepted sample
    negative = graph.legs_msg()
    negative.header.stamp.sec = -5  # crashed the node once (issue 13)
    future = graph.legs_msg()
    future.header.stamp.sec = 4_000_000_000 // 2  # far after the local clock
    bad_cases = {
        'non_finite': [graph.legs_msg(legs=legs),
                       graph.legs_msg(currents=[0.0, 0.0, math.inf, 0.0, 0.0, 0.0])],
        'out_of_range': [graph.legs_msg(legs=far),
                         graph.legs_msg(currents=[0.0, 1e308, 0.0, 0.0, 0.0, 0.0])],
        'bad_layout': [graph.legs_msg(legs=list(graph.device.home_legs)[:5]),
                       graph.legs_msg(names=['a', 'b', 'c', 'd', 'e', 'f'])],
        'out_of_order': [past],
        'bad_stamp': [negative],
        'future': [future],
    }
    n_commands = len(graph.commands)
    for msgs in bad_cases.values():
        for msg in msgs:
            graph.legs_pub.publish(msg)
    graph.spin_until(lambda: graph.node._rejected_legs >= 9, 5.0)
    graph.spin_until(lambda: False, 0.1)
    assert len(graph.commands) == n_commands  # none answered
    rejected = graph.node.controller.stats.rejected
    for reason, msgs in bad_cases.items():
        assert rejected.get(f'leg_states.{reason}', 0) == len(msgs), (reason, rejected)
    assert graph.node._rejected_legs == 9
    # The next good sample is answered as if nothing had happened.
    again = graph.cycle()
    np.testing.assert_allclose(effort(again), effort(cmd), atol=1e-6)
    before = graph.node.controller.reference.copy()
    graph.cycle(servo=[math.nan, 0, 0, 0, 0, 0])
    graph.cycle(servo=[1e300, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(graph.node.controller.reference, before)
    assert rejected['servo_cf.non_finite'] == 1 and rejected['servo_cf.out_of_range'] == 1
    assert graph.node._rejected_servo == 2
    # Recovers on good input; never non-finite.
    cmd = graph.cycle()
    assert np.all(np.isfinite(effort(cmd))) and np.abs(effort(cmd)).max() > 0.1
    # A periodic report published before the rejections may still be queued: read only the
    # one published now.
    graph.spin_until(lambda: False, 0.2)
    graph.diags.clear()
    graph.node._publish_diagnostics()
    assert graph.spin_until(lambda: graph.diags, 2.0)
    values = {kv.key: kv.value for kv in graph.diags[-1].status[0].values}
    assert values['rejected_leg_states'] == '9'
    assert values['rejected_servo_cf'] == '2'
    assert 'leg_states.bad_stamp=1' in values['rejected_by_reason']
    for key in ('loop_rate_hz', 'jitter_std_ms', 'compute_median_us', 'fk_iterations_max',
                'fk_residual_max_m', 'jacobian_inverse_condition_min', 'current_limited_cycles'):
        assert key in values


def test_engagement_is_followed_and_bad_ones_are_counted(graph):
    """The driver's engagement holds the integrator unless 'engaged'; another string, or bytes
    that are no String (issue 13: dropped by the middleware before, uncounted), are counted
    with their reason and change nothing."""
    from std_msgs.msg import String

    from haptic_common.qos import LATCHED_QOS

    pub = graph.peer.create_publisher(String, 'engagement', LATCHED_QOS)
    assert graph.spin_until(lambda: pub.get_subscription_count() > 0, 5.0)
    rejected = graph.node.controller.stats.rejected
    pub.publish(String(data='engaged'))
    assert graph.spin_until(lambda: graph.node._engagement == 'engaged')
    assert not graph.node.controller.integrator_held
    # one at a time: the topic keeps the newest state only (depth 1)
    for bad, reason, n in ((String(data='ENGAGED'), 'unknown_state', 1),
                           (b'\x00\x01\x00\x00\xff\xff\xff\x7fab', 'malformed', 1),  # 2 GB
                           (b'\x00\x01', 'malformed', 2)):
        pub.publish(bad)
        assert graph.spin_until(lambda r=reason, n=n: rejected.get(f'engagement.{r}', 0) == n), \
            rejected
    assert graph.node._engagement == 'engaged' and not graph.node.controller.integrator_held
    pub.publish(String(data='fading'))
    assert graph.spin_until(lambda: graph.node.controller.integrator_held)


def test_strategy_parameter_switches_at_run_time(graph):
    assert graph.node.controller.config.strategy == 'computed_torque_pi'
    result = graph.node.set_parameters([Parameter('strategy', value='open_loop')])
    assert result[0].successful
    assert graph.node.controller.config.strategy == 'open_loop'
    bad = graph.node.set_parameters([Parameter('strategy', value='telepathy')])
    assert not bad[0].successful
    assert graph.node.controller.config.strategy == 'open_loop'
    out_of_range = graph.node.set_parameters([Parameter('kp', value=50.0)])
    assert not out_of_range[0].successful
    ok = graph.node.set_parameters([Parameter('ki', value=100.0)])
    assert ok[0].successful and graph.node.controller.config.ki == 100.0


def test_parameters_have_descriptions_and_ranges(graph):
    from haptic_control.controller import CONTROL_NODE_PARAMETERS

    # 34 on main (calibration_file among them) + cpu_affinity (issue 17) + stamp_tolerance
    # (issue 13) + 8 of issue 11 (estimator, rotational inertia, dead band, virtual damping x2,
    # contact thresholds x2 and return time) + 2 (contact friction memory, friction play)
    # + 2 of issue 13 (motion_settle_time, motion_ramp_time)
    assert len(CONTROL_NODE_PARAMETERS.parameters) == 48
    for name, spec in CONTROL_NODE_PARAMETERS.parameters.items():
        desc = graph.node.describe_parameter(name)
        assert desc.description == spec.description, name
        assert desc.read_only == spec.read_only, name
        if spec.bounds is not None:
            ranges = desc.floating_point_range or desc.integer_range
            assert (ranges[0].from_value, ranges[0].to_value) == spec.bounds, name
    strategy = graph.node.describe_parameter('strategy')
    assert strategy.additional_constraints == (
        'one of: open_loop, gravity_compensation, computed_torque, computed_torque_pi')
    estimator = graph.node.describe_parameter('estimator')
    assert estimator.additional_constraints == 'one of: force_observer, alpha_beta_gamma'
    assert graph.node.describe_parameter('device_config').read_only


def test_controller_defaults_are_the_declared_ones(graph):
    """ControllerConfig's defaults come from the node's spec: one declaration."""
    from haptic_control.controller import CONTROL_NODE_PARAMETERS, ControllerConfig

    config = ControllerConfig()
    for name, value in vars(config).items():
        assert value == CONTROL_NODE_PARAMETERS[name].default, name
        assert graph.node.get_parameter(name).value == value, name


def test_cross_parameter_rule_is_refused_and_nothing_changes(graph):
    before = graph.node.controller.config
    result = graph.node.set_parameters_atomically([
        Parameter('singularity_low', value=0.5), Parameter('singularity_high', value=0.1)])
    assert not result.successful and 'singularity_low' in result.reason
    assert graph.node.controller.config is before
    assert graph.node.get_parameter('singularity_low').value == before.singularity_low


@pytest.mark.parametrize('graph', [{'strategy': 'open_loop', 'sync_servo_cf': True,
                                    'sync_timeout': 0.2}], indirect=True)
def test_sync_servo_cf_waits_for_the_matching_reference(graph):
    fe = [0.0, 0.0, 3.0, 0.0, 0.0, 0.0]
    graph.cycle(servo=fe)  # first servo_cf seen, no measured_cp before: no wait
    graph.spin_until(lambda: graph.poses, 1.0)
    stamp = graph.poses[-1].header.stamp
    # Next leg_states is held until the servo_cf answering the last measured_cp arrives.
    n = len(graph.commands)
    graph.legs_pub.publish(graph.legs_msg())
    graph.spin_until(lambda: len(graph.commands) > n, 0.05)
    assert len(graph.commands) == n and graph.node.waiting
    w = WrenchStamped()
    w.header.stamp = stamp
    w.header.frame_id = 'base'
    w.wrench.force.z = 3.0
    graph.servo_pub.publish(w)
    assert graph.spin_until(lambda: len(graph.commands) > n, 1.0)
    assert not graph.node.waiting
    graph.time_ns += 1_000_000
    # Without an answer the wait is bounded by sync_timeout.
    n = len(graph.commands)
    graph.legs_pub.publish(graph.legs_msg())
    assert graph.spin_until(lambda: len(graph.commands) > n, 2.0)
    assert graph.node._sync_timeouts == 1


def test_follows_the_drivers_engagement(graph):
    """Issue 13: the node starts as if the driver applied nothing (a restart: the latched
    engagement state may arrive after the first leg_states), so its integrator cannot wind up
    against the zero currents before it hears the driver; then it follows the driver's state."""
    from std_msgs.msg import String

    from haptic_common.qos import LATCHED_QOS

    ctrl = graph.node.controller
    assert ctrl.engagement == 'disengaged' and ctrl.integrator_held
    for _ in range(30):
        graph.cycle()
    np.testing.assert_array_equal(ctrl.integrator, np.zeros(6))
    pub = graph.peer.create_publisher(String, 'engagement', LATCHED_QOS)
    for state, held in (('engaging', True), ('engaged', False), ('fading', True)):
        pub.publish(String(data=state))
        assert graph.spin_until(lambda s=state: ctrl.engagement == s, 5.0), state
        assert ctrl.integrator_held is held
    pub.publish(String(data='asleep'))  # not a state: counted, nothing changes
    assert graph.spin_until(
        lambda: ctrl.stats.rejected.get('engagement.unknown_state', 0) == 1, 5.0)
    assert ctrl.engagement == 'fading'


@pytest.mark.parametrize('graph', [{'qos_overrides./engagement.subscription.depth': 1000}],
                         indirect=True)
def test_the_engagement_input_takes_a_depth_override(graph):
    """A client that sends engagement states in bursts may deepen the latched input
    (DEPTH_OVERRIDES); the shared profile keeps its depth."""
    from haptic_common.qos import LATCHED_QOS

    depths = {sub.topic_name: sub.qos_profile.depth for sub, _ in graph.node._intake._subs}
    assert depths['/engagement'] == 1000
    assert LATCHED_QOS.depth == 1
    assert graph.node.has_parameter('qos_overrides./engagement.subscription.depth')


@pytest.mark.parametrize('graph', [{'strategy': 'computed_torque'}], indirect=True)
def test_a_republished_step_gets_the_same_answer_and_steps_nothing(graph):
    """Lockstep re-publishes a step whose answer it has not seen: the controller answers it
    again with the same command, without stepping (a dt of 0 was a bad period that
    restarted the estimator, so a loaded machine changed a lockstep run)."""
    for _ in range(5):
        graph.cycle()
    legs = [x + 1e-5 for x in graph.device.home_legs]
    first = effort(graph.cycle(graph.legs_msg(legs=legs)))
    graph.time_ns -= 1_000_000  # that step again
    again = graph.cycle(graph.legs_msg(legs=legs))
    np.testing.assert_array_equal(effort(again), first)
    assert graph.node._repeated_samples == 1
    assert 'bad_period' not in graph.node.controller.stats.rejected
    assert graph.node.controller.estimator.initialised
