"""Real-hardware backend: current set-points and leg samples over UDP to a real-time board.

The board streams STATE packets (encoder counts, currents, status) at its own rate (1 kHz) and
applies the newest COMMAND packet it receives; the layout is in :mod:`udp_protocol`. Each
:meth:`UdpBackend.exchange` sends one command, drains every datagram waiting in the socket and
returns the sample of the newest STATE packet by (wrap-aware) sequence number.

Why these choices:

* The socket is non-blocking and never waited on in exchange(): the driver's 1 ms loop must
  not stall on the network. When no new packet arrived, the previous sample (with its old
  ``stamp_s``) is returned and ``stale_periods`` is counted; after ``timeout_s`` without new
  data :class:`BoardTimeoutError` is raised every period until data flows again.
* Velocities are differenced on the host, over the *board* timestamps of consecutive accepted
  packets (so host jitter and lost packets do not bias them), optionally low-passed
  (``velocity_filter_hz``). The board protocol carries no velocity to keep the board firmware
  trivial. With 0.01 mm counts at 1 kHz the raw difference is quantised to 10 mm/s.
* Packets are accepted only from the board's IP address (any source port).
* Loss accounting as in RTP: a forward sequence jump of n counts n - 1 ``lost``; a packet that
  later fills such a gap is counted ``reordered`` (and no longer lost) and is dropped, since
  a newer sample was already used. A packet seen before is a ``duplicate``. A corrupted
  packet counts as ``malformed`` and, its sequence never arriving intact, also as ``lost``.
* Board restarts: a packet more than ``reorder_window`` sequence numbers behind the newest, or
  the first packet after a timeout that is not newer, resets the tracking (``resyncs``).

The board has its own watchdog (zero currents when commands stop), so a dead host is safe.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import socket
import time

import numpy as np

from .backend import (
    N_LEGS,
    BackendConfigError,
    BackendError,
    BackendStateError,
    BoardTimeoutError,
    DeviceBackend,
    InvalidSetpointError,
    LegSample,
)
from .udp_protocol import (
    DEFAULT_COUNTS_PER_METRE,
    SEQUENCE_MODULUS,
    CommandPacket,
    MalformedPacketError,
    StatePacket,
    StatusFlags,
    decode_state,
    encode_command,
    sequence_delta,
)

DEFAULT_BOARD_PORT = 47801
"""UDP port the board receives commands on."""
DEFAULT_LOCAL_PORT = 47802
"""UDP port the host receives state packets on."""

_MALFORMED_REASONS = ('length', 'magic', 'version', 'type', 'crc', 'non_finite', 'flags')
_MAX_DATAGRAM = 2048  # larger than any packet, so an oversized datagram is seen as 'length'
_RTT_RING = 1024  # command send times remembered for the round-trip measurement


@dataclass(frozen=True)
class UdpBackendConfig:
    """Configuration of :class:`UdpBackend` (SI units)."""

    board_host: str = '127.0.0.1'
    """Board IP address or host name; state packets from other addresses are dropped."""
    board_port: int = DEFAULT_BOARD_PORT
    """Board UDP port for commands."""
    local_host: str = '127.0.0.1'
    """Local address to bind (the host NIC facing the board; '0.0.0.0' for any)."""
    local_port: int = DEFAULT_LOCAL_PORT
    """Local UDP port to bind; 0 picks a free one (the board learns it from the commands)."""
    period_s: float = 0.001
    """Nominal exchange period [s]."""
    timeout_s: float = 0.05
    """Raise BoardTimeoutError when no new state packet arrived for this long [s]."""
    connect_timeout_s: float = 1.0
    """start() waits this long for the first state packet before raising [s]."""
    counts_per_metre: float = DEFAULT_COUNTS_PER_METRE
    """Encoder resolution [counts/m] (1e5: 0.01 mm per count)."""
    position_offsets_m: tuple[float, ...] = field(default=(0.0,) * N_LEGS)
    """Added to counts / counts_per_metre, per leg [m] (encoder zero -> leg coordinate)."""
    max_current_a: float = 8.0
    """Set-points are clipped to +-this before sending [A]."""
    velocity_filter_hz: float = 0.0
    """Cut-off of a first-order low-pass on the differenced velocity [Hz]; 0 = raw."""
    reorder_window: int = 1024
    """Packets further behind the newest than this are taken as a board restart."""
    receive_buffer_bytes: int = 1 << 20
    """SO_RCVBUF request, so a host stall of some 100 ms does not overflow the socket."""

    def __post_init__(self) -> None:
        for name in ('board_port', 'local_port'):
            port = getattr(self, name)
            if not 0 <= port <= 65535:
                raise BackendConfigError(f'{name} = {port} is not a UDP port')
        if self.board_port == 0:
            raise BackendConfigError('board_port must not be 0')
        positive = (
            'period_s',
            'timeout_s',
            'connect_timeout_s',
            'counts_per_metre',
            'max_current_a',
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise BackendConfigError(f'{name} = {value} must be finite and > 0')
        if not (math.isfinite(self.velocity_filter_hz) and self.velocity_filter_hz >= 0):
            raise BackendConfigError('velocity_filter_hz must be finite and >= 0')
        if len(self.position_offsets_m) != N_LEGS or not all(
            math.isfinite(v) for v in self.position_offsets_m
        ):
            raise BackendConfigError(f'position_offsets_m needs {N_LEGS} finite values')
        if not 1 <= self.reorder_window < SEQUENCE_MODULUS >> 1:
            raise BackendConfigError('reorder_window must be in 1 .. 2**31 - 1')
        if self.receive_buffer_bytes < 0:
            raise BackendConfigError('receive_buffer_bytes must be >= 0')


class UdpBackend(DeviceBackend):
    """Device backend talking to the real-time board over UDP (see module docstring)."""

    def __init__(self, config: UdpBackendConfig | None = None) -> None:
        self.config = config or UdpBackendConfig()
        self.period_s = self.config.period_s
        self._sock: socket.socket | None = None
        self._board_ip: str | None = None
        self._board_address: tuple[str, int] | None = None
        self._offsets_m = np.asarray(self.config.position_offsets_m, dtype=np.float64)
        self._reset_tracking()
        self._command_sequence = 0
        self._sent_at = [(-1, 0.0)] * _RTT_RING
        self._last_echo: int | None = None
        self._last_rx_s = 0.0
        self._timed_out = False
        self._resync_pending = False
        self._status = 0
        self._board_time_us = 0
        self._rtt_last_s = math.nan
        self._rtt_max_s = 0.0
        self._counters: dict[str, int] = dict.fromkeys(
            (
                'packets_received',  # valid state packets decoded (incl. late and duplicates)
                'packets_accepted',  # newer than the newest: used for a sample
                'lost',
                'reordered',
                'duplicates',
                'malformed',
                *(f'malformed_{reason}' for reason in _MALFORMED_REASONS),
                'foreign_source',
                'stale_periods',
                'timeouts',
                'resyncs',
                'commands_sent',
                'send_errors',
                'clipped_setpoints',
                'watchdog_packets',
                'fault_packets',
                'max_packets_per_exchange',
            ),
            0,
        )

    # -- life cycle -------------------------------------------------------------------------

    @property
    def local_address(self) -> tuple[str, int]:
        """Bound local (host, port); useful with local_port = 0."""
        return self._require_socket().getsockname()[:2]

    def start(self) -> None:
        """Bind, resolve the board and wait for its first state packet.

        Raises BoardTimeoutError when none arrives within connect_timeout_s (disabled zero
        commands are sent meanwhile, so a board that learns its peer starts streaming).
        """
        if self._sock is not None:
            raise BackendStateError('UdpBackend already started')
        cfg = self.config
        try:
            infos = socket.getaddrinfo(
                cfg.board_host, cfg.board_port, socket.AF_INET, socket.SOCK_DGRAM
            )
        except OSError as exc:
            raise BackendConfigError(
                f'cannot resolve board_host {cfg.board_host!r}: {exc}'
            ) from exc
        self._board_address = infos[0][4][:2]
        self._board_ip = self._board_address[0]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if cfg.receive_buffer_bytes:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, cfg.receive_buffer_bytes)
            sock.bind((cfg.local_host, cfg.local_port))
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise BackendError(
                f'cannot bind UDP {cfg.local_host}:{cfg.local_port}: {exc}'
            ) from exc
        self._sock = sock
        self._reset_tracking()
        zeros = np.zeros(N_LEGS)
        deadline = time.monotonic() + cfg.connect_timeout_s
        try:
            while True:
                self._send(zeros, enabled=False)
                # Short blocking-free polls: the board may need a command before it streams.
                poll_until = min(deadline, time.monotonic() + 0.01)
                while time.monotonic() < poll_until:
                    if self._drain(time.monotonic()):
                        self._last_rx_s = time.monotonic()
                        return
                    time.sleep(0.0005)
                if time.monotonic() >= deadline:
                    raise BoardTimeoutError(
                        f'no state packet from board {cfg.board_host}:{cfg.board_port} '
                        f'within {cfg.connect_timeout_s} s of start'
                    )
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Send a last disabled zero command (best effort) and close the socket."""
        if self._sock is None:
            return
        try:
            self._send(np.zeros(N_LEGS), enabled=False)
        finally:
            self._sock.close()
            self._sock = None

    # -- the 1 kHz exchange -----------------------------------------------------------------

    def exchange(self, current_setpoints_a: np.ndarray, enabled: bool) -> LegSample:
        """Send set-points for the coming period and return the newest sample.

        Zeros (and enable = 0) are sent when not enabled; set-points beyond max_current_a are
        clipped. Raises BoardTimeoutError after timeout_s without a new state packet, and
        InvalidSetpointError (after sending a disabled zero command) for bad set-points.
        """
        self._require_socket()
        setpoints = np.asarray(current_setpoints_a, dtype=np.float64)
        if setpoints.shape != (N_LEGS,) or not np.all(np.isfinite(setpoints)):
            self._send(np.zeros(N_LEGS), enabled=False)
            raise InvalidSetpointError(
                f'current set-points must be {N_LEGS} finite values, got {setpoints!r}'
            )
        if enabled:
            limit = self.config.max_current_a
            if np.any(np.abs(setpoints) > limit):
                self._counters['clipped_setpoints'] += 1
                setpoints = np.clip(setpoints, -limit, limit)
        else:
            setpoints = np.zeros(N_LEGS)
        self._send(setpoints, enabled=bool(enabled))
        now = time.monotonic()
        if self._drain(now):
            self._last_rx_s = now
            self._timed_out = False
            return self._sample
        if now - self._last_rx_s > self.config.timeout_s:
            if not self._timed_out:
                self._counters['timeouts'] += 1
                self._timed_out = True
            # The board may have restarted (sequence from 0): accept what comes next.
            self._resync_pending = True
            raise BoardTimeoutError(
                f'no state packet from the board for {now - self._last_rx_s:.3f} s '
                f'(timeout {self.config.timeout_s} s)'
            )
        self._counters['stale_periods'] += 1
        return self._sample

    def statistics(self) -> dict[str, float | int]:
        """Counters (see module docstring) plus the newest status, board time and latency.

        ``rtt_*_s``: host time from sending a command to processing the first state packet
        that echoes it; includes the board's sampling wait and any host scheduling delay.
        """
        stats: dict[str, float | int] = dict(self._counters)
        stats['last_sequence'] = -1 if self._newest is None else self._newest
        stats['status_flags'] = self._status
        stats['board_time_s'] = self._board_time_us * 1e-6
        stats['sample_age_s'] = (
            time.monotonic() - self._last_rx_s if self._newest is not None else math.nan
        )
        stats['rtt_last_s'] = self._rtt_last_s
        stats['rtt_max_s'] = self._rtt_max_s
        return stats

    # -- internals --------------------------------------------------------------------------

    def _require_socket(self) -> socket.socket:
        if self._sock is None:
            raise BackendStateError('UdpBackend is not started (call start() first)')
        return self._sock

    def _reset_tracking(self) -> None:
        self._newest: int | None = None
        self._first: int | None = None
        self._seen = [-1] * self.config.reorder_window  # slot seq % window holds seq if seen
        self._prev_time_us: int | None = None
        self._prev_positions_m: np.ndarray | None = None
        self._velocities_m_s = np.zeros(N_LEGS)
        self._sample: LegSample | None = None

    def _send(self, setpoints_a: np.ndarray, enabled: bool) -> None:
        sock = self._require_socket()
        assert self._board_address is not None
        sequence = self._command_sequence
        packet = CommandPacket(
            sequence=sequence,
            state_echo=self._newest or 0,
            host_time_us=time.monotonic_ns() // 1000,
            current_setpoints_a=tuple(setpoints_a.tolist()),
            enable=enabled,
        )
        self._command_sequence = (sequence + 1) % SEQUENCE_MODULUS
        try:
            sock.sendto(encode_command(packet), self._board_address)
        except OSError:
            # Full buffer or unreachable network: the board watchdog and our timeout cover a
            # persistent failure; a single one must not abort the control loop.
            self._counters['send_errors'] += 1
            return
        self._counters['commands_sent'] += 1
        self._sent_at[sequence % _RTT_RING] = (sequence, time.monotonic())

    def _drain(self, now_s: float) -> bool:
        """Read every waiting datagram; True when at least one newer state packet arrived."""
        sock = self._require_socket()
        accepted = False
        count = 0
        while True:
            try:
                data, source = sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # e.g. ECONNREFUSED from an ICMP error: not a packet, keep draining.
                continue
            count += 1
            if source[0] != self._board_ip:
                self._counters['foreign_source'] += 1
                continue
            try:
                packet = decode_state(data)
            except MalformedPacketError as exc:
                self._counters['malformed'] += 1
                self._counters[f'malformed_{exc.reason}'] += 1
                continue
            self._counters['packets_received'] += 1
            if self._track(packet):
                self._accept(packet, now_s)
                accepted = True
        if count > self._counters['max_packets_per_exchange']:
            self._counters['max_packets_per_exchange'] = count
        return accepted

    def _track(self, packet: StatePacket) -> bool:
        """Sequence bookkeeping; True when the packet is the new newest."""
        seq = packet.sequence
        window = self.config.reorder_window
        if self._newest is None:
            self._start_epoch(seq)
            return True
        delta = sequence_delta(seq, self._newest)
        if delta > 0:
            self._counters['lost'] += delta - 1
            self._newest = seq
            self._seen[seq % window] = seq
            self._resync_pending = False
            return True
        if self._resync_pending or -delta >= window:
            self._counters['resyncs'] += 1
            self._reset_tracking()
            self._start_epoch(seq)
            return True
        if delta == 0 or self._seen[seq % window] == seq:
            self._counters['duplicates'] += 1
            return False
        self._seen[seq % window] = seq
        self._counters['reordered'] += 1
        # Only gaps after the epoch's first packet were counted as lost.
        if self._first is not None and sequence_delta(seq, self._first) > 0:
            self._counters['lost'] -= 1
        return False

    def _start_epoch(self, seq: int) -> None:
        self._newest = seq
        self._first = seq
        self._seen[seq % self.config.reorder_window] = seq
        self._resync_pending = False

    def _accept(self, packet: StatePacket, now_s: float) -> None:
        self._counters['packets_accepted'] += 1
        positions = (
            np.asarray(packet.encoder_counts, dtype=np.float64) / self.config.counts_per_metre
            + self._offsets_m
        )
        if self._prev_time_us is not None and packet.board_time_us > self._prev_time_us:
            dt_s = (packet.board_time_us - self._prev_time_us) * 1e-6
            raw = (positions - self._prev_positions_m) / dt_s
            cutoff = self.config.velocity_filter_hz
            if cutoff > 0:
                alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * dt_s)
                self._velocities_m_s = self._velocities_m_s + alpha * (raw - self._velocities_m_s)
            else:
                self._velocities_m_s = raw
        else:
            # First sample, or the board clock did not advance (restart): no difference.
            self._velocities_m_s = np.zeros(N_LEGS)
        self._prev_time_us = packet.board_time_us
        self._prev_positions_m = positions
        self._board_time_us = packet.board_time_us
        self._status = packet.status
        if packet.status & StatusFlags.WATCHDOG:
            self._counters['watchdog_packets'] += 1
        if packet.status & (StatusFlags.FAULT | StatusFlags.ESTOP):
            self._counters['fault_packets'] += 1
        echo = packet.command_echo
        if echo != self._last_echo:
            self._last_echo = echo
            sent_seq, sent_s = self._sent_at[echo % _RTT_RING]
            if sent_seq == echo:
                self._rtt_last_s = now_s - sent_s
                self._rtt_max_s = max(self._rtt_max_s, self._rtt_last_s)
        self._sample = LegSample(
            stamp_s=packet.board_time_us * 1e-6,
            positions_m=positions,
            velocities_m_s=self._velocities_m_s,
            currents_a=np.asarray(packet.currents_a, dtype=np.float64),
            sequence=packet.sequence,
        )
