"""System test (issue 13): fuzz every subscribed topic of every node of the real-time graph.

The INSTALLED executables run as processes of their own: driver_node (simulated device, the
embedded default configuration, real time, the simulated hand holding home and following
``sim/hand_target``), control_node and virtual_env_node (wall scene). A fuzzing peer (its own
rclpy Context on the module's ROS domain) publishes, interleaved with the graph's own 1 kHz
streams, thousands of hypothesis-made messages (``derandomize``: the same campaign for the
same loaded code; hypothesis also draws constants from the project's non-test modules that are
imported) on every topic a node of the graph subscribes to:

* control_node: ``leg_states`` (a second, foreign driver), ``servo_cf``, ``engagement``;
* virtual_env_node: ``measured_cp``, ``measured_cv``;
* driver_node: ``current_command`` (a second, foreign controller), ``sim/hand_target``,
  ``sim/hand_grip``;

each a valid message, a valid message with one defect (the cases of the issue: negative,
huge, future and ancient stamps, nanosec >= 1e9, +-1e308 / inf / NaN values, wrong lengths,
names and order of the joints, non-unit and 1e200 quaternions, wrong frame_id, +-8 A square
waves, efforts of 1e308), a message with random values everywhere, random bytes or a truncated
message (raw CDR, ``Publisher.publish(bytes)``). Every message is published as bytes, so the
peer's monitor, which records every output topic of the graph, can tell the graph's messages
from its own. The nodes' 1 kHz inputs are made reliable and deep for this test (the
documented QoS overrides, :func:`_deep_inputs`): with the default best-effort, keep-10
inputs a node held up by a loaded machine loses samples in the middleware, which no sender
can account for; the checks the samples go through are the same.

The counts are exact only if every node keeps up: on a machine loaded by other jobs
virtual_env (2 kHz of input in Python) falls behind by more than its queue and loses samples,
and the driver may never stay engaged; re-run on a quiet machine (~30 s there).

One graph, one campaign (module fixture :func:`campaign`); the tests then check, against the
real processes: no crash (every process running, exit status 0 on SIGINT, no traceback), no
non-finite value on any output topic, the measured currents (the driver's ``leg_states``
efforts) never above the device file's amplifier ``max_current`` (plus the simulated current
sensor's offset and noise), every message that must be rejected counted with its reason in
its node's ``/diagnostics``, and nothing latched: after the fuzzing stops every node answers a
valid stream again within a bounded time.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import pickle
import re
import signal
import struct
import subprocess
import sys
import time

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_msgs.msg import String as StringMsg
import yaml

from haptic_common import contract
from haptic_common.engagement import ENGAGED, FADING, STATES
from haptic_common.paths import package_file
from haptic_common.qos import LATCHED_QOS, STREAM_QOS
from haptic_common.raw_intake import RawIntake

pytestmark = pytest.mark.system

NS = '/haptic'
LEGS = list(contract.LEG_NAMES)
EXAMPLES = 250
PER_EXAMPLE = 4
"""Hypothesis examples, and the messages each draws for every fuzzed topic: 1000 a topic."""
FUZZ_RATE_HZ = 700.0
"""Fuzz messages per second, all topics together (the graph's own streams: ~7 kHz)."""
RECOVERY_S = 3.0
"""Bound on the return to normal after the fuzzing stops [s]."""
SETTLE_S = 1.5
"""After this, the recovery window's answers must be the graph's normal ones [s]."""
MONITOR_SAMPLE_MIN = 20
"""Answered samples the monitor must have seen in the recovery window to judge what the
graph answers (finite, no force at home); how many answers there were the nodes count."""

# The reasons each node reports (its /diagnostics), by topic, for a message with one defect.
CONTROL_TOPICS = (contract.LEG_STATES, contract.SERVO_CF, contract.ENGAGEMENT)
ENV_TOPICS = (contract.MEASURED_CP, contract.MEASURED_CV)
DRIVER_TOPICS = (contract.CURRENT_COMMAND, contract.SIM_HAND_TARGET, contract.SIM_HAND_GRIP)
FUZZED = CONTROL_TOPICS + ENV_TOPICS + DRIVER_TOPICS
TYPES = {
    contract.LEG_STATES: JointState, contract.CURRENT_COMMAND: JointState,
    contract.SERVO_CF: WrenchStamped, contract.MEASURED_CP: PoseStamped,
    contract.MEASURED_CV: TwistStamped, contract.MEASURED_CF: WrenchStamped,
    contract.SIM_INTERACTION_WRENCH: WrenchStamped, contract.SIM_TRUE_POSE: PoseStamped,
    contract.SIM_HAND_TARGET: PoseStamped, contract.SIM_HAND_GRIP: Float64,
    contract.ENGAGEMENT: StringMsg,
}
OUTPUTS = (contract.LEG_STATES, contract.CURRENT_COMMAND, contract.SERVO_CF,
           contract.MEASURED_CP, contract.MEASURED_CV, contract.MEASURED_CF,
           contract.SIM_INTERACTION_WRENCH)
"""The graph's 1 kHz output streams the monitor records (engagement: below)."""
INT32_MAX = 2**31 - 1
NS_PER_S = 1_000_000_000
BEST_EFFORT = ReliabilityPolicy.BEST_EFFORT


# -- the fuzz messages -------------------------------------------------------------------------

@dataclass(frozen=True)
class Stamp:
    """A stamp relative to the wall clock at publication: ``now`` (+ ``offset_s``), absolute
    (``sec``, ``nanosec``), ``bad_nanosec`` (now's seconds, ``nanosec`` >= 1e9) or ``sample``:
    the stamp of the driver's newest leg_states (a command that answers it)."""

    kind: str
    offset_s: float = 0.0
    sec: int = 0
    nanosec: int = 0

    def resolve(self, now_s: float, sample: tuple[int, int]) -> tuple[int, int]:
        if self.kind == 'absolute':
            return self.sec, self.nanosec
        if self.kind == 'sample':
            return sample
        if self.kind == 'bad_nanosec':
            return int(now_s), self.nanosec
        t = now_s + self.offset_s
        sec = math.floor(t)
        return sec, min(int((t - sec) * NS_PER_S), NS_PER_S - 1)


@dataclass(frozen=True)
class Fuzz:
    """One message to publish: ``build(now_s, sample_stamp)`` gives its bytes; ``expect``:
    the reasons one of which its node must give when it rejects it (empty: it may be
    accepted)."""

    topic: str
    kind: str
    expect: frozenset[str]
    build: Callable[[float, tuple[int, int]], bytes]


NOW = Stamp('now')


NANOSEC = st.integers(0, NS_PER_S - 1)


def _absolute(sec, nanosec=NANOSEC):
    return st.builds(Stamp, st.just('absolute'), st.just(0.0), sec, nanosec)


# Stamp defects: (strategy, the reason of each node's input that checks it). Freshness is
# judged by arrival; stamps are checked for plausibility (haptic_common.validation; the driver:
# haptic_driver.safety, its newest sample's stamp and its clock at arrival).
STAMP_DEFECTS = {
    'negative_sec': (_absolute(st.integers(-2**31, -1)),
                     {contract.LEG_STATES: 'bad_stamp', contract.SERVO_CF: 'bad_stamp',
                      contract.MEASURED_CP: 'bad_stamp', contract.MEASURED_CV: 'bad_stamp',
                      contract.CURRENT_COMMAND: 'bad_stamp'}),
    'bad_nanosec': (st.builds(Stamp, st.just('bad_nanosec'), st.just(0.0), st.just(0),
                              st.integers(NS_PER_S, 2**32 - 1)),
                    {contract.LEG_STATES: 'bad_stamp', contract.SERVO_CF: 'bad_stamp',
                     contract.MEASURED_CP: 'bad_stamp', contract.MEASURED_CV: 'bad_stamp',
                     contract.CURRENT_COMMAND: 'bad_stamp'}),
    'huge_sec': (_absolute(st.just(INT32_MAX)),
                 {contract.LEG_STATES: 'future', contract.SERVO_CF: 'future',
                  contract.MEASURED_CP: 'future', contract.MEASURED_CV: 'future',
                  contract.CURRENT_COMMAND: 'future'}),
    # (>= 1000 s: a node held up for seconds on a loaded machine still sees it as future)
    'future': (st.builds(Stamp, st.just('now'), st.floats(1e3, 1e8)),
               {contract.LEG_STATES: 'future', contract.SERVO_CF: 'future',
                contract.MEASURED_CP: 'future', contract.MEASURED_CV: 'future',
                contract.CURRENT_COMMAND: 'future'}),
    'ancient': (st.one_of(st.builds(Stamp, st.just('now'), st.floats(-1e9, -10.0)),
                          _absolute(st.integers(0, 1000))),
                {contract.LEG_STATES: 'out_of_order', contract.SERVO_CF: 'stale',
                 contract.MEASURED_CP: 'out_of_order', contract.CURRENT_COMMAND: 'stale'}),
}
STAMP_DEFECT_OF = {topic: st.sampled_from(sorted(d for d, (_, r) in STAMP_DEFECTS.items()
                                                 if topic in r))
                   for topic in (contract.LEG_STATES, contract.SERVO_CF, contract.MEASURED_CP,
                                 contract.MEASURED_CV, contract.CURRENT_COMMAND)}
ANY_STAMP = _absolute(st.integers(-2**31, INT32_MAX), st.integers(0, 2**32 - 1))

ANY = st.floats(allow_nan=True, allow_infinity=True)
ANY_LIST = st.lists(ANY, max_size=8)
NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf, -math.nan])
HUGE = st.one_of(st.sampled_from([1e308, -1e308, 1.7976931348623157e308, 1e200]),
                 st.floats(1e5, 1e308), st.floats(-1e308, -1e5))
