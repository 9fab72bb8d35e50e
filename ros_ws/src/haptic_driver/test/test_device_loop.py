"""The device loop without ROS: lockstep hand-shake, real-time pacing, watchdog, failures."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from haptic_driver.backend import BackendError, DeviceBackend, LegSample
from haptic_driver.device_loop import DeviceLoop
from haptic_driver.diagnostics import DriverDiagnostics, status
from haptic_driver.driver_config import DriverConfig

LEGS = [f'leg_{i + 1}' for i in range(6)]


class Backend(DeviceBackend):
    """Each leg integrates its current; optionally fails after ``fail_after`` exchanges."""

    def __init__(self, period_s, fail_after=None, error=RuntimeError):
        self.period_s = period_s
        self.k = 0
        self.x = np.full(6, 0.065)
        self.calls = []
        self.fail_after = fail_after
        self.error = error

    def start(self):
        pass

    def close(self):
        pass

    def exchange(self, current_setpoints_a, enabled):
        if self.fail_after is not None and self.k >= self.fail_after:
            raise self.error('board on fire')
        sp = np.array(current_setpoints_a, dtype=float)
        self.calls.append((sp, bool(enabled)))
        current = sp if enabled else np.zeros(6)
        self.x = self.x + 1e-4 * current
        self.k += 1
        return LegSample(self.k * self.period_s, self.x, 0.1 * current, current, self.k)


class Outputs:
    """Stands in for the node's publishers; ``answer`` plays the controller."""

    def __init__(self):
        self.samples = []
        self.clock = []
        self.engagement = []
        self.answer = None

    def publish_engagement(self, state):
        self.engagement.append(state)

    def publish_sample(self, sample, t_ns):
        self.samples.append((t_ns, sample))
        if self.answer is not None:
            self.answer(t_ns)

    def publish_clock(self, t_ns):
        self.clock.append(t_ns)

    def sample_subscribers(self):
        return 1

    def flush(self, timeout_s):
        return []


class Log:
    def __init__(self):
        self.lines = []

    def info(self, message):
        self.lines.append(('info', message))

    def warning(self, message):
        self.lines.append(('warning', message))

    def error(self, message):
        self.lines.append(('error', message))

    def fatal(self, message):
        self.lines.append(('fatal', message))


def make(backend=None, **config):
    config = DriverConfig(**{'realtime_priority': 0, **config})
    outputs, log = Outputs(), Log()
    loop = DeviceLoop(config, backend or Backend(config.period_s), outputs, log)
    return loop, outputs, log


def test_the_module_needs_no_rclpy():
    code = 'import sys, haptic_driver.device_loop; print("rclpy" in sys.modules)'
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == 'False'


def test_lockstep_steps_only_when_answered_and_applies_the_answer():
    loop, outputs, _ = make(mode='lockstep', max_steps=50, command_timeout=0.005,
                            engagement_ramp_time=0.0)
    loop.set_active(True)

    def answer(t_ns):
        loop.submit_command(LEGS, [0.5] * 6, t_ns / 1e9, time.time())

    outputs.answer = answer
    loop.start()
    assert loop.finished.wait(10.0)
    loop.stop()
    stamps = [t for t, _ in outputs.samples]
    assert sorted(set(stamps)) == [k * 1_000_000 for k in range(1, 51)]
    assert outputs.clock[-1] == 50 * 1_000_000
    # every step after the first was driven by its answer, motors enabled
    applied = [sp for sp, enabled in loop.backend.calls[1:] if enabled]
    assert len(applied) >= 49 and all(np.allclose(sp, 0.5) for sp in applied)


def test_lockstep_ramps_the_commands_in_and_publishes_the_engagement():
    """The first answered steps apply a growing fraction of the command (20 ms ramp: 5 % a
    step), never the whole command at once; the state goes disengaged -> engaging ->
    engaged, each change published once."""
    loop, outputs, _ = make(mode='lockstep', max_steps=40, command_timeout=0.005,
                            engagement_ramp_time=0.02)
    loop.set_active(True)
    outputs.answer = lambda t_ns: loop.submit_command(LEGS, [2.0] * 6, t_ns / 1e9, time.time())
    loop.start()
    assert loop.finished.wait(10.0)
    loop.stop()
    applied = np.array([sp[0] for sp, enabled in loop.backend.calls[1:] if enabled])
    assert applied[0] <= 0.1 + 1e-9
    steps = np.diff(applied)
    assert np.all(steps >= -1e-12) and np.all(steps <= 2.0 * 0.05 + 1e-9)
    np.testing.assert_allclose(applied[-10:], 2.0)
    # (a loaded machine may take longer than the republish period: the same state again)
    changes = [s for i, s in enumerate(outputs.engagement)
               if i == 0 or s != outputs.engagement[i - 1]]
    assert changes == ['disengaged', 'engaging', 'engaged']


