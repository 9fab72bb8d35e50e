"""1 kHz inputs taken by the thread that uses them, not by an executor callback.

At 1 kHz the executor path (rclpy's EventsExecutor calls a Python callback per message) cost a
node's main thread more CPU per message than the work the message asks for (the driver: 184 µs
a command for ~15 µs of validation; the controller: ~270 µs a cycle in the graph for a 58 µs
cycle in-process; README, "The whole graph in real time"). A :class:`RawIntake` holds raw
subscriptions that one thread waits on itself: :meth:`RawIntake.wait` blocks in ``rcl_wait``
(the GIL released) until a message is in or the timeout ends, :meth:`RawIntake.drain` takes
what is queued without waiting (one ``take`` of ~1 µs per subscription when nothing is). Each
taken message goes to its subscription's ``handle(data, received_s)`` as serialised CDR, with
the time the middleware received it (rmw's reception timestamp, :func:`received_s`): a
message queued while the thread simulated or computed keeps its true arrival time, so ages and
latencies measured from it are the transport's, not the taking thread's schedule.

The subscriptions belong to a helper node (``<node name>_<suffix>``, no parameter services)
that no executor spins, as the front end's sampler node does: an executor would otherwise take
the messages itself. Their QoS overrides (``qos_overrides.<topic>.subscription.*``) are
declared on the node itself, as ``create_subscription`` would, so the user sets them there.
"""

from __future__ import annotations

from collections.abc import Callable
import time

import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions, _declare_qos_parameters
from rclpy.subscription import Subscription

RawHandler = Callable[[bytes, float], None]
"""``handle(data, received_s)``: raw CDR of one message and the wall-clock time [s] it was
received (:func:`received_s`)."""


def received_s(info: dict) -> float:
    """Wall-clock time [s] the middleware received a message (``received_timestamp`` of its
    message info, system clock like ``time.time()``); the time now where the rmw gives none."""
    stamp_ns = info.get('received_timestamp')
    return stamp_ns * 1e-9 if stamp_ns else time.time()


class RawIntake:
    """Raw subscriptions that one thread waits on and takes from (see the module)."""

    def __init__(self, node: Node, suffix: str, *, interleave: bool = False) -> None:
        """``interleave``: :meth:`drain` takes one message of each subscription in turn, so
        streams published in lock-step (a sample's ``measured_cp`` then its ``measured_cv``)
        are handled in the order they arrived, also when several samples are queued."""
        self._parent = node
        self._interleave = interleave
        self._node = rclpy.create_node(f'{node.get_name()}_{suffix}',
                                       namespace=node.get_namespace(), context=node.context,
                                       start_parameter_services=False)
        self._subs: list[tuple[Subscription, RawHandler]] = []
        self._handles: list = []
        self._wait_set = None
        self.waits = 0
        """rcl_wait calls (each costs some 30 µs of CPU, so a loop waits only when it must)."""

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile, handle: RawHandler,
                  overrides: QoSOverridingOptions | None = None) -> Subscription:
        """Add a raw subscription whose messages go to ``handle``; returns it."""
        if overrides is not None:
            _declare_qos_parameters(Subscription, self._parent,
                                    self._parent.resolve_topic_name(topic), qos, overrides)
        sub = self._node.create_subscription(msg_type, topic, _unused, qos, raw=True)
        self._subs.append((sub, handle))
        self._handles = [s.handle for s, _ in self._subs]
        self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0,
                                        self._node.context.handle)
        return sub

    @property
    def subscriptions(self) -> list[Subscription]:
        """The raw subscriptions, in the order they were added."""
        return [sub for sub, _ in self._subs]

    def topic_name(self, index: int = 0) -> str:
        return self._subs[index][0].topic_name

    def drain(self) -> int:
        """Take every queued message of every subscription now; how many."""
        if self._interleave:
            return self._drain_interleaved()
        taken = 0
        for sub, handle in self._subs:
            with sub.handle:
                while True:
                    message = sub.handle.take_message(sub.msg_type, True)
                    if message is None:
                        break
                    handle(message[0], received_s(message[1]))
                    taken += 1
        return taken

    def _drain_interleaved(self) -> int:
        taken = 0
        busy = list(self._subs)
        while busy:
            for entry in list(busy):
                sub, handle = entry
                with sub.handle:
                    message = sub.handle.take_message(sub.msg_type, True)
                if message is None:
                    busy.remove(entry)
                    continue
                handle(message[0], received_s(message[1]))
                taken += 1
        return taken

    def wait(self, timeout_s: float) -> int:
        """Take the queued messages, or wait up to ``timeout_s`` for one; how many taken."""
        taken = self.drain()
        if taken or timeout_s <= 0.0 or self._wait_set is None:
            return taken
        self._wait(timeout_s)
        return self.drain()

    def wait_ready(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for a message, then take one message of each subscription
        the wait found ready, in the order they were added; how many taken. A loop of these
        never ``take``s from an empty queue (a few µs each, twice a cycle with two streams),
        and handles streams published in lock-step in their arrival order."""
        if self._wait_set is None:
            return 0
        ready = self._wait(timeout_s)
        taken = 0
        for sub, handle in self._subs:
            if sub.handle.pointer in ready:
                with sub.handle:
                    message = sub.handle.take_message(sub.msg_type, True)
                if message is not None:
                    handle(message[0], received_s(message[1]))
                    taken += 1
        return taken

    def _wait(self, timeout_s: float) -> list[int]:
        """rcl_wait on every subscription (the GIL released); the pointers of the ready."""
        wait_set, handles = self._wait_set, self._handles
        for h in handles:  # held for the wait: not destroyed under it
            h.__enter__()
        try:
            wait_set.clear_entities()
            for h in handles:
                wait_set.add_subscription(h)
            self.waits += 1
            wait_set.wait(int(timeout_s * 1e9))  # releases the GIL
            return wait_set.get_ready_entities('subscription')
        finally:
            for h in handles:
                h.__exit__(None, None, None)

    def destroy(self) -> None:
        for sub, _ in self._subs:
            self._node.destroy_subscription(sub)
        self._subs.clear()
        self._handles = []
        self._wait_set = None
        self._node.destroy_node()


def _unused(_data: bytes) -> None:
    """A subscription's callback, never called: no executor spins the intake's node."""
