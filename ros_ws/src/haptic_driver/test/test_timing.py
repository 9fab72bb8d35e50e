"""Unit tests of haptic_driver.timing (ROS-free)."""

import math
import time

import numpy as np
import pytest

from haptic_driver.timing import LoopPacer, PeriodMonitor, period_statistics


class FakeClock:
    """A monotonic clock that only advances when slept on or told to."""

    def __init__(self):
        self.t = 100.0
        self.sleeps = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s

    def advance(self, s):
        self.t += s


def test_period_statistics_of_a_perfect_grid():
    stamps = 5.0 + 0.001 * np.arange(1001)
    s = period_statistics(stamps, 0.001)
    assert s.samples == 1001
    assert s.rate_hz == pytest.approx(1000.0)
    assert s.mean_period_s == pytest.approx(0.001)
    assert s.std_period_s < 1e-12
    assert s.max_abs_jitter_s < 1e-12
    assert s.late_periods == 0


def test_period_statistics_sees_a_late_period():
    stamps = list(0.001 * np.arange(100))
    stamps[50] += 0.0008  # one cycle 0.8 ms late: one long, one short period
    s = period_statistics(stamps, 0.001)
    assert s.max_abs_jitter_s == pytest.approx(0.0008)
    assert s.max_period_s == pytest.approx(0.0018)
    assert s.min_period_s == pytest.approx(0.0002)
    assert s.late_periods == 1
    assert s.rate_hz == pytest.approx(1000.0)


def test_period_statistics_degenerate():
    s = period_statistics([], 0.001)
    assert s.samples == 0 and math.isnan(s.rate_hz)
    s = period_statistics([1.0], None)
    assert s.samples == 1 and math.isnan(s.mean_period_s)
    s = period_statistics([1.0, 1.5, 2.0])
    assert s.rate_hz == pytest.approx(2.0) and math.isnan(s.max_abs_jitter_s)
    assert set(s.as_dict()) >= {'rate_hz', 'std_period_s', 'p99_abs_jitter_s'}


def test_monitor_windows_are_contiguous():
    m = PeriodMonitor(0.001, capacity=64)
    for k in range(11):
        m.tick(k * 0.001)
    first = m.report()
    assert first.samples == 11 and first.rate_hz == pytest.approx(1000.0)
    for k in range(11, 21):
        m.tick(k * 0.002)
    second = m.report()
    # The new window starts at the last stamp of the old one (0.010): 10 more periods.
    assert second.samples == 11
    assert second.max_period_s == pytest.approx(0.022 - 0.010)
    assert m.total_ticks == 21


def test_monitor_overflow_keeps_newest():
    m = PeriodMonitor(0.001, capacity=8)
    for k in range(100):
        m.tick(k * 0.001)
    s = m.report()
    assert s.samples <= 8
    assert s.rate_hz == pytest.approx(1000.0)


def test_pacer_keeps_an_absolute_grid():
    clock = FakeClock()
    pacer = LoopPacer(0.001, busy_wait_s=0.0, clock=clock, sleep=clock.sleep)
    pacer.start()
    wakeups = []
    for _ in range(10):
        pacer.wait()
        wakeups.append(clock.t - 100.0)
        clock.advance(0.0003)  # work of the cycle
    np.testing.assert_allclose(wakeups, 0.001 * np.arange(10), atol=1e-12)
    assert pacer.late_cycles == 1  # the first deadline is "now"
    assert pacer.skipped_cycles == 0


def test_pacer_catches_up_after_a_short_stall():
    clock = FakeClock()
    pacer = LoopPacer(0.001, busy_wait_s=0.0, resync_after=10, clock=clock, sleep=clock.sleep)
    pacer.start()
    pacer.wait()
    clock.advance(0.0035)  # a 3.5 ms stall
    wakeups = []
    for _ in range(6):
        pacer.wait()
        wakeups.append(round((clock.t - 100.0) * 1e4) / 1e4)
    # deadlines 1, 2, 3 ms are late (run at once), then the grid resumes at 4, 5, 6 ms.
    assert wakeups == [0.0035, 0.0035, 0.0035, 0.004, 0.005, 0.006]
    assert pacer.late_cycles == 4  # incl. the first
    assert pacer.skipped_cycles == 0


def test_pacer_resyncs_after_a_long_stall():
    clock = FakeClock()
    pacer = LoopPacer(0.001, busy_wait_s=0.0, resync_after=10, clock=clock, sleep=clock.sleep)
    pacer.start()
    pacer.wait()
    clock.advance(0.0505)
    pacer.wait()  # 49.5 ms late -> restart the grid at now
    assert pacer.resyncs == 1
    assert pacer.skipped_cycles == 49
    t_resync = clock.t
    pacer.wait()
    assert clock.t == pytest.approx(t_resync + 0.001)


def test_pacer_busy_waits_the_last_part():
    clock = FakeClock()
    pacer = LoopPacer(0.001, busy_wait_s=0.0002, clock=clock, sleep=clock.sleep)
    calls = {'n': 0}

    def ticking_clock():
        calls['n'] += 1
        clock.t += 1e-5  # every clock read takes 10 us
        return clock.t

    pacer._clock = ticking_clock
    pacer.start(t0=clock.t + 0.001)
    lateness = pacer.wait()
    assert clock.sleeps and clock.sleeps[0] == pytest.approx(0.0008, abs=2e-5)
    assert 0 <= lateness <= 1e-5 + 1e-12
    assert calls['n'] > 10  # spun on the clock after the sleep


def test_pacer_argument_checks():
    with pytest.raises(ValueError):
        LoopPacer(0.0)
    with pytest.raises(ValueError):
        LoopPacer(0.001, busy_wait_s=-1.0)
    with pytest.raises(ValueError):
        LoopPacer(0.001, resync_after=0.5)


def test_pacer_real_clock_mean_rate():
    """Absolute deadlines: the mean rate is exact even with a sloppy sleep (loose bound)."""
    pacer = LoopPacer(0.002)
    stamps = []
    pacer.start()
    for _ in range(101):
        pacer.wait()
        stamps.append(time.monotonic())
    s = period_statistics(stamps, 0.002)
    assert 0.002 * 100 - 0.001 <= stamps[-1] - stamps[0] < 0.002 * 100 + 0.05
    assert s.rate_hz > 400
