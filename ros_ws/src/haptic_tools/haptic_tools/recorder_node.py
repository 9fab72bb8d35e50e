"""Recorder node: every topic of the graph into a rosbag2 bag (MCAP + metadata.yaml).

`ros2 run haptic_tools recorder_node --ros-args -p output:=bags/open_loop -p strategy:=open_loop`

Subscriptions are raw (serialised CDR bytes, no deserialisation), keep-last depth
`queue_depth`, reliable or best effort by `reliability` (:func:`resolve_reliability`; `auto`:
reliable with sim time, best effort in real time, where a reliable reader that falls behind
makes the real-time writers re-send, README: the whole graph in real time); the callback
only stamps the receive time and queues the bytes; a writer thread writes them with rosbags
into the bag. The bytes stored are the ones rmw delivered, as
`ros2 bag record` stores them.

Accounting per topic: received, written, DDS `message_lost` events, and the messages its
publisher wrote that never reached the recorder: gaps in the publication sequence numbers
rmw gives with each message (:class:`SequenceGaps`). A topic's ``drops`` are the messages not
written plus the larger of the last two (a best-effort reader's middleware reports the gaps it
sees as ``message_lost`` too).
For the topics in `gap_topics` (default leg_states: one message per device sample) the gaps
in the header stamps are reported too (``stamp_gaps``): samples the device did not produce on
time (a late or skipped driver cycle), which are not the recorder's drops.

On shutdown (SIGINT/SIGTERM, which end the spin loop of haptic_common.node.run_node,
rclpy.(try_)shutdown of the node's context, or destroy_node) the queue is drained, the bag is
closed (metadata.yaml complete) and the summary is logged and written to
`<output>/recording_summary.yaml` and into metadata.yaml custom_data (`recorder_summary`).
"""

from __future__ import annotations

from array import array
import datetime
import importlib
import json
from pathlib import Path
import queue
import sys
import threading
import time

import numpy as np
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
import yaml

from haptic_common.node import run_node, running
from haptic_common.parameter_spec import NodeParameters
from haptic_common.parameters import ParameterBinding
from haptic_common.qos import recorder_qos
from haptic_tools import bag_io

SUMMARY_FILE = 'recording_summary.yaml'
RECORDER_PARAMETERS = NodeParameters.from_package('haptic_tools', 'recorder_node_parameters.yaml')
"""Every parameter of the recorder (all read at start)."""


def message_class(msgtype: str):
    """'pkg/msg/Type' -> the rclpy message class."""
    pkg, sub, name = bag_io.to_ros2_type(msgtype).split('/')
    return getattr(importlib.import_module(f'{pkg}.{sub}'), name)


RELIABILITY_CHOICES = RECORDER_PARAMETERS['reliability'].choices
"""auto, best_effort, reliable (the parameter file's one_of)."""


def resolve_reliability(choice: str, use_sim_time: bool) -> str:
    """The subscriptions' reliability, ``'reliable'`` or ``'best_effort'``, for the
    ``reliability`` parameter's ``choice``.

    ``auto`` is reliable with sim time: a lockstep graph advances only as fast as it answers,
    so re-sends delay nobody's deadline, and its bag must hold every sample (the session's
    report). In real time it is best effort: on a saturated 2-core machine a reliable recorder
    that fell behind made the SCHED_FIFO writers of driver and control re-send to it, which
    starved it further (a re-send storm: 6 of 7 runs of 20-60 s on one host, up to 107 watchdog
    trips and 13.8 ms latency p99; with best effort 0 of 6, README). What a best-effort
    recorder loses is still counted (``drops``).
    """
    if choice not in RELIABILITY_CHOICES:
        raise ValueError(f'reliability must be one of {RELIABILITY_CHOICES}, not {choice!r}')
    if choice == 'auto':
        return 'reliable' if use_sim_time else 'best_effort'
    return choice


def stamp_gaps(stamps_ns) -> dict:
    """Gaps in a per-sample stamp sequence: nominal period = median positive difference."""
    st = np.asarray(stamps_ns, dtype=np.int64)
    out = {'period_s': None, 'missing': 0, 'gaps': 0, 'non_increasing': 0}
    if len(st) < 3:
        return out
    d = np.diff(st)
    out['non_increasing'] = int(np.sum(d <= 0))
    pos = d[d > 0]
    if len(pos) == 0:
        return out
    period = float(np.median(pos))
    big = pos[pos > 1.5 * period]
    out.update(period_s=period * 1e-9, gaps=int(len(big)),
               missing=int(np.sum(np.rint(big / period) - 1)))
    return out


