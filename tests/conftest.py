"""System-test fixtures: the installed node executables as processes of their own.

``start_node(package, executable, *ros_args)`` starts ``lib/<package>/<executable>`` on the
test's reserved ROS domain (``ros_domain_id``, from the top-level conftest.py) in the
``/haptic`` namespace unless told otherwise, its output in a log file under the test's
tmp_path; every process it started is stopped (SIGINT, then SIGKILL) when the test ends.
"""

from __future__ import annotations

import itertools

import pytest

from haptic_common.processes import ExecutableNotFoundError, NodeProcess, executable

NAMESPACE = '/haptic'


def installed(package: str, name: str):
    """Path of an installed executable, or skip the test (the workspace is not built)."""
    try:
        return executable(package, name)
    except ExecutableNotFoundError as exc:
        pytest.skip(f'{exc}')


@pytest.fixture
def start_node(ros_domain_id, tmp_path):
    started: list[NodeProcess] = []
    counter = itertools.count()

    def start(package: str, name: str, *ros_args: str, namespace: str | None = NAMESPACE,
              domain_id: int | None = None) -> NodeProcess:
        command = [installed(package, name), '--ros-args']
        if namespace:
            command += ['-r', f'__ns:={namespace}']
        proc = NodeProcess([*command, *ros_args],
                           domain_id=ros_domain_id if domain_id is None else domain_id,
                           log_path=tmp_path / f'{name}_{next(counter)}.log')
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()
