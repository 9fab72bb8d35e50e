"""ThrottledLog: one line per key and period, the held-back lines counted and reported."""

import math

import pytest

from haptic_common.log_throttle import ThrottledLog


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def _log(period_s: float = 1.0):
    lines: list[str] = []
    clock = _Clock()
    return ThrottledLog(lines.append, period_s, clock=clock), lines, clock


def test_one_line_per_key_and_period_and_the_held_back_are_reported():
    log, lines, clock = _log(1.0)
    assert log('target.malformed', 'bad bytes')
    for _ in range(41):
        clock.now_s += 0.02
        assert not log('target.malformed', 'bad bytes')
    assert lines == ['bad bytes']
    assert log.held_back == 41
    clock.now_s = 101.0  # one period after the first line
    assert log('target.malformed', 'bad bytes again')
    assert lines[1] == 'bad bytes again (and 41 more like it in the last 1.0 s)'
    clock.now_s += 1.0  # nothing held back since: the plain text
    assert log('target.malformed', 'once more')
    assert lines[2] == 'once more'


def test_keys_are_throttled_apart():
    log, lines, clock = _log(5.0)
    assert log('grip.out_of_range', 'a')
    assert log('target.wrong_frame', 'b')
    clock.now_s += 1.0
    assert not log('grip.out_of_range', 'a')
    assert not log('target.wrong_frame', 'b')
    assert lines == ['a', 'b']
    assert log.held_back == 2


def test_period_zero_emits_every_line():
    log, lines, _ = _log(0.0)
    for k in range(5):
        assert log('k', str(k))
    assert lines == ['0', '1', '2', '3', '4']
    assert log.held_back == 0


@pytest.mark.parametrize('period_s', [-1.0, math.nan])
def test_a_bad_period_is_refused(period_s):
    with pytest.raises(ValueError, match='period_s'):
        ThrottledLog(print, period_s)


def test_a_held_back_line_never_reaches_the_logger():
    """The point of the class: the logger (rclpy's, which inspects its caller on every call)
    is not called at all for a held-back line."""
    calls = []

    def emit(text: str) -> None:
        calls.append(text)

    log = ThrottledLog(emit, 60.0)
    for _ in range(1000):
        log('k', 'flood')
    assert calls == ['flood']
    assert log.held_back == 999
