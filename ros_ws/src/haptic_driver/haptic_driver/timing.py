"""Loop timing of the driver (ROS-free): period/jitter statistics and a real-time pacer.

* :func:`period_statistics` summarises a series of time stamps (used on the published stamps by
  the benchmark and, through :class:`PeriodMonitor`, by the driver's diagnostics).
* :class:`PeriodMonitor` collects cycle start times in a fixed-size buffer and reports the
  statistics of the window since the last report (one report per diagnostics period).
* :class:`LoopPacer` paces a loop on absolute deadlines ``t0 + k * period``: it sleeps until
  shortly before the deadline (``time.sleep`` wakes up late by tens of microseconds on a loaded
  Linux machine) and busy-waits the rest. Absolute deadlines do not accumulate the error of
  each sleep, so the mean rate is exact as long as the loop keeps up; a cycle that starts late
  does not move the later deadlines (the loop catches up), unless it is more than
  ``resync_after`` periods late -- then the grid restarts at now and the lost cycles are
  counted as ``skipped`` instead of being run in a burst.

Times are seconds (floats) on a monotonic clock; the clock and the sleep function are
injectable for tests.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
import time

import numpy as np


@dataclass(frozen=True)
class PeriodStatistics:
    """Statistics of the periods between consecutive stamps (seconds, Hz)."""

    samples: int
    """Number of stamps (periods = samples - 1)."""
    rate_hz: float
    """(samples - 1) / (last - first): the achieved mean rate; nan with fewer than 2 stamps."""
    mean_period_s: float
    std_period_s: float
    """Standard deviation of the periods: the period jitter."""
    min_period_s: float
    max_period_s: float
    max_abs_jitter_s: float
    """max |period - nominal| (nan without a nominal period)."""
    p99_abs_jitter_s: float
    """99th percentile of |period - nominal| (nan without a nominal period)."""
    late_periods: int
    """Periods longer than 1.5 x nominal (0 without a nominal period)."""

    def as_dict(self) -> dict[str, float | int]:
        return {
            'samples': self.samples,
            'rate_hz': self.rate_hz,
            'mean_period_s': self.mean_period_s,
            'std_period_s': self.std_period_s,
            'min_period_s': self.min_period_s,
            'max_period_s': self.max_period_s,
            'max_abs_jitter_s': self.max_abs_jitter_s,
            'p99_abs_jitter_s': self.p99_abs_jitter_s,
            'late_periods': self.late_periods,
        }


def period_statistics(
    stamps_s: Sequence[float] | np.ndarray, nominal_period_s: float | None = None
) -> PeriodStatistics:
    """Statistics of the periods of ``stamps_s`` (increasing times in seconds)."""
    t = np.asarray(stamps_s, dtype=np.float64)
    nan = math.nan
    if t.size < 2:
        return PeriodStatistics(int(t.size), nan, nan, nan, nan, nan, nan, nan, 0)
    periods = np.diff(t)
    span = float(t[-1] - t[0])
    rate = (t.size - 1) / span if span > 0 else nan
    if nominal_period_s is not None and nominal_period_s > 0:
        deviation = np.abs(periods - nominal_period_s)
        max_jitter = float(deviation.max())
        p99 = float(np.percentile(deviation, 99))
        late = int(np.count_nonzero(periods > 1.5 * nominal_period_s))
    else:
        max_jitter = p99 = nan
        late = 0
    return PeriodStatistics(
        samples=int(t.size),
        rate_hz=rate,
        mean_period_s=float(periods.mean()),
        std_period_s=float(periods.std()),
        min_period_s=float(periods.min()),
        max_period_s=float(periods.max()),
        max_abs_jitter_s=max_jitter,
        p99_abs_jitter_s=p99,
        late_periods=late,
    )


class PeriodMonitor:
    """Cycle start times of the current reporting window, in a preallocated buffer.

    :meth:`tick` is cheap (one store) so it can run every cycle of a 1 kHz loop;
    :meth:`report` computes the statistics of the window and starts a new one, whose first
    stamp is the last of the old one (no period is lost between windows). When the buffer is
    full the oldest half is dropped.
    """

    def __init__(self, nominal_period_s: float, capacity: int = 20000) -> None:
        if not nominal_period_s > 0:
            raise ValueError('nominal_period_s must be > 0')
        if capacity < 4:
            raise ValueError('capacity must be >= 4')
        self.nominal_period_s = float(nominal_period_s)
        self._buffer = np.empty(capacity, dtype=np.float64)
        self._count = 0
        self.total_ticks = 0

    def tick(self, t_s: float) -> None:
        if self._count == self._buffer.size:
            half = self._buffer.size // 2
            self._buffer[: self._count - half] = self._buffer[half : self._count]
            self._count -= half
        self._buffer[self._count] = t_s
        self._count += 1
        self.total_ticks += 1

    def report(self) -> PeriodStatistics:
        """Statistics since the previous report; the window restarts at the last stamp."""
        n = self._count
        stats = period_statistics(self._buffer[:n], self.nominal_period_s)
        if n:
            self._buffer[0] = self._buffer[n - 1]
            self._count = 1
        return stats

    def reset(self) -> None:
        self._count = 0


class LoopPacer:
    """Absolute-deadline pacing of a periodic loop (see the module docstring).

    Usage::

        pacer = LoopPacer(0.001)
        while running:
            pacer.wait()        # returns at (or just after) the next deadline
            do_one_cycle()
    """

    def __init__(
        self,
        period_s: float,
        *,
        busy_wait_s: float = 0.0002,
        resync_after: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError('period_s must be finite and > 0')
        if not (math.isfinite(busy_wait_s) and busy_wait_s >= 0):
            raise ValueError('busy_wait_s must be finite and >= 0')
        if not resync_after >= 1:
            raise ValueError('resync_after must be >= 1 period')
        self.period_s = float(period_s)
        self.busy_wait_s = float(busy_wait_s)
        self.resync_after = float(resync_after)
        self._clock = clock
        self._sleep = sleep
        self._t0: float | None = None
        self._k = 0
        self.cycles = 0
        """Deadlines returned from wait()."""
        self.late_cycles = 0
        """Cycles whose deadline had already passed when wait() was called."""
        self.skipped_cycles = 0
        """Deadlines dropped by a resync (the loop fell more than resync_after behind)."""
        self.resyncs = 0
        self.max_lateness_s = 0.0
        """Largest wake-up lateness (return time - deadline) seen."""

    @property
    def next_deadline(self) -> float | None:
        if self._t0 is None:
            return None
        return self._t0 + self._k * self.period_s

    def start(self, t0: float | None = None) -> None:
        """Put the first deadline at ``t0`` (default: now)."""
        self._t0 = self._clock() if t0 is None else float(t0)
        self._k = 0

    def wait(self) -> float:
        """Block until the next deadline; return the lateness [s] (>= 0) of the wake-up."""
        if self._t0 is None:
            self.start()
        assert self._t0 is not None
        deadline = self._t0 + self._k * self.period_s
        now = self._clock()
        if now >= deadline:
            self.late_cycles += 1
            lag = now - deadline
            if lag > self.resync_after * self.period_s:
                # Too far behind (a stall): restart the grid at now rather than burst.
                missed = int(lag // self.period_s)
                self.skipped_cycles += missed
                self.resyncs += 1
                self._t0 = now
                self._k = 0
                deadline = now
        else:
            sleep_s = deadline - now - self.busy_wait_s
            if sleep_s > 0:
                self._sleep(sleep_s)
            now = self._clock()
            while now < deadline:
                now = self._clock()
        self._k += 1
        self.cycles += 1
        lateness = max(0.0, now - deadline)
        if lateness > self.max_lateness_s:
            self.max_lateness_s = lateness
        return lateness

    def statistics(self) -> dict[str, float | int]:
        return {
            'cycles': self.cycles,
            'late_cycles': self.late_cycles,
            'skipped_cycles': self.skipped_cycles,
            'resyncs': self.resyncs,
            'max_wakeup_lateness_s': self.max_lateness_s,
        }
