"""The whole graph in real time (issue 17): what a user runs, measured from outside.

Starts the installed executables as separate processes, each on its own: ``recorder_node``
(every topic of the contract into an MCAP bag), ``virtual_env_node`` (``tooth`` scene),
``control_node``, optionally a normally scheduled observer (``python bench_graph.py observe``:
an ``rclpy.spin`` subscriber of ``current_command``, what a user's script or ``ros2 topic hz``
is) and last ``driver_node`` (real time, sim backend) whose simulated hand follows a generated
script that presses the burr into the tooth and lifts it again, so the graph is in contact
part of the time. After ``--warmup`` seconds it measures ``--seconds`` (default 60) and reports:

* samples answered by the controller and rendered by virtual_env, from the nodes' own
  counters over the window (the driver's accepted commands per cycle; virtual_env's renders
  per second over the driver's cycles per second), and the same from the recorder's bag (the
  ``leg_states`` stamps that have a ``current_command`` / ``servo_cf`` with the same stamp),
  which agrees when the recorder lost nothing and otherwise counts its losses as unanswered
  samples (a re-send storm: 43 % "answered" in the bag while the driver accepted every
  command);
* the recorder's drops per topic (its ``recording_summary.yaml``: messages a publisher wrote
  that the bag lacks, from the publication sequence numbers), and apart from them the gaps in
  ``leg_states``' stamps (device cycles the driver ran late or skipped: not drops);
* the driver's command latency (its ``/diagnostics``, windows of ``--diagnostics-period``:
  median of the window medians, worst window p99), late answers, watchdog trips, pacer
  lateness;
* the observer's ``current_command`` messages per second (mean and worst 10 s window);
* CPU per process and per thread from ``/proc/<pid>/task/*/schedstat`` over the window, per
  device cycle against the cycle's budget (cores x period), and the rest of the machine's load
  (``/proc/stat``), since absolute figures on a shared machine are not comparable.

Each line of issue 17's acceptance is printed with PASS/FAIL; the JSON goes to ``--out``.

Usage (environment of ``make bench``; ``make bench-graph`` runs the default)::

    python benchmarks/bench_graph.py [--seconds 60] [--observer] [--rate 2000]
        [--layout default] [--param driver busy_wait:=0.0] [--out results/bench_graph]

``--param NODE NAME:=VALUE`` (NODE: driver, control, virtual_env, recorder) passes a ROS
parameter to one node; ``--layout`` names a preset of such parameters (``LAYOUTS``), so
alternatives can be compared back to back with the same command.
"""

from __future__ import annotations

import argparse
from array import array
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

REPO = Path(__file__).resolve().parents[1]

# Issue 17's acceptance (name -> (description, check on the results)).
ANSWERED_MIN = 0.995
RENDERED_MIN = 0.99
LATENCY_MEDIAN_MAX_S = 0.5e-3
LATENCY_P99_MAX_S = 1.0e-3
OBSERVER_RATE_MIN_HZ = 990.0
OBSERVER_WINDOW_S = 10.0

# Presets of node parameters (node -> [name:=value]); '--param' adds to or overrides them.
LAYOUTS: dict[str, dict[str, list[str]]] = {
    # whatever the nodes declare as their defaults
    'default': {},
    # the driver busy-waits the last 0.2 ms before each deadline (the default before issue 17)
    'spin200': {'driver': ['busy_wait:=0.0002']},
    # a short sleep to 20 us before the deadline, then a brief spin
    'spin20': {'driver': ['busy_wait:=0.00002']},
    # the real-time round trip (driver, control) on the last CPU, the rest anywhere
    'pinned': {'driver': ['cpu_affinity:=last'], 'control': ['cpu_affinity:=last']},
    # every process on every CPU
    'unpinned': {'driver': ["cpu_affinity:=''"], 'control': ["cpu_affinity:=''"]},
}

NODES = ('driver', 'control', 'virtual_env', 'recorder')


