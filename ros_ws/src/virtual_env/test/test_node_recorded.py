"""A recorded input sequence through the node's handlers gives the servo_cf it gave before
the node's hot path was reworked for CPU (issue 17).

``data/recorded_tooth_render.npz``: two segments of measured_cp/measured_cv recorded by the
graph benchmark (benchmarks/bench_graph.py: the simulated hand presses the burr into the
tooth scene's molar and lifts it): ``seg_in`` (free, then into contact, sliding) and
``seg_out`` (in contact, then free), each with the servo_cf wrenches the node on main
(af40beb) rendered from them, each segment from a fresh node, every pose followed by its twist
as they arrive. The renderer is the same; this checks what the node does around it (parsing,
validation, rotation, velocity and dt, the wrench template).
"""

from pathlib import Path

from geometry_msgs.msg import PoseStamped, TwistStamped
import numpy as np
import pytest
from rclpy.parameter import Parameter

from haptic_common.cdr import RawTemplate, parse_wrench_stamped
from virtual_env.virtual_env_node import VirtualEnvNode

DATA = np.load(Path(__file__).parent / 'data' / 'recorded_tooth_render.npz')
POSE = RawTemplate(PoseStamped(), [f'pose.position.{a}' for a in 'xyz']
                   + [f'pose.orientation.{a}' for a in 'xyzw'])
TWIST = RawTemplate(TwistStamped(), [f'twist.linear.{a}' for a in 'xyz']
                    + [f'twist.angular.{a}' for a in 'xyz'])


@pytest.mark.parametrize('segment', ['seg_in', 'seg_out'])
def test_recorded_inputs_give_the_recorded_wrenches(ros_context, segment):
    stamps = DATA[f'{segment}.stamp_ns']
    poses, twists = DATA[f'{segment}.pose'], DATA[f'{segment}.twist']
    expected = DATA[f'{segment}.servo_cf']
    node = VirtualEnvNode(context=ros_context,
                          parameter_overrides=[Parameter('scene', value='tooth')])
    try:
        sent = []
        node.pub_wrench.publish = sent.append
        got = np.full_like(expected, np.nan)
        for k in range(len(stamps)):
            sec, nanosec = divmod(int(stamps[k]), 1_000_000_000)
            before = len(sent)
            node._on_pose(POSE.fill(sec, nanosec, poses[k].tolist()))
            if len(sent) > before:
                s, n, _frame, wrench = parse_wrench_stamped(sent[-1])
                assert (s, n) == (sec, nanosec)
                got[k] = wrench
            node._on_twist(TWIST.fill(sec, nanosec, twists[k].tolist()))
    finally:
        node.destroy_node()
    contact = np.linalg.norm(expected[:, :3], axis=1) > 0.01
    assert contact.any() and not contact.all()  # the segment has both
    np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-9)
