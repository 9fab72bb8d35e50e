"""Real-time scheduling of a node's threads (Linux; ROS-free).

The driver's device loop runs SCHED_FIFO with 1 us timer slack; the driver's other threads
and the whole control process run SCHED_FIFO one level lower, so the path driver -> control
-> driver is not queued behind other processes on a 2-core machine (README, benchmarks).
"""

from __future__ import annotations

import os
import sys
from typing import Protocol


class Logger(Protocol):
    def warning(self, message: str) -> object: ...


_PR_SET_TIMERSLACK = 29  # linux/prctl.h


def set_timer_slack(slack_s: float) -> bool:
    """Set the calling thread's timer slack (Linux; normal threads default to 50 us, by which
    every sleep may overshoot). True when set; False where not supported."""
    if not sys.platform.startswith('linux'):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        nanoseconds = max(1, round(slack_s * 1e9))
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(nanoseconds), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_fifo_priority(priority: int, *, whole_process: bool = False) -> None:
    """SCHED_FIFO ``priority`` (1-99) for the calling thread, or for every thread the process
    has now (DDS threads included; threads started later inherit it from their creator).

    Raises OSError (e.g. not permitted) or AttributeError (no SCHED_FIFO on this platform).
    """
    param = os.sched_param(priority)
    if not whole_process:
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
        return
    for task in os.listdir('/proc/self/task'):
        try:
            os.sched_setscheduler(int(task), os.SCHED_FIFO, param)
        except ProcessLookupError:
            pass  # the thread ended meanwhile


def try_fifo_priority(priority: int, logger: Logger, *, whole_process: bool = False,
                      what: str = 'this thread') -> bool:
    """:func:`set_fifo_priority` when ``priority > 0``; when the system refuses, log a warning
    and go on with normal scheduling. True when the priority was set."""
    if priority <= 0:
        return False
    try:
        set_fifo_priority(priority, whole_process=whole_process)
    except (OSError, AttributeError) as exc:
        logger.warning(f'SCHED_FIFO priority {priority} for {what} not permitted ({exc}); '
                       'running with normal scheduling')
        return False
    return True
