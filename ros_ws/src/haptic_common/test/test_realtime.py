"""Real-time scheduling helpers: timer slack, SCHED_FIFO for a thread or a process."""

import sys
import threading

import pytest

from haptic_common.realtime import (
    CpuListError,
    allowed_cpus,
    parse_cpu_list,
    set_thread_name,
    set_timer_slack,
    try_cpu_affinity,
    try_fifo_priority,
)


class _Log:
    def __init__(self):
        self.messages = []

    def warning(self, message):
        self.messages.append(message)


def test_no_priority_asked_changes_nothing():
    log = _Log()
    assert try_fifo_priority(0, log) is False
    assert log.messages == []


def test_refused_priority_is_logged_and_scheduling_stays_normal(monkeypatch):
    def refuse(*_args):
        raise PermissionError(1, 'Operation not permitted')

    monkeypatch.setattr('os.sched_setscheduler', refuse)
    log = _Log()
    assert try_fifo_priority(7, log, what='the loop thread') is False
    assert len(log.messages) == 1
    assert 'priority 7 for the loop thread not permitted' in log.messages[0]


def test_timer_slack_can_be_set_on_linux():
    result = []
    thread = threading.Thread(target=lambda: result.append(set_timer_slack(1e-6)))
    thread.start()
    thread.join()
    assert result == [sys.platform.startswith('linux')]


def test_fifo_priority_for_the_whole_process_reaches_every_thread():
    """In a child process (never make the test runner real-time): every thread it has, and
    one started afterwards, ends up SCHED_FIFO at the priority."""
    import os
    import subprocess

    code = """
import os, threading, time
from haptic_common.realtime import set_fifo_priority
stop = threading.Event()
threading.Thread(target=stop.wait, daemon=True).start()
try:
    set_fifo_priority(3, whole_process=True)
except PermissionError:
    print('not permitted'); raise SystemExit(0)
late = threading.Thread(target=stop.wait, daemon=True)
late.start()
tasks = [int(t) for t in os.listdir('/proc/self/task')]
print(len(tasks), sorted({(os.sched_getscheduler(t), os.sched_getparam(t).sched_priority)
                          for t in tasks}))
stop.set()
"""
    if not sys.platform.startswith('linux'):
        return
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ), check=True).stdout.strip()
    if out == 'not permitted':
        return
    count, policies = out.split(' ', 1)
    assert int(count) >= 3
    assert policies == f'[({os.SCHED_FIFO}, 3)]'


@pytest.mark.parametrize(('text', 'cpus'), [
    ('', None), ('  ', None), ('1', {1}), ('0,2-3', {0, 2, 3}), ('1-1', {1}),
    ('last', {3}), ('first', {0}),
])
def test_cpu_lists_parse_as_taskset_writes_them(text, cpus):
    assert parse_cpu_list(text, allowed={0, 1, 2, 3}) == cpus


@pytest.mark.parametrize(('text', 'problem'), [
    ('x', 'not a CPU number'), ('1-', 'not a CPU number'), ('3-1', 'bad range'),
    ('-1', 'not a CPU number'), ('4', 'not available'), ('0,7', '[7]'),
])
def test_bad_cpu_lists_are_refused_with_the_reason(text, problem):
    with pytest.raises(CpuListError, match=problem.replace('[', r'\[').replace(']', r'\]')):
        parse_cpu_list(text, allowed={0, 1, 2, 3})


def test_empty_affinity_changes_nothing():
    log = _Log()
    before = allowed_cpus()
    assert try_cpu_affinity('', log) is None
    assert allowed_cpus() == before and log.messages == []


def test_refused_affinity_is_logged_and_kept(monkeypatch):
    def refuse(*_args):
        raise PermissionError(1, 'Operation not permitted')

    monkeypatch.setattr('os.sched_setaffinity', refuse)
    log = _Log()
    assert try_cpu_affinity('first', log, what='the driver') is None
    assert len(log.messages) == 1 and 'for the driver not set' in log.messages[0]


def test_affinity_for_the_whole_process_reaches_every_thread():
    """In a child process: every thread it has, and one started afterwards, runs on the one
    CPU asked for."""
    import os
    import subprocess

    code = """
import os, threading
from haptic_common.realtime import try_cpu_affinity
stop = threading.Event()
threading.Thread(target=stop.wait, daemon=True).start()
class Log:
    def warning(self, message): print('warning', message)
cpus = try_cpu_affinity('last', Log())
late = threading.Thread(target=stop.wait, daemon=True)
late.start()
tasks = [int(t) for t in os.listdir('/proc/self/task')]
print(len(tasks), sorted(cpus), sorted({tuple(sorted(os.sched_getaffinity(t))) for t in tasks}))
stop.set()
"""
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True, env=dict(os.environ)).stdout.split(maxsplit=1)
    last = max(allowed_cpus())
    assert int(out[0]) >= 3
    assert out[1].strip() == f'[{last}] [({last},)]'


def test_thread_name_is_what_the_os_shows():
    import os

    result = {}

    def named():
        result['set'] = set_thread_name('device_loop_with_a_long_name')
        result['comm'] = open(f'/proc/self/task/{threading.get_native_id()}/comm').read()

    thread = threading.Thread(target=named)
    thread.start()
    thread.join()
    if not sys.platform.startswith('linux'):
        assert result['set'] is False
        return
    assert result['set'] is True
    assert result['comm'].strip() == 'device_loop_wit'  # 15 bytes: the kernel's limit
    assert os.path.exists('/proc/self/task')
