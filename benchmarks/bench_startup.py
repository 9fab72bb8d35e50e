"""Start-up of a (re)started node (issue 13: "output flows again <= 2 s after a restart").

Measured from outside, as a user's ``ros2 run`` after a crash: the INSTALLED executable
(``ros_ws/install/<pkg>/lib/<pkg>/<exe>``) is started with the environment of a sourced shell
(so the ROS wheels' re-exec of Python is paid, ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` unset), and
the time runs from just before ``exec`` to the first output message that a subscriber in this
process receives, with the rest of the graph running in real time:

* ``driver``: ``driver_node`` (real time, sim backend) alone -> first ``leg_states``;
* ``control``: ``control_node`` with a running driver -> first ``current_command``;
* ``wall`` / ``tooth``: ``virtual_env_node`` (``scene:=wall`` / ``scene:=tooth``) with a
  running driver and controller -> first ``servo_cf``;
* ``floor``: a minimal rclpy publisher (``python -c``, the same interpreter and re-exec): what
  Python, rclpy and DDS discovery cost before any of the project's code runs;
* ``listen``: discovery alone, a minimal subscriber of the running driver's ``leg_states``
  (``ready_to_first_input_s``: its subscription made -> the first sample).

The subscriber that hears the output (the watcher, this process) is a participant of the graph
like the others, and by default uses the graph's Fast DDS profile (``--watcher-profile
shipped``; the probes inherit it). A watcher on Fast DDS's defaults announces itself every
3 s, and a node started into the graph sometimes heard of it only then: the 1.1-1.9 s
"discovery outliers" of the README's restart-time figures were that watcher's (none in 90
starts with the shipped profile, 4 in 50 without; ``--watcher-profile default``).

Each start is split with the node's own log: its "ready" line (the node built, about to spin;
ROS log stamps are wall time) and, for control and virtual_env, the stamp of the first answer
(= the stamp of the sample it answers, so: when its input started to arrive). ``exec -> ready``
is Python, imports and construction; ``ready -> heard`` is what discovery and matching still
take after that (and the first input's arrival). ``cpu_to_first_output_s`` is the CPU time
(all threads) the new process used until then: the work of its start-up, which other jobs on
the machine inflate much less than the wall time. Each started node is stopped (SIGINT) before
the next start; the load of the machine (``/proc/loadavg``) is reported, since figures of a
shared machine are not those of a quiet one.

Usage (environment of ``make bench``; ``make bench-startup`` runs the default)::

    python benchmarks/bench_startup.py [--starts 5] [--nodes driver control wall tooth]
        [--out results/bench_startup.json]
    python benchmarks/bench_startup.py profile control|wall|tooth|driver [--lines 30]
        # in-process cProfile of the import and the construction of the node, phases timed
    python -X importtime -c 'import haptic_control.control_node'   # the import tree
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time

REPO = Path(__file__).resolve().parents[1]
NS = '/haptic'

# scenario -> (package, executable, ros args, topic heard, "ready" log line pattern)
SCENARIOS = {
    'driver': ('haptic_driver', 'driver_node', (), 'leg_states', r'configured:'),
    'control': ('haptic_control', 'control_node', (), 'current_command', r'ready:'),
    'wall': ('virtual_env', 'virtual_env_node', ('-p', 'scene:=wall'), 'servo_cf',
             r"scene 'wall'"),
    'tooth': ('virtual_env', 'virtual_env_node', ('-p', 'scene:=tooth'), 'servo_cf',
              r"scene 'tooth'"),
    'floor': (None, None, (), 'startup_probe', r'probe ready'),
    'listen': (None, None, (), 'startup_probe', r'probe ready'),
}
# What each scenario needs running (started once, before its starts).
NEEDS = {'driver': (), 'control': ('driver',), 'wall': ('driver', 'control'),
         'tooth': ('driver', 'control'), 'floor': (), 'listen': ('driver',)}
FIRST_OUTPUT_TIMEOUT_S = 120.0
WATCH_SPIN_S = 0.05
"""Longest wait of the watcher's executor between checks of the started process, s."""