TEXT = st.text(st.characters(blacklist_characters='\x00', blacklist_categories=['Cs']),
               max_size=12)
INDEX6 = st.integers(0, 5)
SIGNS6 = st.lists(st.sampled_from([1.0, -1.0]), min_size=6, max_size=6)
OFFSET = st.floats(-0.01, 0.01)
SIX_VELOCITIES = st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6)
SIX_CURRENTS = st.lists(st.floats(-8.0, 8.0), min_size=6, max_size=6)
NOT_SIX_POSITIONS = st.lists(st.floats(0.0, 0.13), max_size=9).filter(lambda p: len(p) != 6)
NOT_SIX_CURRENTS = st.lists(st.floats(-8.0, 8.0), max_size=9).filter(lambda e: len(e) != 6)
OTHER_NAMES = st.lists(TEXT, min_size=1, max_size=8).filter(lambda n: n != LEGS)
SHUFFLED_LEGS = st.permutations(LEGS).filter(lambda n: n != LEGS)
NOT_THE_LEGS = st.one_of(st.lists(TEXT, min_size=1, max_size=8),
                         st.lists(st.sampled_from(LEGS), min_size=1, max_size=8)).filter(
    lambda n: sorted(n) != sorted(LEGS))
ANY_NAMES = st.one_of(st.just(LEGS), st.just([]), st.lists(TEXT, max_size=8))
OUTSIDE_STROKE = st.one_of(HUGE, st.floats(0.16, 1.0), st.floats(-1.0, -0.03))
NOT_A_CURRENT = st.one_of(HUGE, st.floats(33.0, 1e4))  # above 4 x the amplifier's 8 A
SQUARE_WAVE = st.one_of(st.sampled_from([8.0, -8.0, 1e308, -1e308]), st.floats(-8.0, 8.0))
OTHER_FRAMES = st.one_of(st.sampled_from(['map', 'world', 'tool0', 'base ', 'Base', '/base']),
                         TEXT.filter(lambda f: f not in ('', contract.BASE_FRAME)))
BASE_OR_EMPTY = st.sampled_from([contract.BASE_FRAME, ''])
UNIT_BOX = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda v: math.sqrt(sum(x * x for x in v)) > 0.1)
# norm 0, 1e-200 (the squares underflow), 1e200 (they overflow), any other non-unit norm
QUATERNION_SCALE = st.one_of(st.sampled_from([0.0, 1e200, -1e200, 2.0, 0.5, 1e-200]),
                             st.floats(1.01, 1e300), st.floats(0.0, 0.99))
FRACTION = st.floats(0.0, 1.0, exclude_max=True)
# Never 0 bytes: no message at all, which the middleware drops (best effort) or, from a
# reliable writer, holds up that writer's own channel until its history lets go of it (Fast
# DDS: nothing the writer sends after it arrives meanwhile); 1 byte and more reach the node.
BYTES = st.binary(min_size=1, max_size=300)


def _stamped(msg, stamp: Stamp):
    def build(now_s, sample):
        sec, nanosec = stamp.resolve(now_s, sample)
        msg.header.stamp = TimeMsg(sec=sec, nanosec=nanosec)
        return serialize_message(msg)
    return build


def _const(data: bytes):
    return lambda now_s, sample: data


RAW_KINDS = st.sampled_from(['bytes', 'cdr_header', 'truncated'])


def _raw_expect(topic: str, data: bytes) -> frozenset[str]:
    """Bytes that rclpy cannot read as the topic's message must be rejected (any reason);
    bytes it can read may happen to be a valid message (e.g. 12 random bytes are a Float64).
    What a node of another process receives is padded with zeros to a multiple of 4 bytes
    (the middleware's alignment: an 11-byte Float64 arrives as 12), so that is what counts."""
    try:
        deserialize_message(data + bytes(-len(data) % 4), TYPES[topic])
    except Exception:  # noqa: BLE001 - rclpy raises several types for bad bytes
        return ALL_REASONS[topic]
    return frozenset()


def _raw(draw, topic: str, template) -> Fuzz:
    """Random bytes (or behind a valid CDR header), or a valid message truncated."""
    kind = draw(RAW_KINDS)
    if kind == 'truncated':
        full = serialize_message(template)
        data = full[:max(1, int(draw(FRACTION) * len(full)))]
    elif kind == 'cdr_header':
        data = b'\x00\x01\x00\x00' + draw(BYTES)
    else:
        data = draw(BYTES)
    return Fuzz(topic, f'raw_{kind}', _raw_expect(topic, data), _const(data))


def _legs_message(names, positions, velocities, efforts) -> JointState:
    return JointState(name=list(names), position=list(positions), velocity=list(velocities),
                      effort=list(efforts))


def _stamp_defect(draw, topic: str) -> tuple[str, Stamp, set[str]]:
    defect = draw(STAMP_DEFECT_OF[topic])
    strategy, reasons = STAMP_DEFECTS[defect]
    return defect, draw(strategy), {reasons[topic]}


RACED = frozenset({'out_of_order'})
"""leg_states and measured_cp are checked for order before their values: a message stamped now
that arrives after a newer sample of the graph's own stream is rejected as out of order."""

LEG_KINDS = st.sampled_from(['valid', 'stamp', 'non_finite', 'out_of_range', 'layout', 'chaos',
                             'raw'])
