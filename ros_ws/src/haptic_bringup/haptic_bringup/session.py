"""The paper's experiment (section 5) end to end: one recorded run per control strategy.

    python -m haptic_bringup.session [--out results] [--strategies open_loop ...]

For each strategy the real graph is started as separate processes, the installed executables
of ``virtual_env_node``, ``control_node``, ``recorder_node`` and last ``driver_node`` (sim
backend, lockstep mode by default so that a loaded machine changes nothing but the wall time).
The simulated user follows ``config/user_session.yaml``: free-space moves in all six DoF at 1,
0.5 and 0.3 s per move, then pushing into the 50 N/mm wall. Each bag gets a sidecar
``session.yaml`` (strategy, scene, script) for the report. The driver ends the run after the
script's duration; the others are then stopped with SIGINT, the recorder closes its bag, and
finally the report (``haptic_tools.report``) turns the bags into ``results/metrics.json``,
``results/report.md`` and the figures.

``ros2 launch haptic_bringup haptic.launch.py`` brings up the same graph for users with a full
ROS 2 install; this runner needs only rclpy, which is why ``make demo`` uses it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
import shutil
import signal
import sys
import time

from haptic_common.domain import reserve_domain_id
from haptic_common.processes import ExecutableNotFoundError, NodeProcess
from haptic_common.processes import executable as _installed

# open_loop: the paper's baseline; gravity_compensation: open loop plus G(X) only (what every
# commercial device does), which isolates the gravity step; then the paper's two strategies.
STRATEGIES = ('open_loop', 'gravity_compensation', 'computed_torque', 'computed_torque_pi')
# Lockstep cannot fall behind, only slow down (to ~80 device steps a second on a 2-core machine
# loaded by other jobs): a run fails when its device time stops advancing, not when it is slow.
STALL_TIMEOUT_S = 60.0
SESSION_ENGAGEMENT_RAMP_S = 0.2
"""s: engagement ramp of the experiment's driver (its scripts start moving at 0.3 s)."""
# Lockstep: each step's messages must all get through (a best-effort sample lost on a loaded
# machine would stall the step until the driver re-publishes it), so the session makes the
# nodes' stream subscriptions reliable (QoSOverridingOptions, haptic_common.qos).
RELIABLE_INPUTS = {
    'virtual_env': ('/measured_cp', '/measured_cv'),
    'control': ('/leg_states', '/servo_cf'),
    'driver': ('/current_command',),
}


# Lockstep: virtual_env answers every pose, late if it must (the default keeps the newest 10,
# right in real time, where an old pose is not worth rendering); a 2-core machine loaded by
# other jobs starved it for longer than 10 steps and it skipped ~7 % of the steps' servo_cf.
LOCKSTEP_INPUT_DEPTH = {'virtual_env': 1000}
LOCKSTEP_RECORDER_DEPTH = 5000


def _stream_input_args(node: str, lockstep: bool = False) -> list[str]:
    """The QoS overrides of ``node``'s stream subscriptions: reliable, and in lockstep the
    node's LOCKSTEP_INPUT_DEPTH if it has one."""
    settings = ['reliability:=reliable']
    if lockstep and node in LOCKSTEP_INPUT_DEPTH:
        settings.append(f'depth:={LOCKSTEP_INPUT_DEPTH[node]}')
    return [arg for topic in RELIABLE_INPUTS[node] for setting in settings
            for arg in ('-p', f'qos_overrides.{topic}.subscription.{setting}')]
DISCOVERY_TIMEOUT_S = 30.0
# The graph shows a subscriber before every writer has matched it: the recorder's servo_cf
# reader once matched virtual_env's writer 0.7 s (684 steps) after the count was reached.
DISCOVERY_SETTLE_S = 1.5


class SessionError(RuntimeError):
    """A node of the graph failed to start, crashed, or a run did not finish in time."""


@dataclass(frozen=True)
class SessionConfig:
    """What to run; paths are resolved before the run starts."""

    strategies: tuple[str, ...]
    user_script: Path
    scene: str
    out: Path
    mode: str  # 'lockstep' or 'realtime'
    duration_s: float
    run_timeout_s: float
    domain_id: int | None  # None: reserve a free one for the session
    report: bool = True


def executable(package: str, name: str) -> Path:
    """The installed executable ``lib/<package>/<name>`` (SessionError when missing)."""
    try:
        return _installed(package, name)
    except ExecutableNotFoundError as exc:
        raise SessionError(str(exc)) from exc


def shipped_config(name: str) -> Path:
    """``config/<name>`` shipped by haptic_bringup (the session's default script)."""
    from haptic_common.paths import package_file

    return package_file('haptic_bringup', 'config', name)


def script_duration(path: Path) -> float:
    """Length [s] of the intended-motion script: the time of its last waypoint."""
    from haptic_common import yaml_text

    data = yaml_text.safe_load(path.read_text())
    waypoints = data['intended_motion']['waypoints']
    return float(waypoints[-1]['time'])


