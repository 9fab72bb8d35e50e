"""Exceptions of the device model: narrow types, all ``ValueError`` so callers can be coarse."""


class HapticModelError(ValueError):
    """Base class of every error raised by :mod:`haptic_model`."""


class ConfigError(HapticModelError):
    """A device description (YAML) is missing a key, has an unknown key or a bad value."""


class InvalidInputError(HapticModelError):
    """An argument has the wrong shape, is not finite, or is not a proper rotation."""


class UnreachablePoseError(HapticModelError):
    """No leg configuration reaches the pose: a link cannot span the distance."""


class StrokeLimitError(UnreachablePoseError):
    """The pose is geometrically reachable but an actuator would leave its stroke."""


class ForwardKinematicsError(HapticModelError):
    """Newton-Raphson did not converge for the given leg positions."""


class SingularConfigurationError(HapticModelError):
    """The Jacobian is singular at the pose: forces and rates cannot be mapped."""
