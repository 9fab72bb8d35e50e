"""The carved tooth's display chunks between virtual_env's ``tooth_mesh`` and the browser.

virtual_env re-meshes only the chunks the drill changed and publishes them on ``tooth_mesh``
(visualization_msgs/MarkerArray: one ``TRIANGLE_LIST`` per chunk, ns ``tooth``, id = the
chunk's linear index, per-vertex colours; ``DELETE`` for a chunk that became empty, see
docs/interfaces.md). :class:`ToothChunks` keeps the newest mesh of every chunk (bounded by
``max_chunks``) and the set of chunks changed since the last display frame, so that

* :meth:`ToothChunks.take_update` sends, at most once per display frame, one
  ``foxglove.SceneUpdate`` with an entity per changed chunk (a chunk re-meshed several times
  between two frames goes out once, its newest mesh: latest wins) and a deletion per chunk
  that became empty;
* :meth:`ToothChunks.snapshot` gives a client that just subscribed every current chunk;
* :meth:`ToothChunks.clear` forgets the tooth (scene change) and makes the next update delete
  every chunk entity the clients hold.

Entity ids are ``tooth/<ns>/<id>``; a chunk entity replaces the previous one of the same id
(Foxglove's SceneUpdate semantics).

Every update also carries the entity ``tooth/_sync`` (no primitives: nothing to draw) whose
metadata numbers the updates: ``sequence`` (1, 2, ... since the bridge started; every update
goes to every subscriber), ``full`` (``true``: this update replaces every tooth entity a client
holds, a snapshot or a clear) and ``chunks`` (how many chunks the bridge holds after it). A
slow client's queue drops its oldest messages (the bridge's ``message_backlog``), and a lost
update of a stateful channel would leave that client's tooth wrong for good: a client that sees
``sequence`` jump, or ``/frontend/state`` report a newer ``tooth_mesh.sequence`` than the last
it got, re-subscribes and gets a full update (the browser view does, ``web/src/stream_sync.js``).

ROS-free: the node hands in markers decoded by
``haptic_common.marker_cdr``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from foxglove.messages import (
    Color,
    KeyValuePair,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TriangleListPrimitive,
    Vector3,
)
import numpy as np

from haptic_common.marker_cdr import ADD, DELETE, DELETEALL, TRIANGLE_LIST, MarkerData

from .entities import timestamp

ENTITY_PREFIX = 'tooth/'
SYNC_ENTITY_ID = f'{ENTITY_PREFIX}_sync'  # not a chunk: numbers the updates (module docstring)
_IDENTITY = Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                 orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


@dataclass(frozen=True, eq=False)
class ChunkMesh:
    """The newest mesh of one chunk, indexed: ``points`` (n, 3) [m] in the marker's frame,
    ``colors`` (n, 4) RGBA, ``indices`` (3k,) for k triangles."""

    key: tuple[str, int]  # (marker ns, marker id)
    points: np.ndarray
    colors: np.ndarray
    indices: np.ndarray

    @property
    def triangles(self) -> int:
        return len(self.indices) // 3

    @property
    def entity_id(self) -> str:
        return entity_id(self.key)


def entity_id(key: tuple[str, int]) -> str:
    return f'{ENTITY_PREFIX}{key[0]}/{key[1]}'


def chunk_mesh(marker: MarkerData) -> ChunkMesh:
    """A TRIANGLE_LIST marker (corner after corner, optional per-vertex colours) as an indexed
    mesh: a vertex shared by ~6 triangles goes on the wire once (with its colour: vertices of
    the same place and another tissue colour stay apart)."""
    points = np.asarray(marker.points, dtype=np.float64).reshape(-1, 3)
    if len(points) % 3:
        raise ValueError(f'tooth chunk {marker.ns}/{marker.id}: a triangle list needs 3k '
                         f'points, got {len(points)}')
    colors = np.asarray(marker.colors, dtype=np.float64).reshape(-1, 4)
    if len(colors) == 0:
        colors = np.tile(np.asarray(marker.color, dtype=np.float64), (len(points), 1))
    elif len(colors) != len(points):
        raise ValueError(f'tooth chunk {marker.ns}/{marker.id}: {len(colors)} colours for '
                         f'{len(points)} points')
    if not (np.isfinite(points).all() and np.isfinite(colors).all()):
        raise ValueError(f'tooth chunk {marker.ns}/{marker.id}: non-finite points or colours')
    if len(points) == 0:
        return ChunkMesh((marker.ns, marker.id), points, colors, np.zeros(0, np.int64))
    unique, inverse = np.unique(np.hstack([points, colors]), axis=0, return_inverse=True)
    return ChunkMesh((marker.ns, marker.id), unique[:, :3].copy(), unique[:, 3:].copy(),
                     inverse.reshape(-1).astype(np.int64))


def chunk_entity(chunk: ChunkMesh, stamp_ns: int, frame_id: str) -> SceneEntity:
    points = [Point3(x=x, y=y, z=z) for x, y, z in chunk.points.tolist()]
    colors = [Color(r=r, g=g, b=b, a=a) for r, g, b, a in chunk.colors.tolist()]
    meta = [KeyValuePair(key='triangles', value=str(chunk.triangles))]
    return SceneEntity(timestamp=timestamp(stamp_ns), frame_id=frame_id, id=chunk.entity_id,
                       metadata=meta, triangles=[TriangleListPrimitive(
                           pose=_IDENTITY, points=points, colors=colors,
                           indices=chunk.indices.tolist())])


class ToothChunks:
    """Newest mesh per chunk, changes coalesced per display frame (see the module docstring).

    Memory is bounded: at most ``max_chunks`` chunks are kept; a marker of a further chunk is
    refused and counted (``counters['refused']``), as are unusable markers."""

    def __init__(self, max_chunks: int) -> None:
        if max_chunks < 1:
            raise ValueError(f'max_chunks must be >= 1, got {max_chunks}')
        self.max_chunks = int(max_chunks)
        self._chunks: dict[tuple[str, int], ChunkMesh] = {}
        self._changed: dict[tuple[str, int], None] = {}  # ordered set: changed since sent
        self._clear_pending = False
        self.counters = {'received': 0, 'coalesced': 0, 'refused': 0, 'sent': 0,
                         'deleted': 0}
        self.last_error = ''
        self.sequence = 0
        """Number of the last update or snapshot made (0: none yet)."""

    def __len__(self) -> int:
        return len(self._chunks)

    @property
    def triangles(self) -> int:
        return sum(c.triangles for c in self._chunks.values())

    @property
    def pending(self) -> int:
        return len(self._changed) + (1 if self._clear_pending else 0)

    def chunk(self, key: tuple[str, int]) -> ChunkMesh | None:
        return self._chunks.get(key)

    def apply(self, markers: Iterable[MarkerData]) -> None:
        """Take one tooth_mesh message: ADD replaces a chunk's mesh, DELETE (or an empty
        triangle list) removes it, DELETEALL removes every chunk."""
        for m in markers:
            self.counters['received'] += 1
            if m.action == DELETEALL:
                self.clear()
                continue
            key = (m.ns, int(m.id))
            if m.action == DELETE:
                self._remove(key)
                continue
            if m.action != ADD or m.type != TRIANGLE_LIST:
                self._refuse(f'marker {m.ns}/{m.id}: type {m.type} action {m.action} is not '
                             'a TRIANGLE_LIST ADD/DELETE')
                continue
            if key not in self._chunks and len(self._chunks) >= self.max_chunks:
                self._refuse(f'more than max_chunks={self.max_chunks} tooth chunks')
                continue
            try:
                mesh = chunk_mesh(m)
            except ValueError as exc:
                self._refuse(str(exc))
                continue
            if mesh.triangles == 0:
                self._remove(key)
                continue
            self._chunks[key] = mesh
            self._mark(key)

    def clear(self) -> None:
        """Forget every chunk; the next update deletes all tooth entities of the clients."""
        self._chunks.clear()
        self._changed.clear()
        self._clear_pending = True

    def take_update(self, stamp_ns: int, frame_id: str = 'base') -> SceneUpdate | None:
        """The changes since the last call as one SceneUpdate (None if nothing changed)."""
        if not self.pending:
            return None
        deletions, entities = [], []
        if self._clear_pending:
            deletions.append(SceneEntityDeletion(timestamp=timestamp(stamp_ns),
                                                 type=SceneEntityDeletionType.All))
        for key in self._changed:
            chunk = self._chunks.get(key)
            if chunk is None:
                deletions.append(SceneEntityDeletion(
                    timestamp=timestamp(stamp_ns), type=SceneEntityDeletionType.MatchingId,
                    id=entity_id(key)))
                self.counters['deleted'] += 1
            else:
                entities.append(chunk_entity(chunk, stamp_ns, frame_id))
                self.counters['sent'] += 1
        full = self._clear_pending
        self._changed.clear()
        self._clear_pending = False
        entities.append(self._sync_entity(stamp_ns, frame_id, full))
        return SceneUpdate(deletions=deletions, entities=entities)

    def snapshot(self, stamp_ns: int, frame_id: str = 'base') -> SceneUpdate:
        """Every current chunk, after a deletion of all tooth entities (for a client that just
        subscribed; harmless to the others). Pending changes are in it, so they are taken."""
        self._changed.clear()
        self._clear_pending = False
        entities = [chunk_entity(c, stamp_ns, frame_id) for c in self._chunks.values()]
        self.counters['sent'] += len(entities)
        entities.append(self._sync_entity(stamp_ns, frame_id, True))
        return SceneUpdate(deletions=[SceneEntityDeletion(
            timestamp=timestamp(stamp_ns), type=SceneEntityDeletionType.All)],
            entities=entities)

    def _sync_entity(self, stamp_ns: int, frame_id: str, full: bool) -> SceneEntity:
        self.sequence += 1
        meta = [KeyValuePair(key='sequence', value=str(self.sequence)),
                KeyValuePair(key='full', value='true' if full else 'false'),
                KeyValuePair(key='chunks', value=str(len(self._chunks)))]
        return SceneEntity(timestamp=timestamp(stamp_ns), frame_id=frame_id, id=SYNC_ENTITY_ID,
                           metadata=meta)

    def _mark(self, key: tuple[str, int]) -> None:
        if key in self._changed:
            self.counters['coalesced'] += 1
        self._changed[key] = None

    def _remove(self, key: tuple[str, int]) -> None:
        if self._chunks.pop(key, None) is not None:
            self._mark(key)  # a deletion for the clients (harmless if they never had it)

    def _refuse(self, why: str) -> None:
        self.counters['refused'] += 1
        self.last_error = why
