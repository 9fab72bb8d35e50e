"""ToothChunks: tooth_mesh chunks coalesced per display frame, late joiners, clearing."""

import numpy as np
import pytest

from haptic_common.marker_cdr import (
    DELETE,
    DELETEALL,
    SPHERE,
    MarkerData,
    marker_array_cdr,
    read_marker_array,
)
from haptic_frontend.tooth_chunks import SYNC_ENTITY_ID, ToothChunks, chunk_mesh

ALL, MATCHING_ID = 1, 0  # foxglove SceneEntityDeletionType values


def _deletion_type(d) -> int:
    return int(d.type)


def _decoded(update):
    """A SceneUpdate as a client decodes it (with its advertised protobuf schema)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    if update is None:
        return None
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(type(update).get_schema().data).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(
        'foxglove.SceneUpdate')).FromString(update.encode())


def _tetra(offset: float, n_copies: int = 1, tissue_rgba=(0.9, 0.9, 0.8, 1.0)) -> tuple:
    """A closed tetrahedron (4 triangles, 12 corners, 4 distinct vertices), n_copies times
    shifted along x: 4 * n_copies triangles."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 1e-3
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    corners = np.vstack([v[faces.ravel()] + [offset + 2e-3 * k, 0, 0]
                         for k in range(n_copies)])
    colors = np.tile(np.array(tissue_rgba, np.float32), (len(corners), 1))
    return corners, colors


def _chunk(cid: int, offset: float = 0.0, n_copies: int = 1, rgba=(0.9, 0.9, 0.8, 1.0)):
    points, colors = _tetra(offset, n_copies, rgba)
    return MarkerData(ns='tooth', id=cid, frame_id='base', points=points, colors=colors)


def _chunks(update) -> list:
    """The chunk entities of an update (not its sync entity)."""
    return [e for e in update.entities if e.id != SYNC_ENTITY_ID]


def _sync(update) -> dict:
    """The sync entity's metadata (every update has exactly one, last)."""
    assert [e.id for e in update.entities].count(SYNC_ENTITY_ID) == 1
    sync = update.entities[-1]
    assert sync.id == SYNC_ENTITY_ID and not sync.triangles
    return {kv.key: kv.value for kv in sync.metadata}


