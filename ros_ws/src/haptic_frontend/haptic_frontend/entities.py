"""Foxglove well-known messages of the simulator view, from plain arrays (ROS-free).

* the scene: :func:`scene_update` -- every object as a ``SceneEntity`` (meshes as indexed
  ``TriangleListPrimitive``, slabs and boxes as cubes, spheres), all previous entities deleted
  first, the scene version in each entity's metadata (``scene_version``);
* the tool: :func:`tool_update` -- burr (sphere at the TCP), shaft (cylinder along tool +z)
  and the god-object proxy;
* the contacts: :func:`contacts_update` -- one arrow per contact point along its normal,
  scaled with the rendered force, plus a dot at the point;
* :func:`pose_in_frame` and :func:`wrench_json` for the TCP pose and the wrench channels.

Units are SI (m), frame ``base`` (z up).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    KeyValuePair,
    Point3,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)
import numpy as np

BURR_COLOR = (0.85, 0.75, 0.3, 1.0)
SHAFT_COLOR = (0.7, 0.72, 0.75, 1.0)
PROXY_COLOR = (0.2, 0.8, 0.2, 0.45)
CONTACT_COLOR = (1.0, 0.25, 0.2, 1.0)
MIN_ARROW_M = 0.001


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object of the scene as the view draws it (from virtual_env's scene markers).

    ``kind``: 'cube' (``size`` = edge lengths), 'sphere' (``size`` = diameters) or 'triangles'
    (``vertices`` (3k, 3): k triangles, corner after corner, in the base frame)."""

    name: str
    kind: str
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)  # x y z w
    size: tuple[float, float, float] = (1.0, 1.0, 1.0)
    color: tuple[float, float, float, float] = (0.9, 0.9, 0.85, 1.0)
    vertices: np.ndarray | None = None


def timestamp(stamp_ns: int) -> Timestamp:
    return Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


def _pose(position: Sequence[float], orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
          ) -> Pose:
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in orientation)
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _color(rgba: Sequence[float]) -> Color:
    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _vector(v: Sequence[float]) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def indexed_mesh(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner-after-corner triangle vertices (3k, 3) -> (unique vertices, indices (3k,)).

    A watertight mesh shares each vertex among ~6 triangles: the indexed form is ~4x smaller
    on the wire (the 20k-triangle molar: 0.5 MB instead of 1.8 MB)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if v.shape[0] % 3:
        raise ValueError(f'a triangle list needs 3k vertices, got {v.shape[0]}')
    unique, inverse = np.unique(v, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1).astype(np.int64)


def scene_update(objects: Sequence[SceneObject], version: int, stamp_ns: int,
                 frame_id: str = 'base') -> SceneUpdate:
    """All entities of a scene, replacing whatever was shown before."""
    meta = [KeyValuePair(key='scene_version', value=str(int(version)))]
    entities = []
    for i, obj in enumerate(objects):
        kwargs = {}
        pose = _pose(obj.position, obj.orientation)
        if obj.kind == 'cube':
            kwargs['cubes'] = [CubePrimitive(pose=pose, size=_vector(obj.size),
                                             color=_color(obj.color))]
        elif obj.kind == 'sphere':
            kwargs['spheres'] = [SpherePrimitive(pose=pose, size=_vector(obj.size),
                                                 color=_color(obj.color))]
        elif obj.kind == 'triangles':
            if obj.vertices is None:
                raise ValueError(f'scene object {obj.name!r}: a triangle list needs vertices')
            unique, indices = indexed_mesh(obj.vertices)
            kwargs['triangles'] = [TriangleListPrimitive(
                pose=pose, points=[Point3(x=a, y=b, z=c) for a, b, c in unique.tolist()],
                color=_color(obj.color), indices=indices.tolist())]
        else:
            raise ValueError(f'scene object {obj.name!r}: unknown kind {obj.kind!r}')
        entities.append(SceneEntity(timestamp=timestamp(stamp_ns), frame_id=frame_id,
                                    id=f'scene/{i}/{obj.name}', metadata=meta, **kwargs))
    deletions = [SceneEntityDeletion(timestamp=timestamp(stamp_ns),
                                     type=SceneEntityDeletionType.All)]
    return SceneUpdate(deletions=deletions, entities=entities)


def _rotate(q: Sequence[float], v: Sequence[float]) -> list[float]:
    """Rotate v by the unit quaternion q (x, y, z, w)."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return [vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx]


def quaternion_x_to(direction: Sequence[float]) -> tuple[float, float, float, float]:
    """Shortest rotation taking +x onto ``direction`` (an arrow's pose: arrows point along +x)."""
    dx, dy, dz = (float(v) for v in direction)
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    if n < 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    dx, dy, dz = dx / n, dy / n, dz / n
    w = 1.0 + dx  # q = (x cross d, 1 + x . d), normalised
    if w < 1e-9:  # opposite: half a turn about z
        return (0.0, 0.0, 1.0, 0.0)
    qx, qy, qz = 0.0, -dz, dy
    s = math.sqrt(qx * qx + qy * qy + qz * qz + w * w)
    return (qx / s, qy / s, qz / s, w / s)


def tool_update(position: Sequence[float], orientation: Sequence[float], burr_radius: float,
                shaft_radius: float, shaft_length: float, proxy: Sequence[float] | None,
                stamp_ns: int, frame_id: str = 'base') -> SceneUpdate:
    """Burr and shaft at the TCP pose; the proxy as a translucent sphere (if known)."""
    q = tuple(float(v) for v in orientation)
    axis = _rotate(q, (0.0, 0.0, 0.5 * shaft_length))
    centre = [float(position[i]) + axis[i] for i in range(3)]
    d = 2.0 * burr_radius
    stamp = timestamp(stamp_ns)
    entities = [
        SceneEntity(timestamp=stamp, frame_id=frame_id, id='tool/burr', spheres=[
            SpherePrimitive(pose=_pose(position, q), size=Vector3(x=d, y=d, z=d),
                            color=_color(BURR_COLOR))]),
        SceneEntity(timestamp=stamp, frame_id=frame_id, id='tool/shaft', cylinders=[
            CylinderPrimitive(pose=_pose(centre, q),
                              size=Vector3(x=2 * shaft_radius, y=2 * shaft_radius,
                                           z=shaft_length),
                              bottom_scale=1.0, top_scale=1.0, color=_color(SHAFT_COLOR))]),
    ]
    if proxy is not None:
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame_id, id='tool/proxy',
                                    spheres=[SpherePrimitive(
                                        pose=_pose(proxy), size=Vector3(x=d, y=d, z=d),
                                        color=_color(PROXY_COLOR))]))
    return SceneUpdate(entities=entities)


