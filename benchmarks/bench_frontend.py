"""Does the front end delay control? The real-time graph on the simulated device, three ways.

    python benchmarks/bench_frontend.py [--seconds 20]

1. the graph (``haptic_bringup.sim``): driver, control, virtual_env (tooth) and
   frontend_bridge, with only the benchmark reading the state channel (10 Hz);
2. + a client that subscribes to every channel and drags the hand (publishes
   ``sim/hand_target`` at 60 Hz on a 5 mm circle) -- what the page does;
3. + a stalled client: subscribes to every channel and never reads (its socket fills, then the
   SDK drops its oldest messages), next to the dragging client.

For each: the driver's own 1 kHz rate and its leg_states stamp -> current_command received
latency (median, p99 of its /diagnostics windows), the bridge's display rate. The numbers
come from the graph's /diagnostics through the bridge's state channel, so the benchmark adds
no 1 kHz subscriber. Not a pytest benchmark (it needs the whole graph); prints a table.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
from pathlib import Path
import random
import socket
import statistics
import struct
import sys
import tempfile
import time

import websockets

SUBPROTOCOL = 'foxglove.sdk.v1'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def connect(port: int, only: str | None = None):
    ws = await websockets.connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL],
                                  max_size=None)
    channels = {}
    while len(channels) < 8:
        msg = await ws.recv()
        if isinstance(msg, str) and json.loads(msg)['op'] == 'advertise':
            for ch in json.loads(msg)['channels']:
                channels[ch['topic']] = ch['id']
    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
        {'id': i + 1, 'channelId': cid} for i, (topic, cid) in enumerate(channels.items())
        if only is None or topic == only]}))
    return ws, channels


async def measure(port: int, seconds: float, drag: bool, stall: bool) -> dict:
    ws, channels = await connect(port, None if drag else '/frontend/state')
    stalled = None
    if stall:
        stalled, _ = await connect(port)  # never read again
    home = None
    samples = []
    if drag:
        await ws.send(json.dumps({'op': 'advertise', 'channels': [
            {'id': 1, 'topic': 'sim/hand_target', 'encoding': 'json',
             'schemaName': 'geometry_msgs/msg/PoseStamped'}]}))
    state_sub = list(channels).index('/frontend/state') + 1
    start = time.monotonic()
    next_drag = start
    while time.monotonic() - start < seconds:
        try:
            msg = await asyncio.wait_for(ws.recv(), 0.005)
        except asyncio.TimeoutError:
            msg = None
        if isinstance(msg, bytes) and msg[0] == 1 and struct.unpack_from('<I', msg, 1)[0] \
                == state_sub:
            state = json.loads(msg[13:])
            home = state['home']['position']
            samples.append(state)
        now = time.monotonic()
        if drag and home is not None and now >= next_drag:
            next_drag += 1 / 60
            a = 2 * math.pi * 0.5 * (now - start)
            target = [home[0] + 0.005 * math.cos(a), home[1] + 0.005 * math.sin(a), home[2]]
            await ws.send(struct.pack('<BI', 1, 1) + json.dumps({
                'header': {'frame_id': 'base'},
                'pose': {'position': dict(zip('xyz', target, strict=True))}}).encode())
    await ws.close()
    if stalled is not None:
        stalled.transport.abort()
    # one value per driver diagnostics window (1 s)
    windows = {}
    for s in samples:
        key = (s['rates'].get('driver_hz'), s['latency'].get('command_median_ms'))
        windows[key] = s
    usable = [s for s in windows.values() if s['latency'].get('command_median_ms')]
    usable = usable[2:] or usable  # skip the windows before the clients were running
    pick = lambda f: [f(s) for s in usable if f(s) is not None]  # noqa: E731
    return {
        'driver_hz': statistics.median(pick(lambda s: s['rates']['driver_hz'])),
        'median_ms': statistics.median(pick(lambda s: s['latency']['command_median_ms'])),
        'p99_ms': statistics.median(pick(lambda s: s['latency']['command_p99_ms'])),
        'p99_worst_ms': max(pick(lambda s: s['latency']['command_p99_ms'])),
        'display_hz': statistics.median(pick(lambda s: s['rates']['bridge']
                                             .get('display_hz'))),
        'windows': len(usable),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    args = parser.parse_args(argv)
    from haptic_bringup.sim import SimConfig, start

    config = SimConfig(scene='tooth', port=free_port(), http_port=free_port(),
                       logs=Path(tempfile.mkdtemp(prefix='bench_frontend_')),
                       domain_id=random.randint(1, 200))
    graph = start(config)
    try:
        time.sleep(8.0)  # let the scene load and the windows fill
        rows = []
        for label, drag, stall in (('no client', False, False),
                                   ('client dragging the hand', True, False),
                                   ('+ a stalled client', True, True)):
            result = asyncio.run(measure(config.port, args.seconds, drag, stall))
            rows.append((label, result))
    finally:
        graph.stop()
    print('| graph + bridge | driver rate [Hz] | driver->control latency median / p99 '
          '(worst window) [ms] | display rate [Hz] |')
    print('|---|---:|---:|---:|')
    for label, r in rows:
        print(f"| {label} | {r['driver_hz']:.1f} | {r['median_ms']:.2f} / {r['p99_ms']:.2f} "
              f"({r['p99_worst_ms']:.2f}) | {r['display_hz']:.1f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