class NoOutputError(RuntimeError):
    """A started node sent nothing the subscriber heard within the timeout."""
LOG_STAMP = re.compile(r'\[(\d+\.\d+)\]')

# The floor: rclpy and a publisher, nothing of the project.
PROBE = """\
import rclpy
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node('startup_probe', namespace='NAMESPACE')
pub = node.create_publisher(Header, 'startup_probe', 10)
node.get_logger().info('probe ready')
while rclpy.ok():
    pub.publish(Header(frame_id='probe'))
    rclpy.spin_once(node, timeout_sec=0.001)
""".replace('NAMESPACE', NS)

# Discovery alone: a minimal subscriber of the running driver's leg_states, which publishes
# (to this process) once it has heard the first sample.
LISTEN_PROBE = """\
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
rclpy.init()
node = rclpy.create_node('startup_probe', namespace='NAMESPACE')
pub = node.create_publisher(Header, 'startup_probe', 10)
heard = []
node.create_subscription(JointState, 'leg_states', heard.append,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
                         raw=True)
node.get_logger().info('probe ready')
while rclpy.ok() and not heard:
    rclpy.spin_once(node, timeout_sec=0.001)
node.get_logger().info('probe heard')
while rclpy.ok():
    pub.publish(Header(frame_id='probe'))
    rclpy.spin_once(node, timeout_sec=0.001)
""".replace('NAMESPACE', NS)


def child_environment(domain_id: int) -> dict[str, str]:
    """A sourced shell's environment: the wheels' bootstrap re-execs Python as it would."""
    env = dict(os.environ)
    env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
    # PYTHONFAULTHANDLER: a start that hangs is sent SIGABRT, and its log then shows where
    env.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1', PYTHONFAULTHANDLER='1')
    return env


