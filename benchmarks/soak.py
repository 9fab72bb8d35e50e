"""Soak benchmark (``make soak``): the full real-time graph for a long run, watched from outside.

Starts the installed driver (real time, simulated device, the session's hand script, after
which the hand holds still), control_node, virtual_env_node (scene ``wall``) and the front end's
frontend_bridge (any free ports, no browser; ``--no-bridge`` leaves it out) as separate
processes on a reserved ROS domain, and for ``--seconds`` (default 600) samples every
``--every`` seconds

* the resident memory (VmRSS from /proc) of each process, and
* the nodes' /diagnostics: the driver's watchdog trips, late answers, rejected commands and
  engagement; the controller's and virtual_env's rejected inputs by reason; each node's
  garbage collections of the oldest generation and longest collector pause (``gc.*``).

It prints a table and writes ``--json`` (default ``results/soak.json``): per process the RSS
at the end of the warm-up (``--warmup``) and at the end, the growth and its rate per hour, and
the counters' increase over the measured window. Exit status 1 when a process died or its RSS
grew by more than ``--max-growth-mb``. Figures measured on a machine that other jobs load are
no real-time figures (the watchdog trips and late answers then mostly count the load).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.executors import SingleThreadedExecutor

from haptic_common.domain import reserve_domain_id
from haptic_common.paths import package_file
from haptic_common.processes import NodeProcess, executable

NS = '/haptic'
GC_KEYS = ('gc.collections_gen2', 'gc.pause_max_s')
DRIVER_KEYS = ('watchdog_trips', 'late_answers', 'commands_rejected', 'commands_accepted',
               'cycles', 'tcp_wrench_limited', 'tcp_speed_limited', 'engagements', *GC_KEYS)
CONTROL_KEYS = ('rejected_leg_states', 'rejected_servo_cf', *GC_KEYS)
ENV_KEYS = ('rejected_inputs', 'cycles', *GC_KEYS)


def rss_mb(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=600.0)
    parser.add_argument('--warmup', type=float, default=30.0)
    parser.add_argument('--every', type=float, default=10.0)
    parser.add_argument('--max-growth-mb', type=float, default=20.0)
    parser.add_argument('--json', default='results/soak.json')
    parser.add_argument('--no-bridge', dest='bridge', action='store_false',
                        help='leave the front end bridge out')
    args = parser.parse_args(argv)

    domain = reserve_domain_id()
    logs = Path(tempfile.mkdtemp(prefix='soak_'))
    script = package_file('haptic_bringup', 'config', 'user_session.yaml')
    ns = ['-r', f'__ns:={NS}']
    procs = {
        'control_node': NodeProcess([executable('haptic_control', 'control_node'),
                                     '--ros-args', *ns], domain_id=domain.domain_id,
                                    log_path=logs / 'control.log'),
        'virtual_env_node': NodeProcess([executable('virtual_env', 'virtual_env_node'),
                                         '--ros-args', *ns, '-p', 'scene:=wall'],
                                        domain_id=domain.domain_id, log_path=logs / 'env.log'),
    }
    if args.bridge:
        procs['frontend_bridge'] = NodeProcess(
            [executable('haptic_frontend', 'frontend_bridge'), '--ros-args', *ns,
             '-p', 'port:=0', '-p', 'http_port:=0'],
            domain_id=domain.domain_id, log_path=logs / 'bridge.log')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain.domain_id)
    node = rclpy.create_node('soak_watcher', context=ctx)
    latest: dict[str, dict[str, str]] = {}

    def on_diag(array: DiagnosticArray) -> None:
        for status in array.status:
            latest[status.name] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)

    def values(prefix: str, keys: tuple[str, ...]) -> dict[str, float]:
        for name, vals in latest.items():
            if name.startswith(prefix) or prefix in name:
                return {k: float(vals.get(k, 'nan')) for k in keys}
        return dict.fromkeys(keys, float('nan'))

    def counters() -> dict[str, dict[str, float]]:
        return {'driver_node': values(f'{NS}/driver_node', DRIVER_KEYS),
                'control_node': values('control_node', CONTROL_KEYS),
                'virtual_env_node': values('virtual_env', ENV_KEYS)}

    samples: list[dict] = []
    failed = []
    try:
        spin(15.0)  # the nodes load their kernels
        procs['driver_node'] = NodeProcess(
            [executable('haptic_driver', 'driver_node'), '--ros-args', *ns,
             '-p', f'user_script:={script}', '-p', 'diagnostics_period:=1.0'],
            domain_id=domain.domain_id, log_path=logs / 'driver.log')
        spin(args.warmup)
        start = time.monotonic()
        base = {'rss_mb': {n: rss_mb(p.proc.pid) for n, p in procs.items()},
                'counters': counters()}
        while time.monotonic() - start < args.seconds:
            spin(args.every)
            dead = [n for n, p in procs.items() if not p.running()]
            if dead:
                failed = dead
                break
            samples.append({'t_s': time.monotonic() - start,
                            'rss_mb': {n: rss_mb(p.proc.pid) for n, p in procs.items()}})
            print(f"{samples[-1]['t_s']:7.1f} s  " + '  '.join(
                f'{n} {v:6.1f} MB' for n, v in samples[-1]['rss_mb'].items()), flush=True)
        end = counters()
    finally:
        for p in procs.values():
            p.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        domain.release()
    if failed:
        print(f'soak: {", ".join(failed)} died; logs in {logs}')
        return 1
    last = samples[-1] if samples else {'t_s': 0.0, 'rss_mb': base['rss_mb']}
    hours = max(last['t_s'], 1e-9) / 3600.0
    result = {'seconds': last['t_s'], 'logs': str(logs), 'processes': {}}
    growth_ok = True
    for name in procs:
        begin, finish = base['rss_mb'][name], last['rss_mb'][name]
        growth = finish - begin
        growth_ok &= growth <= args.max_growth_mb
        increase = {k: end[name][k] - base['counters'][name][k] for k in end.get(name, {})}
        result['processes'][name] = {'rss_begin_mb': begin, 'rss_end_mb': finish,
                                     'rss_growth_mb': growth,
                                     'rss_growth_mb_per_h': growth / hours,
                                     'counters_increase': increase}
    result['rejected_by_reason'] = {name: vals.get('rejected_by_reason', '')
                                    for name, vals in latest.items()
                                    if 'rejected_by_reason' in vals}
    print(json.dumps(result, indent=2))
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + '\n')
    return 0 if growth_ok else 1


if __name__ == '__main__':
    sys.exit(main())