def test_the_engagement_is_published_again_while_it_does_not_change(monkeypatch):
    """Issue 13: published only on a change, a state another publisher put on the topic (or a
    lost message) stayed with the controller for good; now the driver's own follows within
    ENGAGEMENT_REPUBLISH_S."""
    from haptic_driver import device_loop

    monkeypatch.setattr(device_loop, 'ENGAGEMENT_REPUBLISH_S', 0.05)
    loop, outputs, _ = make(rate_hz=500.0, command_timeout=0.05, max_steps=200,
                            engagement_ramp_time=0.0)
    loop.set_active(True)
    outputs.answer = lambda t_ns: loop.submit_command(LEGS, [0.1] * 6, t_ns / 1e9, time.time())
    started = time.monotonic()
    loop.start()
    assert loop.finished.wait(10.0)
    loop.stop()
    elapsed = time.monotonic() - started
    assert outputs.engagement[-1] == 'engaged'
    engaged = outputs.engagement.count('engaged')
    assert engaged >= 3 and engaged >= 0.5 * elapsed / 0.05, (engaged, elapsed)
    assert engaged <= elapsed / 0.05 + 2  # not every cycle


def test_lockstep_republishes_an_unanswered_step():
    loop, outputs, _ = make(mode='lockstep', lockstep_republish_period=0.01)
    loop.start()
    time.sleep(0.2)
    loop.stop()
    assert {t for t, _ in outputs.samples} == {1_000_000}
    assert loop.counters['republished'] >= 5


def test_realtime_paces_and_the_watchdog_zeroes_the_currents():
    loop, outputs, _ = make(rate_hz=500.0, command_timeout=0.02, fade_time=0.01,
                            max_steps=200, engagement_ramp_time=0.02)
    loop.set_active(True)
    sent = []

    def answer(t_ns):
        if len(sent) < 50:  # answers for 0.1 s, then the controller goes silent
            sent.append(t_ns)
            loop.submit_command(LEGS, [1.0] * 6, t_ns / 1e9, time.time())

    outputs.answer = answer
    started = time.monotonic()
    loop.start()
    assert loop.finished.wait(10.0)
    loop.stop()
    assert time.monotonic() - started >= 0.35  # 200 periods of 2 ms, not a burst
    enabled = [sp for sp, en in loop.backend.calls if en]
    assert any(np.allclose(sp, 1.0) for sp in enabled)
    assert np.allclose(enabled[-1], 0.0)  # faded to zero after the silence
    values = DriverDiagnostics().values(loop.config, loop, 'active')
    assert values['cycles'] == 200 and values['commands_accepted'] >= 10
    assert values['watchdog_trips'] >= 1


def test_backend_errors_are_counted_not_fatal():
    loop, outputs, log = make(backend=Backend(1e-3, fail_after=3, error=BackendError))
    loop.start()
    time.sleep(0.2)
    loop.stop()
    assert loop.counters['backend_errors'] > 0 and not loop.failed.is_set()
    assert sum(level == 'error' for level, _ in log.lines) <= 1  # logged once a second
    assert loop.last_backend_error == 'board on fire'


def test_an_unexpected_error_stops_the_loop_and_is_reported():
    loop, _, log = make(backend=Backend(1e-3, fail_after=5))
    loop.start()
    assert loop.failed.wait(5.0)
    loop.stop()
    assert 'device loop failed: RuntimeError: board on fire' in loop.failure
    assert ('fatal', loop.failure) in log.lines
    values = DriverDiagnostics().values(loop.config, loop, 'active')
    assert status(values, failure=loop.failure, finished=False, lockstep=False) == (
        'ERROR', loop.failure)


def test_each_window_counts_the_answers_above_the_latency_target():
    # A run's p99 over many windows is then exact: at most 1 % of all answers above 1 ms.
    loop, _, _ = make()
    for latency_s in [0.2e-3] * 95 + [1.5e-3] * 4 + [1e-3]:  # 1 ms itself is on target
        loop.command_latency.add(latency_s)
    values = DriverDiagnostics().values(loop.config, loop, 'active')
    assert values['command_latency_samples'] == 100
    assert values['command_latency_over_1ms'] == 4
    assert values['command_latency_max_s'] == pytest.approx(1.5e-3)
    again = DriverDiagnostics().values(loop.config, loop, 'active')  # a new window
    assert again['command_latency_samples'] == 0 and again['command_latency_over_1ms'] == 0


@pytest.mark.parametrize(('state', 'expected'), [('inactive', 'WARN'), ('active', 'OK')])
def test_status_levels(state, expected):
    values = {'lifecycle_state': state, 'rate_hz': 1000.0, 'rate_hz_nominal': 1000.0,
              'watchdog_state': 'active'}
    assert status(values, failure='', finished=False, lockstep=False)[0] == expected


def test_default_config_is_the_declared_one():
    from haptic_driver.driver_config import DRIVER_NODE_PARAMETERS

    config = DriverConfig()
    assert config.rate_hz == DRIVER_NODE_PARAMETERS['rate_hz'].default
    assert config.udp.board_port == DRIVER_NODE_PARAMETERS['udp.board_port'].default
    assert config.period_ns == 1_000_000 and not config.lockstep
    with pytest.raises(AttributeError):
        config.rate_hz = 5.0


def test_stop_is_prompt_while_waiting_for_an_answer():
    loop, _, _ = make(mode='lockstep', lockstep_republish_period=5.0)
    loop.start()
    time.sleep(0.05)
    begin = time.monotonic()
    loop.stop()
    assert time.monotonic() - begin < 1.0
    assert not any(t.name == 'device_loop' for t in threading.enumerate())
