"""Domain reservations: unique while held, also across processes, free again once released."""

import subprocess
import sys

import pytest

from haptic_common.domain import DomainsExhaustedError, reserve_domain_id


def test_held_ids_are_not_handed_out_again(tmp_path):
    ids = range(10, 14)
    held = [reserve_domain_id(ids, tmp_path) for _ in ids]
    assert sorted(r.domain_id for r in held) == list(ids)
    with pytest.raises(DomainsExhaustedError, match='all 4 ROS domain ids'):
        reserve_domain_id(ids, tmp_path)
    held[2].release()
    again = reserve_domain_id(ids, tmp_path)
    assert again.domain_id == held[2].domain_id


def test_another_process_sees_the_reservation(tmp_path):
    with reserve_domain_id(range(20, 22), tmp_path) as mine:
        code = ('from pathlib import Path; from haptic_common.domain import reserve_domain_id; '
                f'print(reserve_domain_id(range(20, 22), Path({str(tmp_path)!r})).domain_id)')
        other = int(subprocess.run([sys.executable, '-c', code], capture_output=True,
                                   text=True, check=True).stdout)
    assert {mine.domain_id, other} == {20, 21}
    assert not mine.held


def test_a_dead_process_leaves_no_reservation(tmp_path):
    code = ('from pathlib import Path; from haptic_common.domain import reserve_domain_id; '
            f'r = reserve_domain_id(range(30, 31), Path({str(tmp_path)!r})); print(r.domain_id)')
    subprocess.run([sys.executable, '-c', code], check=True, capture_output=True)
    assert reserve_domain_id(range(30, 31), tmp_path).domain_id == 30
