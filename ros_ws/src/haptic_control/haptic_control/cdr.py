"""Fast CDR (XCDR1, little endian) read/write of the node's fixed-layout messages.

rclpy's Python <-> C message conversion costs 15-35 us per message (measured in
benchmarks/bench_control.py), more than the whole control computation. The node therefore
subscribes ``leg_states``/``servo_cf`` with ``raw=True`` and parses the few fields it needs
here, and publishes pre-serialised templates in which only the numbers are overwritten
(``Publisher.publish(bytes)``). Offsets are found by serialising the template with sentinel
values through rclpy itself, so the layout always matches the installed typesupport; the tests
round-trip every message through ``rclpy.serialization.deserialize_message``.
"""

from __future__ import annotations

import struct

import numba
import numpy as np
from rclpy.serialization import serialize_message

_HEADER_LE = b'\x00\x01'  # CDR_LE encapsulation
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR message of the expected layout."""


class RawTemplate:
    """A serialised message whose stamp and float fields are patched in place.

    ``fields`` are attribute paths of float (float64) fields, or ``'effort'``-style sequence
    fields given as ``(path, length)``; their values must be laid out contiguously in the
    CDR stream (true for the geometry messages and one double sequence), which is checked.
    """

    def __init__(self, message, fields) -> None:
        sentinels = []
        for k, field in enumerate(fields):
            if isinstance(field, tuple):
                path, length = field
                values = [_sentinel(len(sentinels) + j) for j in range(length)]
                _set(message, path, values)
                sentinels.extend(values)
            else:
                value = _sentinel(len(sentinels))
                _set(message, field, value)
                sentinels.append(value)
            del k
        data = serialize_message(message)
        offsets = []
        for value in sentinels:
            needle = struct.pack('<d', value)
            at = data.find(needle)
            if at < 0 or data.find(needle, at + 1) >= 0:
                raise CdrError('could not locate a field in the serialised template')
            offsets.append(at)
        self.offset = offsets[0]
        if offsets != [self.offset + 8 * j for j in range(len(offsets))]:
            raise CdrError('template fields are not contiguous doubles')
        if data[:2] != _HEADER_LE:
            raise CdrError('template is not little-endian CDR')
        self.count = len(offsets)
        self.buffer = bytearray(data)
        self._pack = struct.Struct(f'<{self.count}d').pack_into
        # Zero the sentinels.
        self._pack(self.buffer, self.offset, *([0.0] * self.count))

    def fill(self, sec: int, nanosec: int, values) -> bytes:
        """Bytes of the message with this stamp and these ``count`` values."""
        buf = self.buffer
        _STAMP.pack_into(buf, 4, sec, nanosec)
        self._pack(buf, self.offset, *values)
        return bytes(buf)


def _sentinel(k: int) -> float:
    return -1.2345678901234567e-277 * (k + 3)


def _set(message, path: str, value) -> None:
    parts = path.split('.')
    target = message
    for part in parts[:-1]:
        target = getattr(target, part)
    setattr(target, parts[-1], value)


def _align(pos: int, n: int) -> int:
    # Alignment is relative to the start of the payload (after the 4-byte encapsulation).
    rel = pos - 4
    return pos + (-rel % n)


def read_stamp(data: bytes) -> tuple[int, int]:
    """(sec, nanosec) of a std_msgs/Header-first message."""
    if len(data) < 12 or data[:2] != _HEADER_LE:
        raise CdrError('not a little-endian CDR message')
    return _STAMP.unpack_from(data, 4)


def _string(data: bytes, pos: int) -> tuple[bytes, int]:
    pos = _align(pos, 4)
    (length,) = _U32.unpack_from(data, pos)
    pos += 4
    end = pos + length
    if length == 0 or end > len(data):
        raise CdrError('bad string')
    return data[pos:end - 1], end


def _double_sequence(data: bytes, pos: int) -> tuple[int, int, int]:
    """(offset of the first double, count, position after) of a sequence<double>."""
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(data, pos)
    pos += 4
    if count:
        pos = _align(pos, 8)
    end = pos + 8 * count
    if end > len(data):
        raise CdrError('truncated double sequence')
    return pos, count, end


def parse_joint_state(data: bytes) -> tuple[int, int, list[bytes], int, int, int, int]:
    """sensor_msgs/JointState: (sec, nanosec, names, pos_offset, n_pos, eff_offset, n_eff)."""
    sec, nanosec = read_stamp(data)
    try:
        _frame, pos = _string(data, 12)
        pos = _align(pos, 4)
        (n_names,) = _U32.unpack_from(data, pos)
        pos += 4
        if n_names > 64:
            raise CdrError('too many names')
        names = []
        for _ in range(n_names):
            name, pos = _string(data, pos)
            names.append(name)
        p_off, n_pos, pos = _double_sequence(data, pos)
        _v_off, _n_vel, pos = _double_sequence(data, pos)
        e_off, n_eff, pos = _double_sequence(data, pos)
    except struct.error as err:
        raise CdrError(f'truncated JointState: {err}') from err
    return sec, nanosec, names, p_off, n_pos, e_off, n_eff


_SIX = struct.Struct('<6d')


def parse_wrench_stamped(data: bytes) -> tuple[int, int, bytes, tuple[float, ...]]:
    """geometry_msgs/WrenchStamped: (sec, nanosec, frame_id, (fx, fy, fz, tx, ty, tz))."""
    sec, nanosec = read_stamp(data)
    try:
        frame, pos = _string(data, 12)
        pos = _align(pos, 8)
        values = _SIX.unpack_from(data, pos)
    except struct.error as err:
        raise CdrError(f'truncated WrenchStamped: {err}') from err
    return sec, nanosec, frame, values


# -- compiled fast path for leg_states ---------------------------------------------------------

JS_OK = 0
JS_MALFORMED = 1  # truncated or not little-endian CDR: no stamp to answer
JS_BAD_LAYOUT = 2  # stamp readable, but names/lengths are not the six legs


@numba.njit(cache=True, nogil=True)
def _u32(data, pos):
    return (data[pos] | (data[pos + 1] << 8) | (data[pos + 2] << 16)
            | (data[pos + 3] << 24))


@numba.njit(cache=True, nogil=True)
def _doubles(data, pos, out, scratch):
    for k in range(out.shape[0]):
        for b in range(8):
            scratch[b] = data[pos + 8 * k + b]
        out[k] = scratch.view(np.float64)[0]


@numba.njit(cache=True, nogil=True)
def _align4(pos):
    return pos + ((-(pos - 4)) % 4)


@numba.njit(cache=True, nogil=True)
def joint_state_into(data, names, name_lengths, positions, efforts, stamp, scratch):
    """Parse a JointState (uint8 array) into ``positions``/``efforts`` (6,) and ``stamp`` (2,).

    ``names`` (6, L) uint8 and ``name_lengths`` (6,) are the expected leg names (an empty name
    list is accepted too). Returns JS_OK, JS_MALFORMED or JS_BAD_LAYOUT.
    """
    n = data.shape[0]
    if n < 16 or data[0] != 0 or data[1] != 1:
        return JS_MALFORMED
    stamp[0] = _u32(data, 4)
    stamp[1] = _u32(data, 8)
    status = JS_OK
    pos = 12
    length = _u32(data, pos)
    pos += 4 + length
    pos = _align4(pos)
    if pos + 4 > n:
        return JS_BAD_LAYOUT
    count = _u32(data, pos)
    pos += 4
    if count != 0 and count != 6:
        status = JS_BAD_LAYOUT
    if count > 64:
        return JS_BAD_LAYOUT
    for i in range(count):
        pos = _align4(pos)
        if pos + 4 > n:
            return JS_BAD_LAYOUT
        length = _u32(data, pos)
        pos += 4
        if pos + length > n:
            return JS_BAD_LAYOUT
        if count == 6:
            if length != name_lengths[i] + 1:
                status = JS_BAD_LAYOUT
            else:
                for c in range(length - 1):
                    if data[pos + c] != names[i, c]:
                        status = JS_BAD_LAYOUT
                        break
        pos += length
    for seq in range(3):
        pos = _align4(pos)
        if pos + 4 > n:
            return JS_BAD_LAYOUT
        count = _u32(data, pos)
        pos += 4
        if count:
            pos += (-(pos - 4)) % 8
        if pos + 8 * count > n:
            return JS_BAD_LAYOUT
        if seq != 1:
            if count != 6:
                status = JS_BAD_LAYOUT
            elif seq == 0:
                _doubles(data, pos, positions, scratch)
            else:
                _doubles(data, pos, efforts, scratch)
        pos += 8 * count
    return status


class JointStateReader:
    """Preallocated parser of leg_states for the six named legs."""

    def __init__(self, names) -> None:
        encoded = [name.encode() for name in names]
        width = max(len(e) for e in encoded)
        self._names = np.zeros((len(encoded), width), dtype=np.uint8)
        for i, e in enumerate(encoded):
            self._names[i, :len(e)] = np.frombuffer(e, dtype=np.uint8)
        self._lengths = np.array([len(e) for e in encoded], dtype=np.int64)
        self.positions = np.zeros(6)
        self.efforts = np.zeros(6)
        self.stamp = np.zeros(2, dtype=np.int64)
        self._scratch = np.zeros(8, dtype=np.uint8)

    def read(self, data: bytes) -> int:
        return joint_state_into(np.frombuffer(data, _U8), self._names, self._lengths,
                                self.positions, self.efforts, self.stamp, self._scratch)


_U8 = np.dtype(np.uint8)
