"""Real-time scheduling helpers: timer slack, SCHED_FIFO for a thread or a process."""

import sys
import threading

from haptic_common.realtime import set_timer_slack, try_fifo_priority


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
