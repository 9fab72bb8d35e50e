"""Fast CDR (XCDR1, little endian) read/write of the stack's fixed-layout messages.

rclpy's Python <-> C message conversion costs more per message than the whole control
computation (benchmarks/bench_control.py measures both; figures in the README), and it sits on
the latency path driver -> control -> driver. The driver and the control node therefore subscribe
their inputs with ``raw=True`` and parse the few fields they need here, and publish
pre-serialised templates in which only the numbers are overwritten
(``Publisher.publish(bytes)``). Offsets are found by serialising the template with sentinel
values through rclpy itself, so the layout always matches the installed typesupport; the tests
round-trip every message through ``rclpy.serialization.deserialize_message``.
"""

from __future__ import annotations

import struct

import numpy as np
from rclpy.serialization import serialize_message

from haptic_common._cdr_kernels import JS_BAD_LAYOUT, JS_MALFORMED, JS_OK, joint_state_into

__all__ = [
    'JS_BAD_LAYOUT',
    'JS_MALFORMED',
    'JS_OK',
    'CdrError',
    'JointStateReader',
    'RawTemplate',
    'joint_state_into',
    'parse_joint_state',
    'parse_pose_stamped',
    'parse_twist_stamped',
    'parse_wrench_stamped',
    'read_stamp',
]

_HEADER_LE = b'\x00\x01'  # CDR_LE encapsulation
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR message of the expected layout."""


class RawTemplate:
    """A serialised message whose stamp and float fields are patched in place.

    ``fields`` are attribute paths of float (float64) fields, or ``'effort'``-style sequence
    fields given as ``(path, length)``. Values are written in that order; fields that lie
    next to each other in the CDR stream are written with one ``pack_into`` (a JointState's
    position, velocity and effort sequences are three runs, the geometry messages one).
    """

    def __init__(self, message, fields) -> None:
        sentinels = []
        for field in fields:
            if isinstance(field, tuple):
                path, length = field
                values = [_sentinel(len(sentinels) + j) for j in range(length)]
                _set(message, path, values)
                sentinels.extend(values)
            else:
                value = _sentinel(len(sentinels))
                _set(message, field, value)
                sentinels.append(value)
        data = serialize_message(message)
        offsets = []
        for value in sentinels:
            needle = struct.pack('<d', value)
            at = data.find(needle)
            if at < 0 or data.find(needle, at + 1) >= 0:
                raise CdrError('could not locate a field in the serialised template')
            offsets.append(at)
        if data[:2] != _HEADER_LE:
            raise CdrError('template is not little-endian CDR')
        # runs of adjacent doubles: (offset, first value, count)
        runs = []
        for k, at in enumerate(offsets):
            if runs and at == runs[-1][0] + 8 * runs[-1][2]:
                runs[-1][2] += 1
            else:
                runs.append([at, k, 1])
        self.count = len(offsets)
        self.buffer = bytearray(data)
        self._runs = [
            (struct.Struct(f'<{n}d').pack_into, at, first, first + n) for at, first, n in runs
        ]
        # Zero the sentinels.
        for pack, at, first, end in self._runs:
            pack(self.buffer, at, *([0.0] * (end - first)))

    def fill(self, sec: int, nanosec: int, values) -> bytes:
        """Bytes of the message with this stamp and these ``count`` values."""
        buf = self.buffer
        _STAMP.pack_into(buf, 4, sec, nanosec)
        for pack, at, first, end in self._runs:
            pack(buf, at, *values[first:end])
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
_SEVEN = struct.Struct('<7d')


def _parse_stamped_doubles(data: bytes, doubles: struct.Struct, what: str
                           ) -> tuple[int, int, bytes, tuple[float, ...]]:
    """A std_msgs/Header followed by only float64 fields (``doubles``: the stamped geometry
    messages): (sec, nanosec, frame_id, values)."""
    sec, nanosec = read_stamp(data)
    try:
        frame, pos = _string(data, 12)
        values = doubles.unpack_from(data, _align(pos, 8))
    except struct.error as err:
        raise CdrError(f'truncated {what}: {err}') from err
    return sec, nanosec, frame, values


def parse_wrench_stamped(data: bytes) -> tuple[int, int, bytes, tuple[float, ...]]:
    """geometry_msgs/WrenchStamped: (sec, nanosec, frame_id, (fx, fy, fz, tx, ty, tz))."""
    return _parse_stamped_doubles(data, _SIX, 'WrenchStamped')


def parse_twist_stamped(data: bytes) -> tuple[int, int, bytes, tuple[float, ...]]:
    """geometry_msgs/TwistStamped: (sec, nanosec, frame_id, (vx, vy, vz, wx, wy, wz))."""
    return _parse_stamped_doubles(data, _SIX, 'TwistStamped')


def parse_pose_stamped(data: bytes) -> tuple[int, int, bytes, tuple[float, ...]]:
    """geometry_msgs/PoseStamped: (sec, nanosec, frame_id, (x, y, z, qx, qy, qz, qw))."""
    return _parse_stamped_doubles(data, _SEVEN, 'PoseStamped')


# -- compiled fast path for leg_states (the kernel is in _cdr_kernels) ------------------------

class JointStateReader:
    """Preallocated parser of a JointState of the six named legs: leg_states (positions and
    efforts) or, with ``need_positions=False``, a current command (efforts)."""

    def __init__(self, names, need_positions: bool = True) -> None:
        self._need_positions = need_positions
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
                                self.positions, self.efforts, self.stamp, self._scratch,
                                self._need_positions)


_U8 = np.dtype(np.uint8)