def contact_arrow_lengths(depths: Sequence[float], force_n: float, metres_per_newton: float
                          ) -> list[float]:
    """Arrow length of each contact [m]: its share of the rendered force, by penetration depth
    (the burr and shaft forces are penalties, so the force goes with the depth), times
    ``metres_per_newton``; at least 1 mm so that a touching contact shows."""
    d = [max(0.0, float(v)) for v in depths]
    total = sum(d)
    if not d:
        return []
    shares = [v / total for v in d] if total > 0.0 else [1.0 / len(d)] * len(d)
    return [max(MIN_ARROW_M, metres_per_newton * abs(force_n) * s) for s in shares]


def contacts_update(points: Sequence[Sequence[float]], normals: Sequence[Sequence[float]],
                    depths: Sequence[float], force_n: float, metres_per_newton: float,
                    stamp_ns: int, frame_id: str = 'base') -> SceneUpdate:
    """One entity 'contacts' with an arrow per contact (from the point along its normal) and a
    dot at the point; no contacts = an empty entity (the old arrows disappear)."""
    arrows, dots = [], []
    color = _color(CONTACT_COLOR)
    for point, normal, length in zip(points, normals,
                                     contact_arrow_lengths(depths, force_n, metres_per_newton),
                                     strict=True):
        head = min(0.3 * length, 0.0015)
        arrows.append(ArrowPrimitive(pose=_pose(point, quaternion_x_to(normal)),
                                     shaft_length=length - head, shaft_diameter=0.0003,
                                     head_length=head, head_diameter=0.0008, color=color))
        dots.append(SpherePrimitive(pose=_pose(point), size=Vector3(x=6e-4, y=6e-4, z=6e-4),
                                    color=color))
    entity = SceneEntity(timestamp=timestamp(stamp_ns), frame_id=frame_id, id='contacts',
                         arrows=arrows, spheres=dots)
    return SceneUpdate(entities=[entity])


def pose_in_frame(position: Sequence[float], orientation: Sequence[float], stamp_ns: int,
                  frame_id: str = 'base') -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(stamp_ns), frame_id=frame_id,
                       pose=_pose(position, orientation))


def wrench_json(stamp_ns: int, frame_id: str, wrench: Sequence[float]) -> dict:
    """geometry_msgs/WrenchStamped in ROS's JSON form (what the Foxglove app plots)."""
    fx, fy, fz, tx, ty, tz = (float(v) for v in wrench)
    return {'header': {'stamp': {'sec': stamp_ns // 1_000_000_000,
                                 'nanosec': stamp_ns % 1_000_000_000},
                       'frame_id': frame_id},
            'wrench': {'force': {'x': fx, 'y': fy, 'z': fz},
                       'torque': {'x': tx, 'y': ty, 'z': tz}}}


def _xyz_schema() -> dict:
    return {'type': 'object', 'properties': {k: {'type': 'number'} for k in 'xyz'}}


WRENCH_STAMPED_SCHEMA = {
    'title': 'geometry_msgs/msg/WrenchStamped',
    'type': 'object',
    'properties': {
        'header': {'type': 'object', 'properties': {
            'stamp': {'type': 'object', 'properties': {'sec': {'type': 'integer'},
                                                       'nanosec': {'type': 'integer'}}},
            'frame_id': {'type': 'string'}}},
        'wrench': {'type': 'object', 'properties': {'force': _xyz_schema(),
                                                    'torque': _xyz_schema()}},
    },
}