def _triangles(entity) -> int:
    return sum(len(t.indices) // 3 for t in entity.triangles)


def test_chunk_mesh_is_indexed_and_keeps_the_triangles():
    marker = _chunk(3, n_copies=2)
    mesh = chunk_mesh(marker)
    assert mesh.triangles == 8
    assert len(mesh.points) == 8  # 4 distinct vertices per tetrahedron
    # the indexed form gives back the same corners and colours
    assert np.allclose(mesh.points[mesh.indices], marker.points)
    assert np.allclose(mesh.colors[mesh.indices], marker.colors)


def test_vertices_of_two_tissues_stay_apart():
    a_points, a_colors = _tetra(0.0, 1, (1.0, 0.0, 0.0, 1.0))
    b_colors = np.tile(np.array([0.0, 0.0, 1.0, 1.0], np.float32), (len(a_points), 1))
    marker = MarkerData(ns='tooth', id=0, points=np.vstack([a_points, a_points]),
                        colors=np.vstack([a_colors, b_colors]))
    mesh = chunk_mesh(marker)
    assert len(mesh.points) == 8
    assert np.allclose(mesh.colors[mesh.indices], marker.colors)


def test_changes_between_frames_are_coalesced_latest_wins():
    book = ToothChunks(max_chunks=100)
    book.apply([_chunk(1), _chunk(2)])
    first = _decoded(book.take_update(1, 'base'))
    assert sorted(e.id for e in _chunks(first)) == ['tooth/tooth/1', 'tooth/tooth/2']
    assert _decoded(book.take_update(2, 'base')) is None  # nothing new: nothing sent
    # chunk 1 re-meshed three times between two frames: one entity, the newest mesh
    for n in (1, 2, 3):
        book.apply([_chunk(1, n_copies=n)])
    update = _decoded(book.take_update(3, 'base'))
    assert [e.id for e in _chunks(update)] == ['tooth/tooth/1']
    assert _triangles(_chunks(update)[0]) == 12
    assert _chunks(update)[0].frame_id == 'base'
    assert book.counters['coalesced'] == 2
    assert not update.deletions


def test_an_emptied_chunk_is_deleted_by_id():
    book = ToothChunks(max_chunks=100)
    book.apply([_chunk(1), _chunk(2)])
    _decoded(book.take_update(1, 'base'))
    book.apply([MarkerData(ns='tooth', id=2, action=DELETE)])
    update = _decoded(book.take_update(2, 'base'))
    assert not _chunks(update)
    assert [(d.id, _deletion_type(d)) for d in update.deletions] == \
        [('tooth/tooth/2', MATCHING_ID)]
    assert len(book) == 1
    # re-meshed then emptied within one frame: the deletion wins
    book.apply([_chunk(1, n_copies=2), MarkerData(ns='tooth', id=1, action=DELETE)])
    update = _decoded(book.take_update(3, 'base'))
    assert not _chunks(update) and [d.id for d in update.deletions] == ['tooth/tooth/1']
    assert len(book) == 0


def test_a_late_joiner_gets_every_current_chunk_once():
    book = ToothChunks(max_chunks=100)
    book.apply([_chunk(i, n_copies=i + 1) for i in range(5)])
    _decoded(book.take_update(1, 'base'))  # the first client had them
    book.apply([_chunk(0, n_copies=3), MarkerData(ns='tooth', id=4, action=DELETE)])
    snap = _decoded(book.snapshot(2, 'base'))
    assert [_deletion_type(d) for d in snap.deletions] == [ALL]
    got = {e.id: _triangles(e) for e in _chunks(snap)}
    assert got == {'tooth/tooth/0': 12, 'tooth/tooth/1': 8, 'tooth/tooth/2': 12,
                   'tooth/tooth/3': 16}
    # the snapshot carried the pending changes
    assert _decoded(book.take_update(3, 'base')) is None


def test_clear_deletes_everything_and_the_tooth_comes_back_afresh():
    book = ToothChunks(max_chunks=100)
    book.apply([_chunk(1), _chunk(2)])
    _decoded(book.take_update(1, 'base'))
    book.clear()
    update = _decoded(book.take_update(2, 'base'))
    assert [_deletion_type(d) for d in update.deletions] == [ALL]
    assert not _chunks(update) and len(book) == 0
    book.apply([_chunk(7)])  # the new scene's tooth
    update = _decoded(book.take_update(3, 'base'))
    assert [e.id for e in _chunks(update)] == ['tooth/tooth/7'] and not update.deletions
    book.apply([MarkerData(ns='tooth', id=0, type=SPHERE, action=DELETEALL)])
    assert len(book) == 0
    assert _deletion_type(_decoded(book.take_update(4, 'base')).deletions[0]) == ALL


def test_memory_is_bounded_and_refusals_are_counted():
    book = ToothChunks(max_chunks=3)
    book.apply([_chunk(i) for i in range(5)])
    assert len(book) == 3 and book.counters['refused'] == 2
    assert 'max_chunks=3' in book.last_error
    book.apply([_chunk(0, n_copies=2)])  # a kept chunk may still change
    assert book.chunk(('tooth', 0)).triangles == 8
    bad = MarkerData(ns='tooth', id=1, points=np.zeros((4, 3)))
    book.apply([bad, MarkerData(ns='tooth', id=2, type=SPHERE)])
    assert book.counters['refused'] == 4 and book.chunk(('tooth', 1)).triangles == 4
    with pytest.raises(ValueError, match='max_chunks'):
        ToothChunks(0)


def test_round_trip_through_the_wire_format():
    """What the node does: CDR bytes of tooth_mesh -> markers -> one SceneUpdate that a
    Foxglove client decodes with the advertised schema."""
    data = marker_array_cdr([_chunk(1, n_copies=2), _chunk(9)])
    book = ToothChunks(max_chunks=10)
    book.apply(read_marker_array(data))
    decoded = _decoded(book.take_update(5, 'base'))
    by_id = {e.id: e for e in _chunks(decoded)}
    t = by_id['tooth/tooth/1'].triangles[0]
    assert len(t.indices) == 24 and len(t.colors) == len(t.points) == 8
    assert {kv.key: kv.value for kv in by_id['tooth/tooth/9'].metadata} == {'triangles': '4'}


def test_updates_are_numbered_and_say_when_they_replace_everything():
    """A client that lost a message (its queue overflowed) sees the gap in ``sequence``; a
    full update (snapshot or clear) is its way back to the bridge's tooth."""
    book = ToothChunks(max_chunks=100)
    book.apply([_chunk(1), _chunk(2)])
    first = _decoded(book.take_update(1, 'base'))
    assert _sync(first) == {'sequence': '1', 'full': 'false', 'chunks': '2'}
    assert _decoded(book.take_update(2, 'base')) is None  # nothing sent: no number used
    book.apply([_chunk(1, n_copies=2)])
    assert _sync(_decoded(book.take_update(3, 'base')))['sequence'] == '2'
    snap = _decoded(book.snapshot(4, 'base'))
    assert _sync(snap) == {'sequence': '3', 'full': 'true', 'chunks': '2'}
    assert len(_chunks(snap)) == 2
    book.clear()
    cleared = _decoded(book.take_update(5, 'base'))
    assert _sync(cleared) == {'sequence': '4', 'full': 'true', 'chunks': '0'}
    book.apply([MarkerData(ns='tooth', id=0, action=DELETE)])  # deletion-only: still numbered
    assert book.sequence == 4
