"""visualization_msgs/MarkerArray as raw CDR (XCDR1, little endian), points and colours as numpy.

A triangle-list marker of a tooth chunk or the molar holds thousands of ``geometry_msgs/Point``;
rclpy builds a Python object per point and converts each to C when it publishes (about 1 ms per
100 triangles here: 70 ms for four display chunks of the drilled tooth, seconds for the shipped
molar's scene). Publishers here write the CDR bytes directly from numpy arrays and publish them
with ``Publisher.publish(bytes)``; subscribers take ``raw=True`` and read the points back as one
array. Every field of the Jazzy ``Marker`` is written (those not modelled here empty), so the
bytes deserialise with rclpy, rosbags or any DDS reader; the tests round-trip both ways through
``rclpy.serialization``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
import struct

import numpy as np

__all__ = [
    'ADD',
    'CUBE',
    'DELETE',
    'DELETEALL',
    'SPHERE',
    'TRIANGLE_LIST',
    'MarkerCdrError',
    'MarkerData',
    'marker_array_cdr',
    'read_marker_array',
]

# visualization_msgs/Marker constants (the message's own values)
CUBE, SPHERE, TRIANGLE_LIST = 1, 2, 11
ADD, DELETE, DELETEALL = 0, 2, 3

_ENCAPSULATION = b'\x00\x01\x00\x00'  # CDR_LE, options 0
_U32 = struct.Struct('<I')
_I32 = struct.Struct('<i')
_STAMP = struct.Struct('<iI')
_3I = struct.Struct('<3i')
_10D = struct.Struct('<10d')  # pose (position, orientation) and scale
_4F = struct.Struct('<4f')


class MarkerCdrError(ValueError):
    """Bytes that are not a little-endian CDR visualization_msgs/MarkerArray."""


@dataclass(frozen=True)
class MarkerData:
    """The fields of a visualization_msgs/Marker this stack uses (the others are empty)."""

    ns: str
    id: int
    type: int = TRIANGLE_LIST
    action: int = ADD
    frame_id: str = ''
    stamp: tuple[int, int] = (0, 0)  # sec, nanosec
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x, y, z, w
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # r, g, b, a
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (n, 3) m
    # (n, 4) r, g, b, a per point, or (0, 4)
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.float32))
    text: str = ''


class _Writer:
    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def align(self, n: int) -> None:
        # alignment counts from the payload, after the 4-byte encapsulation
        self.buf += bytes(-(len(self.buf) - 4) % n)

    def u32(self, value: int) -> None:
        self.align(4)
        self.buf += _U32.pack(value)

    def string(self, text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        self.u32(len(data))
        self.buf += data

    def empty_sequences(self, n: int) -> None:
        for _ in range(n):
            self.u32(0)


def _write_marker(w: _Writer, m: MarkerData) -> None:
    w.align(4)
    w.buf += _STAMP.pack(*m.stamp)
    w.string(m.frame_id)
    w.string(m.ns)
    w.align(4)
    w.buf += _3I.pack(m.id, m.type, m.action)
    w.align(8)
    w.buf += _10D.pack(*m.position, *m.orientation, *m.scale)
    w.buf += _4F.pack(*m.color)
    w.buf += _STAMP.pack(0, 0)  # lifetime: forever
    w.buf.append(0)  # frame_locked
    points = np.ascontiguousarray(m.points, dtype='<f8').reshape(-1, 3)
    w.u32(len(points))
    if len(points):
        w.align(8)
        w.buf += points.tobytes()
    colors = np.ascontiguousarray(m.colors, dtype='<f4').reshape(-1, 4)
    w.u32(len(colors))
    w.buf += colors.tobytes()
    w.string('')  # texture_resource
    w.align(4)
    w.buf += _STAMP.pack(0, 0)  # texture (sensor_msgs/CompressedImage): header,
    w.string('')
    w.string('')  # format,
    w.empty_sequences(2)  # data; uv_coordinates
    w.string(m.text)
    w.string('')  # mesh_resource
    w.string('')  # mesh_file: filename,
    w.empty_sequences(1)  # data
    w.buf.append(0)  # mesh_use_embedded_materials


def marker_array_cdr(markers: Iterable[MarkerData]) -> bytes:
    """The serialised visualization_msgs/MarkerArray of ``markers`` (for publish(bytes))."""
    markers = list(markers)
    w = _Writer()
    w.u32(len(markers))
    for m in markers:
        _write_marker(w, m)
    return bytes(w.buf)


class _Reader:
    def __init__(self, data: bytes) -> None:
        if len(data) < 8 or bytes(data[:2]) != _ENCAPSULATION[:2]:
            raise MarkerCdrError('not a little-endian CDR message')
        self.data = memoryview(data)
        self.pos = 4

    def align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def take(self, n: int) -> memoryview:
        end = self.pos + n
        if end > len(self.data):
            raise MarkerCdrError('truncated MarkerArray')
        out = self.data[self.pos:end]
        self.pos = end
        return out

    def unpack(self, fmt: struct.Struct, alignment: int):
        self.align(alignment)
        return fmt.unpack(self.take(fmt.size))

    def u32(self) -> int:
        return self.unpack(_U32, 4)[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            raise MarkerCdrError('bad string (no terminator)')
        return bytes(self.take(n)[:-1]).decode('utf-8', errors='replace')

    def array(self, count: int, dtype: str, width: int, alignment: int) -> np.ndarray:
        if count == 0:
            return np.zeros((0, width), dtype=dtype[1:])
        self.align(alignment)
        size = np.dtype(dtype).itemsize * width * count
        return np.frombuffer(self.take(size), dtype=dtype).reshape(count, width).copy()

    def skip_bytes(self) -> None:
        self.take(self.u32())


def _read_marker(r: _Reader) -> MarkerData:
    stamp = r.unpack(_STAMP, 4)
    frame_id = r.string()
    ns = r.string()
    marker_id, kind, action = r.unpack(_3I, 4)
    values = r.unpack(_10D, 8)
    color = r.unpack(_4F, 4)
    r.unpack(_STAMP, 4)  # lifetime
    r.take(1)  # frame_locked
    points = r.array(r.u32(), '<f8', 3, 8)
    colors = r.array(r.u32(), '<f4', 4, 4)
    r.string()  # texture_resource
    r.unpack(_STAMP, 4)  # texture: header,
    r.string()
    r.string()  # format,
    r.skip_bytes()  # data
    uv = r.u32()
    r.take(8 * uv)
    text = r.string()
    r.string()  # mesh_resource
    r.string()  # mesh_file: filename,
    r.skip_bytes()  # data
    r.take(1)  # mesh_use_embedded_materials
    return MarkerData(ns=ns, id=marker_id, type=kind, action=action, frame_id=frame_id,
                      stamp=tuple(stamp), position=values[0:3], orientation=values[3:7],
                      scale=values[7:10], color=color, points=points, colors=colors, text=text)


def read_marker_array(data: bytes) -> list[MarkerData]:
    """The markers of a serialised visualization_msgs/MarkerArray (a raw subscription's
    bytes), points and colours as arrays; raises :class:`MarkerCdrError` on bad bytes."""
    r = _Reader(data)
    try:
        count = r.u32()
        if count > len(data):
            raise MarkerCdrError(f'MarkerArray claims {count} markers in {len(data)} bytes')
        return [_read_marker(r) for _ in range(count)]
    except struct.error as exc:
        raise MarkerCdrError(f'truncated MarkerArray: {exc}') from exc
