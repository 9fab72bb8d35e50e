"""System tests of the INSTALLED driver executable, started as a separate process.

Needs the workspace built (``make setup``) and the environment of ``make test`` (venv + the
workspace overlay + AMENT_PREFIX_PATH). Each test uses its own ROS_DOMAIN_ID. Timing
asserts are deliberately loose (a loaded 2-core machine): the real rate is measured by
benchmarks/bench_driver_rate.py, not here.
"""

from __future__ import annotations

import math
from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from haptic_common.node import wait_until

pytestmark = pytest.mark.system

REPO = Path(__file__).resolve().parents[1]
LEGS = [f'leg_{i + 1}' for i in range(6)]
NS = '/haptic'


@pytest.fixture
def driver(start_node):
    """Starts the installed driver_node with these ROS arguments."""
    return lambda *ros_args: start_node('haptic_driver', 'driver_node', *ros_args)


class Peer:
    """In-test ROS node: records the driver's topics and optionally answers leg_states."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('system_test_peer', namespace=NS, context=self.ctx)
        # EventsExecutor (spin_once): about half the CPU of SingleThreadedExecutor per message,
        # which matters for a Python peer answering 1 kHz on a loaded machine.
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.states: list[JointState] = []
        self.received_at: list[float] = []
        self.diagnostics: list[DiagnosticArray] = []
        self.cycles: list[tuple[float, int]] = []  # (driver stamp, driver cycle counter)
        self.clock: list[Clock] = []
        self.answer = None  # callable(JointState) -> list of 6 efforts, or None
        self.pub = self.node.create_publisher(JointState, 'current_command', 100)
        # Depth 2: like a controller, answer the newest sample rather than work off a backlog
        # (a backlog's answers would be stale and rejected when this process lags).
        self.node.create_subscription(JointState, 'leg_states', self._on_state, 2)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.node.create_subscription(Clock, '/clock', self.clock.append, 100)

    def _on_state(self, msg: JointState) -> None:
        self.states.append(msg)
        self.received_at.append(time.monotonic())
        if self.answer is not None:
            efforts = self.answer(msg)
            if efforts is not None:
                self.send(efforts, msg.header.stamp)

    def _on_diagnostics(self, array: DiagnosticArray) -> None:
        self.diagnostics.append(array)
        values = self.diag()
        if 'cycles' in values:
            t = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
            self.cycles.append((t, int(values['cycles'])))

    def send(self, efforts, stamp, names=LEGS) -> None:
        cmd = JointState()
        cmd.header.stamp = stamp
        cmd.name = list(names)
        cmd.effort = [float(e) for e in efforts]
        self.pub.publish(cmd)

    def spin_until(self, condition, timeout: float) -> bool:
        return wait_until(self.executor, condition, timeout, 0.01)

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def diag(self) -> dict[str, str]:
        for array in reversed(self.diagnostics):
            for status in array.status:
                if status.name.startswith(f'{NS}/driver_node'):
                    return {kv.key: kv.value for kv in status.values}
        return {}

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def peer(ros_domain_id):
    p = Peer(ros_domain_id)
    yield p
    p.close()


def test_realtime_rate_units_commands_and_watchdog(driver, peer):
    # A generous watchdog (50 ms) so that this in-test Python commander, which may lag on a
    # loaded machine, still commands most of the time; the mechanism is the same.
    driver = driver('-p', 'diagnostics_period:=0.5', '-p', 'engagement_ramp_time:=0.1',
                    '-p', 'command_timeout:=0.05', '-p', 'fade_time:=0.02')
    try:
        peer.answer = lambda msg: [0.5, -0.5, 0.5, -0.5, 0.5, -0.5]
        assert peer.spin_until(lambda: len(peer.states) > 200, timeout=30), driver.log
        # Published rate: the driver's cycle counter over its own diagnostics stamps (this
        # Python peer may drop samples on a loaded machine, so its count is not the rate).
        start = len(peer.states)
        n_diag = len(peer.cycles)
        assert peer.spin_until(lambda: len(peer.cycles) >= n_diag + 3, timeout=10)
        (t_a, c_a), (t_b, c_b) = peer.cycles[n_diag], peer.cycles[-1]
        rate = (c_b - c_a) / (t_b - t_a)
        assert rate > 500, f'{rate:.0f} Hz'
        window = peer.states[start:]
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in window]
        assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
        # Names and units: positions in the stroke [m], currents follow the command [A].
        last = window[-1]
        assert list(last.name) == LEGS
        assert all(0.0 < p < 0.13 for p in last.position)
        assert all(abs(v) < 1.0 for v in last.velocity)
        # Measured currents follow the command (amplifier static gain 0.94) whenever this peer
        # kept up; episodes where it lagged beyond the watchdog show zeros, so look for
        # samples that match rather than at the mean.
        expected = [0.94 * (0.5 if i % 2 == 0 else -0.5) for i in range(6)]
        matching = [m for m in window
                    if all(abs(e - x) < 0.1 for e, x in zip(m.effort, expected, strict=True))]
        assert len(matching) > 10, [list(m.effort) for m in window[-5:]]
        # Ground truth (sim default backend) is published too.
        assert peer.spin_until(lambda: bool(peer.diag()), timeout=5)
        values = peer.diag()
        assert float(values['rate_hz']) > 500
        assert int(values['commands_accepted']) > 100

        # Bad commands: rejected and counted, visible in /diagnostics.
        stamp = peer.states[-1].header.stamp
        stale = type(stamp)(sec=stamp.sec - 10, nanosec=stamp.nanosec)
        before = {k: int(values.get(f'commands_rejected.{k}', 0))
                  for k in ('non_finite', 'wrong_length', 'stale')}
        peer.answer = None
        peer.send([math.nan] * 6, stamp)
        peer.send([1.0] * 4, stamp)
        peer.send([1.0] * 6, stale)

        def rejected():
            v = peer.diag()
            return all(int(v.get(f'commands_rejected.{k}', 0)) >= before[k] + 1
                       for k in before)

        assert peer.spin_until(rejected, timeout=10), peer.diag()
        # Watchdog: no more commands -> measured currents reach zero (noise aside).
        peer.spin_for(0.3)
        recent = peer.states[-50:]
        assert max(abs(e) for m in recent for e in m.effort) < 0.05
        assert peer.spin_until(lambda: int(peer.diag().get('watchdog_trips', 0)) >= 1, 5)
        assert peer.diag()['watchdog_state'] == 'zero'
    finally:
        code = driver.stop()
    assert code == 0, driver.log


def _record_lockstep(driver, peer, steps):
    script = REPO / 'ros_ws/src/haptic_bringup/config/user_session.yaml'
    driver = driver('--params-file', str(REPO / 'config/driver_params.yaml'),
                    '-p', 'mode:=lockstep', '-p', f'max_steps:={steps}',
                    '-p', f'user_script:={script}', '-p', 'seed:=7')

    def answer(msg):
        k = round((msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec) / 1e6)
        return [0.8 * math.sin(0.05 * k + i) for i in range(6)]

    peer.answer = answer
    try:
        assert peer.spin_until(lambda: not driver.running(), timeout=60), driver.log
    finally:
        code = driver.stop()
    assert code == 0, driver.log
    by_stamp = {}
    for m in peer.states:
        key = (m.header.stamp.sec, m.header.stamp.nanosec)
        record = (tuple(m.name), tuple(m.position), tuple(m.velocity), tuple(m.effort))
        # A re-published step carries the same content.
        assert by_stamp.setdefault(key, record) == record
    peer.states.clear()
    return by_stamp


def test_lockstep_is_deterministic(driver, peer):
    steps = 300
    first = _record_lockstep(driver, peer, steps)
    assert sorted(first) == [(0, k * 1_000_000) for k in range(1, steps + 1)]
    assert peer.clock and peer.clock[-1].clock.nanosec == steps * 1_000_000
    second = _record_lockstep(driver, peer, steps)
    assert first == second  # bit for bit: floats compared exactly
    # The device actually moved under the commands (not a trivially constant record).
    positions = [first[k][1] for k in sorted(first)]
    assert positions[0] != positions[-1]


@pytest.mark.parametrize(
    ('args', 'needle'),
    [
        (('-p', 'backend:=warp_drive'), "unknown backend 'warp_drive'"),
        (('-p', 'device_config:=/nonexistent/device.yaml'), '/nonexistent/device.yaml'),
        (('-p', 'rate_hz:=0.0'), 'rate_hz'),
        (('-p', 'cpu_affinity:=0,4096'), 'cpu_affinity'),
        (('-p', 'cpu_affinity:=core one'), 'not a CPU number'),
    ],
)
def test_bad_start_exits_non_zero_naming_the_problem(driver, args, needle):
    driver = driver(*args)
    try:
        code = driver.wait(timeout=60)
    finally:
        driver.stop()
    assert code != 0
    assert needle in driver.log
