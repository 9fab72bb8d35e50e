"""What the driver reports on /diagnostics, ROS-free: the values and the status they give.

:class:`DriverDiagnostics` turns the device loop's state into name -> value pairs (rates,
jitter, counters of every rejected, clamped or late input, the backend's own statistics) once
per diagnostics period, and :func:`status` into a level and a message. The node only wraps
them in a diagnostic_msgs/DiagnosticArray.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .device_loop import zero_counters
from .driver_config import NS_PER_S, DriverConfig

OK, WARN, ERROR = 'OK', 'WARN', 'ERROR'
LATENCY_TARGET_S = 1e-3
"""The answer latency the real-time graph is held to at its p99 (issue 17): each window
reports how many answers took longer, so a run's p99 over many windows is known exactly
(at most 1 % of the answers above it), not only each window's."""


class DriverDiagnostics:
    """The windowed diagnostics of one node (steps per wall second since the last report)."""

    def __init__(self) -> None:
        self._wall_last = time.monotonic()
        self._steps_last = 0

    def values(self, config: DriverConfig, loop: Any, lifecycle_state: str) -> dict[str, Any]:
        """Everything /diagnostics reports (``loop``: the DeviceLoop, None when unconfigured)."""
        values: dict[str, Any] = {
            'lifecycle_state': lifecycle_state,
            'motor_output_enabled': bool(loop is not None and loop.active),
            'backend': config.backend,
            'mode': config.mode,
            'rate_hz_nominal': config.rate_hz,
        }
        now = time.monotonic()
        if loop is not None:
            with loop.stats_lock:
                stats = loop.monitor.report()
                counters = dict(loop.counters)
        else:
            stats, counters = None, zero_counters()
        wall = max(now - self._wall_last, 1e-9)
        values['steps_per_wall_second'] = (counters['cycles'] - self._steps_last) / wall
        self._wall_last = now
        self._steps_last = counters['cycles']
        if stats is not None:
            values['rate_hz'] = stats.rate_hz
            values['period_mean_s'] = stats.mean_period_s
            values['period_jitter_std_s'] = stats.std_period_s
            values['period_min_s'] = stats.min_period_s
            values['period_max_s'] = stats.max_period_s
            values['period_max_abs_jitter_s'] = stats.max_abs_jitter_s
            values['period_p99_abs_jitter_s'] = stats.p99_abs_jitter_s
            values['late_periods'] = stats.late_periods
        values.update(counters)
        if loop is None:
            return values
        if loop.pacer is not None and not config.lockstep:
            values.update({f'pacer.{k}': v for k, v in loop.pacer.statistics().items()})
            values.update({f'loop_time.{k}': v for k, v in loop.loop_time.items()})
        if loop.last_sample_ns is not None:
            values['sample_time_s'] = loop.last_sample_ns / NS_PER_S
        if not config.lockstep:
            latency = loop.command_latency
            values['command_latency_median_s'] = latency.percentile(50)
            values['command_latency_p99_s'] = latency.percentile(99)
            kept = latency.values()
            values['command_latency_max_s'] = float(kept.max(initial=0.0))
            values['command_latency_samples'] = int(kept.size)
            values['command_latency_over_1ms'] = int(np.count_nonzero(kept > LATENCY_TARGET_S))
            latency.clear()
        values.update(loop.gate.statistics())
        values.update(loop.guard.statistics())
        values['current_clamps'] = values['commands_clamped']
        if loop.last_backend_error:
            values['last_backend_error'] = loop.last_backend_error
        try:
            values.update({f'backend.{k}': v for k, v in loop.backend.statistics().items()})
        except Exception as exc:  # noqa: BLE001 - diagnostics must not kill the node
            values['backend.statistics_error'] = str(exc)
        return values


def status(values: dict[str, Any], *, failure: str, finished: bool,
           lockstep: bool) -> tuple[str, str]:
    """(level, message) of the values: an error, a warning, or running."""
    level, message = OK, 'running'
    state = values['lifecycle_state']
    if failure:
        level, message = ERROR, failure
    elif state != 'active':
        level, message = WARN, f'{state}: motor output disabled'
    elif values.get('watchdog_state') in ('idle', 'fading', 'zero'):
        level, message = WARN, (
            f"watchdog {values['watchdog_state']}: no valid current_command, currents zero")
    elif (not lockstep and math.isfinite(values.get('rate_hz', math.nan))
          and values['rate_hz'] < 0.9 * values['rate_hz_nominal']):
        level, message = WARN, f"rate {values['rate_hz']:.1f} Hz low"
    if finished:
        message = 'finished (max_steps/duration reached)'
    return level, message


def format_value(value: Any) -> str:
    """A diagnostics value as text (bools lower case, floats exact)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)