def process_cpu_seconds(pid: int) -> float:
    """CPU time (user + system, all threads) a process has used so far [s]: the work of its
    start-up, independent of what else shares the cores."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def loadavg() -> list[float]:
    return [float(x) for x in Path('/proc/loadavg').read_text().split()[:3]]


class Graph:
    """The processes of one run and a subscriber that times the first message of a topic."""

    def __init__(self, domain_id: int, logs: Path,
                 timeout: float = FIRST_OUTPUT_TIMEOUT_S) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.timeout = timeout
        self.domain_id = domain_id
        self.logs = logs
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('startup_bench', namespace=NS, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running: dict[str, object] = {}
        self._count = 0

    def start(self, scenario: str):
        from haptic_common.processes import NodeProcess, executable

        package, name, args, _topic, _ready = SCENARIOS[scenario]
        if package is None:
            command = [sys.executable, '-c', LISTEN_PROBE if scenario == 'listen' else PROBE]
        else:
            command = [str(executable(package, name)), '--ros-args', '-r', f'__ns:={NS}', *args]
        self._count += 1
        log = self.logs / f'{scenario}_{self._count}.log'
        return NodeProcess(command, domain_id=self.domain_id, log_path=log,
                           env=child_environment(self.domain_id))

    def time_first_output(self, scenario: str) -> dict[str, float]:
        """Start the scenario's node and wait for its first output; then stop it."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Header

        from haptic_common.cdr import read_stamp

        _package, _name, _args, topic, ready = SCENARIOS[scenario]
        heard: list[tuple[float, float]] = []  # (arrival, wall; stamp of the message)

        def on_message(data: bytes) -> None:
            if not heard:
                sec, nanosec = read_stamp(data)
                heard.append((time.time(), sec + 1e-9 * nanosec))

        msg_type = Header if scenario in ('floor', 'listen') else _topic_type(topic)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        sub = self.node.create_subscription(msg_type, topic, on_message, qos, raw=True)
        proc = None
        try:
            t_exec = time.time()
            proc = self.start(scenario)
            deadline = time.monotonic() + self.timeout
            # blocks until a message (or WATCH_SPIN_S) instead of polling: a watcher that
            # spins every millisecond takes ~0.1-0.2 of a core from the starting node
            while not heard and time.monotonic() < deadline and proc.running():
                self.executor.spin_once(timeout_sec=WATCH_SPIN_S)
            if not heard:
                if proc.running():  # where it hangs: faulthandler's dump of every thread
                    proc.proc.send_signal(signal.SIGABRT)
                    try:
                        proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        pass
                raise NoOutputError(f'{scenario}: no {topic} in {self.timeout:.0f} s (exit '
                                    f'{proc.returncode}):\n{proc.log[-6000:]}')
            t_heard, stamp = heard[0]
            cpu = process_cpu_seconds(proc.proc.pid)
        finally:
            if proc is not None:
                proc.stop()
            self.node.destroy_subscription(sub)
        t_ready = _log_stamp(proc.log, ready)
        result = {'exec_to_first_output_s': t_heard - t_exec, 'cpu_to_first_output_s': cpu}
        if t_ready is not None:
            result['exec_to_ready_s'] = t_ready - t_exec
            result['ready_to_first_output_s'] = t_heard - t_ready
        t_probe_heard = _log_stamp(proc.log, 'probe heard')
        if scenario == 'listen' and t_ready is not None and t_probe_heard is not None:
            result['ready_to_first_input_s'] = t_probe_heard - t_ready
        if scenario in ('control', 'wall', 'tooth'):
            # the stamp of the first answer is the stamp of the sample it answers
            result['exec_to_first_input_stamp_s'] = stamp - t_exec
        return result

    def keep_running(self, scenario: str) -> None:
        """Start a node the scenarios need and wait until it publishes."""
        if scenario in self.running:
            return
        _package, _name, _args, topic, _ready = SCENARIOS[scenario]
        proc = self.start(scenario)
        self.running[scenario] = proc
        deadline = time.monotonic() + FIRST_OUTPUT_TIMEOUT_S
        while time.monotonic() < deadline and proc.running():
            if self.node.count_publishers(f'{NS}/{topic}') > 0:
                break
            self.executor.spin_once(timeout_sec=0.05)
        else:
            raise RuntimeError(f'{scenario} did not come up:\n{proc.log[-3000:]}')
        self.executor.spin_once(timeout_sec=1.0)  # its stream flowing

    def keep_only(self, scenarios) -> None:
        """Stop the running nodes that a scenario does not need (a driver scenario times a
        driver, not one already running)."""
        for name in [n for n in self.running if n not in scenarios]:
            self.running.pop(name).stop()
        self.executor.spin_once(timeout_sec=0.5)

    def close(self) -> None:
        import rclpy

        for proc in reversed(list(self.running.values())):
            proc.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _topic_type(topic: str):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    return {'leg_states': JointState, 'current_command': JointState,
            'servo_cf': WrenchStamped}[topic]


def _log_stamp(log: str, pattern: str) -> float | None:
    for line in log.splitlines():
        if re.search(pattern, line):
            match = LOG_STAMP.search(line)
            if match:
                return float(match.group(1))
    return None


