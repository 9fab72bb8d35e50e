"""Reading and writing rosbag2 bags (MCAP storage + metadata.yaml) with the rosbags library.

ROS-free: only rosbags, numpy, PyYAML and the topic contract (``haptic_common.contract``) are
used, so the report runs without a ROS install.

The bytes stored in a bag are CDR exactly as rmw publishes them (what `ros2 bag record` stores
too). rclpy / Fast CDR pads serialised messages at the end with up to 8 bytes (uninitialised
padding after e.g. an empty sequence), which rosbags' strict size check rejects
("CDR message size mismatch"); `deserialize` therefore retries on a prefix of the buffer.
A prefix that parses gives exactly the message the full buffer encodes, because CDR is read
front to back and the retry only drops trailing bytes.

Strategy of a session: stored in the bag's metadata.yaml `custom_data` (key `strategy`),
which rosbag2 keeps and `ros2 bag info` ignores; a sidecar `session.yaml` with a `strategy`
key in the bag directory is read as a fallback (for bags recorded with `ros2 bag record`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
import struct

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from haptic_common import yaml_text
from haptic_common.contract import BASE_FRAME, RECORDED_TOPICS

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

# Topic contract of docs/interfaces.md (names relative; recorded fully resolved).
DEFAULT_TOPICS: dict[str, str] = RECORDED_TOPICS

STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
# rosbag2 metadata version 8 (Jazzy reads versions <= 9; 8 is also readable by Iron).
BAG_VERSION = 8
SESSION_FILE = 'session.yaml'


def to_ros2_type(msgtype: str) -> str:
    """Normalise 'pkg/Type' or 'pkg/msg/Type' to 'pkg/msg/Type'."""
    parts = msgtype.split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    return msgtype


def known_type(msgtype: str) -> bool:
    return to_ros2_type(msgtype) in TYPESTORE.types


def header_stamp_ns(raw: bytes | memoryview) -> int:
    """Stamp of a CDR message whose first field is std_msgs/Header (no deserialisation).

    Layout: 4 bytes encapsulation header, int32 sec, uint32 nanosec (little or big endian).
    """
    fmt = '<iI' if raw[1] == 1 else '>iI'
    sec, nsec = struct.unpack_from(fmt, raw, 4)
    return sec * 1_000_000_000 + nsec


def deserialize(raw: bytes | memoryview, msgtype: str):
    """CDR bytes -> rosbags message; tolerant to the trailing padding rclpy writes."""
    msgtype = to_ros2_type(msgtype)
    try:
        return TYPESTORE.deserialize_cdr(raw, msgtype)
    except SerdeError as exc:
        if 'size mismatch' not in str(exc):
            raise
        err = exc
    data = bytes(raw)
    for cut in range(4, 13, 4):
        try:
            return TYPESTORE.deserialize_cdr(data[:len(data) - cut], msgtype)
        except SerdeError as exc:
            err = exc
    raise err


def needs_normalising(raw: bytes | memoryview, msgtype: str) -> bool:
    """True when rosbags cannot read these rclpy bytes as they are (trailing padding).

    Fast CDR pads some messages (a JointState with empty arrays: 8 bytes) beyond what rosbags'
    size check accepts; rosbags' own reader then refuses the whole topic.
    """
    try:
        TYPESTORE.deserialize_cdr(raw, to_ros2_type(msgtype))
    except SerdeError:
        return True
    return False


def normalise_cdr(raw: bytes | memoryview, msgtype: str) -> bytes:
    """The same message as canonical CDR, which rosbags and rclpy both read."""
    if to_ros2_type(msgtype) == _JOINT_STATE:
        try:
            return canonical_joint_state(raw)
        except ValueError:
            pass  # not a little-endian JointState this reads: rosbags names the problem
    return serialize(deserialize(raw, msgtype), msgtype)


_JOINT_STATE = 'sensor_msgs/msg/JointState'
_U32 = struct.Struct('<I')
_TRAILING_MAX = 15
"""Trailing bytes a parse may leave (rclpy pads up to 8; :func:`deserialize` drops up to 12
plus rosbags' own 3 of alignment)."""


def canonical_joint_state(raw: bytes | memoryview) -> bytes:
    """A little-endian sensor_msgs/JointState as canonical CDR: the bytes rosbags'
    ``serialize(deserialize(raw))`` gives (the padding zeroed, no trailing bytes), at a
    fraction of its cost (the recorder normalises every ``current_command``, 1 kHz).
    Raises ValueError on anything else."""
    try:
        return _canonical_joint_state(bytes(raw))
    except struct.error as err:
        raise ValueError(f'truncated JointState: {err}') from err


def _canonical_joint_state(data: bytes) -> bytes:
    if len(data) < 12 or data[:2] != b'\x00\x01':
        raise ValueError('not little-endian CDR')
    out = bytearray(b'\x00\x01\x00\x00')
    out += data[4:12]  # stamp
    pos = _copy_string(data, 12, out)  # frame_id
    pos += -(pos - 4) % 4
    (count,) = _U32.unpack_from(data, pos)
    if 8 * count > len(data):
        raise ValueError('too many names')
    pos += 4
    _pad(out, 4)
    out += _U32.pack(count)
    for _ in range(count):
        pos = _copy_string(data, pos, out)
    for _ in range(3):  # position, velocity, effort
        pos += -(pos - 4) % 4
        (count,) = _U32.unpack_from(data, pos)
        pos += 4
        _pad(out, 4)
        out += _U32.pack(count)
        if count:
            pos += -(pos - 4) % 8
            _pad(out, 8)
            end = pos + 8 * count
            if end > len(data):
                raise ValueError('truncated double sequence')
            out += data[pos:end]
            pos = end
    if not 0 <= len(data) - pos <= _TRAILING_MAX:
        raise ValueError('trailing bytes')
    return bytes(out)


def _pad(out: bytearray, n: int) -> None:
    out += bytes(-(len(out) - 4) % n)


def _copy_string(data: bytes, pos: int, out: bytearray) -> int:
    """Copy the CDR string at ``pos`` (aligned first) to ``out``; the position after it."""
    pos += -(pos - 4) % 4
    (length,) = _U32.unpack_from(data, pos)
    pos += 4
    end = pos + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError('bad string')
    data[pos:end - 1].decode()  # rosbags reads text: bytes it cannot decode take its path
    _pad(out, 4)
    out += _U32.pack(length)
    out += data[pos:end]
    return end


def serialize(msg, msgtype: str) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(msg, to_ros2_type(msgtype)))