class _Graph:
    """The processes of one run, started in order and stopped in reverse."""

    def __init__(self, domain_id: int, log_dir: Path) -> None:
        self._domain_id = domain_id
        self._log_dir = log_dir
        self._procs: list[tuple[str, NodeProcess]] = []

    def start(self, name: str, command: list[str]) -> NodeProcess:
        proc = NodeProcess(command, domain_id=self._domain_id,
                           log_path=self._log_dir / f'{name}.log', new_session=True)
        self._procs.append((name, proc))
        return proc

    def check_alive(self, *, exit_ok: bool = True) -> None:
        """Raise SessionError if a node has failed; with ``exit_ok=False`` also if one has
        ended at all (a graph that runs until Ctrl-C has no node that may finish)."""
        for name, proc in self._procs:
            code = proc.returncode
            if code is not None and not (exit_ok and code == 0):
                raise SessionError(
                    f'{name} exited with code {proc.returncode}; see {self._log_dir / name}.log'
                )

    def stop(self) -> dict[str, int]:
        return {name: proc.stop() for name, proc in reversed(self._procs)}


class _Monitor:
    """A tiny rclpy node of the runner: waits for discovery and reports sim-time progress."""

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.qos import qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock

        self._context = rclpy.context.Context()
        rclpy.init(context=self._context, domain_id=domain_id)
        self.node = rclpy.create_node('haptic_session', context=self._context)
        self.sim_time_s = 0.0
        self.node.create_subscription(Clock, '/clock', self._on_clock, qos_profile_sensor_data)
        from rclpy.executors import SingleThreadedExecutor

        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)

    def _on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self._executor.spin_once(timeout_sec=max(0.0, min(0.1, deadline - time.monotonic())))

    def wait_for_subscribers(self, wanted: dict[str, int], graph: _Graph) -> None:
        deadline = time.monotonic() + DISCOVERY_TIMEOUT_S
        while True:
            missing = {
                topic: n for topic, n in wanted.items() if self.node.count_subscribers(topic) < n
            }
            if not missing:
                return
            graph.check_alive()
            if time.monotonic() > deadline:
                raise SessionError(f'nodes not discovered in {DISCOVERY_TIMEOUT_S} s: {missing}')
            self.spin_for(0.1)

    def close(self) -> None:
        import rclpy

        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def _overlay(path: Path, node: str, values: dict) -> Path:
    """A parameter file with this run's values; the nodes' declared defaults apply to the
    rest."""
    import yaml

    path.write_text(yaml.safe_dump({node: {'ros__parameters': values}}))
    return path


def run_strategy(config: SessionConfig, strategy: str, monitor: _Monitor, domain_id: int) -> Path:
    """Run the graph once with ``strategy``; returns the recorded bag directory."""
    bag = config.out / 'bags' / strategy
    logs = config.out / 'logs' / strategy
    if bag.exists():
        shutil.rmtree(bag)
    bag.parent.mkdir(parents=True, exist_ok=True)
    logs.mkdir(parents=True, exist_ok=True)
    lockstep = config.mode == 'lockstep'
    sim_time = ['-p', f'use_sim_time:={"true" if lockstep else "false"}']
    graph = _Graph(domain_id, logs)
    monitor.sim_time_s = 0.0
    started = time.monotonic()
    try:
        graph.start('recorder', [
            str(executable('haptic_tools', 'recorder_node')), '--ros-args', *sim_time,
            '-p', f'output:={bag}', '-p', f'strategy:={strategy}',
            # the report needs every sample: reliable in real time too (the recorder's auto
            # is best effort there)
            '-p', 'reliability:=reliable',
            # lockstep runs as fast as the graph answers, with the recorder outside that loop:
            # 5 s of every stream queued (1 s, the default, was lost silently, ~4 % of one
            # topic, with the machine shared by other jobs)
            *(['-p', f'queue_depth:={LOCKSTEP_RECORDER_DEPTH}'] if lockstep else []),
        ])
        graph.start('virtual_env', [
            str(executable('virtual_env', 'virtual_env_node')), '--ros-args', *sim_time,
            '-p', f'scene:={config.scene}', *_stream_input_args('virtual_env', lockstep),
        ])
        graph.start('control', [
            str(executable('haptic_control', 'control_node')), '--ros-args',
            '--params-file', str(_overlay(logs / 'control_run.yaml', 'control_node', {
                'strategy': strategy, 'sync_servo_cf': lockstep, 'use_sim_time': lockstep})),
            *_stream_input_args('control'),
        ])
        # The driver goes last, once its listeners are matched, so that the recorder sees every
        # step from the first one.
        monitor.wait_for_subscribers(
            {'leg_states': 2, 'measured_cp': 2, 'servo_cf': 2, 'current_command': 1}, graph
        )
        monitor.spin_for(DISCOVERY_SETTLE_S)
        driver = graph.start('driver', [
            str(executable('haptic_driver', 'driver_node')), '--ros-args',
            '--params-file', str(_overlay(logs / 'driver_run.yaml', 'driver_node', {
                'mode': config.mode, 'user_script': str(config.user_script),
                'duration': float(config.duration_s),
                # the scripts start moving at 0.3 s: the force is ramped in before that
                # (the driver's default, 1 s, is for a hand that has just grabbed the device)
                'engagement_ramp_time': SESSION_ENGAGEMENT_RAMP_S,
                'lockstep_wait_for_subscribers': 2})),  # control + recorder
            *_stream_input_args('driver'),
        ])
        last_print = 0.0
        last_progress, progress_wall = -1.0, time.monotonic()
        while driver.running():
            monitor.spin_for(0.2)
            graph.check_alive()
            wall = time.monotonic() - started
            if wall - last_print >= 2.0:
                last_print = wall
                shown = monitor.sim_time_s if lockstep else min(wall, config.duration_s)
                bar = '#' * int(30 * min(shown / config.duration_s, 1.0))
                print(f'  [{strategy:<18}] {bar:<30} {shown:5.1f} / {config.duration_s:.1f} s '
                      f'device time, {wall:5.1f} s wall', flush=True)
            if wall > config.run_timeout_s:
                raise SessionError(f'{strategy}: run did not finish in {config.run_timeout_s} s')
            if lockstep:
                if monitor.sim_time_s > last_progress:
                    last_progress, progress_wall = monitor.sim_time_s, time.monotonic()
                elif time.monotonic() - progress_wall > STALL_TIMEOUT_S:
                    raise SessionError(f'{strategy}: device time stuck at {last_progress:.3f} s '
                                       f'for {STALL_TIMEOUT_S:.0f} s; see {logs}')
        if driver.returncode != 0:
            raise SessionError(f'driver exited with {driver.returncode}; see {logs}/driver.log')
    finally:
        codes = graph.stop()
    bad = {name: code for name, code in codes.items() if code not in (0, -signal.SIGINT)}
    if bad:
        raise SessionError(f'{strategy}: nodes exited with errors {bad}; logs in {logs}')
    write_session_file(bag, config, strategy)
    print(f'  [{strategy:<18}] done in {time.monotonic() - started:.1f} s wall, bag {bag}')
    return bag


