"""Real-time rate and jitter of the driver node, measured from outside via the published stamps.

Starts the installed driver executable (real-time mode, default sim backend; extra ROS
arguments after ``--``), subscribes to its ``leg_states`` and, by default, answers every sample
with a current command like a controller would (``--no-answer`` to only listen). After a
warm-up it records ``--seconds`` of samples and reports:

* the published rate: the driver's cycle counter (in its /diagnostics) over the driver's own
  stamps of those messages -- the pass/fail criterion (within ``--tolerance`` of nominal);
* the received rate from the stamps, (samples - 1) / (last - first), and how many samples the
  stamp grid implies (samples this subscriber lost show as the difference);
* the period jitter of the stamps (std, p99 and max of |period - nominal|);
* the jitter of the arrival times at this subscriber (includes DDS and this process);
* the driver's own /diagnostics (rate, jitter, watchdog trips, rejected commands).

Usage (environment of ``make bench``)::

    python benchmarks/bench_driver_rate.py --seconds 60
    python benchmarks/bench_driver_rate.py --seconds 10 --json out.json -- -p rate_hz:=500.0

Exit status 0 when the rate is within ``--tolerance`` (default 0.5 %) of nominal.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
import rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState

REPO = Path(__file__).resolve().parents[1]
EXECUTABLE = REPO / 'ros_ws/install/haptic_driver/lib/haptic_driver/driver_node'
sys.path.insert(0, str(REPO / 'ros_ws/src/haptic_driver'))
from haptic_driver.timing import period_statistics  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=60.0, help='measured duration [s]')
    parser.add_argument('--warmup', type=float, default=3.0, help='ignored start [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='nominal rate [Hz]')
    parser.add_argument('--tolerance', type=float, default=0.005, help='relative rate bound')
    parser.add_argument('--no-answer', action='store_true', help='do not send commands')
    parser.add_argument('--no-launch', action='store_true',
                        help='measure an already running driver (same ROS_DOMAIN_ID)')
    parser.add_argument('--namespace', default='/bench')
    parser.add_argument('--json', type=Path, help='write the results here')
    parser.add_argument('ros_args', nargs='*', help='after --: extra driver ROS arguments')
    args = parser.parse_args(argv)

    domain = int(os.environ.get('ROS_DOMAIN_ID', random.randint(1, 200)))
    driver = None
    if not args.no_launch:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        cmd = [str(EXECUTABLE), '--ros-args', '-r', f'__ns:={args.namespace}',
               '-p', f'rate_hz:={args.rate}', *args.ros_args]
        driver = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_driver_rate', namespace=args.namespace, context=ctx)
    executor = EventsExecutor(context=ctx)
    executor.add_node(node)
    stamps: list[float] = []
    arrivals: list[float] = []
    recording = {'on': False}
    diagnostics: list[DiagnosticArray] = []
    window_diagnostics: list[tuple[float, int]] = []  # (driver stamp, cycles) while recording
    pub = node.create_publisher(JointState, 'current_command', 10)
    command = JointState()
    command.name = [f'leg_{i + 1}' for i in range(6)]
    command.effort = [0.2, -0.2, 0.2, -0.2, 0.2, -0.2]

    def on_state(msg: JointState) -> None:
        if not args.no_answer:
            command.header.stamp = msg.header.stamp
            pub.publish(command)
        if recording['on']:
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
            arrivals.append(time.monotonic())

    node.create_subscription(JointState, 'leg_states', on_state, 100)
    def on_diagnostics(array: DiagnosticArray) -> None:
        diagnostics.append(array)
        for status in array.status:
            if recording['on'] and status.name.startswith(f'{args.namespace}/driver_node'):
                values = {kv.key: kv.value for kv in status.values}
                if 'cycles' in values:
                    t = array.header.stamp.sec + array.header.stamp.nanosec * 1e-9
                    window_diagnostics.append((t, int(values['cycles'])))

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 10)

    def spin_for(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)

    try:
        spin_for(args.warmup)
        recording['on'] = True
        t0 = time.monotonic()
        spin_for(args.seconds)
        recording['on'] = False
        wall = time.monotonic() - t0
    finally:
        if driver is not None:
            driver.send_signal(signal.SIGINT)
            try:
                driver.wait(timeout=10)
            except subprocess.TimeoutExpired:
                driver.kill()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

    nominal = 1.0 / args.rate
    st = period_statistics(stamps, nominal)
    ar = period_statistics(arrivals, nominal)
    last_diag = {}
    for array in diagnostics:
        for status in array.status:
            if status.name.startswith(f'{args.namespace}/driver_node'):
                last_diag = {kv.key: kv.value for kv in status.values}
    # The driver's rate: its cycle counter between the first and last /diagnostics of the
    # window, over the driver's own stamps of those messages (independent of lost samples).
    if len(window_diagnostics) >= 2:
        (t_a, c_a), (t_b, c_b) = window_diagnostics[0], window_diagnostics[-1]
        published_rate = (c_b - c_a) / (t_b - t_a)
    else:
        published_rate = float('nan')
    deviation = (published_rate - args.rate) / args.rate
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    results = {
        'seconds': wall,
        'nominal_rate_hz': args.rate,
        'published_rate_hz': published_rate,
        'rate_deviation': deviation,
        'published_rate_window_s': (window_diagnostics[-1][0] - window_diagnostics[0][0]
                                    if len(window_diagnostics) >= 2 else 0.0),
        'samples_received': st.samples,
        'samples_on_the_stamp_grid': round(span * args.rate) + 1 if span else 0,
        'received_rate_hz': st.rate_hz,
        'stamp_period_std_s': st.std_period_s,
        'stamp_p99_abs_jitter_s': st.p99_abs_jitter_s,
        'stamp_max_abs_jitter_s': st.max_abs_jitter_s,
        'stamp_late_periods': st.late_periods,
        'arrival_period_std_s': ar.std_period_s,
        'arrival_p99_abs_jitter_s': ar.p99_abs_jitter_s,
        'arrival_max_abs_jitter_s': ar.max_abs_jitter_s,
        'driver_diagnostics': {k: last_diag.get(k) for k in (
            'rate_hz', 'period_jitter_std_s', 'period_p99_abs_jitter_s', 'cycles',
            'pacer.late_cycles', 'pacer.skipped_cycles', 'pacer.max_wakeup_lateness_s',
            'commands_accepted', 'commands_rejected', 'watchdog_trips')},
    }
    print(json.dumps(results, indent=2))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    ok = abs(deviation) <= args.tolerance
    print(f'published rate {published_rate:.2f} Hz ({100 * deviation:+.3f} %), received '
          f'{st.rate_hz:.2f} Hz, stamp jitter std '
          f'{1e6 * st.std_period_s:.1f} us, p99 {1e6 * st.p99_abs_jitter_s:.1f} us: '
          f"{'OK' if ok else 'OUT OF TOLERANCE'}")
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
