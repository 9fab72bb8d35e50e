"""The numba kernels of haptic_model that other packages' kernels call (a public interface).

Numba code lives in ``_kernels.py`` (private: its layout may change with the model); the
control node's fused 1 kHz cycle compiles these into its own kernel, so they are named here,
and nowhere else may another package reach into haptic_model's private modules.
"""

from haptic_model._kernels import (
    cartesian_force_simplified,
    forward_kinematics,
    jacobian_from_links,
    legs_and_links,
    solve6,
)

__all__ = [
    'cartesian_force_simplified',
    'forward_kinematics',
    'jacobian_from_links',
    'legs_and_links',
    'solve6',
]