# --------------------------------------------------------------------------------- the script
HOME_Z_M = 0.20881468525362276  # home TCP height (the tooth scene puts the cusps 3 mm below)


def tooth_script(duration_s: float, cycle_s: float = 4.0) -> dict:
    """A hand motion that presses the burr into the molar's fossa and lifts it, every
    ``cycle_s``: about half of each cycle in contact, with some sliding across the crown."""
    waypoints = [{'time': 1.0, 'position': [0.0, 0.0, 0.0], 'grip': 1.0,
                  'active_force': [0.0, 0.0, 0.0]}]
    t = 1.0
    k = 0
    while t < duration_s:
        dx = 0.0008 * (1 if k % 2 else -1)
        waypoints += [
            {'time': t + 0.8, 'position': [0.0, 0.0, -0.0040],
             'active_force': [0.0, 0.0, -1.5]},
            {'time': t + 1.6, 'position': [dx, 0.0005, -0.0042],
             'active_force': [0.0, 0.0, -2.5]},
            {'time': t + 2.4, 'position': [-dx, -0.0005, -0.0042]},
            {'time': t + 3.2, 'position': [0.0, 0.0, 0.0], 'active_force': [0.0, 0.0, 0.0]},
        ]
        t += cycle_s
        k += 1
    return {'intended_motion': {'reference': 'home', 'waypoints': waypoints}}


# ------------------------------------------------------------------------------ /proc reading
def thread_cpu_ns(pid: int) -> dict[str, int]:
    """On-CPU time [ns] of every thread of ``pid`` ('<tid>:<name>' -> ns; schedstat)."""
    out = {}
    task_dir = Path(f'/proc/{pid}/task')
    try:
        tids = os.listdir(task_dir)
    except FileNotFoundError:
        return out
    for tid in tids:
        try:
            run_ns = int((task_dir / tid / 'schedstat').read_text().split()[0])
            name = (task_dir / tid / 'comm').read_text().strip()
        except (FileNotFoundError, ProcessLookupError, ValueError, IndexError):
            continue
        out[f'{tid}:{name}'] = run_ns
    return out


