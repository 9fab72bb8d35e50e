"""bag_io: MCAP bags with rosbags, CDR round trips rclpy <-> rosbags (incl. empty arrays)."""

from geometry_msgs.msg import WrenchStamped
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from haptic_tools import bag_io

LEGS = [f'leg_{i}' for i in range(1, 7)]


@pytest.mark.parametrize('sizes', [(6, 6, 6), (0, 0, 6), (6, 0, 0), (0, 0, 0), (6, 6, 0)])
def test_rclpy_bytes_deserialize_with_rosbags_and_back(sizes):
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345
    m.name = LEGS
    m.position, m.velocity, m.effort = ([0.1 * (j + 1) + i for j in range(n)]
                                        for i, n in enumerate(sizes))
    raw = serialize_message(m)
    rb = bag_io.deserialize(raw, 'sensor_msgs/msg/JointState')   # tolerant to rclpy padding
    assert list(rb.position) == list(m.position)
    assert list(rb.velocity) == list(m.velocity)
    assert list(rb.effort) == list(m.effort)
    assert bag_io.header_stamp_ns(raw) == 12_000_000_345
    back = deserialize_message(bag_io.serialize(rb, 'sensor_msgs/JointState'), JointState)
    assert back.name == LEGS
    assert list(back.effort) == list(m.effort) and list(back.position) == list(m.position)


def test_write_read_mcap_with_custom_data(tmp_path):
    path = tmp_path / 'bag'
    with bag_io.BagWriter(path, custom_data={'strategy': 'computed_torque'}) as w:
        for k in range(50):
            t = 1_000_000_000 + k * 1_000_000
            w.write('/servo_cf', t, bag_io.wrench_stamped(t, (0, 0, k)))
            w.write('/leg_states', t, bag_io.joint_state(t, LEGS, effort=np.full(6, k)))
            raw = serialize_message(WrenchStamped())
            w.add_topic('/measured_cf', 'geometry_msgs/WrenchStamped')
            w.write_raw('/measured_cf', t, raw)
    meta = bag_io.read_metadata(path)
    assert meta['storage_identifier'] == 'mcap' and meta['message_count'] == 150
    assert bag_io.session_info(path)['strategy'] == 'computed_torque'
    s = bag_io.load_series(path)
    assert s['/servo_cf'].fields['force'][:, 2].tolist() == list(range(50))
    assert s['/servo_cf'].t[1] - s['/servo_cf'].t[0] == pytest.approx(1e-3)
    assert s['/leg_states'].fields['effort'].shape == (50, 6)
    assert s['/leg_states'].fields['position'].shape == (50, 0)
    raws = [r for _, _, _, r in bag_io.iter_raw(path, ['/servo_cf'])]
    assert deserialize_message(raws[7], WrenchStamped).wrench.force.z == 7.0


def test_sidecar_session_yaml_and_topic_matching(tmp_path):
    path = tmp_path / 'x'
    bag_io.BagWriter(path, storage='sqlite3').close()
    (path / bag_io.SESSION_FILE).write_text('strategy: open_loop\n')
    assert bag_io.session_info(path)['strategy'] == 'open_loop'
    assert bag_io.find_bags([tmp_path]) == [path]
    names = ['/haptic/servo_cf', '/haptic/sim/interaction_wrench', '/diagnostics']
    assert bag_io.match_topic(names, 'servo_cf') == '/haptic/servo_cf'
    assert bag_io.match_topic(names, 'sim/interaction_wrench') == names[1]
    assert bag_io.match_topic(names, '/diagnostics') == '/diagnostics'
    assert bag_io.match_topic(names, 'measured_cf') is None


def test_normalised_joint_state_is_read_by_rosbags_and_rclpy():
    """rclpy pads a JointState with empty arrays; the recorder stores canonical CDR instead."""
    msg = JointState()
    msg.name = [f'leg_{i + 1}' for i in range(6)]
    msg.effort = [0.5, -1.0, 1.5, 0.0, 2.0, -0.25]
    raw = serialize_message(msg)
    msgtype = 'sensor_msgs/msg/JointState'
    assert bag_io.needs_normalising(raw, msgtype)
    canonical = bag_io.normalise_cdr(raw, msgtype)
    assert not bag_io.needs_normalising(canonical, msgtype)
    back = deserialize_message(canonical, JointState)
    assert list(back.name) == list(msg.name)
    assert list(back.effort) == list(msg.effort)
    assert len(back.position) == 0 and len(back.velocity) == 0


_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=150, deadline=None)
@given(frame=st.text(max_size=9), names=st.lists(st.text(max_size=7), max_size=7),
       sizes=st.tuples(*[st.integers(0, 7)] * 3), values=st.lists(_finite, min_size=21,
                                                                  max_size=21),
       sec=st.integers(0, 2**31 - 1), nanosec=st.integers(0, 999_999_999))
def test_canonical_joint_state_equals_the_rosbags_round_trip(frame, names, sizes, values, sec,
                                                             nanosec):
    """The recorder's fast normaliser gives exactly rosbags' serialize(deserialize(raw)), for
    any JointState rclpy publishes (strings of any length, empty and full sequences)."""
    msg = JointState()
    msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec = frame, sec, nanosec
    msg.name = names
    msg.position, msg.velocity, msg.effort = (values[7 * i:7 * i + n]
                                              for i, n in enumerate(sizes))
    raw = serialize_message(msg)
    msgtype = 'sensor_msgs/msg/JointState'
    expected = bag_io.serialize(bag_io.deserialize(raw, msgtype), msgtype)
    assert bag_io.canonical_joint_state(raw) == expected
    assert bag_io.normalise_cdr(raw, msgtype) == expected


def test_canonical_joint_state_refuses_what_it_cannot_read():
    msg = JointState()
    msg.name = ['leg_1']
    msg.effort = [1.0]
    raw = serialize_message(msg)
    for bad in (raw[:20], b'\x01\x00' + raw[2:], raw + bytes(32)):
        with pytest.raises(ValueError):
            bag_io.canonical_joint_state(bad)
