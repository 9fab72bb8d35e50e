"""UdpBackend against the fake board (in a thread and as a process) and a scripted peer.

Only 127.0.0.1 and ports picked by the OS (bind port 0). Timing is never asserted tightly:
loops run until a condition holds or a generous deadline passes, so a loaded 2-core machine
only makes them slower.
"""

from collections.abc import Callable, Iterator
import json
import os
from pathlib import Path
import selectors
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from haptic_driver.backend import (
    BackendStateError,
    BoardTimeoutError,
    DeviceBackend,
    InvalidSetpointError,
    LegSample,
)
from haptic_driver.fake_board import FakeBoard, FakeBoardConfig
from haptic_driver.udp_backend import UdpBackend, UdpBackendConfig
from haptic_driver.udp_protocol import (
    StatePacket,
    StatusFlags,
    decode_command,
    encode_state,
)

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
SETPOINTS_A = np.array([0.5, -0.5, 0.25, -0.25, 0.0, 1.0])
FAULTS = {'drop_probability': 0.05, 'reorder_probability': 0.02, 'corrupt_probability': 0.01}


def wait_until(condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.002)
    return condition()


def run_loop(backend: UdpBackend, duration_s: float, setpoints=SETPOINTS_A, enabled=True):
    """Exchange about once per ms for duration_s; returns the last sample."""
    sample = None
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        sample = backend.exchange(setpoints, enabled)
        time.sleep(0.001)
    return sample


def drain_until_quiet(backend: UdpBackend) -> dict:
    """After the board stopped: exchange until no further datagram arrives."""

    def total():
        stats = backend.statistics()
        return stats['packets_received'] + stats['malformed']

    last = -1
    while total() != last:
        last = total()
        time.sleep(0.1)
        backend.exchange(np.zeros(6), False)
    return backend.statistics()


@pytest.fixture
def make_board() -> Iterator[Callable[..., FakeBoard]]:
    boards = []

    def make(**kwargs) -> FakeBoard:
        board = FakeBoard(FakeBoardConfig(port=kwargs.pop('port', 0), **kwargs)).start()
        boards.append(board)
        return board

    yield make
    for board in boards:
        board.stop()


@pytest.fixture
def make_backend() -> Iterator[Callable[..., UdpBackend]]:
    backends = []

    def make(board_port: int, start: bool = True, **kwargs) -> UdpBackend:
        kwargs.setdefault('timeout_s', 2.0)  # generous: a loaded CI machine stalls threads
        kwargs.setdefault('connect_timeout_s', 5.0)
        backend = UdpBackend(UdpBackendConfig(board_port=board_port, local_port=0, **kwargs))
        backends.append(backend)
        if start:
            backend.start()
        return backend

    yield make
    for backend in backends:
        backend.close()


def assert_fault_counters(host: dict, board: dict) -> None:
    """Host counters against what the board injected, with a small tolerance."""
    slack = 3 + board['generated'] // 100  # startup packets, real loss under heavy load
    assert board['dropped'] > 0 and board['corrupted'] > 0 and board['reordered'] > 0
    assert board['corrupted'] - slack <= host['malformed'] <= board['corrupted']
    assert (
        host['malformed']
        == host['malformed_crc']
        + host['malformed_magic']
        + host['malformed_version']
        + host['malformed_type']
        + host['malformed_length']
    )
    assert abs(host['reordered'] - board['reordered']) <= slack
    expected_lost = board['dropped'] + board['corrupted']
    assert abs(host['lost'] - expected_lost) <= slack
    assert abs(host['packets_received'] + host['malformed'] - board['sent']) <= slack
    assert host['duplicates'] == 0
    assert host['packets_accepted'] + host['reordered'] == host['packets_received']


# -- with the fake board in a thread -----------------------------------------------------------


def test_is_a_device_backend():
    assert issubclass(UdpBackend, DeviceBackend)
    assert UdpBackend().period_s == pytest.approx(0.001)


def test_exchange_before_start_raises():
    with pytest.raises(BackendStateError):
        UdpBackend().exchange(np.zeros(6), False)