def machine_busy() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs (``/proc/stat``)."""
    fields = [int(v) for v in Path('/proc/stat').read_text().split('\n')[0].split()[1:]]
    idle = fields[3] + fields[4]
    total = sum(fields[:8])
    return total - idle, total


def cpu_delta(before: dict[str, int], after: dict[str, int]) -> dict[str, float]:
    """Seconds on CPU per thread over the window (threads born in it count from 0)."""
    return {k: (v - before.get(k, 0)) * 1e-9 for k, v in after.items()}


def group_threads(per_thread: dict[str, float]) -> dict[str, float]:
    """Per-thread seconds summed by thread name (the DDS threads share a few names)."""
    out: dict[str, float] = {}
    for key, seconds in per_thread.items():
        name = key.split(':', 1)[1]
        out[name] = out.get(name, 0.0) + seconds
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


# ------------------------------------------------------------------------------- the observer
def observe(argv: list[str]) -> int:
    """A normally scheduled user of the graph: rclpy.spin with one JointState subscription of
    ``current_command`` (depth 10, the QoS a user's script gives), arrival times to a file."""
    parser = argparse.ArgumentParser(prog='bench_graph.py observe')
    parser.add_argument('--out', type=Path, required=True)
    parser.add_argument('--topic', default='current_command')
    args, ros_args = parser.parse_known_args(argv)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from sensor_msgs.msg import JointState

    rclpy.init(args=ros_args)
    node = rclpy.create_node('graph_observer')
    arrivals = array('d')

    def on_message(msg: JointState) -> None:
        arrivals.append(time.time())

    node.create_subscription(JointState, args.topic, on_message, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        args.out.write_bytes(arrivals.tobytes())
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def observer_rates(arrivals: list[float], t0: float, t1: float) -> dict:
    """Messages per second in [t0, t1): the mean and the worst ``OBSERVER_WINDOW_S`` window
    (stepping 1 s)."""
    import numpy as np

    a = np.asarray(arrivals)
    a = a[(a >= t0) & (a < t1)]
    span = t1 - t0
    worst = math.inf
    start = t0
    while start + OBSERVER_WINDOW_S <= t1 + 1e-9:
        n = np.count_nonzero((a >= start) & (a < start + OBSERVER_WINDOW_S))
        worst = min(worst, n / OBSERVER_WINDOW_S)
        start += 1.0
    return {'messages': int(a.size), 'mean_hz': a.size / span if span > 0 else math.nan,
            f'worst_{OBSERVER_WINDOW_S:g}s_window_hz': worst if math.isfinite(worst) else None}


# ----------------------------------------------------------------------------- the bag figures
def bag_figures(bag: Path, t0_ns: int, t1_ns: int) -> dict:
    """From the recorder's bag: which samples of [t0, t1) were answered and rendered, and how
    much of the window the tool was in contact."""
    from haptic_common.cdr import parse_wrench_stamped
    from haptic_tools import bag_io

    stamps: dict[str, set[int]] = {}
    contact = 0
    wrenches = 0
    for topic, _type, _t, raw in bag_io.iter_raw(bag):
        name = topic.rsplit('/', 1)[-1]
        if name not in ('leg_states', 'current_command', 'servo_cf', 'measured_cp'):
            continue
        stamp = bag_io.header_stamp_ns(raw)
        if not t0_ns <= stamp < t1_ns:
            continue
        stamps.setdefault(name, set()).add(stamp)
        if name == 'servo_cf':
            wrenches += 1
            force = parse_wrench_stamped(bytes(raw))[3][:3]
            if math.hypot(*force) > 0.01:
                contact += 1
    samples = stamps.get('leg_states', set())
    n = len(samples)

    def share(topic: str) -> float:
        return len(samples & stamps.get(topic, set())) / n if n else math.nan

    return {
        'samples': n,
        'answered_by_controller': share('current_command'),
        'measured_cp_published': share('measured_cp'),
        'rendered_by_virtual_env': share('servo_cf'),
        'in_contact_share': contact / wrenches if wrenches else math.nan,
    }


# ------------------------------------------------------------------------- the diagnostics
class Diagnostics:
    """The graph's /diagnostics in the benchmark process (1 Hz: no load on the graph)."""

    def __init__(self, domain_id: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('bench_graph', context=self.context)
        self.windows: dict[str, list[tuple[float, dict[str, str]]]] = {}
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on, 50)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)

    def _on(self, array) -> None:
        t = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
        for status in array.status:
            self.windows.setdefault(status.name, []).append(
                (t, {kv.key: kv.value for kv in status.values}))

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=min(0.1, max(0.0, end - time.monotonic())))

    def of(self, prefix: str) -> list[tuple[float, dict[str, str]]]:
        for name, windows in self.windows.items():
            if prefix in name:
                return windows
        return []

    def subscribers(self, topic: str) -> int:
        return self.node.count_subscribers(topic)

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def _f(values: dict[str, str], key: str) -> float:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return math.nan


def bounded_share(part: float, whole: float) -> float:
    """``part / whole`` at most 1 (counters of two reports can differ by a cycle), NaN
    unless both are finite and ``whole`` > 0."""
    if not (math.isfinite(part) and math.isfinite(whole) and whole > 0):
        return math.nan
    return min(1.0, part / whole)


