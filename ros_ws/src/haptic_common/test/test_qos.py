"""haptic_common.qos: the 1 kHz writers' history, by mode."""

from rclpy.qos import HistoryPolicy, ReliabilityPolicy

from haptic_common.qos import LOCKSTEP_STREAM_DEPTH, STREAM_DEPTH, STREAM_QOS, stream_qos


def test_real_time_writers_keep_one_second():
    assert stream_qos(False) is STREAM_QOS
    assert STREAM_QOS.depth == STREAM_DEPTH == 1000


def test_lockstep_writers_keep_more_than_a_demo_strategy_needs_repaired():
    qos = stream_qos(True)
    # keep-last, never keep-all (a full keep-all writer blocks, then fails its publish), and
    # deep enough that a sample the recorder missed is still there to re-send
    assert qos.history == HistoryPolicy.KEEP_LAST
    assert qos.reliability == ReliabilityPolicy.RELIABLE
    assert qos.depth == LOCKSTEP_STREAM_DEPTH >= 10 * STREAM_DEPTH
    assert stream_qos(True) is not stream_qos(True)  # rclpy may write into a profile
