"""scene_markers: the scene's markers written as raw CDR are the message rclpy would have
serialised from Marker objects (the reference below builds that message field by field).
Compared as deserialised messages: the padding bytes of CDR are unspecified (rclpy leaves
whatever was in its buffer, marker_cdr zeros)."""

import math

from geometry_msgs.msg import Point
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from haptic_common.marker_cdr import marker_array_cdr
from haptic_common.rotations import quaternion_from_matrix
from virtual_env.scene import Box, HalfSpace, Mesh, Sphere, parse_scene, resolve_scene
from virtual_env.tissue import VolumeObject
from virtual_env.virtual_env_node import scene_markers


def reference(scene, frame_id, stamp) -> MarkerArray:
    """The scene's markers built from rclpy's message classes (what the node published before
    it wrote the CDR itself)."""
    markers = [Marker(action=Marker.DELETEALL)]
    for i, o in enumerate(scene.objects):
        m = Marker(ns=o.name, id=i, action=Marker.ADD)
        m.header.frame_id = frame_id
        m.header.stamp.sec, m.header.stamp.nanosec = stamp
        m.color.r, m.color.g, m.color.b, m.color.a = o.color
        m.pose.orientation.w = 1.0
        if isinstance(o, HalfSpace):
            m.type = Marker.CUBE
            p = o.normal * (o.offset - 0.001)
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            z = np.array([0.0, 0.0, 1.0])
            axis = np.cross(z, o.normal)
            s, c = float(np.linalg.norm(axis)), float(np.dot(z, o.normal))
            q = m.pose.orientation
            if s < 1e-12:
                q.w, q.x = (1.0, 0.0) if c > 0 else (0.0, 1.0)
            else:
                angle = math.atan2(s, c)
                q.x, q.y, q.z = (float(v) * math.sin(angle / 2) for v in axis / s)
                q.w = math.cos(angle / 2)
            m.scale.x, m.scale.y, m.scale.z = 0.3, 0.3, 0.002
        elif isinstance(o, Box):
            m.type = Marker.CUBE
            p = o.pose.position
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            q = m.pose.orientation
            q.x, q.y, q.z, q.w = quaternion_from_matrix(o.pose.rotation).tolist()
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in o.size)
        elif isinstance(o, Sphere):
            m.type = Marker.SPHERE
            p = o.center
            m.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))
            m.scale.x = m.scale.y = m.scale.z = 2.0 * o.radius
        elif isinstance(o, VolumeObject):
            continue
        elif isinstance(o, Mesh):
            m.type = Marker.TRIANGLE_LIST
            m.scale.x = m.scale.y = m.scale.z = 1.0
            v = o.vertices[o.faces].reshape(-1, 3).tolist()
            m.points = [Point(x=a, y=b, z=c) for a, b, c in v]
        markers.append(m)
    return MarkerArray(markers=markers)


MIXED = {'objects': [
    {'name': 'floor', 'type': 'halfspace', 'normal': [0, 0, 1], 'offset': 0.1,
     'stiffness': 1e4, 'damping': 1},
    {'name': 'ceiling', 'type': 'plane', 'normal': [0, 0, -1], 'offset': -0.3,
     'stiffness': 1e4, 'damping': 1},
    {'name': 'slope', 'type': 'halfspace', 'normal': [0.3, -0.2, 1], 'offset': 0.1,
     'stiffness': 1e4, 'damping': 1, 'color': [0.1, 0.2, 0.3, 0.4]},
    {'name': 'block', 'type': 'box', 'size': [0.03, 0.014, 0.01],
     'pose': {'position': [0.01, 0, 0.19], 'rpy': [0.1, 0.2, 0.3]},
     'stiffness': 1e4, 'damping': 5},
    {'name': 'ball', 'type': 'sphere', 'radius': 0.005, 'pose': {'position': [0, 0.02, 0.1]},
     'stiffness': 1e4, 'damping': 5},
]}


@pytest.mark.parametrize('scene', ['wall', 'tooth', 'drill_tooth', 'mixed'])
def test_scene_markers_are_the_bytes_rclpy_serialises(scene, tmp_path):
    scene = (parse_scene(MIXED, 'mixed.yaml', tmp_path) if scene == 'mixed'
             else resolve_scene(scene))
    stamp = (12, 345)
    got = deserialize_message(marker_array_cdr(scene_markers(scene, 'base', stamp)),
                              MarkerArray)
    want = deserialize_message(serialize_message(reference(scene, 'base', stamp)), MarkerArray)
    assert len(got.markers) == len(want.markers) > 1
    for g, w in zip(got.markers, want.markers, strict=True):
        assert g == w, (g.ns, g.id)