def driver_figures(windows, t0: float, t1: float) -> dict:
    """The driver's counters over [t0, t1] and its latency windows inside it."""
    import numpy as np

    inside = [(t, v) for t, v in windows if t0 <= t <= t1 + 0.5]
    before = [(t, v) for t, v in windows if t < t0]
    if not inside:
        return {'error': 'no driver diagnostics in the window'}
    t_first, first = before[-1] if before else inside[0]
    t_last, last = inside[-1]
    span = t_last - t_first  # the counters' own time base (a lost report widens it)

    def delta(key: str) -> float:
        return _f(last, key) - _f(first, key)

    medians = np.array([_f(v, 'command_latency_median_s') for _, v in inside])
    p99s = np.array([_f(v, 'command_latency_p99_s') for _, v in inside])
    late_wakeups = [_f(v, 'period_p99_abs_jitter_s') for _, v in inside]
    # each window's count of answers above 1 ms: the run's own p99 (<= 1 ms iff <= 1 %)
    answers = np.nansum([_f(v, 'command_latency_samples') for _, v in inside])
    over = np.nansum([_f(v, 'command_latency_over_1ms') for _, v in inside])
    out = {
        'counter_span_s': span,
        'cycles_per_s': delta('cycles') / span if span > 0 else math.nan,
        'cycles': delta('cycles'),
        'late_answers': delta('late_answers'),
        'watchdog_trips': delta('watchdog_trips'),
        'commands_accepted': delta('commands_accepted'),
        'commands_rejected': delta('commands_rejected'),
        'answered_share': bounded_share(delta('commands_accepted'), delta('cycles')),
        'pacer_late_cycles': delta('pacer.late_cycles'),
        'pacer_skipped_cycles': delta('pacer.skipped_cycles'),
        'latency_median_s': float(np.nanmedian(medians)),
        'latency_p99_worst_window_s': float(np.nanmax(p99s)),
        'latency_p99_median_window_s': float(np.nanmedian(p99s)),
        'latency_max_s': float(np.nanmax([_f(v, 'command_latency_max_s') for _, v in inside])),
        'answers_over_1ms_share': float(over / answers) if answers > 0 else math.nan,
        'period_p99_abs_jitter_worst_window_s': float(np.nanmax(late_wakeups)),
        'windows': len(inside),
    }
    # the loop's own time split (cumulative seconds, see haptic_driver.device_loop)
    for key in sorted(last):
        if key.startswith('loop_time.'):
            out[key] = delta(key)
    return out


def control_figures(windows, t0: float, t1: float) -> dict:
    import numpy as np

    inside = [v for t, v in windows if t0 <= t <= t1 + 0.5]
    if not inside:
        return {'error': 'no control diagnostics in the window'}

    def med(key: str) -> float:
        return float(np.nanmedian([_f(v, key) for v in inside]))

    return {'loop_rate_hz': med('loop_rate_hz'), 'compute_median_us': med('compute_median_us'),
            'compute_p99_us': med('compute_p99_us'),
            'command_latency_median_ms': med('command_latency_median_ms'),
            'command_latency_p99_ms': med('command_latency_p99_ms')}


def virtual_env_figures(windows, t0: float, t1: float) -> dict:
    import numpy as np

    timed = [(t, v) for t, v in windows if t0 <= t <= t1 + 0.5]
    inside = [v for _, v in timed]
    if not inside:
        return {'error': 'no virtual_env diagnostics in the window'}
    before = [(t, v) for t, v in windows if t < t0]
    (t_first, first), (t_last, last) = (before[-1] if before else timed[0]), timed[-1]
    span = t_last - t_first  # arrival times of the reports (the renders are counted in them)
    renders = _f(last, 'cycles') - _f(first, 'cycles')
    return {'renders_per_s': renders / span if span > 0 else math.nan,
            'cycles_per_window_median': float(np.nanmedian(
                [_f(v, 'cycles_in_window') for v in inside])),
            'query_time_mean_us_median': float(np.nanmedian(
                [_f(v, 'query_time_mean_us') for v in inside])),
            'penetration_depth_max_m': float(np.nanmax(
                [_f(v, 'penetration_depth_max_in_window_m') for v in inside]))}


# ------------------------------------------------------------------------------ the run
def _executable(package: str, name: str) -> Path:
    from haptic_common.processes import executable

    return executable(package, name)


