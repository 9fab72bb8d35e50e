"""The entry point every node of the graph shares: the Jazzy ``main`` of ros2/demos.

``main`` of a node only wires: :func:`run_node` initialises rclpy, builds the node, spins it on
an executor and always destroys the node and shuts rclpy down, whatever ends the run
(Ctrl-C, ``rclpy.shutdown`` from elsewhere, an error). It returns the process exit status.

Ctrl-C (SIGINT) and SIGTERM only *request* the stop: the spin loop ends after the callback that
is running, then the node is destroyed and rclpy shut down, in that order. rclpy's own handler
shuts the context down at once instead, under a running callback, whose next publish then fails
("publisher's context is invalid", a FATAL line and a traceback from the executor).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import os
import signal
import threading
import time
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from .dds_profile import use_shipped_profile
from .gc_pauses import freeze_heap, process_gc_pauses

EXECUTORS = ('events', 'single_threaded')
"""Executors a node may be spun on (``make_executor``)."""

DELIVER_ON_STOP_S = 1.0
"""s: the longest a stopping node waits for its reliable subscribers to have all it published
(:func:`deliver_published`)."""


def make_executor(kind: str = 'events', context: rclpy.context.Context | None = None
                  ) -> Executor:
    """``'events'``: rclpy's EventsExecutor, about half the CPU of the SingleThreadedExecutor
    per message of a 1 kHz subscription; ``'single_threaded'``: rclpy's default."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind in ('single_threaded', 'single'):
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"unknown executor '{kind}' (expected one of {', '.join(EXECUTORS)})")


_STOP = threading.Event()

_EARLY_NODE: Node | None = None
"""The hidden node of :func:`start_participant` until :func:`run_node` takes over."""


def start_participant() -> None:
    """Initialise rclpy (``sys.argv``, as ``run_node(args=None)`` would) and create the
    process's DDS participant now, with a hidden helper node, before the node's own modules
    are imported (``haptic_common.entry.run``).

    A restarted node's output waits for DDS discovery: the new participant and those of the
    running graph must exchange every endpoint they have (a driver has ~50) before a sample
    can flow, and here that took 0-2.5 s (README, issue 13: restart). Started first, it runs
    in Fast DDS's own threads while Python imports numba, loads the kernels and builds the
    node (~1 s); the node's endpoints then match in tens of ms. rclpy makes the participant
    with the first node of a context, hence the helper: ``_startup_<pid>`` (hidden: a leading
    underscore), no global arguments (no remapping onto the real node's name), no rosout, no
    parameter or type-description services. :func:`run_node` builds the real node in this
    context and destroys the helper.
    """
    global _EARLY_NODE
    if _EARLY_NODE is not None:
        return
    use_shipped_profile()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # run_node installs its own
    _EARLY_NODE = rclpy.create_node(
        f'_startup_{os.getpid()}', use_global_arguments=False, enable_rosout=False,
        start_parameter_services=False,
        parameter_overrides=[Parameter('start_type_description_service', value=False)])


def try_shutdown() -> None:
    """``rclpy.try_shutdown()``, also when rclpy's own SIGINT handler shuts the default context
    down between try_shutdown's check and its call (a Ctrl-C while a node that keeps rclpy's
    signal handlers starts: ``RCLError: rcl_shutdown already called``, a traceback and exit 1).
    """
    try:
        rclpy.try_shutdown()
    except _rclpy.RCLError:
        if rclpy.ok():
            raise


def stop_participant() -> None:
    """Undo :func:`start_participant` (a stop while the node's modules were importing)."""
    global _EARLY_NODE
    node, _EARLY_NODE = _EARLY_NODE, None
    if node is not None:
        node.destroy_node()
    rclpy.try_shutdown()  # also when the stop came between rclpy.init and the helper


def request_stop(*_: Any) -> None:
    """End the spin loops of this process after the running callback (the SIGINT and SIGTERM
    handler of :func:`run_node`; also callable from code)."""
    _STOP.set()


def running(context: rclpy.context.Context | None = None) -> bool:
    """The context is up and no stop was requested: the condition of every spin loop."""
    return not _STOP.is_set() and (context.ok() if context is not None else rclpy.ok())


def spin_until(executor: Executor, done: Callable[[], bool] | None = None, *,
               timeout_sec: float = 0.05, context: rclpy.context.Context | None = None,
               after_each: Callable[[], Any] | None = None) -> None:
    """``spin_once`` until ``done()`` or the context shuts down.

    (``EventsExecutor.spin()`` never runs callbacks in the Jazzy wheels, so every node spins
    this way.) ``after_each`` runs after every ``spin_once``.
    """
    while running(context) and (done is None or not done()):
        executor.spin_once(timeout_sec=timeout_sec)
        if after_each is not None:
            after_each()


