"""Real-time scheduling of a node's threads (Linux; ROS-free).

The driver's device loop runs SCHED_FIFO with 1 us timer slack; the driver's other threads
and the whole control process run SCHED_FIFO one level lower, so the path driver -> control
-> driver is not queued behind other processes on a 2-core machine (README, benchmarks).
virtual_env's render path (its input thread and DDS threads) runs SCHED_FIFO below them, so
that a pose is rendered before the normally scheduled recorder and observers take the core.
A CPU affinity (:func:`parse_cpu_list`, :func:`try_cpu_affinity`; the nodes' ``cpu_affinity``
parameter) keeps that sequential round trip on one core and leaves the other cores to the
other processes (virtual_env's normally scheduled threads, the recorder, observers).
"""

from __future__ import annotations

import os
import sys
from typing import Protocol


class Logger(Protocol):
    def warning(self, message: str) -> object: ...


_PR_SET_NAME = 15  # linux/prctl.h
_PR_SET_TIMERSLACK = 29


def _prctl(option: int, value) -> bool:
    if not sys.platform.startswith('linux'):
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(option, value, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_thread_name(name: str) -> bool:
    """Name the calling thread for the OS (``/proc/<pid>/task/<tid>/comm``, ``top -H``; at
    most 15 bytes). True when set."""
    import ctypes

    return _prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]))


def set_timer_slack(slack_s: float) -> bool:
    """Set the calling thread's timer slack (Linux; normal threads default to 50 us, by which
    every sleep may overshoot). True when set; False where not supported."""
    import ctypes

    return _prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(max(1, round(slack_s * 1e9))))


def set_fifo_priority(priority: int, *, whole_process: bool = False,
                      except_threads: frozenset[int] = frozenset()) -> None:
    """SCHED_FIFO ``priority`` (1-99) for the calling thread, or for every thread the process
    has now (DDS threads included; threads started later inherit it from their creator) but
    those whose native ids are in ``except_threads``.

    Raises OSError (e.g. not permitted) or AttributeError (no SCHED_FIFO on this platform).
    """
    param = os.sched_param(priority)
    if not whole_process:
        os.sched_setscheduler(0, os.SCHED_FIFO, param)
        return
    for task in os.listdir('/proc/self/task'):
        if int(task) in except_threads:
            continue
        try:
            os.sched_setscheduler(int(task), os.SCHED_FIFO, param)
        except ProcessLookupError:
            pass  # the thread ended meanwhile


def set_normal_scheduling(thread_id: int = 0) -> bool:
    """SCHED_OTHER for a thread (native id; 0: the calling one), e.g. a worker started by a
    SCHED_FIFO thread, which inherits its policy. True when set (or already normal)."""
    try:
        os.sched_setscheduler(thread_id, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        return False
    return True


def try_fifo_priority(priority: int, logger: Logger, *, whole_process: bool = False,
                      what: str = 'this thread',
                      except_threads: frozenset[int] = frozenset()) -> bool:
    """:func:`set_fifo_priority` when ``priority > 0``; when the system refuses, log a warning
    and go on with normal scheduling. True when the priority was set."""
    if priority <= 0:
        return False
    try:
        set_fifo_priority(priority, whole_process=whole_process, except_threads=except_threads)
    except (OSError, AttributeError) as exc:
        logger.warning(f'SCHED_FIFO priority {priority} for {what} not permitted ({exc}); '
                       'running with normal scheduling')
        return False
    return True


class CpuListError(ValueError):
    """A CPU list that does not parse or names CPUs this process may not use."""


def allowed_cpus() -> set[int]:
    """The CPUs the calling thread may run on (all of them on non-Linux systems)."""
    try:
        return set(os.sched_getaffinity(0))
    except AttributeError:
        return set(range(os.cpu_count() or 1))


def parse_cpu_list(text: str, allowed: set[int] | None = None) -> set[int] | None:
    """A CPU list as ``taskset -c`` writes it (``'1'``, ``'0,2-3'``), or ``'last'`` (the
    highest-numbered allowed CPU) / ``'first'``; ``''`` gives None (keep the inherited
    affinity). Raises :class:`CpuListError` for bad syntax or CPUs not in ``allowed``
    (default: :func:`allowed_cpus`)."""
    text = text.strip()
    if not text:
        return None
    allowed = allowed_cpus() if allowed is None else allowed
    if text in ('last', 'first'):
        return {max(allowed) if text == 'last' else min(allowed)}
    cpus: set[int] = set()
    for part in text.split(','):
        lo, sep, hi = part.strip().partition('-')
        try:
            first, last = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise CpuListError(f'CPU list {text!r}: {part!r} is not a CPU number or a range '
                               "(e.g. '1', '0,2-3', 'last')") from None
        if first < 0 or last < first:
            raise CpuListError(f'CPU list {text!r}: bad range {part!r}')
        cpus.update(range(first, last + 1))
    missing = cpus - allowed
    if missing:
        raise CpuListError(f'CPU list {text!r}: CPU(s) {sorted(missing)} not available to this '
                           f'process (allowed: {sorted(allowed)})')
    return cpus


def set_cpu_affinity(cpus: set[int], *, whole_process: bool = True) -> None:
    """Restrict the calling thread, or every thread the process has now (threads started
    later inherit it from their creator), to ``cpus``. Raises OSError when refused."""
    if not whole_process:
        os.sched_setaffinity(0, cpus)
        return
    for task in os.listdir('/proc/self/task'):
        try:
            os.sched_setaffinity(int(task), cpus)
        except ProcessLookupError:
            pass  # the thread ended meanwhile


def try_cpu_affinity(spec: str, logger: Logger, *, what: str = 'this process') -> set[int] | None:
    """:func:`set_cpu_affinity` for the whole process from a :func:`parse_cpu_list` spec;
    an empty spec changes nothing. A bad spec raises :class:`CpuListError`; when the system
    refuses, a warning is logged and the affinity stays. Returns the CPUs set, or None."""
    cpus = parse_cpu_list(spec)
    if cpus is None:
        return None
    try:
        set_cpu_affinity(cpus)
    except (OSError, AttributeError) as exc:
        logger.warning(f'CPU affinity {sorted(cpus)} for {what} not set ({exc})')
        return None
    return cpus