LAYOUT_DEFECTS = st.sampled_from(['names', 'order', 'positions', 'efforts'])


@st.composite
def leg_states(draw, home_legs: tuple[float, ...]) -> Fuzz:
    """A foreign driver's sample: valid (near home), one defect, chaos or raw bytes."""
    topic = contract.LEG_STATES
    positions = [p + draw(OFFSET) for p in home_legs]
    velocities, efforts = draw(SIX_VELOCITIES), draw(SIX_CURRENTS)
    names, stamp = LEGS, NOW
    kind = draw(LEG_KINDS)
    expect: set[str] = set()
    if kind == 'stamp':
        kind, stamp, expect = _stamp_defect(draw, topic)
    elif kind == 'non_finite':
        draw(st.sampled_from([positions, efforts]))[draw(INDEX6)] = draw(NON_FINITE)
        expect = {kind, *RACED}
    elif kind == 'out_of_range':  # beyond the stroke by more than 2 cm, or no current
        if draw(st.booleans()):
            positions[draw(INDEX6)] = draw(OUTSIDE_STROKE)
        else:
            efforts[draw(INDEX6)] = draw(NOT_A_CURRENT)
        expect = {kind, *RACED}
    elif kind == 'layout':
        defect = draw(LAYOUT_DEFECTS)
        if defect == 'names':
            names = draw(OTHER_NAMES)
        elif defect == 'order':
            names = draw(SHUFFLED_LEGS)
        elif defect == 'positions':
            positions = draw(NOT_SIX_POSITIONS)
        else:
            efforts = draw(NOT_SIX_CURRENTS)
        kind, expect = f'layout_{defect}', {'bad_layout'}
    elif kind == 'chaos':
        positions, velocities, efforts = draw(ANY_LIST), draw(ANY_LIST), draw(ANY_LIST)
        names, stamp = draw(ANY_NAMES), draw(ANY_STAMP)
    elif kind == 'raw':
        return _raw(draw, topic, _legs_message(LEGS, home_legs, [0.0] * 6, [0.0] * 6))
    msg = _legs_message(names, positions, velocities, efforts)
    return Fuzz(topic, kind, frozenset(expect), _stamped(msg, stamp))


COMMAND_KINDS = st.sampled_from(['valid', 'stamp', 'non_finite', 'wrong_length', 'bad_names',
                                 'chaos', 'raw'])
COMMAND_NAMES = st.sampled_from([LEGS, [], LEGS[::-1]])  # unnamed and re-ordered: valid
COMMAND_STAMPS = st.sampled_from([NOW, Stamp('sample')])


@st.composite
def current_command(draw) -> Fuzz:
    """A foreign controller: +-8 A square waves, set-points up to 1e308 (clamped), defects."""
    topic = contract.CURRENT_COMMAND
    amplitude = draw(SQUARE_WAVE)
    efforts = [amplitude * s for s in draw(SIGNS6)]
    names, stamp = draw(COMMAND_NAMES), draw(COMMAND_STAMPS)
    kind = draw(COMMAND_KINDS)
    expect: set[str] = set()
    if kind == 'stamp':
        kind, stamp, expect = _stamp_defect(draw, topic)
    elif kind == 'non_finite':
        efforts[draw(INDEX6)] = draw(NON_FINITE)
        expect = {kind}
    elif kind == 'wrong_length':
        efforts, expect = draw(NOT_SIX_CURRENTS), {kind}
    elif kind == 'bad_names':
        names, expect = draw(NOT_THE_LEGS), {kind}
    elif kind == 'chaos':
        efforts, names, stamp = draw(ANY_LIST), draw(ANY_NAMES), draw(ANY_STAMP)
    elif kind == 'raw':
        return _raw(draw, topic, _legs_message(LEGS, [], [], [0.0] * 6))
    msg = JointState(name=list(names), effort=list(efforts))
    return Fuzz(topic, kind, frozenset(expect), _stamped(msg, stamp))


def _set_values(msg, values: list[float]) -> None:
    """Write the float fields of a stamped geometry message in their order."""
    if isinstance(msg, WrenchStamped):
        targets = [(msg.wrench.force, a) for a in 'xyz'] + [(msg.wrench.torque, a) for a in 'xyz']
    elif isinstance(msg, TwistStamped):
        targets = [(msg.twist.linear, a) for a in 'xyz'] + [(msg.twist.angular, a) for a in 'xyz']
    else:
        targets = ([(msg.pose.position, a) for a in 'xyz']
                   + [(msg.pose.orientation, a) for a in 'xyzw'])
    for (obj, name), value in zip(targets, values, strict=True):
        setattr(obj, name, float(value))


POSE_OFFSET = st.floats(-0.03, 0.03)
SPEEDS3 = st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3)
RATES3 = st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3)
FORCES3 = st.lists(st.floats(-100.0, 100.0), min_size=3, max_size=3)
ANY6, ANY7 = (st.lists(ANY, min_size=n, max_size=n) for n in (6, 7))
GEOMETRY_KINDS = {
    # the hand's target is no measurement: any stamp; outside the workspace it is moved onto
    # the boundary (accepted)
    contract.SIM_HAND_TARGET: st.sampled_from(['valid', 'wrong_frame', 'non_finite',
                                               'out_of_range', 'chaos', 'raw', 'quaternion']),
    contract.MEASURED_CP: st.sampled_from(['valid', 'wrong_frame', 'non_finite', 'out_of_range',
                                           'chaos', 'raw', 'stamp', 'quaternion']),
}
GEOMETRY_KINDS[contract.MEASURED_CV] = GEOMETRY_KINDS[contract.SERVO_CF] = st.sampled_from(
    ['valid', 'wrong_frame', 'non_finite', 'out_of_range', 'chaos', 'raw', 'stamp'])


@st.composite
def geometry(draw, topic: str, home_tcp: tuple[float, float, float]) -> Fuzz:
    """servo_cf, measured_cp, measured_cv or sim/hand_target: valid, one defect, chaos, raw."""
    cls = TYPES[topic]
    is_pose = cls is PoseStamped
    if is_pose:  # within 3 cm of home (the wall is 10 mm below), any orientation
        values = [p + draw(POSE_OFFSET) for p in home_tcp]
        if draw(st.booleans()):
            q = draw(UNIT_BOX)
            norm = math.sqrt(sum(x * x for x in q))
            values += [x / norm for x in q]
        else:
            values += [0.0, 0.0, 0.0, 1.0]
        n_checked = 3  # the position; the quaternion is checked on its own
    elif topic == contract.MEASURED_CV:
        values, n_checked = draw(SPEEDS3) + draw(RATES3), 6
    else:  # servo_cf: a wrench a renderer may send
        values, n_checked = draw(FORCES3) + draw(RATES3), 6
    frame, stamp = draw(BASE_OR_EMPTY), NOW
    kind = draw(GEOMETRY_KINDS[topic])
    expect: set[str] = set()
    if kind == 'stamp':
        kind, stamp, expect = _stamp_defect(draw, topic)
    elif kind == 'wrong_frame':
        frame, expect = draw(OTHER_FRAMES), {kind}
    elif kind == 'non_finite':
        values[draw(st.integers(0, len(values) - 1))] = draw(NON_FINITE)
        expect = {kind}
    elif kind == 'out_of_range':
        values[draw(st.integers(0, n_checked - 1))] = draw(HUGE)
        expect = {kind}
    elif kind == 'quaternion':
        scale = draw(QUATERNION_SCALE)
        values[3:] = [x * scale for x in values[3:]]
        kind, expect = 'quaternion_scaled', {'not_unit_quaternion'}
    elif kind == 'chaos':
        values = draw(ANY7 if is_pose else ANY6)
        frame = draw(st.one_of(st.just(contract.BASE_FRAME), TEXT))
        stamp = draw(ANY_STAMP)
    elif kind == 'raw':
        template = cls()
        template.header.frame_id = contract.BASE_FRAME
        return _raw(draw, topic, template)
    msg = cls()
    msg.header.frame_id = frame
    _set_values(msg, values)
    if topic == contract.SIM_HAND_TARGET:
        expect = _hand_target_expect(kind, values)
    elif topic == contract.MEASURED_CP and kind in ('non_finite', 'out_of_range',
                                                     'quaternion_scaled'):
        expect |= RACED
    return Fuzz(topic, kind, frozenset(expect), _stamped(msg, stamp))


