"""QoS profiles of the topic contract (docs/interfaces.md): one definition each.

Every topic is RELIABLE. The publishers of the 1 kHz streams keep the last second, so that a
recorder that falls behind for a moment still receives every sample; the nodes' own 1 kHz
subscriptions keep 10, since a late sample is worth less than the newest one.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STREAM_DEPTH = 1000
"""History of a 1 kHz stream's publisher: 1 s."""

STREAM_QOS = QoSProfile(depth=STREAM_DEPTH, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.RELIABLE)
"""Publishers of leg_states, current_command, servo_cf, measured_cp/cv/cf and sim/*."""

INPUT_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)
"""A node's subscription to a 1 kHz input; also /clock, /diagnostics and contact_markers."""

LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""scene_markers: late joiners get the scene."""


def recorder_qos(depth: int) -> QoSProfile:
    """A recorder's subscription: reliable, keep-last ``depth``."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)
