"""The simulator on the simulated device, in real time, with the front end (``make sim``).

    python -m haptic_bringup.sim [--scene tooth] [--strategy computed_torque_pi]
                                 [--host 127.0.0.1] [--port 8765] [--http-port 8080]

Starts the installed ``virtual_env_node``, ``control_node``, ``driver_node`` (sim backend,
real time; the simulated hand follows ``sim/hand_target``) and ``frontend_bridge`` as
separate processes, like ``ros2 launch haptic_bringup haptic.launch.py frontend:=true`` does
for a full ROS 2 install, prints the view's URL and runs until Ctrl-C (or until a node
fails), then stops the nodes in reverse order with SIGINT. Logs go to ``--logs``. The graph
uses the shell's ROS_DOMAIN_ID, so ``ros2 topic echo`` in another shell sees it.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import os
from pathlib import Path
import signal
import socket
import sys
import time

from haptic_bringup.session import SessionError, _Graph, _overlay, executable

READY_TIMEOUT_S = 90.0


@dataclass(frozen=True)
class SimConfig:
    scene: str = 'tooth'
    strategy: str = 'computed_torque_pi'
    host: str = '127.0.0.1'
    port: int = 8765
    http_port: int = 8080
    logs: Path = Path('results/sim')
    domain_id: int | None = None  # None: the environment's ROS_DOMAIN_ID


def start(config: SimConfig) -> _Graph:
    """Start the graph and the bridge; returns once the view answers on its HTTP port."""
    logs = config.logs.resolve()
    logs.mkdir(parents=True, exist_ok=True)
    domain_id = config.domain_id
    if domain_id is None:
        domain_id = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
    graph = _Graph(domain_id, logs)
    try:
        graph.start('virtual_env', [
            str(executable('virtual_env', 'virtual_env_node')), '--ros-args',
            '-p', f'scene:={config.scene}'])
        graph.start('control', [
            str(executable('haptic_control', 'control_node')), '--ros-args',
            '--params-file', str(_overlay(logs / 'control_sim.yaml', 'control_node',
                                          {'strategy': config.strategy}))])
        graph.start('driver', [
            str(executable('haptic_driver', 'driver_node')), '--ros-args',
            '--params-file', str(_overlay(logs / 'driver_sim.yaml', 'driver_node', {
                'mode': 'realtime', 'user_script': '', 'hand_follows_target': True}))])
        graph.start('frontend_bridge', [
            str(executable('haptic_frontend', 'frontend_bridge')), '--ros-args',
            '-p', f'host:={config.host}', '-p', f'port:={config.port}',
            '-p', f'http_port:={config.http_port}',
            '-p', f'recording_dir:={logs.parent / "recordings"}'])
        wait_for_port(config.host, config.http_port, graph)
    except BaseException:
        graph.stop()
        raise
    return graph


def wait_for_port(host: str, port: int, graph: _Graph, timeout: float = READY_TIMEOUT_S
                  ) -> None:
    deadline = time.monotonic() + timeout
    while True:
        graph.check_alive(exit_ok=False)
        try:
            with socket.create_connection((host, port), timeout=0.5):
                return
        except OSError:
            pass
        if time.monotonic() > deadline:
            raise SessionError(f'the bridge did not listen on {host}:{port} in {timeout} s')
        time.sleep(0.2)


def parse_args(argv: list[str] | None) -> SimConfig:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scene', default='tooth', help='scene name or YAML path')
    parser.add_argument('--strategy', default='computed_torque_pi',
                        choices=('open_loop', 'computed_torque', 'computed_torque_pi'))
    parser.add_argument('--host', default='127.0.0.1',
                        help='address of the bridge (beyond loopback only when you mean it)')
    parser.add_argument('--port', type=int, default=8765, help='WebSocket port')
    parser.add_argument('--http-port', type=int, default=8080, help='port of the view')
    parser.add_argument('--logs', type=Path, default=Path('results/sim'), help='log folder')
    args = parser.parse_args(argv)
    return SimConfig(args.scene, args.strategy, args.host, args.port, args.http_port,
                     args.logs)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    config = parse_args(argv)
    # Ctrl-C and SIGTERM stop the graph cleanly, also when started in the background (where
    # a shell leaves SIGINT ignored)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    print(f'Starting the simulator (scene {config.scene}, {config.strategy}, real time); '
          f'logs in {config.logs}/ ...', flush=True)
    try:
        graph = start(config)
    except SessionError as err:
        print(f'sim failed: {err}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(f'\n  Simulator view:  http://{config.host}:{config.http_port}/\n'
          f'  Foxglove:        ws://{config.host}:{config.port} (Foxglove app / Lichtblick)\n'
          '  Ctrl-C stops everything.\n', flush=True)
    code = 0
    try:
        while True:
            time.sleep(0.5)
            graph.check_alive(exit_ok=False)
    except KeyboardInterrupt:
        print('\nstopping ...', flush=True)
    except SessionError as err:
        print(f'sim stopped: {err}', file=sys.stderr)
        code = 1
    finally:
        # a second Ctrl-C while stopping would leave orphans: ignore it
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        codes = graph.stop()
    bad = {name: c for name, c in codes.items() if c not in (0, -signal.SIGINT)}
    if bad:
        print(f'nodes exited with errors {bad}; logs in {config.logs}/', file=sys.stderr)
        code = code or 1
    else:
        print('all nodes stopped cleanly')
    return code


if __name__ == '__main__':
    sys.exit(main())