def _params(layout: str, extra: list[list[str]]) -> dict[str, list[str]]:
    params = {node: list(LAYOUTS[layout].get(node, [])) for node in NODES}
    for node, assignment in extra:
        if node not in params:
            raise SystemExit(f'--param: unknown node {node!r} (one of {", ".join(NODES)})')
        name = assignment.split(':=', 1)[0]
        params[node] = [p for p in params[node] if p.split(':=', 1)[0] != name]
        params[node].append(assignment)
    return params


def _ros_params(assignments: list[str]) -> list[str]:
    return [arg for a in assignments for arg in ('-p', a)]


def run(args: argparse.Namespace) -> dict:
    import yaml

    from haptic_common.domain import reserve_domain_id
    from haptic_common.processes import NodeProcess

    out: Path = args.out.resolve()
    logs = out / 'logs'
    bag = out / 'bag'
    if bag.exists():
        import shutil

        shutil.rmtree(bag)
    logs.mkdir(parents=True, exist_ok=True)
    params = _params(args.layout, args.param or [])
    run_s = args.warmup + args.seconds + 1.0
    script = out / 'tooth_contact_script.yaml'
    script.write_text(yaml.safe_dump(tooth_script(run_s + 5.0), sort_keys=False))
    if args.sim_timestep is not None:
        from haptic_common.paths import package_file

        sim = yaml.safe_load(package_file('haptic_driver', 'config', 'driver.yaml').read_text())
        sim['sim']['timestep_s'] = args.sim_timestep
        sim_config = out / 'driver_sim.yaml'
        sim_config.write_text(yaml.safe_dump(sim, sort_keys=False))
        params['driver'].append(f'sim_config:={sim_config}')
    arrivals_file = out / 'observer_arrivals.bin'
    if arrivals_file.exists():
        arrivals_file.unlink()

    reservation = reserve_domain_id()
    domain = reservation.domain_id
    procs: dict[str, NodeProcess] = {}

    def start(name: str, command: list[str]) -> NodeProcess:
        procs[name] = NodeProcess(command, domain_id=domain, log_path=logs / f'{name}.log',
                                  new_session=True)
        return procs[name]

    diagnostics = Diagnostics(domain)
    result: dict = {'layout': args.layout, 'parameters': params, 'rate_hz': args.rate,
                    'sim_timestep_s': args.sim_timestep,
                    'seconds': args.seconds, 'observer': args.observer,
                    'with_recorder': not args.no_recorder, 'domain_id': domain}
    try:
        if not args.no_recorder:
            start('recorder', [str(_executable('haptic_tools', 'recorder_node')), '--ros-args',
                               '-p', f'output:={bag}', *_ros_params(params['recorder'])])
        start('virtual_env', [str(_executable('virtual_env', 'virtual_env_node')), '--ros-args',
                              '-p', f'scene:={args.scene}',
                              *_ros_params(params['virtual_env'])])
        start('control', [str(_executable('haptic_control', 'control_node')), '--ros-args',
                          '-p', 'diagnostics_period:=1.0', *_ros_params(params['control'])])
        if args.observer:
            start('observer', [sys.executable, str(Path(__file__).resolve()), 'observe',
                               '--out', str(arrivals_file)])
        recorders = 0 if args.no_recorder else 1
        wanted = {'leg_states': 1 + recorders, 'measured_cp': 1 + recorders,
                  'servo_cf': 1 + recorders,
                  'current_command': recorders + (1 if args.observer else 0)}
        deadline = time.monotonic() + 60.0
        while any(diagnostics.subscribers(t) < n for t, n in wanted.items()):
            for name, proc in procs.items():
                if proc.returncode is not None:
                    raise RuntimeError(f'{name} exited ({proc.returncode}): {proc.log[-2000:]}')
            if time.monotonic() > deadline:
                raise RuntimeError('graph not discovered in 60 s')
            diagnostics.spin_for(0.2)
        driver = start('driver', [
            str(_executable('haptic_driver', 'driver_node')), '--ros-args',
            '-p', f'rate_hz:={args.rate}', '-p', f'user_script:={script}',
            '-p', f'duration:={run_s}', '-p', f'diagnostics_period:={args.diagnostics_period}',
            *_ros_params(params['driver'])])
        # the driver's first sample starts the clock of the window
        started = time.time()
        diagnostics.spin_for(args.warmup)
        t0 = time.time()
        cpu0 = {name: thread_cpu_ns(p.proc.pid) for name, p in procs.items()}
        busy0 = machine_busy()
        diagnostics.spin_for(args.seconds)
        t1 = time.time()
        cpu1 = {name: thread_cpu_ns(p.proc.pid) for name, p in procs.items()}
        busy1 = machine_busy()
        while driver.running() and time.time() < t1 + 10.0:
            diagnostics.spin_for(0.2)
        diagnostics.spin_for(1.5)  # the recorder catches up, the last diagnostics arrive
        result['driver_exit'] = driver.returncode
    finally:
        codes = {}
        for name in ('observer', 'driver', 'control', 'virtual_env', 'recorder'):
            if name in procs:
                codes[name] = procs[name].stop()
        diagnostics.close()
        reservation.release()
    result['exit_codes'] = codes
    result['window_wall_s'] = t1 - t0
    result['warmup_s'] = t0 - started

    driver = driver_figures(diagnostics.of('driver_node'), t0, t1)
    result['driver'] = driver
    result['control'] = control_figures(diagnostics.of('control_node'), t0, t1)
    result['virtual_env'] = virtual_env_figures(diagnostics.of('virtual_env'), t0, t1)
    if not args.no_recorder:
        summary = yaml.safe_load((bag / 'recording_summary.yaml').read_text())
        result['recorder'] = {
            'drops_total': summary['drops_total'],
            'max_queue_backlog': summary['max_queue_backlog'],
            # drops: what a publisher wrote and the bag lacks (publication sequence gaps,
            # DDS message_lost, not written); stamp gaps are the driver's late cycles
            'topics': {name: {'received': t['received'], 'drops': t['drops'],
                              'dds_message_lost': t['dds_message_lost'],
                              'sequence_missing': t.get('sequence', {}).get('missing'),
                              'stamp_gaps': t.get('stamp_gaps', {}).get('gaps'),
                              'stamp_gap_samples': t.get('stamp_gaps', {}).get('missing')}
                       for name, t in summary['topics'].items()}}
        result['bag'] = bag_figures(bag, int(t0 * 1e9), int(t1 * 1e9))
    if args.observer:
        arrivals = array('d')
        arrivals.frombytes(arrivals_file.read_bytes())
        result['observer_rates'] = observer_rates(list(arrivals), t0, t1)

    # CPU: per process, per thread name, per device cycle (the driver's cycle rate over the
    # window: its counters may span a little more or less than the window)
    cycles = (driver.get('cycles_per_s') or math.nan) * (t1 - t0)
    period_s = 1.0 / args.rate
    ncpu = os.cpu_count() or 1
    cpu = {}
    for name in cpu1:
        per_thread = cpu_delta(cpu0.get(name, {}), cpu1[name])
        total = sum(per_thread.values())
        cpu[name] = {'cpu_s': total, 'cores': total / result['window_wall_s'],
                     'us_per_cycle': 1e6 * total / cycles,
                     'threads': {k: round(v, 3) for k, v in
                                 list(group_threads(per_thread).items())[:6]}}
    graph_cores = sum(c['cores'] for c in cpu.values())
    busy = (busy1[0] - busy0[0]) / max(1, busy1[1] - busy0[1]) * ncpu
    result['cpu'] = {
        'processes': cpu,
        'graph_cores': graph_cores,
        'graph_us_per_cycle': sum(c['us_per_cycle'] for c in cpu.values()),
        'budget_us_per_cycle': 1e6 * ncpu * period_s,
        'machine_busy_cores': busy,
        'other_load_cores': max(0.0, busy - graph_cores),
        'cpus': ncpu,
    }
    result['acceptance'] = acceptance(result)
    return result