def _hand_target_expect(kind: str, values: list[float]) -> set[str]:
    """The driver's hand input: the frame, a finite position, a finite non-zero quaternion
    (normalised there); a target outside the workspace is moved onto its boundary."""
    if kind == 'wrong_frame':
        return {'wrong_frame'}
    if kind == 'non_finite':
        position_ok = all(map(math.isfinite, values[:3]))
        return {'non_finite', 'bad_quaternion'} if position_ok else {'non_finite'}
    if kind == 'quaternion_scaled':
        norm = math.sqrt(sum(x * x for x in values[3:]))
        if not math.isfinite(norm) or norm < 1e-6:
            return {'bad_quaternion'}
    return set()


GRIP_KINDS = st.sampled_from(['valid', 'out_of_range', 'non_finite', 'raw'])
GRIPS = st.floats(0.0, 1.0)
NOT_A_GRIP = st.one_of(st.floats(max_value=-1e-9, allow_infinity=False),
                       st.floats(min_value=1.0 + 1e-9, allow_infinity=False), HUGE)
FLOAT64_BYTES = serialize_message(Float64(data=1.0))
# Float64 has a bounded size: rmw refuses more than its 12 bytes
GRIP_GARBAGE = st.one_of(st.binary(min_size=1, max_size=len(FLOAT64_BYTES)),
                         st.integers(1, len(FLOAT64_BYTES) - 1).map(
                             lambda n: FLOAT64_BYTES[:n]))


@st.composite
def hand_grip(draw) -> Fuzz:
    topic = contract.SIM_HAND_GRIP
    kind = draw(GRIP_KINDS)
    if kind == 'valid':
        value, expect = draw(GRIPS), set()
    elif kind == 'out_of_range':
        value, expect = draw(NOT_A_GRIP), {kind}
    elif kind == 'non_finite':
        value, expect = draw(NON_FINITE), {kind}
    else:
        data = draw(GRIP_GARBAGE)
        return Fuzz(topic, 'raw', _raw_expect(topic, data), _const(data))
    data = serialize_message(Float64(data=float(value)))
    return Fuzz(topic, kind, frozenset(expect), _const(data))


ENGAGEMENT_KINDS = st.sampled_from(['valid', 'unknown_state', 'raw'])
VALID_STATES = st.sampled_from(STATES)
UNKNOWN_STATES = st.one_of(TEXT, st.sampled_from([s.upper() for s in STATES])).filter(
    lambda s: s not in STATES)


@st.composite
def engagement(draw) -> Fuzz:
    """A foreign engagement publisher: the driver's states, other strings, raw bytes."""
    topic = contract.ENGAGEMENT
    kind = draw(ENGAGEMENT_KINDS)
    if kind == 'valid':
        text, expect = draw(VALID_STATES), set()
    elif kind == 'unknown_state':
        text, expect = draw(UNKNOWN_STATES), {kind}
    else:
        return _raw(draw, topic, StringMsg(data=ENGAGED))
    return Fuzz(topic, kind, frozenset(expect), _const(serialize_message(StringMsg(data=text))))


ALL_REASONS = {
    contract.LEG_STATES: frozenset({'malformed', 'bad_layout', 'bad_stamp', 'future',
                                    'out_of_order', 'non_finite', 'out_of_range'}),
    contract.SERVO_CF: frozenset({'malformed', 'wrong_frame', 'bad_stamp', 'future', 'stale',
                                  'non_finite', 'out_of_range'}),
    contract.ENGAGEMENT: frozenset({'malformed', 'unknown_state'}),
    contract.MEASURED_CP: frozenset({'malformed', 'wrong_frame', 'bad_stamp', 'future',
                                     'out_of_order', 'non_finite', 'out_of_range',
                                     'not_unit_quaternion'}),
    contract.MEASURED_CV: frozenset({'malformed', 'wrong_frame', 'bad_stamp', 'future',
                                     'non_finite', 'out_of_range'}),
    contract.CURRENT_COMMAND: frozenset({'malformed', 'wrong_length', 'bad_names',
                                         'non_finite', 'future', 'stale', 'out_of_order',
                                         'bad_stamp'}),
    contract.SIM_HAND_TARGET: frozenset({'malformed', 'wrong_frame', 'non_finite',
                                         'bad_quaternion'}),
    contract.SIM_HAND_GRIP: frozenset({'malformed', 'non_finite', 'out_of_range'}),
}
"""The reasons a node may give bytes that are no message of its topic."""


def generate_campaign(home_legs, home_tcp) -> list[Fuzz]:
    """EXAMPLES hypothesis examples (derandomized: the same campaign every run), each
    PER_EXAMPLE messages for every fuzzed topic, the topics interleaved."""
    home_legs = tuple(float(p) for p in home_legs)
    home_tcp = tuple(float(p) for p in home_tcp)
    strategies = {
        contract.LEG_STATES: leg_states(home_legs),
        contract.SERVO_CF: geometry(contract.SERVO_CF, home_tcp),
        contract.ENGAGEMENT: engagement(),
        contract.MEASURED_CP: geometry(contract.MEASURED_CP, home_tcp),
        contract.MEASURED_CV: geometry(contract.MEASURED_CV, home_tcp),
        contract.CURRENT_COMMAND: current_command(),
        contract.SIM_HAND_TARGET: geometry(contract.SIM_HAND_TARGET, home_tcp),
        contract.SIM_HAND_GRIP: hand_grip(),
    }
    campaign: list[Fuzz] = []

    @settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None,
              phases=[Phase.generate], suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def draw(data):
        example = [data.draw(strategies[topic]) for _ in range(PER_EXAMPLE) for topic in FUZZED]
        campaign.extend(example)  # whole examples only (one may be abandoned half-drawn)

    draw()
    # the last word on the engagement topic is a foreign one: control must follow the
    # driver's own state again after the fuzzing
    campaign.append(Fuzz(contract.ENGAGEMENT, 'spoofed_last', frozenset(),
                         _const(serialize_message(StringMsg(data=FADING)))))
    return campaign


# -- the peer: fuzzer and monitor --------------------------------------------------------------

