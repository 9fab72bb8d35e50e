"""QoS profiles of the topic contract (docs/interfaces.md): one definition each.

Publishers are RELIABLE. The publishers of the 1 kHz streams keep the last second, so that a
recorder that falls behind for a moment still receives every sample; with sim time (lockstep:
the graph steps as fast as it answers, ~650 steps a second here) they keep 10 000 samples
(:func:`stream_qos`). A reliable writer's keep-last history drops its oldest sample whether
or not a reader has it: a sample the recorder missed (its shared-memory port full while it
was behind) can be re-sent only while the writer still holds it, and with 1000 the lockstep
bags of ``make demo`` lost 16-388 samples a strategy in mid-stream, so the report's
free-space figures moved in their third digit between two runs of one commit.

The nodes' own subscriptions to a 1 kHz stream (``leg_states``, ``current_command``,
``servo_cf``, ``measured_cp``, ``measured_cv``) are BEST_EFFORT, keep-last 10: a best-effort
subscription matches reliable *and* best-effort publishers, so a client that publishes with
``qos_profile_sensor_data`` (the usual choice for 1 kHz streams, front ends and device bridges)
is heard, and a late sample is worth less than the newest one anyway. Each of these
subscriptions also takes ``QoSOverridingOptions`` (:data:`STREAM_INPUT_OVERRIDES`): a user may
set ``qos_overrides.<topic>.subscription.reliability``/``depth`` at start. The recorder
(:func:`recorder_qos`) has a deep history; it is RELIABLE with sim time and BEST_EFFORT in
real time (its ``reliability`` parameter, ``auto``): a reliable reader makes the real-time
writers process its acknowledgements and re-send what it missed, on their SCHED_FIFO threads
(README, issue 17); its drops are counted from the publication sequence numbers either way. The
reliable command inputs (``engagement``, ``sim/hand_target``, ``sim/hand_grip``) take a
``depth`` override (:data:`DEPTH_OVERRIDES`).
"""

from __future__ import annotations

import copy

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.qos_overriding_options import QoSOverridingOptions

STREAM_DEPTH = 1000
"""History of a 1 kHz stream's publisher: 1 s."""

LOCKSTEP_STREAM_DEPTH = 10000
"""History of a 1 kHz stream's publisher with sim time: ~15 s of a lockstep session."""


def _stream_writer_qos(depth: int) -> QoSProfile:
    # keep-last, never keep-all: a full keep-all writer blocks its publish, then fails it
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


STREAM_QOS = _stream_writer_qos(STREAM_DEPTH)
"""Publishers of leg_states, current_command, servo_cf, measured_cp/cv/cf and sim/* in real
time (:func:`stream_qos`)."""


def stream_qos(lockstep: bool) -> QoSProfile:
    """The QoS of a 1 kHz stream's publisher: :data:`STREAM_QOS` in real time, a history of
    :data:`LOCKSTEP_STREAM_DEPTH` with sim time (see the module)."""
    return _stream_writer_qos(LOCKSTEP_STREAM_DEPTH) if lockstep else STREAM_QOS

STREAM_INPUT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                              reliability=ReliabilityPolicy.BEST_EFFORT)
"""A node's subscription to a 1 kHz stream: hears reliable and best-effort publishers. Give
a node :func:`stream_input_qos` (a copy): rclpy writes the QoS overrides into the profile."""


def stream_input_qos() -> QoSProfile:
    """A fresh :data:`STREAM_INPUT_QOS` for one subscription."""
    return copy.copy(STREAM_INPUT_QOS)

STREAM_INPUT_OVERRIDES = QoSOverridingOptions(
    policy_kinds=(QoSPolicyKind.RELIABILITY, QoSPolicyKind.DEPTH))
"""What a user may override on a stream subscription (read-only ``qos_overrides.*``)."""

DEPTH_OVERRIDES = QoSOverridingOptions(policy_kinds=(QoSPolicyKind.DEPTH,))
"""What a user may override on a reliable command input (``engagement``, ``sim/hand_target``,
``sim/hand_grip``): its depth, for a client that sends bursts faster than the node takes them
(a reader's full keep-last history drops the oldest sample in the middleware, unseen by the
node). Reliability stays: these inputs are commands, not streams."""

INPUT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)
"""/clock, /diagnostics and contact_markers (publishers), non-stream subscriptions."""

LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""scene_markers: late joiners get the scene."""


def recorder_qos(depth: int, reliable: bool = True) -> QoSProfile:
    """A recorder's subscription: keep-last ``depth``, reliable unless told otherwise."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT)