def acceptance(r: dict) -> list[dict]:
    """Issue 17's acceptance lines, each with the measured value and PASS/FAIL."""
    lines = []

    def line(what: str, value, ok: bool | None, shown: str) -> None:
        lines.append({'what': what, 'value': value, 'shown': shown,
                      'result': 'n/a' if ok is None else ('PASS' if ok else 'FAIL')})

    bag = r.get('bag', {})
    d = r['driver']
    # the nodes' own counts; the bag's (which also counts the recorder's losses) beside them
    answered = d.get('answered_share', math.nan)
    rendered = bounded_share(r.get('virtual_env', {}).get('renders_per_s', math.nan),
                             d.get('cycles_per_s', math.nan))
    bag_answered = bag.get('answered_by_controller', math.nan)
    bag_rendered = bag.get('rendered_by_virtual_env', math.nan)
    line(f'samples answered by the controller >= {100 * ANSWERED_MIN:g} %', answered,
         answered >= ANSWERED_MIN if math.isfinite(answered) else None,
         f'{100 * answered:.2f} % (bag {100 * bag_answered:.2f} %)')
    line(f'samples rendered by virtual_env >= {100 * RENDERED_MIN:g} %', rendered,
         rendered >= RENDERED_MIN if math.isfinite(rendered) else None,
         f'{100 * rendered:.2f} % (bag {100 * bag_rendered:.2f} %)')
    if 'recorder' in r:
        drops = {k: v['drops'] for k, v in r['recorder']['topics'].items()}
        worst = max(drops.values()) if drops else 0
        line('recorder drops on every topic == 0', drops, worst == 0,
             f'{sum(drops.values())} in total, worst topic {worst}')
    else:
        line('recorder drops on every topic == 0', None, None, 'no recorder')
    median = d.get('latency_median_s', math.nan)
    p99 = d.get('latency_p99_worst_window_s', math.nan)
    line(f'driver latency median <= {1e3 * LATENCY_MEDIAN_MAX_S:g} ms', median,
         median <= LATENCY_MEDIAN_MAX_S, f'{1e3 * median:.3f} ms')
    line(f'driver latency p99 <= {1e3 * LATENCY_P99_MAX_S:g} ms (worst window)', p99,
         p99 <= LATENCY_P99_MAX_S, f'{1e3 * p99:.3f} ms')
    if r.get('observer'):
        rates = r['observer_rates']
        worst = rates[f'worst_{OBSERVER_WINDOW_S:g}s_window_hz']
        line(f'observer current_command >= {OBSERVER_RATE_MIN_HZ:g} msg/s over '
             f'{OBSERVER_WINDOW_S:g} s (worst window)', worst,
             worst is not None and worst >= OBSERVER_RATE_MIN_HZ,
             f'{worst:.1f} msg/s (mean {rates["mean_hz"]:.1f})' if worst else 'no window')
    else:
        line(f'observer current_command >= {OBSERVER_RATE_MIN_HZ:g} msg/s', None, None,
             'no observer (--observer)')
    if 'recorder' in r:
        leg = r['recorder']['topics'].get('/leg_states', {})
        line('leg_states stamp gaps: late or skipped device cycles (information)',
             leg.get('stamp_gaps'), None,
             f'{leg.get("stamp_gaps")} gaps, {leg.get("stamp_gap_samples")} periods')
    share = d.get('answers_over_1ms_share', math.nan)
    line('answers above 1 ms over the window (information; p99 of the run <= 1 ms iff <= 1 %)',
         share, None, f'{100 * share:.2f} %')
    line('late answers (information)', d.get('late_answers'), None,
         f'{d.get("late_answers", math.nan):.0f} of {d.get("cycles", math.nan):.0f} cycles')
    line('watchdog trips (information)', d.get('watchdog_trips'), None,
         f'{d.get("watchdog_trips", math.nan):.0f}')
    return lines