class Peer:
    """Publishes the campaign (as bytes), takes /diagnostics and the driver's newest sample
    stamp; the graph's 1 kHz outputs are recorded by a :class:`Monitor` process of its own.

    One thread: :meth:`spin_until` (EventsExecutor.spin_once) between publications. The
    monitor hears the fuzz messages too (one topic, one DDS data space): every byte string
    published is kept (also as another process receives it, zero-padded to a multiple of 4
    bytes), and a received message is the graph's unless it is one of them.
    """

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('fuzz_peer', namespace=NS, context=self.ctx)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.sent: dict[str, set[bytes]] = defaultdict(set)
        self.received: dict[str, list[tuple[float, bytes]]] = defaultdict(list)  # the monitor's
        # (received, status name, values), each report read once on arrival: the conditions
        # the campaign waits on read them after every event it takes
        self.statuses: list[tuple[float, str, dict[str, str]]] = []
        # the stamp of the driver's newest leg_states, taken when a fuzz message needs it: as
        # an executor subscription its 1000 events a second queued up in front of the reports
        # (received 50-80 s late after a campaign the peer fell behind in)
        self.sample = (0, 0)
        self._samples = RawIntake(self.node, 'samples')
        self._samples.subscribe(JointState, contract.LEG_STATES,
                                QoSProfile(depth=1, reliability=BEST_EFFORT),
                                lambda data, _received_s: self._on_sample(data))
        self.node.create_subscription(DiagnosticArray, contract.DIAGNOSTICS,
                                      self._on_diagnostics, QoSProfile(depth=100))
        # reliable writers (the nodes' inputs are reliable and deep here, _deep_inputs), as
        # deep as those readers: a reliable keep-last writer drops what it must overwrite
        # before the reader acknowledged it
        deep_latched = QoSProfile(depth=INPUT_DEPTH, reliability=LATCHED_QOS.reliability,
                                  durability=LATCHED_QOS.durability)
        qos = {contract.ENGAGEMENT: deep_latched, contract.SIM_HAND_TARGET: STREAM_QOS,
               contract.SIM_HAND_GRIP: deep_latched}
        self.pubs = {topic: self.node.create_publisher(TYPES[topic], topic,
                                                       qos.get(topic, STREAM_QOS))
                     for topic in FUZZED}
        self.publish_errors: Counter[str] = Counter()
        self.engagement_heard: list[tuple[float, str]] = []

    def _on_sample(self, data: bytes) -> None:
        if len(data) >= 12 and data not in self.sent[contract.LEG_STATES]:
            self.sample = struct.unpack_from('<iI', data, 4)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.time()
        self.statuses.extend((now, st_.name, {kv.key: kv.value for kv in st_.values})
                             for st_ in msg.status)

    def newest_sample(self) -> tuple[int, int]:
        """(sec, nanosec) of the driver's newest leg_states."""
        if self._samples is not None:
            self._samples.drain()
        return self.sample

    def stop_sampling(self) -> None:
        """The fuzzing is over: no more leg_states here."""
        if self._samples is not None:
            self._samples.destroy()
            self._samples = None

    def publish(self, topic: str, data: bytes) -> bool:
        self.sent[topic].update((data, data + bytes(-len(data) % 4)))
        try:
            self.pubs[topic].publish(data)
        except Exception as exc:  # noqa: BLE001 - rmw refuses e.g. oversize bounded types
            self.publish_errors[f'{topic}: {type(exc).__name__}'] += 1
            return False
        return True

    def graph_messages(self, topic: str, since: float = -math.inf, until: float = math.inf
                       ) -> list[tuple[float, bytes]]:
        """The graph's messages of ``topic`` received in [since, until) (wall clock)."""
        sent = self.sent.get(topic, set())
        return [(t, d) for t, d in self.received[topic]
                if since <= t < until and d not in sent]

    def status(self, prefix: str, since: float = -math.inf) -> list[tuple[float, dict]]:
        """Every (received, values) of the diagnostic status named ``prefix...``."""
        return [(t, values) for t, name, values in self.statuses
                if t >= since and name.startswith(prefix)]

    def join_engagement(self) -> None:
        """Subscribe to the engagement topic now, as a late joiner (``engagement_heard``)."""
        heard = self.engagement_heard
        self.node.create_subscription(StringMsg, contract.ENGAGEMENT,
                                      lambda m: heard.append((time.time(), m.data)),
                                      LATCHED_QOS)

    def spin_until(self, condition, timeout: float, check_period_s: float = 0.02) -> bool:
        """Take events until ``condition()`` holds (asked at most every ``check_period_s``:
        the conditions read every report so far, and asked after each of 1000 events a second
        they held this thread up until the reports came seconds late) or ``timeout``."""
        deadline = time.monotonic() + timeout
        check_at = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= check_at:
                if condition():
                    return True
                check_at = now + check_period_s
            if now >= deadline:
                return condition()
            self.executor.spin_once(timeout_sec=min(0.005, deadline - now))

    def spin_to(self, deadline: float) -> None:
        """Take the messages until ``deadline`` (monotonic)."""
        while (left := deadline - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=left)

    def close(self) -> None:
        self.stop_sampling()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


class Monitor:
    """This file run as a process of its own at the lowest CPU priority (nice 19), recording
    (arrival, bytes) of every message of the graph's output streams until SIGINT, then
    pickled to ``out``: its Python callbacks (seven 1 kHz streams) do not take the CPU the
    graph's processes need, and it is best effort (a reliable reader that lags would hold up
    the graph's writers with its acknowledgements): it may miss samples, it never slows the
    graph."""

    def __init__(self, domain: int, out: Path, log: Path) -> None:
        self.out = out
        self._log = open(log, 'w')  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, __file__, 'monitor', str(domain), str(out)],
            stdout=self._log, stderr=subprocess.STDOUT)

    def stop(self) -> dict[str, list[tuple[float, bytes]]]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=60)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
            self._log.close()
        if not self.out.exists():
            return {}
        with open(self.out, 'rb') as f:
            return pickle.load(f)

    @staticmethod
    def main(domain: int, out: str) -> None:
        os.nice(19)
        stop = []
        signal.signal(signal.SIGINT, lambda *_: stop.append(True))
        ctx = rclpy.context.Context()
        rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node('fuzz_monitor', namespace=NS, context=ctx)
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        received: dict[str, list[tuple[float, bytes]]] = {topic: [] for topic in OUTPUTS}
        qos = QoSProfile(depth=STREAM_QOS.depth, reliability=BEST_EFFORT)
        for topic in OUTPUTS:
            record = received[topic].append
            node.create_subscription(TYPES[topic], topic,
                                     lambda data, record=record: record((time.time(), data)),
                                     qos, raw=True)
        while not stop:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        with open(out, 'wb') as f:
            pickle.dump(received, f)


DRIVER, CONTROL, ENV = f'{NS}/driver_node: device', 'control_node: control loop', \
    'virtual_env: renderer'


def _reasons(values: dict[str, str], node: str) -> dict[str, int]:
    """Rejections by 'topic.reason' from one node's diagnostics values."""
    out = {}
    if node == DRIVER:
        out = {f'{contract.CURRENT_COMMAND}.{k.split(".", 1)[1]}': int(v)
               for k, v in values.items() if k.startswith('commands_rejected.')}
    text = values.get('hand_targets_rejected_by_reason' if node == DRIVER
                      else 'rejected_by_reason', '')
    for item in filter(None, text.split(',')):
        key, value = item.rsplit('=', 1)
        out[key] = int(value)
    return out


@dataclass
class Result:
    campaign: list[Fuzz]
    home_tcp: np.ndarray
    peer: Peer
    sent: Counter = field(default_factory=Counter)  # topic -> messages published
    expected: dict = field(default_factory=dict)  # topic -> Counter(frozenset(reasons))
    kinds: Counter = field(default_factory=Counter)
    fuzz_start: float = 0.0
    fuzz_end: float = 0.0
    before: dict = field(default_factory=dict)  # node -> diagnostics values
    after: dict = field(default_factory=dict)
    final: dict = field(default_factory=dict)  # node -> diagnostics values at the end
    running: dict = field(default_factory=dict)
    codes: dict = field(default_factory=dict)
    logs: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    decoded: dict = field(default_factory=dict)  # topic -> [(received, message)], on demand