def summarise(samples: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    keys = sorted({k for s in samples for k in s})
    out = {}
    for key in keys:
        values = [s[key] for s in samples if key in s]
        out[key] = {'median': statistics.median(values), 'min': min(values),
                    'max': max(values), 'n': len(values)}
    return out


def measure(scenarios: list[str], starts: int, timeout: float = FIRST_OUTPUT_TIMEOUT_S) -> dict:
    from haptic_common.domain import reserve_domain_id

    results: dict = {'starts': starts, 'cpus': os.cpu_count(), 'loadavg_before': loadavg(),
                     'scenarios': {}}
    with reserve_domain_id() as reservation, tempfile.TemporaryDirectory() as logs:
        graph = Graph(reservation.domain_id, Path(logs), timeout)
        try:
            for scenario in scenarios:
                graph.keep_only(NEEDS[scenario])
                for need in NEEDS[scenario]:
                    graph.keep_running(need)
                samples, silent = [], []
                for n in range(starts):
                    try:
                        samples.append(graph.time_first_output(scenario))
                    except NoOutputError as exc:  # counted and reported, the run goes on
                        silent.append(str(exc))
                        print(f'{scenario} #{n + 1}: {exc}', flush=True)
                    else:
                        print(f'{scenario} #{n + 1}: ' + ', '.join(
                            f'{k} {v:.3f}' for k, v in samples[-1].items()), flush=True)
                    graph.executor.spin_once(timeout_sec=0.5)  # the graph without it
                results['scenarios'][scenario] = {'samples': samples, 'no_output': silent,
                                                  'summary': summarise(samples)}
        finally:
            graph.close()
    results['loadavg_after'] = loadavg()
    return results


def profile(scenario: str, lines: int) -> None:
    """cProfile of the import and the construction of one node, in this process (with the
    start-up settings of ``haptic_common.entry.run``)."""
    import cProfile
    import importlib
    import pstats

    module_name, class_name = {
        'control': ('haptic_control.control_node', 'ControlNode'),
        'wall': ('virtual_env.virtual_env_node', 'VirtualEnvNode'),
        'tooth': ('virtual_env.virtual_env_node', 'VirtualEnvNode'),
        'driver': ('haptic_driver.driver_node', 'DriverNode'),
    }[scenario]
    from haptic_common.startup import lean_numba_import, limit_blas_threads

    limit_blas_threads()  # as the console scripts' entry.run does
    profiler = cProfile.Profile()
    t0 = time.perf_counter()
    profiler.enable()
    with lean_numba_import():
        module = importlib.import_module(module_name)
    t1 = time.perf_counter()
    import rclpy

    args = ['--ros-args', '-p', f'scene:={scenario}'] if scenario in ('wall', 'tooth') else None
    rclpy.init(args=args)
    t2 = time.perf_counter()
    node = getattr(module, class_name)()
    t3 = time.perf_counter()
    if scenario == 'driver':
        node.start()  # configure + activate: the backend, the kernels, the loop
    t4 = time.perf_counter()
    profiler.disable()
    print(f'{scenario}: import {t1 - t0:.3f} s, rclpy.init {t2 - t1:.3f} s, '
          f'construct {t3 - t2:.3f} s, start {t4 - t3:.3f} s (under cProfile)')
    pstats.Stats(profiler).sort_stats('cumulative').print_stats(lines)
    node.destroy_node()
    rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    sub = parser.add_subparsers(dest='command')
    prof = sub.add_parser('profile', help="cProfile of one node's import and construction")
    prof.add_argument('scenario', choices=('control', 'wall', 'tooth', 'driver'))
    prof.add_argument('--lines', type=int, default=30)
    parser.add_argument('--starts', type=int, default=5)
    parser.add_argument('--nodes', nargs='+', default=['driver', 'control', 'wall', 'tooth'],
                        choices=sorted(SCENARIOS))
    parser.add_argument('--timeout', type=float, default=FIRST_OUTPUT_TIMEOUT_S,
                        help='s without output after which a start counts as silent')
    parser.add_argument('--out', type=Path, default=REPO / 'results' / 'bench_startup.json')
    parser.add_argument('--watcher-profile', choices=('shipped', 'default'), default='shipped',
                        help="Fast DDS profile of this process's watcher (and of the probes): "
                        "the graph's shipped one (announces every 0.5 s, like the nodes), "
                        "or Fast DDS's defaults (every 3 s, like a tool started without it)")
    args = parser.parse_args(argv)
    if args.watcher_profile == 'shipped':
        from haptic_common.dds_profile import use_shipped_profile

        use_shipped_profile()  # before this process's first participant; children inherit it
    if args.command == 'profile':
        profile(args.scenario, args.lines)
        return 0
    results = measure(args.nodes, args.starts, args.timeout)
    results['watcher_profile'] = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                "Fast DDS's defaults")
    print(f"load average before {results['loadavg_before']}, after {results['loadavg_after']} "
          f"({results['cpus']} CPUs)")
    for scenario, data in results['scenarios'].items():
        if data['no_output']:
            print(f"{scenario:8s} NO OUTPUT in {len(data['no_output'])} of {args.starts} starts")
        for key, s in data['summary'].items():
            print(f"{scenario:8s} {key:30s} median {s['median']:.3f} s  max {s['max']:.3f} s  "
                  f"min {s['min']:.3f} s  (n={s['n']})")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2))
    print(f'-> {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
