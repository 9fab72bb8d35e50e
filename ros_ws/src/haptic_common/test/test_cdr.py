"""Raw CDR templates and parsers against rclpy's own (de)serialisation."""

import math

import numpy as np
import pytest

pytest.importorskip('rclpy')

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from haptic_common.cdr import (  # noqa: E402
    CdrError,
    RawTemplate,
    parse_joint_state,
    parse_pose_stamped,
    parse_twist_stamped,
    parse_wrench_stamped,
)

NAMES = [f'leg_{i + 1}' for i in range(6)]


def test_joint_state_template_round_trips():
    msg = JointState()
    msg.name = NAMES
    tpl = RawTemplate(msg, [('effort', 6)])
    data = tpl.fill(12, 345_000_000, [1.0, -2.5, 3.25, 0.0, -0.0, 7.0])
    out = deserialize_message(data, JointState)
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (12, 345_000_000)
    assert list(out.name) == NAMES
    assert list(out.effort) == [1.0, -2.5, 3.25, 0.0, -0.0, 7.0]
    assert len(out.position) == 0 and len(out.velocity) == 0


def test_pose_template_round_trips():
    msg = PoseStamped()
    msg.header.frame_id = 'base'
    tpl = RawTemplate(msg, [f'pose.position.{a}' for a in 'xyz']
                      + [f'pose.orientation.{a}' for a in 'xyzw'])
    out = deserialize_message(tpl.fill(1, 2, [0.1, 0.2, 0.3, 0.0, 0.0, 0.6, 0.8]), PoseStamped)
    assert out.header.frame_id == 'base'
    assert [out.pose.position.x, out.pose.position.y, out.pose.position.z] == [0.1, 0.2, 0.3]
    assert [out.pose.orientation.z, out.pose.orientation.w] == [0.6, 0.8]


@pytest.mark.parametrize('frame', ['', 'base', 'a_longer_frame_name'])
@pytest.mark.parametrize('names', [NAMES, [], ['x']])
def test_parse_joint_state(frame, names):
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 5, 7
    msg.header.frame_id = frame
    msg.name = names
    msg.position = [0.01 * i for i in range(6)]
    msg.velocity = [1.0] * 3
    msg.effort = [-0.5 * i for i in range(6)]
    data = serialize_message(msg)
    sec, nsec, got_names, p_off, n_pos, e_off, n_eff = parse_joint_state(data)
    assert (sec, nsec) == (5, 7)
    assert got_names == [n.encode() for n in names]
    assert n_pos == 6 and n_eff == 6
    np.testing.assert_array_equal(np.frombuffer(data, '<f8', 6, p_off), msg.position)
    np.testing.assert_array_equal(np.frombuffer(data, '<f8', 6, e_off), msg.effort)


def test_parse_wrench_stamped():
    msg = WrenchStamped()
    msg.header.frame_id = 'base'
    msg.wrench.force.z = 3.0
    msg.wrench.torque.x = math.nan
    sec, nsec, frame, values = parse_wrench_stamped(serialize_message(msg))
    assert frame == b'base' and values[2] == 3.0 and math.isnan(values[3])


@pytest.mark.parametrize('frame', ['', 'b', 'base', 'base_link_12345'])
def test_parse_pose_and_twist_stamped_against_rclpy(frame):
    # every frame_id length: the doubles' 8-byte alignment after the string varies with it
    pose = PoseStamped()
    pose.header.frame_id = frame
    pose.header.stamp.sec, pose.header.stamp.nanosec = 17, 999_999_999
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = 0.1, -0.2, 0.3
    o = pose.pose.orientation
    o.x, o.y, o.z, o.w = 0.5, -0.5, 0.25, math.inf
    assert parse_pose_stamped(serialize_message(pose)) == (
        17, 999_999_999, frame.encode(), (0.1, -0.2, 0.3, 0.5, -0.5, 0.25, math.inf))
    twist = TwistStamped()
    twist.header.frame_id = frame
    twist.header.stamp.sec = -3
    twist.twist.linear.y, twist.twist.angular.z = 2.5, -7.0
    assert parse_twist_stamped(serialize_message(twist)) == (
        -3, 0, frame.encode(), (0.0, 2.5, 0.0, 0.0, 0.0, -7.0))
    with pytest.raises(CdrError):
        parse_pose_stamped(serialize_message(twist))  # six doubles, not seven