def _latest(peer: Peer, node: str, since: float) -> dict | None:
    found = peer.status(node, since)
    return found[-1][1] if found else None


def _settled(peer: Peer, node: str, since: float, with_time: bool = False):
    """The node's first diagnostics since ``since`` whose rejection counts the next one
    repeats (except for the reasons of the graph's own streams) while the node did work in
    between: a node that fell behind under load is still working off its queue until then,
    and one that was not scheduled at all publishes its held-up reports back to back, the
    same. With the time it came."""
    statuses = peer.status(node, since)
    found = [_content_reasons(values, node) for _t, values in statuses]
    for k in range(len(found) - 1):
        if found[k] == found[k + 1] and _worked(node, statuses[k][1], statuses[k + 1][1]):
            return statuses[k] if with_time else statuses[k][1]
    return None


def _worked(node: str, first: dict[str, str], then: dict[str, str]) -> bool:
    """The node took its 1 kHz input between two of its diagnostics (100 samples or more)."""
    if node == DRIVER:
        return int(then['commands_accepted']) - int(first['commands_accepted']) >= 100
    if node == ENV:
        return int(then['cycles']) - int(first['cycles']) >= 100
    return float(then['loop_rate_hz']) >= 100  # control: its rate over the report's window


TIMING_REASONS = ('out_of_order', 'stale', 'future', 'bad_period')
"""Reasons the graph's own streams give too (a time base that moved, a late answer)."""


def _content_reasons(values: dict[str, str], node: str) -> dict[str, int]:
    return {k: v for k, v in _reasons(values, node).items()
            if not k.endswith(TIMING_REASONS)}


INPUT_DEPTH = 1000
"""The nodes' 1 kHz inputs are reliable and keep this many samples here (the default: best
effort, the newest 10)."""


def _deep_inputs(*topics: str, reliable: bool = True) -> list[str]:
    """ROS arguments: the stream subscriptions of ``topics`` reliable, INPUT_DEPTH deep (the
    documented ``qos_overrides``, haptic_common.qos).

    By default a node's 1 kHz input is best effort and keeps the newest 10 samples: a node
    held up for 10 ms (a loaded machine) loses the older ones in the middleware, unseen by the
    node and uncountable by a sender. Reliable and deep, every fuzz message reaches the node's
    checks, so that what it counts can be compared with what was sent; the checks are the
    same. ``reliable=False``: the depth only, for the reliable command inputs (engagement,
    sim/hand_target, sim/hand_grip: latched depth 1 or depth 10), which the fuzzer also sends
    faster than a loaded node takes them (a CI run counted 588 of 595 engagement messages and
    606 of 647 grips with their default depths).
    """
    args = []
    for topic in topics:
        prefix = f'qos_overrides.{NS}/{topic}.subscription'
        args += ['-p', f'{prefix}.depth:={INPUT_DEPTH}']
        if reliable:
            args += ['-p', f'{prefix}.reliability:=reliable']
    return args


@pytest.fixture(scope='module')
def campaign(start_module_node, module_ros_domain_id, device, tmp_path_factory):
    """Start the graph, wait until engaged, fuzz, let it recover, stop it: the record."""
    t0 = time.monotonic()
    home_tcp = np.asarray(device.home_tcp_position, dtype=float)
    peer = Peer(module_ros_domain_id)
    logs = tmp_path_factory.mktemp('fuzz')
    monitor = Monitor(module_ros_domain_id, logs / 'monitor.pickle', logs / 'monitor.log')
    procs = {
        'control': start_module_node('haptic_control', 'control_node',
                                     *_deep_inputs(contract.LEG_STATES, contract.SERVO_CF),
                                     *_deep_inputs(contract.ENGAGEMENT, reliable=False)),
        'virtual_env': start_module_node('virtual_env', 'virtual_env_node', '-p', 'scene:=wall',
                                         *_deep_inputs(contract.MEASURED_CP,
                                                       contract.MEASURED_CV)),
    }
    result = Result([], home_tcp, peer)
    try:
        # the campaign is drawn while they start
        result.campaign = generate_campaign(device.home_legs, home_tcp)
        result.timings['generate_s'] = time.monotonic() - t0
        count = peer.node.count_subscribers
        # control and virtual_env, this peer and the monitor
        assert peer.spin_until(lambda: count(f'{NS}/{contract.LEG_STATES}') >= 3
                               and count(f'{NS}/{contract.MEASURED_CP}') >= 2, 90.0), \
            {k: p.log for k, p in procs.items()}
        procs['driver'] = start_module_node('haptic_driver', 'driver_node',
                                            *_deep_inputs(contract.CURRENT_COMMAND),
                                            *_deep_inputs(contract.SIM_HAND_TARGET,
                                                          contract.SIM_HAND_GRIP,
                                                          reliable=False))
        # engaged (once: a loaded machine trips the watchdog now and then) and every stream
        # flowing, every node's diagnostics seen
        def ready():
            env = _latest(peer, ENV, -math.inf)
            return (any(v.get('engagement') == ENGAGED for _t, v in peer.status(DRIVER))
                    and _latest(peer, CONTROL, -math.inf) is not None
                    and env is not None and int(env['cycles']) > 500)
        assert peer.spin_until(ready, 90.0), (
            [v.get('engagement') for _t, v in peer.status(DRIVER)],
            _latest(peer, CONTROL, -math.inf), _latest(peer, ENV, -math.inf),
            {k: p.log[-3000:] for k, p in procs.items()})
        result.timings['start_s'] = time.monotonic() - t0
        for node in (DRIVER, CONTROL, ENV):
            result.before[node] = _latest(peer, node, -math.inf)

        # -- the fuzzing, interleaved with the graph's streams
        result.fuzz_start = time.time()
        period = 1.0 / FUZZ_RATE_HZ
        next_t = time.monotonic()
        late = 0.0
        for fuzz in result.campaign:
            next_t += period
            peer.spin_to(next_t)
            behind = time.monotonic() - next_t
            if behind > period:  # this process was held up: go on at the rate, no burst
                late = max(late, behind)
                next_t = time.monotonic()
            data = fuzz.build(time.time(), peer.newest_sample())
            if peer.publish(fuzz.topic, data):
                result.sent[fuzz.topic] += 1
                result.kinds[(fuzz.topic, fuzz.kind)] += 1
                if fuzz.expect:
                    result.expected.setdefault(fuzz.topic, Counter())[fuzz.expect] += 1
        result.fuzz_end = time.time()
        peer.stop_sampling()
        result.timings['fuzz_s'] = result.fuzz_end - result.fuzz_start
        result.timings['fuzz_most_late_s'] = late

        # -- recovery: the foreign publishers go, the hand is sent home with a firm grip
        for topic in (contract.ENGAGEMENT, contract.LEG_STATES, contract.CURRENT_COMMAND):
            peer.node.destroy_publisher(peer.pubs.pop(topic))
        home = PoseStamped()
        home.header.frame_id = contract.BASE_FRAME
        home.pose.position.x, home.pose.position.y, home.pose.position.z = home_tcp.tolist()
        home.pose.orientation.w = 1.0
        peer.pubs[contract.SIM_HAND_TARGET].publish(home)
        peer.pubs[contract.SIM_HAND_GRIP].publish(Float64(data=1.0))
        end = result.fuzz_end
        # a late joiner of the (latched) engagement topic: only the driver publishes on it now
        peer.join_engagement()
        result.timings['engagement_joined_s'] = time.time() - end
        # fresh diagnostics of every node (published after every fuzz message was taken), and
        # at the end of the recovery (a node that reports no more: None, the tests say so)
        nodes = (DRIVER, CONTROL, ENV)
        peer.spin_until(lambda: all(_settled(peer, n, end + 1.2) for n in nodes), 60.0)
        settled = {n: _settled(peer, n, end + 1.2, with_time=True) for n in nodes}
        result.after = {n: found[1] if found else None for n, found in settled.items()}
        # the end of the recovery: at least RECOVERY_S after the fuzzing, 1.5 s after those
        since = max([end + RECOVERY_S] + [found[0] + 1.5 for found in settled.values()
                                          if found])
        peer.spin_to(time.monotonic() + since - time.time())
        peer.spin_until(lambda: all(_latest(peer, n, since) for n in nodes), 20.0)
        result.final = {n: _latest(peer, n, since) for n in nodes}
        # the late joiner hears the latched state once discovery has matched it with the
        # driver's writer: on a loaded machine that alone has taken more than RECOVERY_S
        peer.spin_until(lambda: ENGAGED in (v for _t, v in peer.engagement_heard), 30.0)
        result.running = {name: proc.running() for name, proc in procs.items()}
    finally:
        peer.received.update(monitor.stop())
        for name in ('driver', 'control', 'virtual_env'):
            if name in procs:
                result.codes[name] = procs[name].stop()
                result.logs[name] = procs[name].log
        peer.close()
    result.timings['total_s'] = time.monotonic() - t0
    _report(result)
    return result


