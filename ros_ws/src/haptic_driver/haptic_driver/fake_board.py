"""Fake real-time board: the UDP peer of :class:`haptic_driver.udp_backend.UdpBackend`.

Simulates a trivial device -- each leg an independent mass with viscous friction, driven by
the measured motor current times the force constant, stopped at the stroke ends -- and streams
STATE packets at a fixed rate while applying the newest COMMAND packet. Positions are
quantised to encoder counts. Like a real board it has a command watchdog: without a valid
command for ``watchdog_s`` the currents are forced to zero (status WATCHDOG).

Network faults are injected deterministically from ``seed`` (one pseudo-random draw set per
generated packet, so a given seed gives the same fault pattern): a packet is dropped, or else
has one bit flipped (corrupted), or else (if intact) is held back and sent after the next sent
packet (reordered). The board counts what it injected, so tests can check the host's counters.

Destination: a fixed ``send_to`` address, or (default) the source address of the newest valid
command -- so the board streams only once a host has spoken.

Command line (runs until SIGTERM/SIGINT; prints the bound address first, statistics as JSON
last)::

    python -m haptic_driver.fake_board --port 47801 --rate 1000 --drop 0.05 --reorder 0.02 \\
        --corrupt 0.01 --seed 1

In-process (tests): ``FakeBoard(FakeBoardConfig(port=0)).start()`` runs it in a thread;
``stop()`` ends it.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
import json
import math
import random
import signal
import socket
import sys
import threading
import time

import numpy as np

from .udp_protocol import (
    DEFAULT_COUNTS_PER_METRE,
    SEQUENCE_MODULUS,
    CommandPacket,
    MalformedPacketError,
    StatePacket,
    StatusFlags,
    decode_command,
    encode_state,
    sequence_newer,
)

N_LEGS = 6
_INT32_MAX = (1 << 31) - 1


@dataclass(frozen=True)
class FakeBoardConfig:
    """Fake board settings (SI units); device defaults from haptic_model's config/device.yaml."""

    host: str = '127.0.0.1'
    """Address to bind."""
    port: int = 47801
    """UDP port receiving commands; 0 picks a free one (read FakeBoard.address)."""
    send_to: tuple[str, int] | None = None
    """Fixed destination of state packets; None = source of the newest valid command."""
    rate_hz: float = 1000.0
    drop_probability: float = 0.0
    reorder_probability: float = 0.0
    corrupt_probability: float = 0.0
    seed: int = 0
    watchdog_s: float = 0.05
    """Zero the currents when no valid command arrived for this long [s]."""
    counts_per_metre: float = DEFAULT_COUNTS_PER_METRE
    moving_mass_kg: float = 0.520
    """Per leg: slider plus reflected motor inertia (Table I actuator mass)."""
    viscous_n_s_m: float = 1.5
    force_constant_n_a: float = 0.0302 / 0.00607
    """Motor torque constant / capstan radius [N/A]."""
    stroke_m: tuple[float, float] = (0.0, 0.130)
    initial_position_m: float = 0.065
    current_time_constant_s: float = 1e-4
    """First-order lag of the current loop (analogue amplifier, ~10 kHz bandwidth)."""
    max_current_a: float = 8.0
    max_catch_up_periods: int = 20
    """When this far behind schedule (loaded machine), skip ahead instead of bursting."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError('rate_hz must be > 0')
        for name in ('drop_probability', 'reorder_probability', 'corrupt_probability'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f'{name} must be in [0, 1]')
        if not self.stroke_m[0] <= self.initial_position_m <= self.stroke_m[1]:
            raise ValueError('initial_position_m must lie within stroke_m')


class FakeDevice:
    """The six-leg physics of the fake board (no networking)."""

    def __init__(self, config: FakeBoardConfig) -> None:
        self.config = config
        self.positions_m = np.full(N_LEGS, config.initial_position_m)
        self.velocities_m_s = np.zeros(N_LEGS)
        self.currents_a = np.zeros(N_LEGS)

    def step(self, current_setpoints_a: np.ndarray, dt_s: float) -> bool:
        """Advance by dt_s with the given (already limited) set-points; True if at a limit."""
        cfg = self.config
        # Exact discretisation of the first-order current loop: stable for any dt.
        decay = math.exp(-dt_s / cfg.current_time_constant_s)
        self.currents_a = current_setpoints_a + (self.currents_a - current_setpoints_a) * decay
        force_n = (
            cfg.force_constant_n_a * self.currents_a - cfg.viscous_n_s_m * self.velocities_m_s
        )
        # Semi-implicit Euler: dt * viscous / mass = 3e-3 at 1 kHz, far inside stability.
        self.velocities_m_s = self.velocities_m_s + dt_s * force_n / cfg.moving_mass_kg
        self.positions_m = self.positions_m + dt_s * self.velocities_m_s
        low, high = cfg.stroke_m
        at_limit = (self.positions_m <= low) | (self.positions_m >= high)
        if np.any(at_limit):
            # Inelastic end stop: clamp and stop the leg.
            self.positions_m = np.clip(self.positions_m, low, high)
            self.velocities_m_s = np.where(at_limit, 0.0, self.velocities_m_s)
        return bool(np.any(at_limit))

    def encoder_counts(self) -> tuple[int, ...]:
        counts = np.rint(self.positions_m * self.config.counts_per_metre).astype(np.int64)
        return tuple(int(c) for c in np.clip(counts, -_INT32_MAX - 1, _INT32_MAX))


class FakeBoard:
    """UDP fake board; run() blocks, start()/stop() run it in a daemon thread."""

    def __init__(self, config: FakeBoardConfig | None = None) -> None:
        self.config = config or FakeBoardConfig()
        self.device = FakeDevice(self.config)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.config.host, self.config.port))
        self._sock.setblocking(False)
        self._rng = random.Random(self.config.seed)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # guards the counters and last command read by tests
        self._destination = self.config.send_to
        self._setpoints_a = np.zeros(N_LEGS)
        self._enabled = False
        self._last_command: CommandPacket | None = None
        self._last_command_s = -math.inf
        self._sequence = 0
        self._tick = 0
        self._held: bytes | None = None
        self._ran = False
        self._counters: dict[str, int] = dict.fromkeys(
            (
                'ticks',
                'generated',  # state packets built (sequence numbers used)
                'sent',  # datagrams handed to the socket
                'dropped',
                'corrupted',
                'reordered',
                'send_errors',
                'commands_received',
                'commands_malformed',
                'commands_stale',
                'overruns',
            ),
            0,
        )

    @property
    def address(self) -> tuple[str, int]:
        """Bound (host, port)."""
        return self._sock.getsockname()[:2]

    def statistics(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def last_command(self) -> CommandPacket | None:
        """Newest valid command applied (None before any)."""
        with self._lock:
            return self._last_command

    # -- running ----------------------------------------------------------------------------

    def start(self) -> FakeBoard:
        if self._thread is not None:
            raise RuntimeError('FakeBoard already started')
        self._thread = threading.Thread(target=self.run, name='fake_board', daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the loop (thread or run()) and close the socket; idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        if not self._ran:
            self._sock.close()  # run() never started, so its finally will not close it

    def request_stop(self) -> None:
        """Ask run() to return (safe from a signal handler)."""
        self._stop.set()

    def run(self) -> None:
        """Loop at rate_hz until stop; flushes a held packet and closes the socket on exit."""
        self._ran = True
        period_s = 1.0 / self.config.rate_hz
        next_s = time.monotonic()
        try:
            while not self._stop.is_set():
                self._receive_commands()
                self._step_and_send(period_s)
                next_s += period_s
                delay_s = next_s - time.monotonic()
                if delay_s > 0:
                    time.sleep(delay_s)
                elif -delay_s > self.config.max_catch_up_periods * period_s:
                    # Starved by the OS: the simulated clock just runs slower than wall time.
                    with self._lock:
                        self._counters['overruns'] += 1
                    next_s = time.monotonic()
            if self._held is not None:
                self._transmit(self._held)  # still arrives after its successor: reordered
                self._held = None
        finally:
            self._sock.close()

    def _receive_commands(self) -> None:
        while True:
            try:
                data, source = self._sock.recvfrom(2048)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue  # ICMP errors for an earlier send: not a datagram
            try:
                command = decode_command(data)
            except MalformedPacketError:
                with self._lock:
                    self._counters['commands_malformed'] += 1
                continue
            with self._lock:
                self._counters['commands_received'] += 1
                last = self._last_command
                if last is not None and not sequence_newer(command.sequence, last.sequence):
                    self._counters['commands_stale'] += 1
                    continue
                self._last_command = command
            self._last_command_s = time.monotonic()
            self._setpoints_a = np.asarray(command.current_setpoints_a, dtype=np.float64)
            self._enabled = command.enable
            if self.config.send_to is None:
                self._destination = source[:2]

    def _step_and_send(self, period_s: float) -> None:
        cfg = self.config
        status = 0
        watchdog = time.monotonic() - self._last_command_s > cfg.watchdog_s
        if watchdog:
            status |= StatusFlags.WATCHDOG
        if self._enabled and not watchdog:
            status |= StatusFlags.ENABLED
            if np.any(np.abs(self._setpoints_a) > cfg.max_current_a):
                status |= StatusFlags.CLIPPED
            setpoints = np.clip(self._setpoints_a, -cfg.max_current_a, cfg.max_current_a)
        else:
            setpoints = np.zeros(N_LEGS)
        if self.device.step(setpoints, period_s):
            status |= StatusFlags.LIMIT
        self._tick += 1
        with self._lock:
            self._counters['ticks'] += 1
        if self._destination is None:
            return  # nobody to talk to yet
        last = self._last_command
        packet = StatePacket(
            sequence=self._sequence,
            board_time_us=round(self._tick * period_s * 1e6),
            encoder_counts=self.device.encoder_counts(),
            currents_a=tuple(self.device.currents_a.tolist()),
            status=int(status),
            command_echo=0 if last is None else last.sequence,
        )
        self._sequence = (self._sequence + 1) % SEQUENCE_MODULUS
        self._inject_and_send(encode_state(packet))

    def _inject_and_send(self, data: bytes) -> None:
        # Always draw the same numbers per packet so the fault pattern depends on the seed only.
        rng = self._rng
        r_drop, r_corrupt, r_reorder = rng.random(), rng.random(), rng.random()
        bit = rng.randrange(len(data) * 8)
        cfg = self.config
        with self._lock:
            self._counters['generated'] += 1
        if r_drop < cfg.drop_probability:
            with self._lock:
                self._counters['dropped'] += 1
            return
        if r_corrupt < cfg.corrupt_probability:
            corrupted = bytearray(data)
            corrupted[bit // 8] ^= 1 << (bit % 8)
            with self._lock:
                self._counters['corrupted'] += 1
            # A corrupted packet is no intact successor: a held packet keeps waiting, so the
            # host sees it late (reordered) exactly when the board counted it so.
            self._transmit(bytes(corrupted))
            return
        if self._held is None and r_reorder < cfg.reorder_probability:
            self._held = data
            with self._lock:
                self._counters['reordered'] += 1
            return
        self._transmit(data)
        self._release_held()

    def _release_held(self) -> None:
        if self._held is not None:
            held, self._held = self._held, None
            self._transmit(held)

    def _transmit(self, data: bytes) -> None:
        if self._destination is None:
            return
        try:
            self._sock.sendto(data, self._destination)
        except OSError:
            with self._lock:
                self._counters['send_errors'] += 1
            return
        with self._lock:
            self._counters['sent'] += 1


def _parse_address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(':')
    if not host or not port.isdigit():
        raise argparse.ArgumentTypeError(f'expected HOST:PORT, got {text!r}')
    return host, int(port)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='python -m haptic_driver.fake_board',
        description='Fake 1 kHz real-time board for the haptic driver UDP backend.',
    )
    parser.add_argument('--host', default='127.0.0.1', help='address to bind')
    parser.add_argument('--port', type=int, default=47801, help='command port (0 = free one)')
    parser.add_argument(
        '--send-to',
        type=_parse_address,
        default=None,
        help='fixed HOST:PORT for state packets (default: command source)',
    )
    parser.add_argument('--rate', type=float, default=1000.0, help='state packet rate [Hz]')
    parser.add_argument('--drop', type=float, default=0.0, help='packet drop probability')
    parser.add_argument('--reorder', type=float, default=0.0, help='reorder probability')
    parser.add_argument('--corrupt', type=float, default=0.0, help='bit-flip probability')
    parser.add_argument('--seed', type=int, default=0, help='fault injection seed')
    parser.add_argument('--watchdog', type=float, default=0.05, help='command watchdog [s]')
    parser.add_argument('--counts-per-metre', type=float, default=DEFAULT_COUNTS_PER_METRE)
    args = parser.parse_args(argv)
    try:
        config = FakeBoardConfig(
            host=args.host,
            port=args.port,
            send_to=args.send_to,
            rate_hz=args.rate,
            drop_probability=args.drop,
            reorder_probability=args.reorder,
            corrupt_probability=args.corrupt,
            seed=args.seed,
            watchdog_s=args.watchdog,
            counts_per_metre=args.counts_per_metre,
        )
        board = FakeBoard(config)
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: board.request_stop())
    host, port = board.address
    # First line: the bound address, so a parent that asked for port 0 can find it.
    print(f'fake_board listening on {host}:{port}', flush=True)
    board.run()
    print(f'fake_board stats {json.dumps(board.statistics(), sort_keys=True)}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
