"""The topic contract of the haptic graph (docs/interfaces.md), ROS-free.

Names of the legs, the base frame, every topic and its message type. All topic names are
relative except ``/clock`` and ``/diagnostics`` (``--ros-args -r __ns:=/haptic`` moves a node);
the QoS of each lives in :mod:`haptic_common.qos`.
"""

from __future__ import annotations

LEG_COUNT = 6
"""Legs (linear actuators) of the 6-PSU device."""
LEG_NAMES = tuple(f'leg_{i + 1}' for i in range(LEG_COUNT))
"""JointState names of the legs, in the order of every leg vector."""

BASE_FRAME = 'base'
"""frame_id of every pose, twist and wrench of the graph (the device's base, REP 103)."""

LEG_STATES = 'leg_states'
CURRENT_COMMAND = 'current_command'
SERVO_CF = 'servo_cf'
MEASURED_CP = 'measured_cp'
MEASURED_CV = 'measured_cv'
MEASURED_CF = 'measured_cf'
SIM_INTERACTION_WRENCH = 'sim/interaction_wrench'
SIM_TRUE_POSE = 'sim/true_pose'
SIM_HAND_TARGET = 'sim/hand_target'  # PoseStamped: the simulated hand's intended TCP pose
SIM_HAND_GRIP = 'sim/hand_grip'  # Float64: its grip, 0 released .. 1 firm
SCENE_MARKERS = 'scene_markers'
CONTACT_MARKERS = 'contact_markers'
REMOVAL_EVENTS = 'removal_events'  # drill scenes: removed voxels (PointCloud2)
TOOTH_MESH = 'tooth_mesh'  # drill scenes: re-meshed chunks of the carved tooth
ENGAGEMENT = 'engagement'
"""std_msgs/String, driver -> control: the engagement state (haptic_common.engagement)."""
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'

RECORDED_TOPICS: dict[str, str] = {
    LEG_STATES: 'sensor_msgs/msg/JointState',
    CURRENT_COMMAND: 'sensor_msgs/msg/JointState',
    SERVO_CF: 'geometry_msgs/msg/WrenchStamped',
    MEASURED_CP: 'geometry_msgs/msg/PoseStamped',
    MEASURED_CV: 'geometry_msgs/msg/TwistStamped',
    MEASURED_CF: 'geometry_msgs/msg/WrenchStamped',
    SIM_INTERACTION_WRENCH: 'geometry_msgs/msg/WrenchStamped',
    SIM_TRUE_POSE: 'geometry_msgs/msg/PoseStamped',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}
"""Topic -> message type of everything a session records (the markers are not recorded)."""
