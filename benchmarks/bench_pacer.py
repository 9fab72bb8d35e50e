"""Wake-up precision and CPU of the driver's pacer: a precise sleep against a busy-wait.

Runs :class:`haptic_driver.timing.LoopPacer` alone in a thread set up as the driver's device
loop is (1 us timer slack, SCHED_FIFO ``--priority`` when permitted), for each ``busy_wait``
in ``--busy-waits``, back to back and in alternating order (``--rounds``), and reports the
wake-up lateness (median, p99, max) and the thread's CPU per cycle. The loop does no work, so
the CPU is the pacer's own: the spin shows as CPU, the sleep does not.

    python benchmarks/bench_pacer.py [--seconds 5] [--busy-waits 0 2e-5 2e-4]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import threading
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def run_pacer(period_s: float, busy_wait_s: float, adaptive: bool, seconds: float,
              priority: int) -> dict:
    from haptic_common.realtime import set_timer_slack, try_fifo_priority
    from haptic_driver.timing import LoopPacer

    result: dict = {}

    class _Log:
        def warning(self, message: str) -> None:
            result['warning'] = message

    def loop() -> None:
        set_timer_slack(1e-6)
        result['fifo'] = try_fifo_priority(priority, _Log(), what='the pacer thread')
        pacer = LoopPacer(period_s, busy_wait_s=busy_wait_s, adaptive_margin=adaptive)
        n = int(seconds / period_s)
        lateness = np.empty(n)
        cpu0 = time.thread_time()
        pacer.start()
        for k in range(n):
            lateness[k] = pacer.wait()
        result['cpu_per_cycle_us'] = 1e6 * (time.thread_time() - cpu0) / n
        result['lateness'] = lateness[10:]
        result['late_cycles'] = pacer.late_cycles
        result['margin_us'] = 1e6 * pacer.margin_s

    thread = threading.Thread(target=loop)
    thread.start()
    thread.join()
    lateness = result.pop('lateness')
    result.update(busy_wait_s=busy_wait_s, adaptive=adaptive,
                  lateness_median_us=1e6 * float(np.median(lateness)),
                  lateness_p99_us=1e6 * float(np.percentile(lateness, 99)),
                  lateness_max_us=1e6 * float(lateness.max()))
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='per run [s]')
    parser.add_argument('--rate', type=float, default=1000.0, help='[Hz]')
    parser.add_argument('--busy-waits', type=float, nargs='+', default=[0.0, 2e-5, 2e-4],
                        help='fixed spins [s]; each is also run with the adaptive margin '
                             '(capped at it) when > 0')
    parser.add_argument('--priority', type=int, default=10, help='SCHED_FIFO; 0 = normal')
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--json', type=Path, default=None)
    args = parser.parse_args(argv)
    variants = [(b, False) for b in args.busy_waits] + [(b, True) for b in args.busy_waits if b]
    runs = []
    for r in range(args.rounds):
        order = variants if r % 2 == 0 else list(reversed(variants))
        for busy, adaptive in order:
            runs.append(run_pacer(1.0 / args.rate, busy, adaptive, args.seconds, args.priority))
            x = runs[-1]
            kind = f"adaptive (margin {x['margin_us']:5.1f} us)" if adaptive else 'fixed'
            print(f"busy_wait {1e6 * busy:5.0f} us {kind}: lateness median "
                  f"{x['lateness_median_us']:6.1f}"
                  f" us, p99 {x['lateness_p99_us']:7.1f} us, max {x['lateness_max_us']:7.1f} us; "
                  f"CPU {x['cpu_per_cycle_us']:6.1f} us per cycle (FIFO {x['fifo']})", flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(runs, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
