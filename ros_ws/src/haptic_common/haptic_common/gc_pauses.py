"""The garbage collector in a real-time process: heap frozen after start-up, pauses reported.

CPython's cyclic collector stops the whole interpreter (every thread that wants the GIL) while
it runs. A full (generation 2) collection walks every tracked object: after the imports of a
node (rclpy, numpy, scipy, MuJoCo, numba) some 70 000 objects, 25 ms on a quiet 2-core machine
and about twice that under load, which the device loop saw as ~50 ms stalls every few tens of
seconds (README, "The whole graph in real time"). The objects of the start-up (modules,
models, compiled kernels) live as long as the process, so :func:`freeze_heap` collects once
and moves them out of the collector's reach (:func:`gc.freeze`); later collections walk only
what the running node allocates. :class:`GcPauses` times every collection (``gc.callbacks``)
so that ``/diagnostics`` shows what is left (``gc.*`` values); a process has one collector,
so it has one monitor (:func:`process_gc_pauses`).

``gc.get_freeze_count()`` walks the whole frozen list (CPython 3.11): some 100 000 objects, about
10 ms of CPU in a loaded 1 kHz node, once per diagnostics message. :func:`freeze_heap` therefore
keeps the count it froze, and the statistics show that.
"""

from __future__ import annotations

import gc
import threading
import time

_frozen_objects = 0  # the count after the last freeze_heap (gc.get_freeze_count is O(n))


def freeze_heap() -> int:
    """Collect once, then exempt every object alive now from later collections; how many
    objects were frozen. Call it when start-up is done and before the real-time work starts
    (the collection itself takes tens of milliseconds)."""
    global _frozen_objects
    gc.collect()
    gc.freeze()
    _frozen_objects = gc.get_freeze_count()
    return _frozen_objects


class GcPauses:
    """Times the collections of this process: counts per generation, the longest pause since
    the last :meth:`statistics` and in total. Install once; ~1 µs per collection."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._started_ns = 0
        self.collections = [0, 0, 0]
        self.pause_total_s = 0.0
        self.pause_max_s = 0.0
        self._window_max_s = 0.0
        self._installed = False

    def install(self) -> GcPauses:
        if not self._installed:
            gc.callbacks.append(self._callback)
            self._installed = True
        return self

    def uninstall(self) -> None:
        if self._installed:
            gc.callbacks.remove(self._callback)
            self._installed = False

    def _callback(self, phase: str, info: dict) -> None:
        # runs with the GIL held inside the collection: no allocation beyond a float or two
        if phase == 'start':
            self._started_ns = time.perf_counter_ns()
            return
        pause_s = (time.perf_counter_ns() - self._started_ns) * 1e-9
        with self._lock:
            self.collections[info['generation']] += 1
            self.pause_total_s += pause_s
            if pause_s > self.pause_max_s:
                self.pause_max_s = pause_s
            if pause_s > self._window_max_s:
                self._window_max_s = pause_s

    def statistics(self) -> dict[str, float | int]:
        """``gc.*`` diagnostics values; the window maximum starts again after each call."""
        with self._lock:
            window_max, self._window_max_s = self._window_max_s, 0.0
            return {
                'gc.collections_gen0': self.collections[0],
                'gc.collections_gen1': self.collections[1],
                'gc.collections_gen2': self.collections[2],
                'gc.pause_window_max_s': window_max,
                'gc.pause_max_s': self.pause_max_s,
                'gc.pause_total_s': self.pause_total_s,
                'gc.frozen_objects': _frozen_objects,  # by the last freeze_heap
            }


_PROCESS_PAUSES: GcPauses | None = None


def process_gc_pauses() -> GcPauses:
    """The monitor of this process's collector, installed at the first call."""
    global _PROCESS_PAUSES
    if _PROCESS_PAUSES is None:
        _PROCESS_PAUSES = GcPauses().install()
    return _PROCESS_PAUSES
