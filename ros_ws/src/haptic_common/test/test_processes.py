"""NodeProcess: environment, log, SIGINT first, SIGKILL when ignored; missing executables."""

import signal
import sys
import time

import pytest

from haptic_common.processes import ExecutableNotFoundError, NodeProcess, executable

LOOP = """
import os, signal, sys, time
print('domain', os.environ['ROS_DOMAIN_ID'], flush=True)
# as a node does it (run_node installs its handlers), also when the tests run from a
# background shell, which starts children with SIGINT ignored
signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[1] == 'ignore'
              else signal.default_int_handler)
while True:
    time.sleep(0.01)
"""


def _wait_for(proc, text, timeout=20.0):
    deadline = time.monotonic() + timeout
    while text not in proc.log and time.monotonic() < deadline:
        time.sleep(0.05)
    return text in proc.log


def test_sigint_stops_a_node_and_the_log_has_its_output(tmp_path):
    proc = NodeProcess([sys.executable, '-c', LOOP, 'obey'], domain_id=42,
                       log_path=tmp_path / 'a.log')
    assert _wait_for(proc, 'domain 42')
    assert proc.stop(timeout=10) in (1, -signal.SIGINT)  # KeyboardInterrupt, or the signal
    assert proc.stop() == proc.returncode  # idempotent


def test_a_process_that_ignores_sigint_is_killed(tmp_path):
    proc = NodeProcess([sys.executable, '-c', LOOP, 'ignore'], domain_id=1,
                       log_path=tmp_path / 'b.log')
    assert _wait_for(proc, 'domain 1')  # the handler is installed right after
    time.sleep(0.2)
    assert proc.stop(timeout=0.5) == -signal.SIGKILL


def test_missing_executable_is_named():
    with pytest.raises(ExecutableNotFoundError, match='no_such_node'):
        executable('haptic_common', 'no_such_node')
