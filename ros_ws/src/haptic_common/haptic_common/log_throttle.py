"""Rate-limited log lines for the paths a flood of bad input runs through (ROS-free).

rclpy's own throttle (``logger.warning(text, throttle_duration_sec=...)``) decides whether to
print only after it has found its caller with :mod:`inspect` -- on every call, printed or not:
0.79 ms a call on the development machine. A client that sent ~180 bad hand targets a second
(the fuzz system test) so took 0.2-1.0 of a core from the driver's executor thread, which runs
at SCHED_FIFO: the normally scheduled processes of a 2-core machine (the test itself, a
browser) starved. :class:`ThrottledLog` decides first, with one clock read and a dict look-up
(~0.3 µs), and hands the logger one line per key and period, which says how many lines like it
were held back since the last (the rejections themselves are counted where they are made).
"""

from __future__ import annotations

from collections.abc import Callable
import time


class ThrottledLog:
    """At most one line per ``key`` and ``period_s`` (monotonic seconds) to ``emit``.

    ``emit`` is a logger method (``node.get_logger().warning``), called with the text only.
    """

    def __init__(self, emit: Callable[[str], object], period_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not period_s >= 0.0:  # also refuses NaN
            raise ValueError(f'period_s must be >= 0, got {period_s!r}')
        self._emit = emit
        self.period_s = float(period_s)
        self._clock = clock
        self._last_s: dict[str, float] = {}
        self._held: dict[str, int] = {}
        self.held_back = 0
        """Lines not emitted in total (held back within their period)."""

    def __call__(self, key: str, text: str) -> bool:
        """Emit ``text`` unless a line of ``key`` went out less than ``period_s`` ago; whether
        it was emitted."""
        now = self._clock()
        last = self._last_s.get(key)
        if last is not None and now - last < self.period_s:
            self._held[key] = self._held.get(key, 0) + 1
            self.held_back += 1
            return False
        self._last_s[key] = now
        held = self._held.pop(key, 0)
        # held > 0 only after a first line: ``last`` is then a time
        self._emit(f'{text} (and {held} more like it in the last {now - last:.1f} s)'
                   if held else text)
        return True
