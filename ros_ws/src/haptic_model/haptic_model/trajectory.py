"""Smooth point-to-point motions for the dynamic analysis (section 2.4 of the paper).

Each degree of freedom follows the quintic ``s(u) = 10u^3 - 15u^4 + 6u^5`` from its start to its
end value: zero velocity and acceleration at both ends, no jerk jump inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from haptic_model.errors import InvalidInputError

if TYPE_CHECKING:
    from haptic_model.device import DeviceModel


def home_offset_pose(device: DeviceModel, translation, rotation_vector) -> np.ndarray:
    """(4, 4) home pose of ``device`` moved by ``translation`` [m] and turned by
    ``rotation_vector`` [rad] about base-frame axes."""
    pose = device.home_pose.copy()
    pose[:3, 3] += np.asarray(translation, dtype=float)
    pose[:3, :3] = Rotation.from_rotvec(rotation_vector).as_matrix() @ device.home_pose[:3, :3]
    return pose


@dataclass(frozen=True)
class QuinticMotion:
    """Motion of the platform from ``start`` to ``end`` in ``duration`` seconds.

    ``start``/``end`` are (6,) offsets from ``origin`` (4x4): x, y, z [m] and rotation-vector
    components [rad] about base-frame axes. The rotation is applied as exp(phi(t)) with phi
    moving along the straight line between the two rotation vectors, and the angular velocity
    is its exact (body-to-base) derivative.
    """

    origin: np.ndarray
    start: np.ndarray
    end: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise InvalidInputError(f'duration must be > 0 s, got {self.duration}')

    def profile(self, t: float) -> tuple[float, float, float]:
        """s, ds/dt, d2s/dt2 of the quintic at time t (clamped to [0, duration])."""
        u = min(max(t / self.duration, 0.0), 1.0)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / self.duration
        dds = 60 * u * (1 - u) * (1 - 2 * u) / self.duration**2
        return s, ds, dds

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose (4x4), twist [v, w] and twist derivative at time t."""
        s, ds, dds = self.profile(t)
        delta = np.asarray(self.end) - np.asarray(self.start)
        offset = np.asarray(self.start) + s * delta
        pose = self.origin.copy()
        pose[:3, 3] += offset[:3]
        phi = offset[3:]
        rotation = Rotation.from_rotvec(phi)
        pose[:3, :3] = rotation.as_matrix() @ self.origin[:3, :3]
        # w = T(phi) phi_dot with T the left Jacobian of SO(3); phi_dot = ds * dphi.
        dphi = delta[3:]
        left = _left_jacobian(phi)
        omega = left @ (ds * dphi)
        # d/dt (T phi_dot): differentiate T numerically along the (straight) path of phi.
        h = 1e-6
        left_rate = (_left_jacobian(phi + h * ds * dphi) - _left_jacobian(phi - h * ds * dphi)) / (
            2 * h
        )
        omega_dot = left @ (dds * dphi) + left_rate @ (ds * dphi)
        twist = np.r_[ds * delta[:3], omega]
        twist_dot = np.r_[dds * delta[:3], omega_dot]
        return pose, twist, twist_dot


def _left_jacobian(phi: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3): w = J_l(phi) phi_dot for R = exp(phi) (base-frame w)."""
    angle = float(np.linalg.norm(phi))
    skew = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    if angle < 1e-8:
        return np.eye(3) + 0.5 * skew
    a = (1 - np.cos(angle)) / angle**2
    b = (angle - np.sin(angle)) / angle**3
    return np.eye(3) + a * skew + b * skew @ skew