def write_session_file(bag: Path, config: SessionConfig, strategy: str) -> None:
    """The bag's sidecar session.yaml (haptic_tools.bag_io.SESSION_FILE): what the report
    needs besides the topics -- above all the scene, whose geometry tells free space from
    contact on the ground truth."""
    import yaml

    from haptic_tools.bag_io import SESSION_FILE

    (bag / SESSION_FILE).write_text(yaml.safe_dump({
        'strategy': strategy, 'scene': config.scene, 'user_script': str(config.user_script),
        'mode': config.mode, 'duration_s': float(config.duration_s)}, sort_keys=False))


def parse_args(argv: list[str] | None) -> SessionConfig:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    parser.add_argument('--strategies', nargs='+', choices=STRATEGIES, default=list(STRATEGIES))
    parser.add_argument('--user-script', type=Path, default=None,
                        help='intended-motion YAML (default: config/user_session.yaml)')
    parser.add_argument('--scene', default='wall', help='virtual_env scene name or YAML path')
    parser.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    parser.add_argument('--duration', type=float, default=None,
                        help='device time per run [s] (default: the script length)')
    parser.add_argument('--run-timeout', type=float, default=None,
                        help='wall-time limit per run [s] (default: 120 s + 20 x the duration; '
                             f'lockstep runs also fail when stuck for {STALL_TIMEOUT_S:.0f} s)')
    parser.add_argument('--domain-id', type=int, default=None,
                        help='ROS_DOMAIN_ID (default: a free one, reserved for the session)')
    parser.add_argument('--no-report', action='store_true', help='record only')
    args = parser.parse_args(argv)
    script = (args.user_script or shipped_config('user_session.yaml')).resolve()
    duration = args.duration if args.duration is not None else script_duration(script)
    return SessionConfig(
        strategies=tuple(args.strategies),
        user_script=script,
        scene=args.scene,
        out=args.out.resolve(),
        mode=args.mode,
        duration_s=duration,
        run_timeout_s=args.run_timeout if args.run_timeout is not None else 120.0 + 20 * duration,
        domain_id=args.domain_id,
        report=not args.no_report,
    )


def main(argv: list[str] | None = None) -> int:
    config = parse_args(argv)
    reservation = reserve_domain_id() if config.domain_id is None else None
    domain_id = reservation.domain_id if reservation is not None else config.domain_id
    print(f'Haptic session: {len(config.strategies)} runs of {config.duration_s:g} s device '
          f'time, {config.mode} mode, scene {config.scene}, ROS_DOMAIN_ID {domain_id}')
    bags = {}
    started = time.monotonic()
    try:
        monitor = _Monitor(domain_id)
        try:
            for strategy in config.strategies:
                bags[strategy] = run_strategy(config, strategy, monitor, domain_id)
        finally:
            monitor.close()
    except SessionError as err:
        print(f'session failed: {err}', file=sys.stderr)
        return 1
    finally:
        if reservation is not None:
            reservation.release()
    if config.report:
        from haptic_tools import report

        bag_args = [arg for s, b in bags.items() for arg in ('--bag', f'{s}={b}')]
        code = report.main([*bag_args, '--out', str(config.out)])
        if code != 0:
            return code
    print(f'session finished in {time.monotonic() - started:.1f} s wall; results in {config.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
