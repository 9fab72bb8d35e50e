"""MarkerArray CDR written and read with numpy, against rclpy's own (de)serialisation."""

import numpy as np
import pytest

pytest.importorskip('rclpy')

from geometry_msgs.msg import Point  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import ColorRGBA  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from haptic_common import marker_cdr  # noqa: E402
from haptic_common.marker_cdr import MarkerCdrError, MarkerData  # noqa: E402


def _markers(rng, n_points=(0, 3, 7)):
    out = []
    for i, n in enumerate(n_points):
        out.append(MarkerData(
            ns='x' * (i + 1), id=i * 7 - 3, type=(marker_cdr.TRIANGLE_LIST, marker_cdr.CUBE,
                                                  marker_cdr.SPHERE)[i % 3],
            action=marker_cdr.ADD if i else marker_cdr.DELETE, frame_id='base' + 'f' * i,
            stamp=(12 + i, 345 + i), position=tuple(rng.normal(size=3)),
            orientation=(0.0, 0.6, 0.0, 0.8), scale=(0.3, 0.2, 0.001),
            color=(0.25, 0.5, 0.75, 1.0), points=rng.normal(size=(n, 3)),
            colors=rng.random((n if i % 2 else 0, 4)).astype(np.float32), text='t' * i))
    return out


@pytest.mark.parametrize('seed', range(4))
def test_written_bytes_deserialise_with_rclpy(seed):
    rng = np.random.default_rng(seed)
    markers = _markers(rng, n_points=tuple(rng.integers(0, 9, size=seed + 1)))
    msg = deserialize_message(marker_cdr.marker_array_cdr(markers), MarkerArray)
    assert len(msg.markers) == len(markers)
    for m, want in zip(msg.markers, markers, strict=True):
        assert (m.ns, m.id, m.type, m.action) == (want.ns, want.id, want.type, want.action)
        assert m.header.frame_id == want.frame_id
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == want.stamp
        p, q = m.pose.position, m.pose.orientation
        assert (p.x, p.y, p.z) == want.position
        assert (q.x, q.y, q.z, q.w) == want.orientation
        assert (m.scale.x, m.scale.y, m.scale.z) == want.scale
        assert (m.color.r, m.color.g, m.color.b, m.color.a) == want.color
        got = np.array([(v.x, v.y, v.z) for v in m.points]).reshape(-1, 3)
        assert np.array_equal(got, want.points)
        got = np.array([(c.r, c.g, c.b, c.a) for c in m.colors], np.float32).reshape(-1, 4)
        assert np.array_equal(got, want.colors)
        assert m.text == want.text


def test_rclpy_bytes_read_back():
    msg = MarkerArray()
    for i in range(3):
        m = Marker(ns=f'chunk{"_" * i}', id=i, type=Marker.TRIANGLE_LIST, action=Marker.ADD)
        m.header.frame_id = 'base'
        m.header.stamp.sec = 4
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 1.0
        m.points = [Point(x=0.1 * k, y=-0.2 * k, z=0.3 + k) for k in range(3 * i)]
        m.colors = [ColorRGBA(r=0.5, g=0.25, b=0.125, a=1.0) for _ in range(3 * i)]
        m.text = 'abc'[:i]
        m.mesh_resource = 'package://x'  # not modelled: skipped over
        msg.markers.append(m)
    got = marker_cdr.read_marker_array(serialize_message(msg))
    assert [g.ns for g in got] == [m.ns for m in msg.markers]
    for g, m in zip(got, msg.markers, strict=True):
        assert g.points.shape == (len(m.points), 3) and g.colors.shape == (len(m.colors), 4)
        want = np.array([(v.x, v.y, v.z) for v in m.points]).reshape(-1, 3)
        assert np.array_equal(g.points, want)
        assert g.text == m.text and g.frame_id == 'base' and g.stamp == (4, 0)
        assert g.orientation == (0.0, 0.0, 0.0, 1.0)


def test_write_read_round_trip_and_empty_array():
    rng = np.random.default_rng(7)
    markers = _markers(rng)
    got = marker_cdr.read_marker_array(marker_cdr.marker_array_cdr(markers))
    for g, want in zip(got, markers, strict=True):
        assert np.array_equal(g.points, want.points) and np.array_equal(g.colors, want.colors)
        assert (g.ns, g.id, g.position) == (want.ns, want.id, want.position)
    assert marker_cdr.read_marker_array(marker_cdr.marker_array_cdr([])) == []
    assert len(deserialize_message(marker_cdr.marker_array_cdr([]), MarkerArray).markers) == 0


def test_bad_bytes_raise():
    data = marker_cdr.marker_array_cdr(_markers(np.random.default_rng(1)))
    for bad in (b'', b'\x01\x00\x00\x00' + data[4:], data[:len(data) // 2],
                data[:4] + b'\xff\xff\xff\x7f'):
        with pytest.raises(MarkerCdrError):
            marker_cdr.read_marker_array(bad)
