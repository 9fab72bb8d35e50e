"""System test (issue 13, "output flows again <= 2 s after a restart"): with the real-time graph
of the INSTALLED executables running (driver_node, control_node, virtual_env_node), a killed
control_node or virtual_env_node is started again, and its first output (``current_command``,
``servo_cf``) reaches a subscriber in time: measured from just before ``exec`` to the first
message the watcher receives that answers a sample stamped after that instant (the stamps of
a real-time driver are wall time), for the controller and for virtual_env with the wall and
with the tooth scene.

The 2 s of the issue hold on a quiet machine (README, issue 13: restart time;
``benchmarks/bench_startup.py`` measures medians and maxima); this test asserts a bound that a
regression would break but a shared, loaded 2-core machine does not (see RESTART_BOUND_S), and
prints the figures, with the CPU time the new process used until then.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import time

from geometry_msgs.msg import WrenchStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from haptic_common.cdr import read_stamp
from haptic_common.domain import reserve_domain_id
from haptic_common.node import wait_until
from haptic_common.processes import ExecutableNotFoundError, NodeProcess, executable

pytestmark = pytest.mark.system

NS = '/haptic'
RESTART_BOUND_S = 10.0
"""exec -> first output, s. A quiet machine: ~1-2 s (README); this shared 2-core machine with
other jobs (load 2-6): 2-6 s. What it catches: kernels compiled at start instead of loaded
from numba's cache (control ~5 s, virtual_env 20-45 s of CPU), a node that never answers
(discovery or input checks stuck: issue 13 saw no servo_cf in 120 s), a start-up that waits
on a timeout. Under an extreme load (load > 10) a start took up to 47 s: re-run there."""
CPU_BOUND_S = 4.0
"""CPU time (all threads) of the restarted process until its first output, s: ~1.0-1.6 s
(1.3-2.5 s before issue 13's start-up work); compiling any kernel exceeds it."""


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Graph:
    """driver (real time), control_node and virtual_env_node, plus a watcher of their output."""

    def __init__(self, domain_id: int, logs: Path) -> None:
        self.domain_id = domain_id
        self.logs = logs
        self.count = 0
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = rclpy.create_node('restart_time_watcher', namespace=NS, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.procs: dict[str, NodeProcess] = {}

    def first_answer(self, topic: str, after: float, timeout: float) -> float | None:
        """Arrival time of the first message on ``topic`` that answers a sample stamped after
        ``after`` (wall time), or None; subscribed only meanwhile (a 1 kHz stream costs this
        process CPU that the started node would miss on 2 cores)."""
        heard: list[float] = []

        def record(data: bytes) -> None:
            sec, nanosec = read_stamp(data)
            if not heard and sec + 1e-9 * nanosec > after:
                heard.append(time.time())

        kind = JointState if topic == 'current_command' else WrenchStamped
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        sub = self.node.create_subscription(kind, topic, record, qos, raw=True)
        try:
            self.spin_until(lambda: bool(heard), timeout)
        finally:
            self.node.destroy_subscription(sub)
        return heard[0] if heard else None

    def start(self, key: str, package: str, name: str, *args: str) -> NodeProcess:
        try:
            path = executable(package, name)
        except ExecutableNotFoundError as exc:
            pytest.skip(str(exc))
        self.count += 1
        proc = NodeProcess([str(path), '--ros-args', '-r', f'__ns:={NS}', *args],
                           domain_id=self.domain_id,
                           log_path=self.logs / f'{name}_{self.count}.log')
        self.procs[key] = proc
        return proc

    def spin_until(self, condition, timeout: float) -> bool:
        return wait_until(self.executor, condition, timeout, 0.02)

    def restart(self, key: str, package: str, name: str, topic: str, *args: str
                ) -> tuple[float, float]:
        """Kill ``key`` (SIGKILL: a crash), start it again; (exec -> first output [s], CPU
        time of the new process until then [s])."""
        old = self.procs[key]
        old.proc.send_signal(signal.SIGKILL)
        old.wait(timeout=10)
        self.spin_until(lambda: False, 0.5)  # the graph without it
        exec_at = time.time()
        proc = self.start(key, package, name, *args)
        arrival = self.first_answer(topic, exec_at, max(60.0, 2 * RESTART_BOUND_S))
        assert arrival is not None and proc.running(), proc.log[-3000:]
        return arrival - exec_at, _cpu_seconds(proc.proc.pid)

    def close(self) -> None:
        for proc in reversed(list(self.procs.values())):
            proc.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    with reserve_domain_id() as reservation:
        g = Graph(reservation.domain_id, tmp_path_factory.mktemp('restart_time'))
        try:
            g.start('control', 'haptic_control', 'control_node')
            g.start('env', 'virtual_env', 'virtual_env_node', '-p', 'scene:=wall')
            g.start('driver', 'haptic_driver', 'driver_node')
            assert g.first_answer('servo_cf', time.time(), 120.0) is not None, (
                g.procs['driver'].log[-2000:], g.procs['control'].log[-2000:],
                g.procs['env'].log[-2000:])
            yield g
        finally:
            g.close()


def _check(what: str, figures: tuple[float, float]) -> None:
    elapsed, cpu = figures
    print(f'{what}: exec -> first output {elapsed:.2f} s, CPU {cpu:.2f} s, '
          f'load {os.getloadavg()[0]:.1f}')
    assert elapsed <= RESTART_BOUND_S, f'{what}: {elapsed:.1f} s to the first output'
    assert cpu <= CPU_BOUND_S, f'{what}: {cpu:.2f} s of CPU to the first output'


def test_a_restarted_control_node_answers_in_time(graph):
    _check('control_node', graph.restart('control', 'haptic_control', 'control_node',
                                         'current_command'))


@pytest.mark.parametrize('scene', ['tooth', 'wall'])
def test_a_restarted_virtual_env_answers_in_time(graph, scene):
    _check(f'virtual_env_node ({scene})',
           graph.restart('env', 'virtual_env', 'virtual_env_node', 'servo_cf',
                         '-p', f'scene:={scene}'))
