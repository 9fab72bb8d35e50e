"""ROS-free math core of the 6-PSU haptic device (no rclpy anywhere in this package).

Constant model, per-call functions: :class:`DeviceModel` holds the device description;
:mod:`haptic_model.kinematics` and :mod:`haptic_model.dynamics` compute with it.
"""

from haptic_common.contract import LEG_COUNT, LEG_NAMES
from haptic_model.device import DeviceModel
from haptic_model.dynamics import (
    DynamicsTerms,
    cartesian_force,
    cartesian_terms,
    inverse_dynamics,
    joint_terms,
    velocity_compensation,
)
from haptic_model.errors import (
    ConfigError,
    ForwardKinematicsError,
    HapticModelError,
    InvalidInputError,
    SingularConfigurationError,
    StrokeLimitError,
    UnreachablePoseError,
)
from haptic_model.kinematics import (
    ForwardKinematicsResult,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    singularity_measure,
    solve_forward_kinematics,
)
from haptic_model.paths import default_config_path

__all__ = [
    'LEG_COUNT',
    'LEG_NAMES',
    'ConfigError',
    'DeviceModel',
    'DynamicsTerms',
    'ForwardKinematicsError',
    'ForwardKinematicsResult',
    'HapticModelError',
    'InvalidInputError',
    'SingularConfigurationError',
    'StrokeLimitError',
    'UnreachablePoseError',
    'cartesian_force',
    'cartesian_terms',
    'default_config_path',
    'forward_kinematics',
    'inverse_dynamics',
    'inverse_kinematics',
    'jacobian',
    'joint_terms',
    'singularity_measure',
    'solve_forward_kinematics',
    'velocity_compensation',
]