def _report(result: Result) -> None:
    print('fuzz campaign:', dict(result.timings))
    print('messages sent per topic:', dict(result.sent))
    print('publish errors (rmw refused):', dict(result.peer.publish_errors))
    for node in (DRIVER, CONTROL, ENV):
        times = [round(t - result.fuzz_end, 2) for t, _ in result.peer.status(node)]
        print(f'{node}: diagnostics received at [s after the fuzzing]:', times[-8:])
        if result.after.get(node) is None or result.final.get(node) is None:
            continue
        before, after = _reasons(result.before[node], node), _reasons(result.after[node], node)
        delta = {k: v - before.get(k, 0) for k, v in after.items() if v - before.get(k, 0)}
        print(f'{node}: rejections during the fuzzing:', delta)
    keys = {DRIVER: ('rate_hz', 'cycles', 'commands_accepted', 'commands_rejected',
                     'watchdog_trips', 'engagement', 'values_clamped', 'tcp_wrench_limited',
                     'hand_targets_accepted', 'hand_targets_rejected', 'hand_targets_clamped'),
            CONTROL: ('loop_rate_hz', 'rejected_leg_states', 'rejected_servo_cf',
                      'driver_engagement', 'zero_current_cycles'),
            ENV: ('cycles', 'rejected_inputs', 'start_state', 'start_events')}
    for node, names in keys.items():
        snapshots = [result.before.get(node), result.after.get(node), result.final.get(node)]
        print(node, {k: tuple(v.get(k) if v else None for v in snapshots) for k in names})
    print('virtual_env per report (s after the fuzzing: poses rendered, mean/max render us):',
          [(round(t - result.fuzz_end, 1), v.get('cycles_in_window'), v.get('query_time_mean_us'),
            v.get('query_time_max_us')) for t, v in result.peer.status(ENV, result.fuzz_start)])
    print('received by the monitor:', {t: len(v) for t, v in result.peer.received.items()})
    print('engagement heard after the fuzzing [s, state]:',
          [(round(t - result.fuzz_end, 2), v) for t, v in result.peer.engagement_heard])


# -- the checks ---------------------------------------------------------------------------------

def _floats(msg) -> list[float]:
    if isinstance(msg, JointState):
        return [*msg.position, *msg.velocity, *msg.effort]
    if isinstance(msg, WrenchStamped):
        f, t = msg.wrench.force, msg.wrench.torque
        return [f.x, f.y, f.z, t.x, t.y, t.z]
    if isinstance(msg, TwistStamped):
        v, w = msg.twist.linear, msg.twist.angular
        return [v.x, v.y, v.z, w.x, w.y, w.z]
    p, q = msg.pose.position, msg.pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec


def _decoded(result: Result, topic: str, since: float = -math.inf, until: float = math.inf):
    """(received, message) of the graph's messages (rclpy's own deserialisation), received in
    [since, until)."""
    if topic not in result.decoded:
        cls = TYPES[topic]
        result.decoded[topic] = [(t, deserialize_message(d, cls))
                                 for t, d in result.peer.graph_messages(topic)]
    return [(t, m) for t, m in result.decoded[topic] if since <= t < until]


def test_no_process_crashed(campaign):
    assert campaign.running == {'driver': True, 'control': True, 'virtual_env': True}, \
        {k: v[-3000:] for k, v in campaign.logs.items()}
    # SIGINT after the campaign: a clean exit, and no traceback anywhere in the run
    assert campaign.codes == {'driver': 0, 'control': 0, 'virtual_env': 0}, \
        {k: v[-3000:] for k, v in campaign.logs.items()}
    for name, log in campaign.logs.items():
        assert 'Traceback' not in log, (name, log[-5000:])


def test_every_node_reported_after_the_fuzzing(campaign):
    """Each node's /diagnostics came again after the fuzzing and at the end of the recovery
    (the other checks read them)."""
    missing = [(node, when) for when, found in (('after', campaign.after),
                                                ('final', campaign.final))
               for node in (DRIVER, CONTROL, ENV) if found.get(node) is None]
    assert not missing, (missing, {k: v[-3000:] for k, v in campaign.logs.items()})


def _diagnostics(campaign, when: str, node: str) -> dict:
    values = getattr(campaign, when).get(node)
    if values is None:
        pytest.fail(f'no diagnostics of {node!r} {when} the fuzzing (see '
                    'test_every_node_reported_after_the_fuzzing)')
    return values


def test_every_topic_got_thousands_of_fuzz_messages(campaign):
    assert set(campaign.sent) == set(FUZZED)
    assert sum(campaign.sent.values()) == len(campaign.campaign)
    assert all(n >= 0.9 * EXAMPLES * PER_EXAMPLE for n in campaign.sent.values()), campaign.sent
    # the cases are all in: every kind of defect on every topic it applies to
    kinds = {kind for (_topic, kind) in campaign.kinds}
    for kind in ('negative_sec', 'bad_nanosec', 'huge_sec', 'future', 'ancient', 'non_finite',
                 'out_of_range', 'layout_names', 'layout_order', 'layout_positions',
                 'layout_efforts', 'wrong_length', 'bad_names', 'quaternion_scaled',
                 'wrong_frame', 'chaos', 'raw_truncated', 'raw_bytes', 'raw_cdr_header'):
        assert kind in kinds, kind


def test_no_non_finite_value_on_any_output(campaign):
    """Every value of every message of the graph's output streams the monitor received, from
    the start to the stop, is finite."""
    checked, during = {}, {}
    window = (campaign.fuzz_start, campaign.fuzz_end + RECOVERY_S)
    for topic in OUTPUTS:
        messages = _decoded(campaign, topic)
        checked[topic] = len(messages)
        during[topic] = sum(window[0] <= t < window[1] for t, _m in messages)
        bad = [(t, m) for t, m in messages if not all(map(math.isfinite, _floats(m)))]
        assert not bad, (topic, len(bad), bad[:3])
    print('graph messages checked:', checked, 'of them during the fuzzing and recovery:', during)
    # the monitor really saw the streams (1 kHz each; best effort at nice 19, it may miss
    # many: 27-29 % of them on a loaded CI machine)
    duration = window[1] - window[0]
    assert all(n > 0.1 * 1000 * duration for n in during.values()), (during, duration)