def wait_until(executor: Executor, condition: Callable[[], bool], timeout_s: float,
               step_s: float = 0.005) -> bool:
    """``spin_once`` (at most ``step_s`` each) until ``condition()`` holds or ``timeout_s``
    (monotonic) has passed; whether it holds. For clients and tests that wait on a graph."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=step_s)
    return condition()


def deliver_published(publishers: Iterable[Publisher], timeout_s: float,
                      logger: Any = None) -> list[str]:
    """Wait, at most ``timeout_s`` in all, until every reliable subscriber of these publishers
    has acknowledged every sample; the topics still waiting then (a warning names them).

    A reliable subscriber that missed a sample holds the later ones back until the writer
    repairs it, which it does at its next heartbeat. So a node that destroys its publishers
    at once when it stops can take the last samples of a run with it: a lockstep recorder's
    bag once lacked the last 580 of 7000 ``measured_cp`` and ``measured_cv``, with no sequence
    gap to count them by. Best-effort publishers (and subscribers) have nothing to wait for.
    """
    deadline = time.monotonic() + timeout_s
    waiting = []
    for publisher in publishers:
        if publisher.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
            continue
        remaining_ns = max(0, int((deadline - time.monotonic()) * 1e9))
        if not publisher.wait_for_all_acked(Duration(nanoseconds=remaining_ns)):
            waiting.append(publisher.topic_name)
    if waiting and logger is not None:
        logger.warning(f'stopping: not acknowledged by every reliable subscriber within '
                       f'{timeout_s:g} s: {", ".join(waiting)}')
    return waiting


def _default_spin(node: Node, executor: Executor) -> int:
    spin_until(executor, context=node.context)
    return 0


def run_node(
    create: Callable[[], Node],
    *,
    args: list[str] | None = None,
    executor: Callable[[Node], Executor] | str = 'events',
    spin: Callable[[Node, Executor], int | None] = _default_spin,
    startup_errors: Mapping[type[BaseException], int] | None = None,
    name: str = 'node',
    deliver_s: float = DELIVER_ON_STOP_S,
) -> int:
    """Run one node to the end; returns the exit status.

    ``create()`` builds the node (an exception of a type in ``startup_errors`` is logged as
    "cannot start" and gives that status); ``executor`` is a kind for :func:`make_executor`
    or a function of the node; ``spin(node, executor)`` runs until the node is done and may
    return a status (None = 0). Ctrl-C and an external shutdown end the run with 0; any other
    error while the context is up is logged and gives 1 (once the context is down, an error
    of a callback cut short by the shutdown is not a failure). The heap of the built node is
    frozen (:func:`~haptic_common.gc_pauses.freeze_heap`) before it spins. When it stops, its
    reliable subscribers get up to ``deliver_s`` to have what it published
    (:func:`deliver_published`; 0: destroy at once) before the node is destroyed. The
    participant is the one :func:`start_participant` made (``args`` None), else a new one;
    either uses the shipped Fast DDS profile unless the user chose one
    (:mod:`haptic_common.dds_profile`).
    """
    global _EARLY_NODE
    _STOP.clear()
    handlers = _stop_on_signals()
    early, _EARLY_NODE = _EARLY_NODE, None
    if early is not None and args is not None:  # not the arguments it was started with
        early.destroy_node()
        rclpy.try_shutdown()
        early = None
    if early is None:
        use_shipped_profile()
        rclpy.init(args=args,
                   signal_handler_options=SignalHandlerOptions.NO if handlers else None)
    node: Node | None = None
    spinner: Executor | None = None
    try:
        try:
            node = create()
        except tuple(startup_errors or ()) as exc:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
            return next(status for kind, status in startup_errors.items()
                        if isinstance(exc, kind))
        if early is not None:  # the participant is the node's now
            early.destroy_node()
            early = None
        spinner = executor(node) if callable(executor) else make_executor(executor)
        spinner.add_node(node)
        # What start-up built lives as long as the process: out of the collector's reach, so
        # that a full collection does not stall a 1 kHz callback for tens of ms (gc_pauses)
        freeze_heap()
        process_gc_pauses()
        return spin(node, spinner) or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except Exception as exc:  # noqa: BLE001 - reported, then a non-zero exit
        if node is not None and not node.context.ok():
            return 0  # Ctrl-C shut the context down under a running callback
        logger = node.get_logger() if node is not None else rclpy.logging.get_logger(name)
        logger.fatal(f'{name} failed: {type(exc).__name__}: {exc}')
        return 1
    finally:
        # A second Ctrl-C while cleaning up (a terminal signals the whole process group, then
        # ros2 launch signals each process again) must not cut the clean-up short with a
        # traceback and a non-zero status.
        previous = _ignore_interrupts()
        try:
            if spinner is not None:
                spinner.shutdown()
            if node is not None and deliver_s > 0.0 and node.context.ok():
                deliver_published(node.publishers, deliver_s, node.get_logger())
            if node is not None:
                node.destroy_node()
            if early is not None:
                early.destroy_node()
            rclpy.try_shutdown()
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            for signum, handler in handlers.items():
                signal.signal(signum, handler)


def _stop_on_signals() -> dict[int, Any]:
    """SIGINT and SIGTERM request the stop; the handlers they replaced ({} when not the main
    thread: a test running a node in a thread keeps rclpy's handling)."""
    try:
        return {signum: signal.signal(signum, request_stop)
                for signum in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:
        return {}



def _ignore_interrupts() -> Any:
    """Ignore SIGINT; the handler it replaced (None: not the main thread, nothing changed)."""
    try:
        return signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread (a test running a node in a thread)
        return None