class SequenceGaps:
    """Messages a topic's publisher wrote that the subscriber never took, from the
    publication sequence numbers (rmw ``publication_sequence_number``: 1, 2, ... per writer).

    rclpy's message info names no writer, so the count holds for a topic with one publisher
    at a time: a number not above the last one is a new writer (a restarted node), counted in
    ``writer_changes`` and not as loss. Several publishers at once interleave their numbers;
    once writer changes exceed :attr:`INTERLEAVED_FRACTION` of the messages the topic is
    reported as ``interleaved`` and its count is not used (``missing`` None).
    """

    INTERLEAVED_FRACTION = 0.01
    __slots__ = ('last', 'missing', 'gaps', 'writer_changes', 'seen', 'unnumbered')

    def __init__(self) -> None:
        self.last: int | None = None
        self.missing = 0
        self.gaps = 0
        self.writer_changes = 0
        self.seen = 0
        self.unnumbered = 0

    def add(self, seq: int | None) -> None:
        if seq is None:                 # an rmw without sequence numbers
            self.unnumbered += 1
            return
        self.seen += 1
        last = self.last
        self.last = seq
        if last is None:
            return
        if seq > last + 1:
            self.missing += seq - last - 1
            self.gaps += 1
        elif seq <= last:
            self.writer_changes += 1

    @property
    def interleaved(self) -> bool:
        return self.writer_changes > max(2, self.INTERLEAVED_FRACTION * self.seen)

    def summary(self) -> dict:
        usable = self.seen > 0 and not self.interleaved
        return {'missing': self.missing if usable else None, 'gaps': self.gaps,
                'writer_changes': self.writer_changes, 'interleaved': self.interleaved,
                'unnumbered': self.unnumbered}


class _TopicStats:
    __slots__ = ('topic', 'msgtype', 'received', 'written', 'lost_events', 'bytes',
                 'stamps', 'first_ns', 'last_ns', 'normalise', 'sequence')

    def __init__(self, topic: str, msgtype: str, track_stamps: bool) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.received = 0
        self.written = 0
        self.lost_events = 0
        self.bytes = 0
        self.stamps = array('q') if track_stamps else None
        self.first_ns = None
        self.last_ns = None
        self.normalise: bool | None = None  # decided on the first message
        self.sequence = SequenceGaps()


