"""The state channel's content from the nodes' /diagnostics (ROS-free).

:class:`DiagnosticsBook` keeps the newest status of every diagnostic task (name -> level,
message, values as strings, receive time); :func:`summary` picks what a front end shows:
rates, the driver -> control latency, the safety state (watchdog, motor output, worst level)
and the counters of rejected, clamped or derated inputs. Everything else stays available under
``diagnostics`` in the state message.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import time

LEVELS = {0: 'ok', 1: 'warn', 2: 'error', 3: 'stale'}
STALE_AFTER_S = 3.0  # diagnostics come at ~1 Hz: three missed means the node is gone

# counters a front end shows (key in the node's /diagnostics values)
DRIVER_COUNTERS = ('commands_rejected', 'commands_clamped', 'watchdog_trips', 'late_answers',
                   'backend_errors', 'backend_timeouts', 'hand_targets_rejected',
                   'hand_targets_clamped')
CONTROL_COUNTERS = ('rejected_leg_states', 'rejected_servo_cf', 'wrench_limited_cycles',
                    'current_limited_cycles', 'derated_cycles', 'stroke_wall_cycles',
                    'workspace_wall_cycles', 'zero_current_cycles')
RENDERER_COUNTERS = ('rejected_inputs',)


@dataclass
class Status:
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]
    received: float  # monotonic [s]


@dataclass
class DiagnosticsBook:
    """Newest status per diagnostic task name."""

    statuses: dict[str, Status] = field(default_factory=dict)

    def update(self, name: str, level: int, message: str, hardware_id: str,
               values: dict[str, str], now: float | None = None) -> None:
        self.statuses[name] = Status(int(level), message, hardware_id, dict(values),
                                     time.monotonic() if now is None else now)

    def find(self, *fragments: str) -> Status | None:
        """The status whose name contains every fragment (the newest if several)."""
        found = [s for n, s in self.statuses.items() if all(f in n for f in fragments)]
        return max(found, key=lambda s: s.received) if found else None


def _float(values: dict[str, str], key: str) -> float | None:
    try:
        value = float(values[key])
    except (KeyError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _counters(status: Status | None, keys: tuple[str, ...]) -> dict[str, int]:
    if status is None:
        return {}
    out = {}
    for key in keys:
        value = _float(status.values, key)
        if value is not None:
            out[key] = int(value)
    return out


def summary(book: DiagnosticsBook, now: float | None = None) -> dict:
    """Rates [Hz], latency [ms], safety and counters from the newest diagnostics."""
    now = time.monotonic() if now is None else now
    driver = book.find(': device')
    control = book.find('control_node')
    renderer = book.find('virtual_env')
    nodes = {'driver': driver, 'control': control, 'virtual_env': renderer}
    rates = {}
    if driver is not None:
        rates['driver_hz'] = _float(driver.values, 'rate_hz')
    if control is not None:
        rates['control_hz'] = _float(control.values, 'loop_rate_hz')
    if renderer is not None:
        cycles = _float(renderer.values, 'cycles_in_window')
        rates['virtual_env_hz'] = cycles  # a 1 s window
    latency = {}
    if driver is not None:
        for key, out in (('command_latency_median_s', 'command_median_ms'),
                         ('command_latency_p99_s', 'command_p99_ms'),
                         ('command_latency_max_s', 'command_max_ms')):
            value = _float(driver.values, key)
            latency[out] = None if value is None else 1e3 * value
        # counts of the window, so a run's p99 over many windows is exact (diagnostics.py)
        for key, out in (('command_latency_samples', 'command_samples'),
                         ('command_latency_over_1ms', 'command_over_1ms')):
            value = _float(driver.values, key)
            latency[out] = None if value is None else int(value)
    worst = 0
    messages = []
    for label, status in nodes.items():
        if status is None:
            worst = max(worst, 3)
            messages.append(f'{label}: no diagnostics')
            continue
        level = status.level
        if now - status.received > STALE_AFTER_S:
            level = 3
            messages.append(f'{label}: diagnostics stale')
        elif level:
            messages.append(f'{label}: {status.message}')
        worst = max(worst, level)
    safety = {'level': LEVELS.get(worst, 'error'), 'messages': messages}
    if driver is not None:
        safety['watchdog_state'] = driver.values.get('watchdog_state')
        safety['motor_output_enabled'] = driver.values.get('motor_output_enabled') == 'true'
        safety['lifecycle_state'] = driver.values.get('lifecycle_state')
    return {
        'rates': rates,
        'latency': latency,
        'safety': safety,
        'counters': {'driver': _counters(driver, DRIVER_COUNTERS),
                     'control': _counters(control, CONTROL_COUNTERS),
                     'virtual_env': _counters(renderer, RENDERER_COUNTERS)},
    }


def all_values(book: DiagnosticsBook) -> dict[str, dict]:
    """Every status, for the state message's ``diagnostics`` (level, message, values)."""
    return {name: {'level': LEVELS.get(s.level, 'error'), 'message': s.message,
                   'values': s.values} for name, s in book.statuses.items()}
