"""System-test fixtures: the installed node executables as processes of their own.

``start_node(package, executable, *ros_args)`` starts ``lib/<package>/<executable>`` on the
test's reserved ROS domain (``ros_domain_id``, from the top-level conftest.py) in the
``/haptic`` namespace unless told otherwise, its output in a log file under the test's
tmp_path; every process it started is stopped (SIGINT, then SIGKILL) when the test ends.
``start_module_node`` is the same for a graph shared by a module's tests (its own domain,
``module_ros_domain_id``), stopped when the module ends.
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


class NodeStarter:
    """Starts installed executables on one domain, logs in ``log_dir``; :meth:`stop_all`."""

    def __init__(self, domain_id: int, log_dir) -> None:
        self.domain_id = domain_id
        self.log_dir = log_dir
        self.started: list[NodeProcess] = []
        self._counter = itertools.count()

    def __call__(self, package: str, name: str, *ros_args: str,
                 namespace: str | None = NAMESPACE, domain_id: int | None = None) -> NodeProcess:
        command = [installed(package, name), '--ros-args']
        if namespace:
            command += ['-r', f'__ns:={namespace}']
        proc = NodeProcess([*command, *ros_args],
                           domain_id=self.domain_id if domain_id is None else domain_id,
                           log_path=self.log_dir / f'{name}_{next(self._counter)}.log')
        self.started.append(proc)
        return proc

    def stop_all(self) -> None:
        for proc in reversed(self.started):
            proc.stop()


@pytest.fixture
def start_node(ros_domain_id, tmp_path):
    starter = NodeStarter(ros_domain_id, tmp_path)
    yield starter
    starter.stop_all()


@pytest.fixture(scope='module')
def module_ros_domain_id():
    """A ROS domain reserved for one test module (a graph shared by its tests)."""
    from haptic_common.domain import reserve_domain_id

    with reserve_domain_id() as reservation:
        yield reservation.domain_id


@pytest.fixture(scope='module')
def start_module_node(module_ros_domain_id, tmp_path_factory):
    """``start_node`` for a module-scoped graph: processes stopped when the module ends."""
    starter = NodeStarter(module_ros_domain_id, tmp_path_factory.mktemp('nodes'))
    yield starter
    starter.stop_all()
