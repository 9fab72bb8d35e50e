"""The heap freeze and the collector's pause monitor."""

import gc

from haptic_common.gc_pauses import GcPauses, freeze_heap, process_gc_pauses


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_frozen_objects_are_out_of_a_full_collections_reach():
    keep = [_Cycle() for _ in range(20_000)]
    try:
        frozen = freeze_heap()
        assert frozen >= len(keep)
        # the diagnostics show the count without walking the frozen list again
        assert process_gc_pauses().statistics()['gc.frozen_objects'] == frozen
        # a full collection walks only what was allocated since: the frozen ones are not
        # counted as collectable, and stay alive
        assert gc.collect() == 0
        assert all(c.me is c for c in keep)
    finally:
        gc.unfreeze()


def test_every_collection_is_counted_with_its_pause():
    pauses = GcPauses().install()
    try:
        gc.collect(0)
        gc.collect(2)
        gc.collect(2)
        first = pauses.statistics()
        second = pauses.statistics()
    finally:
        pauses.uninstall()
    assert first['gc.collections_gen2'] == 2
    assert first['gc.collections_gen0'] >= 1
    assert first['gc.pause_window_max_s'] > 0.0
    assert first['gc.pause_total_s'] >= first['gc.pause_window_max_s']
    # the window maximum starts again; the run's maximum stays
    assert second['gc.pause_window_max_s'] == 0.0
    assert second['gc.pause_max_s'] == first['gc.pause_max_s']
    gc.collect(2)  # uninstalled: no longer counted
    assert pauses.statistics()['gc.collections_gen2'] == 2


def test_the_process_has_one_monitor():
    assert process_gc_pauses() is process_gc_pauses()
    assert process_gc_pauses()._callback in gc.callbacks
