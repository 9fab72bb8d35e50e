"""UDP packet layout between the host (driver) and the real-time board.

The board (dSpace-like, 1 kHz) streams STATE packets to the host; the host sends one COMMAND
packet per control period. One packet per datagram, fixed length, no padding (packed: a C
implementation should use ``memcpy`` or ``__attribute__((packed))``).

Byte order: **little-endian** for every field. Not network order on purpose: both ends (x86
host, x86/PowerPC-LE real-time targets) are little-endian, so neither side swaps bytes in the
1 kHz loop. The magic is chosen so that a byte-swapped peer is detected at once.

Common header (8 bytes)::

    offset size type    field
    0      2    uint16  magic = 0x3648 (bytes 'H' '6' on the wire)
    2      1    uint8   version = 1
    3      1    uint8   packet type: 1 = STATE (board -> host), 2 = COMMAND (host -> board)
    4      4    uint32  sequence number, +1 per packet sent, wraps 2**32 - 1 -> 0

STATE packet, board -> host (76 bytes)::

    0      8            common header (type 1)
    8      8    uint64  board timestamp [us] at sampling (board clock, monotonic)
    16     24   6 int32 encoder counts, legs 0..5 (default 1 count = 1e-5 m = 0.01 mm)
    40     24   6 f32   measured motor currents [A], legs 0..5
    64     4    uint32  status flags (StatusFlags)
    68     4    uint32  sequence of the newest COMMAND the board has applied (0 before any)
    72     4    uint32  CRC32 (zlib.crc32, IEEE 802.3) of bytes 0..71

COMMAND packet, host -> board (52 bytes)::

    0      8            common header (type 2)
    8      4    uint32  echo: sequence of the newest STATE packet the host has used
    12     8    uint64  host timestamp [us] (host monotonic clock) at sending
    20     24   6 f32   current set-points [A], legs 0..5
    44     4    uint32  command flags (CommandFlags); bit 0 = enable, other bits must be 0
    48     4    uint32  CRC32 (zlib.crc32) of bytes 0..47

Sequence numbers are compared with serial-number arithmetic (RFC 1982): ``a`` is newer than
``b`` when ``(a - b) mod 2**32`` is in ``1 .. 2**31 - 1``; see :func:`sequence_delta`.

Decoding checks, in this order, and raises :class:`MalformedPacketError` with ``reason``
``'length'``, ``'magic'``, ``'version'``, ``'type'``, ``'crc'``, ``'non_finite'`` or
``'flags'``. The echo fields let each side measure the round-trip latency.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import enum
import math
import struct
import zlib

import numpy as np

MAGIC = 0x3648
"""uint16 magic; little-endian bytes 0x48 0x36 = 'H6'."""
PROTOCOL_VERSION = 1
SEQUENCE_MODULUS = 1 << 32
N_CHANNELS = 6
DEFAULT_COUNTS_PER_METRE = 100_000.0
"""Encoder resolution: 0.01 mm per count."""

_INT32_MIN, _INT32_MAX = -(1 << 31), (1 << 31) - 1
_UINT64_MAX = (1 << 64) - 1
_FLOAT32_MAX = struct.unpack('<f', b'\xff\xff\x7f\x7f')[0]


class PacketType(enum.IntEnum):
    """Value of the packet-type byte."""

    STATE = 1
    COMMAND = 2


class StatusFlags(enum.IntFlag):
    """Status bits of a STATE packet."""

    ENABLED = 1 << 0
    """Amplifiers enabled and the commanded set-points applied."""
    WATCHDOG = 1 << 1
    """No valid command within the board's watchdog time: currents forced to zero."""
    FAULT = 1 << 2
    """Amplifier or board fault reported by the hardware."""
    LIMIT = 1 << 3
    """At least one leg is at an end of its stroke."""
    CLIPPED = 1 << 4
    """At least one set-point exceeded the board's current limit and was clipped."""
    ESTOP = 1 << 5
    """Emergency stop pressed: amplifiers disabled in hardware."""


class CommandFlags(enum.IntFlag):
    """Flag bits of a COMMAND packet."""

    ENABLE = 1 << 0


_KNOWN_COMMAND_FLAGS = int(CommandFlags.ENABLE)

