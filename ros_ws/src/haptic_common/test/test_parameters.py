"""ParameterBinding on a real rclpy node: descriptors, start checks, on-set/post-set split."""

import pytest
import rclpy
from rclpy.parameter import Parameter

from haptic_common.parameter_spec import InvalidParameterError, NodeParameters
from haptic_common.parameters import ParameterBinding

SPEC = NodeParameters.from_text("""
demo_node:
  gain:
    type: double
    default_value: 1.0
    description: 'A/A, a gain'
    validation:
      bounds<>: [0.0, 5.0]
  low:
    type: double
    default_value: 0.1
    description: 'lower end'
  high:
    type: double
    default_value: 0.2
    description: 'upper end'
  mode:
    type: string
    default_value: 'fast'
    description: 'how'
    validation:
      one_of<>: [[fast, slow]]
  fixed:
    type: int
    default_value: 2
    description: 'read at start'
    read_only: true
""", 'demo.yaml')


def ordered(values, changed):
    return None if values['low'] < values['high'] else 'need low < high'


def make(ctx, overrides=(), applied=None):
    node = rclpy.create_node('demo_node', context=ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides])
    binding = ParameterBinding(node, SPEC, validate=ordered,
                               apply=None if applied is None else applied.append)
    return node, binding


def test_descriptors(ros_context):
    node, _ = make(ros_context)
    gain = node.describe_parameter('gain')
    assert gain.description == 'A/A, a gain'
    assert (gain.floating_point_range[0].from_value, gain.floating_point_range[0].to_value) == (
        0.0, 5.0)
    assert node.describe_parameter('mode').additional_constraints == 'one of: fast, slow'
    assert node.describe_parameter('fixed').read_only
    node.destroy_node()


def test_bad_start_value_is_named(ros_context):
    with pytest.raises(InvalidParameterError, match="unknown mode 'warp'"):
        make(ros_context, [('mode', 'warp')])
    with pytest.raises(InvalidParameterError, match='need low < high'):
        make(ros_context, [('low', 0.5)])


def test_validated_on_set_applied_after(ros_context):
    applied = []
    node, binding = make(ros_context, applied=applied)
    refused = node.set_parameters([Parameter('mode', value='warp')])[0]
    assert not refused.successful and 'warp' in refused.reason
    crossed = node.set_parameters([Parameter('low', value=0.3)])[0]
    assert not crossed.successful and crossed.reason == 'need low < high'
    assert not node.set_parameters([Parameter('gain', value=9.0)])[0].successful  # range
    assert not node.set_parameters([Parameter('fixed', value=3)])[0].successful  # read-only
    assert applied == []  # nothing refused was applied
    assert binding['low'] == 0.1
    ok = node.set_parameters_atomically([Parameter('low', value=0.3),
                                         Parameter('high', value=0.4)])
    assert ok.successful
    assert applied == [{'low': 0.3, 'high': 0.4}]
    assert binding.values['high'] == 0.4
    node.destroy_node()
