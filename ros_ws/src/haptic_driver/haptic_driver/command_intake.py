"""``current_command`` taken by the device loop's own thread, not by an executor callback.

At 1 kHz the executor path (rclpy's EventsExecutor calls a Python callback, which hands the
command to the loop thread through a lock and an event) cost the driver's main thread more
CPU per command than the command's whole validation, and every command moved the GIL twice
between a SCHED_FIFO loop thread and the executor thread (README, "The whole graph in real
time"). The loop thread is the only user of a command, so it waits for it itself:
:meth:`CommandIntake.wait` blocks in ``rcl_wait`` (the GIL released) until a command is in or
the timeout ends, :meth:`CommandIntake.drain` takes what is queued without waiting (one
``take`` of ~1 µs when nothing is). Each taken message goes to ``handle(data, received_s)``.

The subscription belongs to a helper node (``<driver name>_command_intake``, no parameter
services) that no executor spins, as the front end's sampler node does: an executor would
otherwise take the messages itself. Its QoS overrides (``qos_overrides.<topic>.subscription.*``)
are declared on the driver node, as ``create_subscription`` would, so the user sets them there.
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
from sensor_msgs.msg import JointState

CommandHandler = Callable[[bytes, float], None]
"""``handle(data, received_s)``: raw CDR of one command and the wall-clock time it was taken."""


class CommandIntake:
    """A raw ``current_command`` subscription that one thread waits on and takes from."""

    def __init__(self, node: Node, topic: str, qos: QoSProfile,
                 overrides: QoSOverridingOptions | None = None) -> None:
        if overrides is not None:
            _declare_qos_parameters(Subscription, node, node.resolve_topic_name(topic), qos,
                                    overrides)
        self._node = rclpy.create_node(f'{node.get_name()}_command_intake',
                                       namespace=node.get_namespace(), context=node.context,
                                       start_parameter_services=False)
        self._sub = self._node.create_subscription(JointState, topic, _unused, qos, raw=True)
        self._wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        self.waits = 0
        """rcl_wait calls (each costs some 30 µs of CPU, so the loop waits only when it must)."""

    @property
    def topic_name(self) -> str:
        return self._sub.topic_name

    def drain(self, handle: CommandHandler) -> int:
        """Take every queued command now; how many."""
        sub = self._sub
        taken = 0
        with sub.handle:
            while True:
                message = sub.handle.take_message(sub.msg_type, True)
                if message is None:
                    return taken
                handle(message[0], time.time())
                taken += 1

    def wait(self, timeout_s: float, handle: CommandHandler) -> int:
        """Take the queued commands, or wait up to ``timeout_s`` for one; how many taken."""
        taken = self.drain(handle)
        if taken or timeout_s <= 0.0:
            return taken
        sub, wait_set = self._sub, self._wait_set
        with sub.handle:
            wait_set.clear_entities()
            wait_set.add_subscription(sub.handle)
            self.waits += 1
            wait_set.wait(int(timeout_s * 1e9))  # releases the GIL
        return self.drain(handle)

    def destroy(self) -> None:
        self._node.destroy_subscription(self._sub)
        self._node.destroy_node()


def _unused(_data: bytes) -> None:
    """The subscription's callback, never called: no executor spins the intake's node."""