def test_commands_reach_board_and_currents_follow(make_board, make_backend):
    board = make_board()
    backend = make_backend(board.address[1])
    first = backend.exchange(np.zeros(6), False)
    assert isinstance(first, LegSample)
    np.testing.assert_allclose(first.positions_m, 0.065, atol=1e-5)  # fake board home

    def board_has_setpoints() -> bool:
        backend.exchange(SETPOINTS_A, True)
        time.sleep(0.001)
        command = board.last_command()
        return (
            command is not None
            and command.enable
            and np.allclose(command.current_setpoints_a, SETPOINTS_A)
        )

    assert wait_until(board_has_setpoints)

    def currents_follow() -> bool:
        sample = backend.exchange(SETPOINTS_A, True)
        time.sleep(0.001)
        return np.allclose(sample.currents_a, SETPOINTS_A, atol=1e-3)

    assert wait_until(currents_follow)
    sample = run_loop(backend, 0.05)
    moved = sample.positions_m - 0.065
    # Each leg moves in the direction of its current (leg 4 has none and stays put).
    assert np.all(np.sign(moved[[0, 2, 5]]) > 0) and np.all(np.sign(moved[[1, 3]]) < 0)
    assert moved[4] == pytest.approx(0.0, abs=1e-5)
    assert backend.statistics()['status_flags'] & StatusFlags.ENABLED
    assert board.last_command().state_echo > 0  # the host echoes state sequences

    # Disabled: zeros go out whatever the set-points, and the currents decay to zero.
    def currents_zero() -> bool:
        sample = backend.exchange(SETPOINTS_A, False)
        time.sleep(0.001)
        return np.allclose(sample.currents_a, 0.0, atol=1e-6)

    assert wait_until(currents_zero)
    command = board.last_command()
    assert not command.enable and command.current_setpoints_a == (0.0,) * 6
    stats = backend.statistics()
    assert stats['lost'] == stats['malformed'] == stats['reordered'] == 0
    assert stats['commands_sent'] > 0 and stats['packets_accepted'] > 0


def test_setpoints_are_clipped_and_invalid_ones_rejected(make_board, make_backend):
    board = make_board()
    backend = make_backend(board.address[1], max_current_a=2.0)
    backend.exchange(np.full(6, 20.0), True)
    assert wait_until(lambda: board.last_command() is not None and board.last_command().enable)
    assert board.last_command().current_setpoints_a == (2.0,) * 6
    assert backend.statistics()['clipped_setpoints'] == 1
    for bad in (np.array([np.nan, 0, 0, 0, 0, 0]), np.zeros(5)):
        with pytest.raises(InvalidSetpointError):
            backend.exchange(bad, True)
    # ... and a safe command went out instead
    assert wait_until(lambda: not board.last_command().enable)
    assert board.last_command().current_setpoints_a == (0.0,) * 6


def test_loss_reorder_corruption_counted(make_board, make_backend):
    board = make_board(seed=3, **FAULTS)
    backend = make_backend(board.address[1])
    run_loop(backend, 1.5)
    board.stop()  # flushes a held (reordered) packet
    host = drain_until_quiet(backend)
    assert_fault_counters(host, board.statistics())


def test_timeout_raises_and_board_restart_recovers(make_board, make_backend):
    board = make_board()
    port = board.address[1]
    backend = make_backend(port, timeout_s=0.1)
    run_loop(backend, 0.2)
    old_sequence = backend.statistics()['last_sequence']
    board.stop()

    raised = []

    def times_out() -> bool:
        try:
            backend.exchange(SETPOINTS_A, True)
        except BoardTimeoutError as exc:
            raised.append(exc)
            return True
        return False

    assert wait_until(times_out)
    assert 'no state packet' in str(raised[0])
    assert backend.statistics()['timeouts'] == 1
    with pytest.raises(BoardTimeoutError):  # keeps raising while the board is silent
        backend.exchange(np.zeros(6), False)
    assert backend.statistics()['timeouts'] == 1  # one episode

    # A restarted board counts from 0 again: the backend resynchronises instead of dropping
    # its packets as old.
    make_board(port=port)

    samples = []

    def recovers() -> bool:
        try:
            samples.append(backend.exchange(np.zeros(6), False))
        except BoardTimeoutError:
            return False
        return True

    assert wait_until(recovers)
    stats = backend.statistics()
    assert stats['resyncs'] == 1 and stats['timeouts'] == 1
    assert stats['last_sequence'] < old_sequence  # the new board's numbering was taken
    sample = run_loop(backend, 0.05, enabled=False)  # and it flows normally again
    assert sample.sequence > samples[0].sequence