def print_table(r: dict) -> None:
    print(f'\nbench_graph: layout {r["layout"]}, {r["rate_hz"]:g} Hz, '
          f'{r["window_wall_s"]:.1f} s window, recorder {r["with_recorder"]}, '
          f'observer {r["observer"]}')
    print(f'parameters: { {k: v for k, v in r["parameters"].items() if v} }')
    print('\n| acceptance (issue 17) | measured | result |\n|---|---|---|')
    for a in r['acceptance']:
        print(f'| {a["what"]} | {a["shown"]} | {a["result"]} |')
    c = r['cpu']
    print(f'\nCPU over the window ({c["cpus"]} cores, budget {c["budget_us_per_cycle"]:.0f} us '
          f'per cycle; the rest of the machine used {c["other_load_cores"]:.2f} cores):')
    print('| process | cores | us per cycle | main threads (s) |\n|---|---:|---:|---|')
    for name, p in c['processes'].items():
        threads = ', '.join(f'{k} {v:.2f}' for k, v in list(p['threads'].items())[:4])
        print(f'| {name} | {p["cores"]:.3f} | {p["us_per_cycle"]:.0f} | {threads} |')
    print(f'| graph | {c["graph_cores"]:.3f} | {c["graph_us_per_cycle"]:.0f} | |')
    d = r['driver']
    print(f'driver: {d.get("cycles_per_s", math.nan):.1f} cycles/s over '
          f'{d.get("counter_span_s", math.nan):.1f} s of its counters')
    split = {k.split('.', 1)[1]: 1e6 * v / d['cycles'] for k, v in d.items()
             if k.startswith('loop_time.') and d.get('cycles')}
    if split:
        print('driver loop thread per cycle [us]: '
              + ', '.join(f'{k} {v:.0f}' for k, v in split.items()))
    if 'bag' in r:
        print(f'in contact {100 * r["bag"]["in_contact_share"]:.0f} % of the window; '
              f'control {r["control"]}')