class BagWriter:
    """A rosbag2 bag (default MCAP) opened for writing; context manager; close() idempotent."""

    def __init__(self, path: str | Path, storage: str = 'mcap',
                 custom_data: dict[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise ValueError(f'storage must be one of {sorted(STORAGES)}, not {storage!r}')
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(str(key), str(value))
        self._writer.open()
        self._conns: dict[str, object] = {}
        self._types: dict[str, str] = {}
        self.closed = False

    def add_topic(self, topic: str, msgtype: str):
        msgtype = to_ros2_type(msgtype)
        if topic in self._conns:
            if self._types[topic] != msgtype:
                raise ValueError(f'{topic} already added with type {self._types[topic]}')
            return self._conns[topic]
        conn = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
        self._conns[topic] = conn
        self._types[topic] = msgtype
        return conn

    def has_topic(self, topic: str) -> bool:
        return topic in self._conns

    def write_raw(self, topic: str, t_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._conns[topic], int(t_ns), data)

    def write(self, topic: str, t_ns: int, msg, msgtype: str | None = None) -> None:
        """Write a rosbags message object (adds the topic with msg's type if needed)."""
        msgtype = to_ros2_type(msgtype or msg.__msgtype__)
        self.add_topic(topic, msgtype)
        self.write_raw(topic, t_ns, serialize(msg, msgtype))

    def set_custom_data(self, key: str, value: str) -> None:
        self._writer.set_custom_data(str(key), str(value))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def is_bag(path: str | Path) -> bool:
    return (Path(path) / 'metadata.yaml').is_file()


def find_bags(paths: Iterable[str | Path]) -> list[Path]:
    """Bag directories: each path is a bag or a directory whose sub-directories are bags."""
    found: list[Path] = []
    for p in map(Path, paths):
        if is_bag(p):
            found.append(p)
        elif p.is_dir():
            found.extend(sorted(c for c in p.iterdir() if is_bag(c)))
    return found


def read_metadata(path: str | Path) -> dict:
    text = (Path(path) / 'metadata.yaml').read_text()
    return yaml_text.safe_load(text)['rosbag2_bagfile_information']


def session_info(path: str | Path) -> dict[str, str]:
    """custom_data of metadata.yaml, overlaid on the optional sidecar session.yaml."""
    info: dict[str, str] = {}
    side = Path(path) / SESSION_FILE
    if side.is_file():
        sidecar = yaml_text.safe_load(side.read_text()) or {}
        info.update({str(k): str(v) for k, v in sidecar.items()})
    info.update(read_metadata(path).get('custom_data') or {})
    return info


def match_topic(names: Iterable[str], base: str) -> str | None:
    """Fully resolved topic in `names` for a contract name ('servo_cf' -> '/haptic/servo_cf')."""
    names = list(names)
    if base.startswith('/'):
        return base if base in names else None
    hits = [n for n in names if n == base or n == '/' + base or n.endswith('/' + base)]
    return min(hits, key=len) if hits else None


def iter_raw(path: str | Path, topics: Iterable[str] | None = None
             ) -> Iterator[tuple[str, str, int, bytes]]:
    """(topic, msgtype, bag timestamp ns, CDR bytes) in bag order."""
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in set(topics)]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t_ns, raw


def iter_messages(path: str | Path, topics: Iterable[str] | None = None):
    """(topic, msgtype, bag timestamp ns, rosbags message) in bag order."""
    for topic, msgtype, t_ns, raw in iter_raw(path, topics):
        yield topic, msgtype, t_ns, deserialize(raw, msgtype)


@dataclass
class Series:
    """One topic as arrays: t = header stamps [s] (bag time where stamps are zero)."""

    topic: str
    msgtype: str
    t: np.ndarray
    t_bag: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


def _vec3(v) -> list[float]:
    return [v.x, v.y, v.z]


def _row(msgtype: str, msg) -> dict[str, list[float]]:
    if msgtype == 'geometry_msgs/msg/WrenchStamped':
        return {'force': _vec3(msg.wrench.force), 'torque': _vec3(msg.wrench.torque)}
    if msgtype == 'geometry_msgs/msg/PoseStamped':
        q = msg.pose.orientation
        return {'position': _vec3(msg.pose.position), 'orientation': [q.x, q.y, q.z, q.w]}
    if msgtype == 'geometry_msgs/msg/TwistStamped':
        return {'linear': _vec3(msg.twist.linear), 'angular': _vec3(msg.twist.angular)}
    if msgtype == 'sensor_msgs/msg/JointState':
        return {'position': list(msg.position), 'velocity': list(msg.velocity),
                'effort': list(msg.effort)}
    return {}


def _stack(rows: list[list[float]]) -> np.ndarray:
    width = max((len(r) for r in rows), default=0)
    if width == 0 or any(len(r) != width for r in rows):
        return np.zeros((len(rows), 0))
    return np.asarray(rows, dtype=float)


def load_series(path: str | Path, topics: Iterable[str] | None = None) -> dict[str, Series]:
    """Topics of a bag as arrays, keyed by resolved topic name."""
    raw: dict[str, tuple[str, list, list, dict[str, list]]] = {}
    for topic, msgtype, t_ns, msg in iter_messages(path, topics):
        entry = raw.setdefault(topic, (msgtype, [], [], {}))
        stamp = getattr(msg, 'header', None)
        t_stamp = (stamp.stamp.sec * 1_000_000_000 + stamp.stamp.nanosec) if stamp else 0
        entry[1].append(t_stamp if t_stamp > 0 else t_ns)
        entry[2].append(t_ns)
        for key, value in _row(msgtype, msg).items():
            entry[3].setdefault(key, []).append(value)
    out = {}
    for topic, (msgtype, t, t_bag, cols) in raw.items():
        out[topic] = Series(topic, msgtype, np.asarray(t, dtype=np.int64) * 1e-9,
                            np.asarray(t_bag, dtype=np.int64) * 1e-9,
                            {k: _stack(v) for k, v in cols.items()})
    return out


# --- message constructors (rosbags message classes; for synthetic bags and tests) ---------

_T = TYPESTORE.types


def _header(t_ns: int, frame_id: str = BASE_FRAME):
    return _T['std_msgs/msg/Header'](
        stamp=_T['builtin_interfaces/msg/Time'](sec=int(t_ns // 1_000_000_000),
                                                nanosec=int(t_ns % 1_000_000_000)),
        frame_id=frame_id)


def _v3(v, cls='geometry_msgs/msg/Vector3'):
    x, y, z = (float(c) for c in v)
    return _T[cls](x=x, y=y, z=z)


def wrench_stamped(t_ns: int, force, torque=(0.0, 0.0, 0.0), frame_id: str = BASE_FRAME):
    return _T['geometry_msgs/msg/WrenchStamped'](
        header=_header(t_ns, frame_id),
        wrench=_T['geometry_msgs/msg/Wrench'](force=_v3(force), torque=_v3(torque)))


def pose_stamped(t_ns: int, position, orientation=(0.0, 0.0, 0.0, 1.0),
                 frame_id: str = BASE_FRAME):
    qx, qy, qz, qw = (float(c) for c in orientation)
    return _T['geometry_msgs/msg/PoseStamped'](
        header=_header(t_ns, frame_id),
        pose=_T['geometry_msgs/msg/Pose'](
            position=_v3(position, 'geometry_msgs/msg/Point'),
            orientation=_T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw)))


def twist_stamped(t_ns: int, linear, angular=(0.0, 0.0, 0.0), frame_id: str = BASE_FRAME):
    return _T['geometry_msgs/msg/TwistStamped'](
        header=_header(t_ns, frame_id),
        twist=_T['geometry_msgs/msg/Twist'](linear=_v3(linear), angular=_v3(angular)))


def joint_state(t_ns: int, names, position=(), velocity=(), effort=(), frame_id: str = ''):
    return _T['sensor_msgs/msg/JointState'](
        header=_header(t_ns, frame_id), name=list(names),
        position=np.asarray(position, dtype=np.float64),
        velocity=np.asarray(velocity, dtype=np.float64),
        effort=np.asarray(effort, dtype=np.float64))