class RecorderNode(Node):

    def __init__(self, **kwargs) -> None:
        super().__init__('recorder', **kwargs)
        values = ParameterBinding(self, RECORDER_PARAMETERS).values
        self.output = Path(values['output'] or 'bags/session_' +
                           datetime.datetime.now().strftime('%Y%m%d_%H%M%S'))
        self.auto_discover = values['auto_discover']
        self.reliability = resolve_reliability(values['reliability'],
                                               bool(self.get_parameter('use_sim_time').value))
        self._qos = recorder_qos(values['queue_depth'], self.reliability == 'reliable')
        self._gap_topics = {self.resolve_topic_name(t) for t in values['gap_topics']}
        custom = {'recorder': 'haptic_tools/recorder_node'}
        if values['strategy']:
            custom['strategy'] = values['strategy']
        self._bag = bag_io.BagWriter(self.output, values['storage'], custom)

        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stats: dict[str, _TopicStats] = {}
        self._subs = []
        self._takers = []  # (subscription, its callback) for drain()
        self._pending: dict[str, str | None] = {}   # resolved topic -> type (None: from graph)
        self._lock = threading.Lock()
        self._closing = False
        self._done = threading.Event()
        self._context_down = False
        self._late = 0
        self._max_backlog = 0
        self._t_start = time.monotonic()
        self._write_error: str | None = None
        self.summary: dict | None = None

        for topic in values['topics']:
            name = self.resolve_topic_name(topic)
            self._pending[name] = bag_io.DEFAULT_TOPICS.get(topic)
        self._thread = threading.Thread(target=self._write_loop, name='bag_writer', daemon=True)
        self._thread.start()
        self._try_subscribe()
        self._timer = self.create_timer(values['discovery_period'], self._try_subscribe)
        self.context.on_shutdown(self._on_shutdown)
        self.get_logger().info(f'recording to {self.output} ({values["storage"]}, '
                               f'{self.reliability} subscriptions)')

    # --- subscriptions ------------------------------------------------------------------

    def _try_subscribe(self) -> None:
        if self._closing:
            return
        graph = dict(self.get_topic_names_and_types())
        if self.auto_discover:
            for name in graph:
                self._pending.setdefault(name, None)
        for name, msgtype in list(self._pending.items()):
            if msgtype is None:
                types = graph.get(name)
                if not types:
                    continue                       # not on the graph yet; retry on the timer
                msgtype = types[0]
            self._subscribe(name, bag_io.to_ros2_type(msgtype))

    def _subscribe(self, name: str, msgtype: str) -> None:
        del self._pending[name]
        if not bag_io.known_type(msgtype):
            self.get_logger().warning(f'not recording {name}: type {msgtype} unknown to the '
                                      'rosbags Jazzy typestore')
            return
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError) as exc:
            self.get_logger().warning(f'not recording {name}: {exc}')
            return
        stats = _TopicStats(name, msgtype, name in self._gap_topics)
        self._stats[name] = stats
        self._queue.put(('add', name, msgtype))

        def on_lost(info, stats=stats):
            stats.lost_events += int(info.total_count_change)

        # Two parameters: rclpy passes the message info (publication sequence number) too.
        def on_msg(raw, info, stats=stats, put=self._queue.put, now=time.time_ns):
            t = now()
            with self._lock:
                if self._closing:
                    self._late += 1
                    return
                stats.received += 1
                stats.sequence.add(info['publication_sequence_number'])
                put((stats, t, raw))

        sub = self.create_subscription(
            cls, name, on_msg, self._qos, raw=True,
            event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost))
        self._subs.append(sub)
        self._takers.append((sub, on_msg))

    def drain(self) -> int:
        """Take every message waiting on the data subscriptions; returns how many.

        rclpy's executors run one callback per wait, which costs far more than the take itself
        at ~8000 messages a second; taking in a loop here is what lets one Python process keep
        up with the whole graph. Messages the executor takes instead go through the same
        callback, so nothing is counted twice or lost.
        """
        taken = 0
        for sub, on_msg in self._takers:
            handle, msg_type = sub.handle, sub.msg_type
            try:
                with handle:
                    while True:
                        info = handle.take_message(msg_type, True)
                        if info is None:
                            break
                        on_msg(info[0], info[1])
                        taken += 1
            except InvalidHandle:  # destroyed during shutdown
                continue
        return taken

    # --- writer thread ------------------------------------------------------------------

    def _write_loop(self) -> None:
        get = self._queue.get
        bag = self._bag
        while True:
            item = get()
            if item is None:
                return
            if item[0] == 'add':
                bag.add_topic(item[1], item[2])
                continue
            stats, t, raw = item
            if self._write_error is not None:
                continue
            try:
                if stats.normalise is None:
                    stats.normalise = bag_io.needs_normalising(raw, stats.msgtype)
                if stats.normalise:
                    # Keep the bag readable by plain rosbags (see bag_io.needs_normalising);
                    # only topics whose bytes rosbags rejects pay this (current_command).
                    raw = bag_io.normalise_cdr(raw, stats.msgtype)
                bag.write_raw(stats.topic, t, raw)
            except Exception as exc:                # noqa: BLE001 - keep counting, report
                self._write_error = repr(exc)
                continue
            stats.written += 1
            stats.bytes += len(raw)
            if stats.first_ns is None:
                stats.first_ns = t
            stats.last_ns = t
            if stats.stamps is not None:
                stats.stamps.append(bag_io.header_stamp_ns(raw))
            if stats.written % 1000 == 0:
                self._max_backlog = max(self._max_backlog, self._queue.qsize())

    # --- shutdown -----------------------------------------------------------------------

    def make_summary(self) -> dict:
        topics = {}
        total_drop = 0
        for name, s in self._stats.items():
            dur = ((s.last_ns - s.first_ns) * 1e-9) if s.written > 1 else 0.0
            entry = {
                'type': s.msgtype, 'received': s.received, 'written': s.written,
                'not_written': s.received - s.written, 'dds_message_lost': s.lost_events,
                'bytes': s.bytes, 'rate_hz': round((s.written - 1) / dur, 2) if dur > 0 else None,
            }
            sequence = s.sequence.summary()
            entry['sequence'] = sequence
            # A best-effort reader's middleware reports the same gaps as message_lost: the
            # larger of the two counts, not their sum.
            drops = entry['not_written'] + max(s.lost_events, sequence['missing'] or 0)
            if s.stamps is not None:
                # The device's timing, not the recorder's loss: reported, not counted.
                entry['stamp_gaps'] = stamp_gaps(s.stamps)
            entry['drops'] = drops
            total_drop += drops
            topics[name] = entry
        return {
            'bag': str(self.output),
            'reliability': self.reliability,
            'wall_duration_s': round(time.monotonic() - self._t_start, 3),
            'messages_received': sum(s.received for s in self._stats.values()),
            'messages_written': sum(s.written for s in self._stats.values()),
            'drops_total': total_drop,
            'received_after_stop': self._late,
            'max_queue_backlog': self._max_backlog,
            'write_error': self._write_error,
            'not_subscribed': sorted(self._pending),
            'topics': topics,
        }

    def close(self) -> dict:
        """Stop recording, drain the queue, close the bag, write the summary (idempotent)."""
        with self._lock:
            already = self._closing
            self._closing = True
        if already:
            self._done.wait()
            return self.summary
        try:
            self._finish()
        finally:
            self._done.set()
        return self.summary

    def _finish(self) -> None:
        self._queue.put(None)
        self._thread.join()
        self.summary = self.make_summary()
        self._bag.set_custom_data('recorder_summary', json.dumps(
            {'drops_total': self.summary['drops_total'],
             'messages_written': self.summary['messages_written'],
             'drops': {k: v['drops'] for k, v in self.summary['topics'].items()}}))
        self._bag.close()
        (self.output / SUMMARY_FILE).write_text(yaml.safe_dump(self.summary, sort_keys=False))
        self._log_summary()

    def _log_summary(self) -> None:
        s = self.summary
        lines = [f'bag {s["bag"]} closed: {s["messages_written"]} messages written, '
                 f'{s["drops_total"]} dropped ({s["reliability"]} subscriptions)']
        for name, t in s['topics'].items():
            lines.append(f'  {name}: received {t["received"]} written {t["written"]} '
                         f'drops {t["drops"]} rate {t["rate_hz"]} Hz')
        if not self._context_down:
            self.get_logger().info('\n'.join(lines))
        else:                                       # rosout is gone once the context is down
            print(f'[recorder] {lines[0]}', *lines[1:], sep='\n', file=sys.stderr, flush=True)

    def _on_shutdown(self) -> None:
        # Runs inside Context.shutdown() holding the context lock: no context.ok() here.
        self._context_down = True
        self.close()

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def spin_draining(node: RecorderNode, executor, idle_wait_s: float = 0.05,
                  batch_s: float = 0.002, serve_period_s: float = 0.02) -> None:
    """Spin until shutdown: drain the data subscriptions, let the executor run the rest.

    The executor still serves timers (topic discovery), parameter services and QoS events;
    when no data is waiting it blocks until a message (or a timer) is ready, at most
    ``idle_wait_s``: a message wakes it at once, so a long wait costs no latency, where a
    0.5 ms poll woke the process 2000 times a second for nothing (issue 17). While data
    streams in, each drain is followed by a ``batch_s`` sleep, so the next drain takes some
    ``batch_s`` worth of every topic at once instead of waking the process (and one executor
    wait, its dearest part) per message of ~8 topics at 1 kHz; the subscriptions keep
    ``queue_depth`` (1 s) meanwhile. The executor is then served at least every
    ``serve_period_s``.
    """
    context = node.context
    next_serve = time.monotonic() + serve_period_s
    while running(context):
        if node.drain() == 0:
            executor.spin_once(timeout_sec=idle_wait_s)
            next_serve = time.monotonic() + serve_period_s
            continue
        now = time.monotonic()
        if now >= next_serve:
            executor.spin_once(timeout_sec=0.0)
            next_serve = now + serve_period_s
        time.sleep(batch_s)


def main(args=None) -> int:
    return run_node(RecorderNode, args=args, name='recorder', executor='single_threaded',
                    spin=spin_draining)


if __name__ == '__main__':
    sys.exit(main())
