"""Start an installed node executable as a process of its own, and stop it (ROS-free).

The session and the system tests run the real graph this way: each node its own process on
the run's ROS domain, its output in a log file, stopped with SIGINT (what Ctrl-C sends, so
the node shuts down as a user's would) and killed only if it does not exit in time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path
import signal
import subprocess

STOP_TIMEOUT_S = 15.0


class ExecutableNotFoundError(FileNotFoundError):
    """The package is not installed, or installs no such executable."""


def executable(package: str, name: str) -> Path:
    """``lib/<package>/<name>`` of the installed package (what ``ros2 run`` starts)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        path = Path(get_package_prefix(package)) / 'lib' / package / name
    except (PackageNotFoundError, ValueError) as exc:
        raise ExecutableNotFoundError(f'{package} is not installed (make setup): {exc}') from exc
    if not path.is_file():
        raise ExecutableNotFoundError(f'{path} not found: build the workspace (make setup)')
    return path


class NodeProcess:
    """One node executable running as a child process, output to ``log_path``."""

    def __init__(self, command: Sequence[str], *, domain_id: int, log_path: Path,
                 env: Mapping[str, str] | None = None, new_session: bool = False) -> None:
        self.command = [str(c) for c in command]
        self.log_path = Path(log_path)
        environment = dict(os.environ if env is None else env)
        environment.update(ROS_DOMAIN_ID=str(domain_id), PYTHONUNBUFFERED='1')
        self._log = open(self.log_path, 'w')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(self.command, env=environment, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=new_session)

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def running(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself; raises subprocess.TimeoutExpired."""
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self._log.flush()

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGINT, then SIGKILL after ``timeout`` s; returns the exit status (idempotent)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    @property
    def log(self) -> str:
        """What the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors='replace')
