"""The simulator's ground truth as the driver publishes it (ROS-free)."""

from __future__ import annotations

from typing import Any

import numpy as np

from haptic_common.rotations import quaternion_from_matrix

from .backend import DeviceBackend


class GroundTruth:
    """Adapter to the simulator's ground truth (TCP pose and the wrench the hand feels).

    Reads ``backend.last_truth`` (:class:`haptic_driver.sim_backend.SimTruth`: ``tcp_pose``
    4x4, ``felt_wrench`` (6,)) after each exchange; backends without it publish no truth.
    """

    def __init__(self, backend: DeviceBackend) -> None:
        self._backend = backend

    @property
    def available(self) -> bool:
        return hasattr(self._backend, 'last_truth')

    def pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position (3,) [m], quaternion (x, y, z, w)) of the TCP, base frame."""
        truth = getattr(self._backend, 'last_truth', None)
        if truth is None:
            return None
        return pose_parts(truth.tcp_pose)

    def message_values(self) -> tuple[list[float] | None, list[float] | None]:
        """The values of ``sim/true_pose`` (x, y, z, qx, qy, qz, qw) and of
        ``sim/interaction_wrench`` (fx, fy, fz, tx, ty, tz) as floats, None where unknown:
        what the node publishes every cycle, read from the simulator's own (7,) pose vector
        when it has one (no conversion per cycle)."""
        truth = getattr(self._backend, 'last_truth', None)
        if truth is None:
            return None, None
        xyzq = getattr(truth, 'tcp_position_quaternion', None)
        if xyzq is not None:
            pose = xyzq.tolist()
        else:
            position, quat = pose_parts(truth.tcp_pose)
            pose = [*position.tolist(), *quat.tolist()]
        return pose, self.wrench().tolist()

    def wrench(self) -> np.ndarray | None:
        """(6,) [fx, fy, fz, tx, ty, tz] the hand feels, at the TCP, base frame."""
        truth = getattr(self._backend, 'last_truth', None)
        if truth is None:
            return None
        return np.asarray(truth.felt_wrench, dtype=np.float64).reshape(6)


def pose_parts(value: Any) -> tuple[np.ndarray, np.ndarray]:
    """A (4, 4) transform, a (7,) [x y z qx qy qz qw] or a (position, quaternion) pair."""
    if isinstance(value, tuple) and len(value) == 2:
        position, quat = value
        return np.asarray(position, dtype=np.float64), np.asarray(quat, dtype=np.float64)
    array = np.asarray(value, dtype=np.float64)
    if array.shape == (7,):
        return array[:3], array[3:]
    if array.shape == (4, 4):
        return array[:3, 3].copy(), quaternion_from_matrix(array)
    raise ValueError(f'cannot read a pose from shape {array.shape}')
