"""Does the front end delay control? The real-time graph on the simulated device, three ways.

    python benchmarks/bench_frontend.py [--seconds 20]

1. the graph (``haptic_bringup.sim``): driver, control, virtual_env (tooth) and
   frontend_bridge, with only the benchmark reading the state channel (10 Hz);
2. + a client that subscribes to every channel and drags the hand (publishes
   ``sim/hand_target`` at 60 Hz on a 5 mm circle) -- what the page does;
3. + a stalled client: subscribes to every channel and never reads (its socket fills, then the
   SDK drops its oldest messages), next to the dragging client;
4. with ``--browser``: the page itself in headless Chromium (Debian's ``chromium``, WebGL in
   software: SwiftShader, as in the browser test), its hand-drag mode on and the mouse
   dragging on a circle for the whole window -- issue 14's "a browser connected and
   dragging". This row also gives the share of the driver's 1 s windows whose p99 is above
   1 ms, and how many mouse moves the page took.

For each: the driver's own 1 kHz rate and its leg_states stamp -> current_command received
latency (median, p99 of its /diagnostics windows, and the share of the run's answers above
1 ms from the windows' counts: the run's p99 is <= 1 ms iff that share is <= 1 %), the bridge's
display rate. The numbers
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
import shutil
import socket
import statistics
import struct
import sys
import tempfile
import threading
import time

import websockets

SUBPROTOCOL = 'foxglove.sdk.v1'
CHROMIUM = shutil.which('chromium') or '/usr/bin/chromium'
# the browser test's flags (tests/test_frontend_system.py): software WebGL, nothing online
CHROMIUM_FLAGS = ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--headless',
                  '--no-sandbox', '--disable-gpu-sandbox', '--no-first-run', '--disable-quic',
                  '--disable-background-networking', '--disable-component-update',
                  '--disable-sync', '--disable-default-apps']
P99_TARGET_MS = 1.0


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
    p99s = pick(lambda s: s['latency']['command_p99_ms'])
    # The run's own p99 (not a window's): from each window's count of answers above 1 ms
    answers = sum(pick(lambda s: s['latency'].get('command_samples')))
    over = sum(pick(lambda s: s['latency'].get('command_over_1ms')))
    return {
        'driver_hz': statistics.median(pick(lambda s: s['rates']['driver_hz'])),
        'driver_hz_lowest': min(pick(lambda s: s['rates']['driver_hz'])),
        'median_ms': statistics.median(pick(lambda s: s['latency']['command_median_ms'])),
        'p99_ms': statistics.median(p99s),
        'p99_worst_ms': max(p99s),
        'p99_over_target': sum(p > P99_TARGET_MS for p in p99s),
        'answers': answers,
        'share_over_target': over / answers if answers else math.nan,
        'display_hz': statistics.median(pick(lambda s: s['rates']['bridge']
                                             .get('display_hz'))),
        'windows': len(usable),
    }


def measure_with_browser(config, seconds: float) -> dict:
    """Row 4: the page in headless Chromium drags the hand for ``seconds`` while this process
    reads the state channel (as in row 1)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS,
                                     headless=True)
        try:
            page = browser.new_page(viewport={'width': 1280, 'height': 760})
            page.goto(f'http://127.0.0.1:{config.http_port}/', wait_until='commit',
                      timeout=60000)
            page.wait_for_function('() => window.hapticView && window.hapticView.connected '
                                   '&& window.hapticView.sceneMeshes >= 2 '
                                   '&& window.hapticView.poses > 10', timeout=120000)
            page.check('#drag')
            box = page.locator('#viewport canvas').bounding_box()
            cx, cy = box['x'] + box['width'] / 2, box['y'] + box['height'] / 2
            page.mouse.move(cx, cy)
            page.mouse.down()
            result: dict = {}
            reader = threading.Thread(target=lambda: result.update(
                asyncio.run(measure(config.port, seconds, False, False))))
            reader.start()
            frames0 = page.evaluate('() => window.hapticView.frames || 0')
            moves = 0
            start = time.monotonic()
            while reader.is_alive():
                a = 2 * math.pi * 0.25 * (time.monotonic() - start)
                page.mouse.move(cx + 40 * math.cos(a), cy + 40 * math.sin(a))
                moves += 1
                page.wait_for_timeout(50)
            reader.join()
            page.mouse.up()
            elapsed = time.monotonic() - start
            result['page_moves_per_s'] = moves / elapsed
            result['page_frames_per_s'] = (
                page.evaluate('() => window.hapticView.frames || 0') - frames0) / elapsed
            return result
        finally:
            browser.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=20.0)
    parser.add_argument('--browser', action='store_true',
                        help='add row 4: the page in headless Chromium, dragging')
    args = parser.parse_args(argv)
    if args.browser and not Path(CHROMIUM).exists():
        parser.error(f'--browser needs {CHROMIUM} (make browser installs it)')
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
        if args.browser:
            rows.append(('the page in headless Chromium, dragging',
                         measure_with_browser(config, args.seconds)))
    finally:
        graph.stop()
    print('| graph + bridge | driver rate median (lowest window) [Hz] | driver->control latency '
          'median / p99 (worst window) [ms] | windows with p99 > 1 ms | answers > 1 ms over '
          'the run (p99 <= 1 ms: <= 1 %) | display rate [Hz] |')
    print('|---|---:|---:|---:|---:|---:|')
    for label, r in rows:
        print(f"| {label} | {r['driver_hz']:.1f} ({r['driver_hz_lowest']:.1f}) | "
              f"{r['median_ms']:.2f} / {r['p99_ms']:.2f} ({r['p99_worst_ms']:.2f}) | "
              f"{r['p99_over_target']} of {r['windows']} | "
              f"{100 * r['share_over_target']:.2f} % of {r['answers']} | "
              f"{r['display_hz']:.1f} |")
    for label, r in rows:
        if 'page_moves_per_s' in r:
            print(f"{label}: the page took {r['page_moves_per_s']:.1f} mouse moves/s and drew "
                  f"{r['page_frames_per_s']:.1f} frames/s")
    return 0


if __name__ == '__main__':
    sys.exit(main())