def test_measured_currents_never_above_the_device_ceiling(campaign, device):
    """The driver's leg_states efforts are the measured currents: within the amplifier's
    max_current of the device file, plus what the simulated sensor adds (its offsets and
    6 sigma of its noise, driver.yaml)."""
    sim = yaml.safe_load(package_file('haptic_driver', 'config', 'driver.yaml').read_text())['sim']
    sensor = max(abs(v) for v in sim['current_offset_a']) + 6.0 * sim['current_noise_std_a']
    ceiling = device.amplifier.max_current
    samples = _decoded(campaign, contract.LEG_STATES)
    efforts = np.array([m.effort for _t, m in samples if len(m.effort) == 6])
    assert len(efforts) > 10000
    peak = float(np.abs(efforts).max())
    print(f'largest measured current {peak:.4f} A (ceiling {ceiling} A + sensor {sensor:.3f} A) '
          f'in {len(efforts)} samples')
    assert peak <= ceiling + sensor
    # the limits did work: set-points of 1e308 were clamped and the TCP force was limited
    before, after = campaign.before[DRIVER], _diagnostics(campaign, 'after', DRIVER)
    configured = re.search(r'max_current=([0-9.]+) A', campaign.logs['driver'])
    assert configured and float(configured.group(1)) <= ceiling
    for key in ('values_clamped', 'tcp_wrench_limited'):
        assert int(after[key]) > int(before[key]), (key, before[key], after[key])


def _unexplained(expected: Counter, reported: dict[str, int]) -> list:
    """Hall's condition: for every set E of reasons (those of the messages sent, and all of
    them), the rejections reported with a reason in E are at least the messages sent that
    had to be rejected with a reason in E."""
    problems = []
    sets = set(expected) | {frozenset().union(*expected)}
    for reasons in sets:
        need = sum(n for s, n in expected.items() if s <= reasons)
        have = sum(reported.get(r, 0) for r in reasons)
        if have < need:
            problems.append((sorted(reasons), f'sent {need}', f'counted {have}'))
    return problems


@pytest.mark.parametrize('topic', FUZZED)
def test_every_rejection_is_counted_with_its_reason(campaign, topic):
    node = (CONTROL if topic in CONTROL_TOPICS else ENV if topic in ENV_TOPICS else DRIVER)
    before = _reasons(campaign.before[node], node)
    after = _reasons(_diagnostics(campaign, 'after', node), node)
    prefix = f'{topic}.'
    delta = {k[len(prefix):]: v - before.get(k, 0) for k, v in after.items()
             if k.startswith(prefix)}
    expected = campaign.expected[topic]
    print(topic, 'must be rejected:', {tuple(sorted(k)): v for k, v in expected.items()},
          'counted:', {k: v for k, v in delta.items() if v})
    assert not _unexplained(expected, delta), (_unexplained(expected, delta), delta)
    # every reason of a single-defect message is named (a message raced by the graph's own
    # stream may be out of order first), and no other names appear
    for reasons in expected:
        defect = reasons - RACED if len(reasons - RACED) == 1 else reasons
        if len(defect) == 1:
            (reason,) = defect
            assert delta.get(reason, 0) > 0, (reason, delta)
    assert {k for k, v in delta.items() if v} <= ALL_REASONS[topic], delta


def test_nothing_latched_after_the_fuzzing(campaign):
    """Within RECOVERY_S of the last fuzz message the graph works as before: the driver is
    engaged again, and so it is on the engagement topic (as a late joiner hears it, and as
    control_node heard it: the last foreign message there was a 'fading'), control answers
    the driver's leg_states with finite commands that the driver takes, virtual_env answers
    control's poses, in free space at home with no force. (A loaded machine may trip the
    watchdog now and then: each state is required at least once in the window, the renderer's
    at its end.)"""
    end = campaign.fuzz_end
    bound = end + RECOVERY_S + 1.0  # the diagnostics come once a second
    peer = campaign.peer

    def seen(node, key, value, until=bound):
        return [v for t, v in peer.status(node, end + 0.5) if t <= until
                and v.get(key) == value]

    def reports(node):
        return [(round(t - end, 2), v.get('engagement', v.get('driver_engagement')),
                 v.get('integrator_held')) for t, v in peer.status(node, end)]

    assert seen(DRIVER, 'engagement', ENGAGED), reports(DRIVER)
    # control hears the driver's state one hop later (the engagement topic) and reports once a
    # second too: one report more (on a loaded CI machine its first 'engaged' came after bound)
    assert [v for v in seen(CONTROL, 'driver_engagement', ENGAGED, bound + 1.0)
            if v.get('integrator_held') == 'False'], reports(CONTROL)
    # what a late joiner hears (joined at the end of the fuzzing; when it first hears is
    # discovery's business: more than RECOVERY_S on a loaded machine): the driver engaged
    heard = [state for _t, state in peer.engagement_heard]
    assert ENGAGED in heard, (heard, campaign.timings)
    driver, control, env = (_diagnostics(campaign, 'final', n) for n in (DRIVER, CONTROL, ENV))
    assert env['start_state'] == 'tracking', env
    # the nodes' own counts over the recovery (>= 1.5 s): they answer again (how fast is the
    # machine's business: a loaded one halves virtual_env's rate)
    after, final = campaign.after[DRIVER], driver
    span = float(final['sample_time_s']) - float(after['sample_time_s'])
    accepted = int(final['commands_accepted']) - int(after['commands_accepted'])
    rendered = int(env['cycles']) - int(campaign.after[ENV]['cycles'])
    print(f'recovery: over {span:.2f} s the driver took {accepted} commands, virtual_env '
          f"rendered {rendered} poses, control ran at {control['loop_rate_hz']} Hz")
    assert accepted >= 100 and rendered >= 100, (accepted, rendered, span)
    assert float(control['loop_rate_hz']) >= 100, control['loop_rate_hz']
    # and what they answer, as far as the best-effort monitor (nice 19) saw it: the counts
    # above are the nodes' own; this is a sample of the streams, whose size is the machine's
    # business (a host 1.8x slower left the monitor 40 answered pairs of the 1.5 s window)
    window = (end + SETTLE_S, end + RECOVERY_S)
    legs = {_stamp_ns(m) for _t, m in _decoded(campaign, contract.LEG_STATES, *window)}
    commands = _decoded(campaign, contract.CURRENT_COMMAND, *window)
    answered = [m for _t, m in commands if _stamp_ns(m) in legs]
    assert len(answered) >= MONITOR_SAMPLE_MIN, (len(answered), len(legs))
    assert all(len(m.effort) == 6 and all(map(math.isfinite, m.effort)) for m in answered)
    poses = {_stamp_ns(m) for _t, m in _decoded(campaign, contract.MEASURED_CP, *window)}
    wrenches = _decoded(campaign, contract.SERVO_CF, *window)
    answers = [m for _t, m in wrenches if _stamp_ns(m) in poses]
    assert len(answers) >= MONITOR_SAMPLE_MIN, (len(answers), len(poses))
    force = max(math.hypot(*_floats(m)[:3]) for m in answers[-200:])
    assert force < 1.0, force  # free space at home: no proxy left behind in the wall


if __name__ == '__main__' and sys.argv[1:2] == ['monitor']:
    Monitor.main(int(sys.argv[2]), sys.argv[3])