def test_truncated_messages_raise():
    msg = JointState()
    msg.position = [0.0] * 6
    data = serialize_message(msg)
    with pytest.raises(CdrError):
        parse_joint_state(data[:-9])
    with pytest.raises(CdrError):
        parse_joint_state(b'\x00\x00\x00')
    with pytest.raises(CdrError):
        parse_wrench_stamped(serialize_message(WrenchStamped())[:20])
    with pytest.raises(CdrError):
        parse_pose_stamped(serialize_message(PoseStamped())[:-8])


@pytest.mark.parametrize('frame', ['', 'base', 'abc'])
@pytest.mark.parametrize(('names', 'n_pos', 'n_eff', 'expected'), [
    (NAMES, 6, 6, 0),
    ([], 6, 6, 0),
    (NAMES[:5], 6, 6, 2),
    (['leg_1', 'leg_2', 'leg_3', 'leg_4', 'leg_5', 'leg_7'], 6, 6, 2),
    (['leg_1', 'leg_2', 'leg_3', 'leg_4', 'leg_5', 'leg_66'], 6, 6, 2),
    (NAMES, 5, 6, 2),
    (NAMES, 6, 0, 2),
])
def test_compiled_joint_state_reader(frame, names, n_pos, n_eff, expected):
    from haptic_common.cdr import JointStateReader

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1234, 999_999_999
    msg.header.frame_id = frame
    msg.name = names
    msg.position = [0.01 * i + 0.001 for i in range(n_pos)]
    msg.velocity = [9.0] * 6
    msg.effort = [-0.5 * i - 0.25 for i in range(n_eff)]
    reader = JointStateReader(NAMES)
    data = serialize_message(msg)
    assert reader.read(data) == expected
    assert reader.stamp.tolist() == [1234, 999_999_999]
    if expected == 0:
        np.testing.assert_array_equal(reader.positions, msg.position)
        np.testing.assert_array_equal(reader.efforts, msg.effort)
    assert reader.read(data[:10]) == 1
    assert reader.read(data[:-8]) in (1, 2)


def test_joint_state_template_with_three_sequences_round_trips():
    """leg_states: position, velocity and effort are three separate runs in the stream."""
    msg = JointState()
    msg.name = NAMES
    tpl = RawTemplate(msg, [('position', 6), ('velocity', 6), ('effort', 6)])
    values = [0.001 * k - 0.007 for k in range(18)]
    data = tpl.fill(7, 1_000, values)
    out = deserialize_message(data, JointState)
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (7, 1_000)
    assert list(out.name) == NAMES
    assert list(out.position) == values[:6]
    assert list(out.velocity) == values[6:12]
    assert list(out.effort) == values[12:]
    # the same bytes as rclpy's own serialisation of that message
    assert data == serialize_message(out)


@pytest.mark.parametrize(('n_pos', 'expected'), [(0, 0), (6, 0), (3, 0)])
def test_command_reader_needs_no_positions(n_pos, expected):
    from haptic_common.cdr import JointStateReader

    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 5, 6
    msg.name = NAMES
    msg.position = [1.0] * n_pos
    msg.effort = [0.25 * i for i in range(6)]
    reader = JointStateReader(NAMES, need_positions=False)
    assert reader.read(serialize_message(msg)) == expected
    np.testing.assert_array_equal(reader.efforts, msg.effort)
    assert JointStateReader(NAMES).read(serialize_message(msg)) == (0 if n_pos == 6 else 2)