def test_start_times_out_without_board(make_backend):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(('127.0.0.1', 0))  # a port that exists but never answers
        backend = make_backend(silent.getsockname()[1], start=False, connect_timeout_s=0.2)
        with pytest.raises(BoardTimeoutError, match='within 0.2 s'):
            backend.start()
        with pytest.raises(BackendStateError):  # start() cleaned up after itself
            backend.exchange(np.zeros(6), False)


def test_board_watchdog_is_reported(make_board, make_backend):
    board = make_board(watchdog_s=0.05)
    backend = make_backend(board.address[1])
    run_loop(backend, 0.05)
    time.sleep(0.3)  # the host goes quiet: the board zeroes the currents on its own
    sample = backend.exchange(SETPOINTS_A, True)
    assert backend.statistics()['watchdog_packets'] > 0
    assert sample.currents_a.shape == (6,)


# -- against a scripted peer: exact bookkeeping ------------------------------------------------


class ScriptedBoard:
    """A bare socket playing the board, sending exactly the packets a test asks for."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(10.0)
        self.port = self.sock.getsockname()[1]
        self.host_address = None

    def answer_first_command(self, packet: StatePacket) -> threading.Thread:
        def answer():
            data, self.host_address = self.sock.recvfrom(2048)
            decode_command(data)
            self.send(packet)

        thread = threading.Thread(target=answer, daemon=True)
        thread.start()
        return thread

    def send(self, packet: StatePacket) -> None:
        self.sock.sendto(encode_state(packet), self.host_address)

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.host_address)


def state(sequence: int, time_us: int = 0, counts=(0,) * 6) -> StatePacket:
    return StatePacket(sequence, time_us, tuple(counts), (0.0,) * 6, 0, 0)


@pytest.fixture
def scripted(make_backend):
    board = ScriptedBoard()

    def connect(first: StatePacket, **kwargs) -> UdpBackend:
        thread = board.answer_first_command(first)
        backend = make_backend(board.port, **kwargs)
        thread.join()
        return backend

    yield board, connect
    board.sock.close()


def feed(board: ScriptedBoard, backend: UdpBackend, packets) -> LegSample:
    """Send packets (StatePacket or raw bytes) and exchange until all were read."""
    before = backend.statistics()
    for packet in packets:
        if isinstance(packet, bytes):
            board.send_raw(packet)
        else:
            board.send(packet)

    def arrived():
        stats = backend.statistics()
        return (
            stats['packets_received']
            + stats['malformed']
            - before['packets_received']
            - before['malformed']
        ) >= len(packets)

    sample = backend.exchange(np.zeros(6), False)
    while not arrived():
        time.sleep(0.002)
        sample = backend.exchange(np.zeros(6), False)
    return sample


def test_sequence_bookkeeping(scripted):
    board, connect = scripted
    backend = connect(state(0))
    sample = feed(board, backend, [state(1), state(2), state(2)])
    assert sample.sequence == 2 and backend.statistics()['duplicates'] == 1
    sample = feed(board, backend, [state(5), state(3)])  # 3 and 4 missing, then 3 late
    stats = backend.statistics()
    assert sample.sequence == 5
    assert stats['lost'] == 1 and stats['reordered'] == 1
    feed(board, backend, [state(3), state(1)])  # seen before: duplicates, not reordered
    stats = backend.statistics()
    assert stats['duplicates'] == 3 and stats['reordered'] == 1 and stats['lost'] == 1
    # The same sample comes back while nothing new arrives.
    again = backend.exchange(np.zeros(6), False)
    assert again is sample and backend.statistics()['stale_periods'] >= 1
    with pytest.raises(ValueError):
        again.positions_m[0] = 1.0  # samples are read-only


def test_sequence_wrap_is_not_loss(scripted):
    board, connect = scripted
    top = (1 << 32) - 2
    backend = connect(state(top))
    sample = feed(board, backend, [state(top + 1), state(0), state(1)])
    stats = backend.statistics()
    assert sample.sequence == 1
    assert stats['lost'] == stats['reordered'] == stats['duplicates'] == stats['resyncs'] == 0
    assert stats['packets_accepted'] == 4
    feed(board, backend, [state(top + 1)])  # from before the wrap: old, not new
    assert backend.statistics()['duplicates'] == 1


def test_malformed_datagrams_are_dropped_and_counted(scripted):
    board, connect = scripted
    backend = connect(state(0))
    good = encode_state(state(1))
    flipped = bytearray(good)
    flipped[30] ^= 4
    sample = feed(board, backend, [b'junk', good[:-1], bytes(flipped), good])
    stats = backend.statistics()
    assert sample.sequence == 1
    assert stats['malformed'] == 3
    assert stats['malformed_length'] == 2 and stats['malformed_crc'] == 1


def test_velocity_differences_board_timestamps(scripted):
    board, connect = scripted
    backend = connect(state(0, 0, (6500,) * 6))
    sample = feed(board, backend, [state(1, 1000, (6600,) * 6)])  # +1 mm in 1 ms
    np.testing.assert_allclose(sample.velocities_m_s, 1.0)
    np.testing.assert_allclose(sample.positions_m, 0.066)
    assert sample.stamp_s == pytest.approx(1e-3)
    # Packet 2 lost: the difference spans the 2 ms between the board stamps.
    sample = feed(board, backend, [state(3, 3000, (6800,) * 6)])
    np.testing.assert_allclose(sample.velocities_m_s, 1.0)
    assert backend.statistics()['lost'] == 1


def test_position_offsets_and_resolution(scripted):
    board, connect = scripted
    offsets = (0.0, 0.01, -0.01, 0.0, 0.0, 0.0)
    backend = connect(state(0, 0, (100,) * 6), counts_per_metre=1e4, position_offsets_m=offsets)
    sample = backend.exchange(np.zeros(6), False)
    np.testing.assert_allclose(sample.positions_m, 0.01 + np.array(offsets))


# -- with the fake board as a separate process -------------------------------------------------


def test_fake_board_process(make_backend):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [str(PACKAGE_ROOT), *filter(None, [env.get('PYTHONPATH')])]
    )
    process = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'haptic_driver.fake_board',
            '--port',
            '0',
            '--rate',
            '1000',
            '--drop',
            '0.05',
            '--reorder',
            '0.02',
            '--corrupt',
            '0.01',
            '--seed',
            '7',
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        with selectors.DefaultSelector() as selector:
            selector.register(process.stdout, selectors.EVENT_READ)
            assert selector.select(timeout=20.0), 'fake board did not report its port'
        line = process.stdout.readline()
        assert line.startswith('fake_board listening on 127.0.0.1:'), line
        port = int(line.rsplit(':', 1)[1])
        backend = make_backend(port)

        def currents_follow() -> bool:
            sample = backend.exchange(SETPOINTS_A, True)
            time.sleep(0.001)
            return np.allclose(sample.currents_a, SETPOINTS_A, atol=1e-3)

        assert wait_until(currents_follow)
        run_loop(backend, 1.0)
        process.send_signal(signal.SIGTERM)
        stdout, stderr = process.communicate(timeout=20.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    stats_line = stdout.strip().splitlines()[-1]
    assert stats_line.startswith('fake_board stats ')
    board = json.loads(stats_line.removeprefix('fake_board stats '))
    host = drain_until_quiet(backend)
    assert board['commands_received'] > 0 and board['commands_malformed'] == 0
    assert_fault_counters(host, board)
