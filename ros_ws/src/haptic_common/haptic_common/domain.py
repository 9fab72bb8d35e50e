"""ROS domain ids that no other run on this machine uses at the same time (ROS-free).

Tests, benchmarks and the session each run their graph on a domain id of its own, so that
concurrent runs do not see each other's topics. A random id alone collides now and then; a
reservation holds an exclusive lock (``flock``) on ``<lock_dir>/<id>.lock`` for as long as
it is open, and the kernel drops the lock when the process dies, so a crashed run leaves no
stale reservation behind.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
import random
import tempfile

DOMAIN_IDS = range(1, 201)
"""Ids handed out: 1-200 (0 is everybody's default; Fast DDS accepts up to 232)."""
LOCK_DIR = Path(tempfile.gettempdir()) / 'haptic6_ros_domains'


class DomainsExhaustedError(RuntimeError):
    """Every domain id of the range is reserved by another run."""


class DomainReservation:
    """One reserved domain id; release it (or leave the ``with`` block) when the run ends."""

    def __init__(self, domain_id: int, fd: int) -> None:
        self.domain_id = domain_id
        self._fd: int | None = fd

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)  # closing drops the lock

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> DomainReservation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:
        self.release()


def reserve_domain_id(ids: range = DOMAIN_IDS, lock_dir: Path = LOCK_DIR) -> DomainReservation:
    """Reserve a free domain id of ``ids``, trying them from a random start."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    start = random.randrange(len(ids))
    for k in range(len(ids)):
        domain_id = ids[(start + k) % len(ids)]
        fd = os.open(lock_dir / f'{domain_id}.lock', os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainReservation(domain_id, fd)
    raise DomainsExhaustedError(f'all {len(ids)} ROS domain ids in {lock_dir} are reserved')