def _stop_on_sigterm(signum, frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == 'observe':
        return observe(argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0, help='measured window [s]')
    parser.add_argument('--warmup', type=float, default=5.0, help='ignored start [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='device rate [Hz]')
    parser.add_argument('--scene', default='tooth')
    parser.add_argument('--observer', action='store_true',
                        help='add a normally scheduled current_command subscriber')
    parser.add_argument('--no-recorder', action='store_true')
    parser.add_argument('--layout', choices=sorted(LAYOUTS), default='default')
    parser.add_argument('--param', nargs=2, action='append', metavar=('NODE', 'NAME:=VALUE'),
                        help='a ROS parameter for one node (repeatable)')
    parser.add_argument('--sim-timestep', type=float, default=None,
                        help="the simulated plant's MuJoCo step [s] (default: driver.yaml's)")
    parser.add_argument('--diagnostics-period', type=float, default=5.0,
                        help="the driver's latency window [s] (<= 16 s at 1 kHz)")
    parser.add_argument('--out', type=Path, default=REPO / 'results' / 'bench_graph')
    parser.add_argument('--tag', default='', help='name of the JSON file (default: layout)')
    args = parser.parse_args(argv)
    # SIGTERM (timeout, a CI job cancelled) must stop the graph too: the nodes run in sessions
    # of their own and would otherwise outlive the benchmark, SCHED_FIFO ones included.
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    result = run(args)
    name = args.tag or args.layout
    path = args.out / f'bench_graph_{name}.json'
    path.write_text(json.dumps(result, indent=2, default=str))
    print_table(result)
    print(f'\nJSON: {path}')
    return 0 if all(a['result'] != 'FAIL' for a in result['acceptance']) else 1


if __name__ == '__main__':
    try:
        sys.exit(main())
    except subprocess.SubprocessError as exc:
        print(f'bench_graph: {exc}', file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        sys.exit(130)
