"""The runner's process group: a node that ended is noticed (session: only a failure; sim: any
end, since nothing in a graph that runs until Ctrl-C may finish)."""

from __future__ import annotations

import sys
import time

import pytest

from haptic_bringup.session import SessionError, _Graph


def _wait_ended(graph: _Graph) -> None:
    deadline = time.monotonic() + 20.0
    while any(proc.running() for _, proc in graph._procs):
        assert time.monotonic() < deadline
        time.sleep(0.05)


@pytest.fixture
def graph(tmp_path):
    g = _Graph(domain_id=0, log_dir=tmp_path)
    yield g
    g.stop()


def test_a_clean_exit_is_fine_for_a_session_but_not_for_a_running_graph(graph):
    graph.start('done', [sys.executable, '-c', 'pass'])
    # SIGINT as a node takes it, also when the tests run from a background shell (SIG_IGN)
    graph.start('runs', [sys.executable, '-c', 'import signal, time; signal.signal('
                         'signal.SIGINT, signal.default_int_handler); time.sleep(60)'])
    deadline = time.monotonic() + 20.0
    while graph._procs[0][1].running():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    graph.check_alive()  # exit status 0: a lockstep driver finishing its script
    with pytest.raises(SessionError, match='done exited with code 0'):
        graph.check_alive(exit_ok=False)


def test_a_failure_is_reported_either_way(graph):
    graph.start('fails', [sys.executable, '-c', 'raise SystemExit(3)'])
    _wait_ended(graph)
    for exit_ok in (True, False):
        with pytest.raises(SessionError, match='fails exited with code 3'):
            graph.check_alive(exit_ok=exit_ok)