_HEADER = struct.Struct('<HBBI')
_STATE = struct.Struct('<HBBIQ6i6fIII')
_COMMAND = struct.Struct('<HBBIIQ6fII')
_CRC = struct.Struct('<I')
STATE_SIZE = _STATE.size
COMMAND_SIZE = _COMMAND.size
HEADER_SIZE = _HEADER.size
_EXPECTED_SIZE = {PacketType.STATE: STATE_SIZE, PacketType.COMMAND: COMMAND_SIZE}


class MalformedPacketError(ValueError):
    """A datagram is not a valid packet; ``reason`` names the failed check."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f'malformed packet ({reason}): {message}')
        self.reason = reason


@dataclass(frozen=True)
class StatePacket:
    """Decoded STATE packet (board -> host)."""

    sequence: int
    board_time_us: int
    encoder_counts: tuple[int, ...]
    currents_a: tuple[float, ...]
    status: int = 0
    command_echo: int = 0


@dataclass(frozen=True)
class CommandPacket:
    """Decoded COMMAND packet (host -> board)."""

    sequence: int
    state_echo: int
    host_time_us: int
    current_setpoints_a: tuple[float, ...]
    enable: bool


def _crc32(data: bytes | bytearray | memoryview) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def _check_uint(name: str, value: int, maximum: int) -> int:
    value = int(value)
    if not 0 <= value <= maximum:
        raise ValueError(f'{name} = {value} is outside 0..{maximum}')
    return value


def _check_floats(name: str, values: Sequence[float]) -> tuple[float, ...]:
    floats = tuple(float(v) for v in values)
    if len(floats) != N_CHANNELS:
        raise ValueError(f'{name} needs {N_CHANNELS} values, got {len(floats)}')
    for v in floats:
        # The decoder rejects non-finite values, so refuse to produce them; float32 overflow
        # would turn into inf on the wire.
        if not math.isfinite(v) or abs(v) > _FLOAT32_MAX:
            raise ValueError(f'{name} contains a non-finite or float32-overflowing value: {v}')
    return floats


def encode_state(packet: StatePacket) -> bytes:
    """Serialise a STATE packet (with CRC); raises ValueError on out-of-range fields."""
    counts = tuple(int(c) for c in packet.encoder_counts)
    if len(counts) != N_CHANNELS:
        raise ValueError(f'encoder_counts needs {N_CHANNELS} values, got {len(counts)}')
    for c in counts:
        if not _INT32_MIN <= c <= _INT32_MAX:
            raise ValueError(f'encoder count {c} does not fit in int32')
    body = _STATE.pack(
        MAGIC,
        PROTOCOL_VERSION,
        PacketType.STATE,
        _check_uint('sequence', packet.sequence, SEQUENCE_MODULUS - 1),
        _check_uint('board_time_us', packet.board_time_us, _UINT64_MAX),
        *counts,
        *_check_floats('currents_a', packet.currents_a),
        _check_uint('status', packet.status, 0xFFFFFFFF),
        _check_uint('command_echo', packet.command_echo, SEQUENCE_MODULUS - 1),
        0,
    )[: -_CRC.size]
    return body + _CRC.pack(_crc32(body))


def encode_command(packet: CommandPacket) -> bytes:
    """Serialise a COMMAND packet (with CRC); raises ValueError on out-of-range fields."""
    flags = CommandFlags.ENABLE if packet.enable else 0
    body = _COMMAND.pack(
        MAGIC,
        PROTOCOL_VERSION,
        PacketType.COMMAND,
        _check_uint('sequence', packet.sequence, SEQUENCE_MODULUS - 1),
        _check_uint('state_echo', packet.state_echo, SEQUENCE_MODULUS - 1),
        _check_uint('host_time_us', packet.host_time_us, _UINT64_MAX),
        *_check_floats('current_setpoints_a', packet.current_setpoints_a),
        int(flags),
        0,
    )[: -_CRC.size]
    return body + _CRC.pack(_crc32(body))


def peek_type(data: bytes | bytearray | memoryview) -> int | None:
    """Packet-type byte of a datagram with our magic and version, else None (no CRC check)."""
    if len(data) < HEADER_SIZE:
        return None
    magic, version, packet_type, _ = _HEADER.unpack_from(data)
    if magic != MAGIC or version != PROTOCOL_VERSION:
        return None
    return packet_type


def _check_frame(data: bytes | bytearray | memoryview, expected: PacketType) -> None:
    """Validate length, magic, version, type and CRC; raise MalformedPacketError."""
    size = len(data)
    if size < HEADER_SIZE:
        raise MalformedPacketError(
            'length', f'{size} bytes is shorter than the {HEADER_SIZE}-byte header'
        )
    magic, version, packet_type, _ = _HEADER.unpack_from(data)
    if magic != MAGIC:
        swapped = ' (byte-swapped peer?)' if magic == 0x4836 else ''
        raise MalformedPacketError('magic', f'magic 0x{magic:04x} is not 0x{MAGIC:04x}{swapped}')
    if version != PROTOCOL_VERSION:
        raise MalformedPacketError(
            'version', f'protocol version {version} is not the supported {PROTOCOL_VERSION}'
        )
    if packet_type != expected:
        try:
            name = PacketType(packet_type).name
        except ValueError:
            name = 'unknown'
        raise MalformedPacketError(
            'type', f'packet type {packet_type} ({name}) where {expected.name} was expected'
        )
    want = _EXPECTED_SIZE[expected]
    if size != want:
        raise MalformedPacketError(
            'length', f'{expected.name} packet of {size} bytes, expected {want}'
        )
    (crc,) = _CRC.unpack_from(data, want - _CRC.size)
    actual = _crc32(memoryview(data)[: want - _CRC.size])
    if crc != actual:
        raise MalformedPacketError(
            'crc', f'CRC32 0x{crc:08x} in the trailer, 0x{actual:08x} computed'
        )


def _check_finite(name: str, values: tuple[float, ...]) -> None:
    for index, v in enumerate(values):
        if not math.isfinite(v):
            raise MalformedPacketError('non_finite', f'{name}[{index}] is {v}')


def decode_state(data: bytes | bytearray | memoryview) -> StatePacket:
    """Parse and validate a STATE datagram; raises MalformedPacketError."""
    _check_frame(data, PacketType.STATE)
    fields = _STATE.unpack(data)
    currents = fields[11:17]
    _check_finite('currents_a', currents)
    return StatePacket(
        sequence=fields[3],
        board_time_us=fields[4],
        encoder_counts=fields[5:11],
        currents_a=currents,
        status=fields[17],
        command_echo=fields[18],
    )


def decode_command(data: bytes | bytearray | memoryview) -> CommandPacket:
    """Parse and validate a COMMAND datagram; raises MalformedPacketError."""
    _check_frame(data, PacketType.COMMAND)
    fields = _COMMAND.unpack(data)
    setpoints = fields[6:12]
    _check_finite('current_setpoints_a', setpoints)
    flags = fields[12]
    if flags & ~_KNOWN_COMMAND_FLAGS:
        # Unknown bits might mean something to a newer peer: refuse rather than guess.
        raise MalformedPacketError('flags', f'unknown command flag bits 0x{flags:08x}')
    return CommandPacket(
        sequence=fields[3],
        state_echo=fields[4],
        host_time_us=fields[5],
        current_setpoints_a=setpoints,
        enable=bool(flags & CommandFlags.ENABLE),
    )


def sequence_delta(a: int, b: int) -> int:
    """Signed wrap-aware difference a - b of two uint32 sequence numbers, in [-2**31, 2**31)."""
    return ((a - b + (SEQUENCE_MODULUS >> 1)) % SEQUENCE_MODULUS) - (SEQUENCE_MODULUS >> 1)


def sequence_newer(a: int, b: int) -> bool:
    """True when sequence number a comes after b (RFC 1982 serial-number order)."""
    return sequence_delta(a, b) > 0


def sequence_next(a: int) -> int:
    """The sequence number after a (wraps at 2**32)."""
    return (a + 1) % SEQUENCE_MODULUS


def counts_to_metres(counts: Sequence[int] | np.ndarray, counts_per_metre: float) -> np.ndarray:
    """Encoder counts -> positions [m]."""
    return np.asarray(counts, dtype=np.float64) / counts_per_metre


def metres_to_counts(
    positions_m: Sequence[float] | np.ndarray, counts_per_metre: float
) -> np.ndarray:
    """Positions [m] -> nearest encoder counts (int64; clip to int32 before encoding)."""
    return np.rint(np.asarray(positions_m, dtype=np.float64) * counts_per_metre).astype(np.int64)
