"""The simulated hand's live input: ``sim/hand_target`` and ``sim/hand_grip`` (sim backend).

``sim/hand_target`` (geometry_msgs/PoseStamped, frame ``base``): the TCP pose the user's hand
intends, e.g. from a browser (frontend_bridge). ``sim/hand_grip`` (std_msgs/Float64): the grip,
0 released .. 1 the firm grasp of the paper's identification. Both go to a
:class:`haptic_model.user.FollowedTarget`, the hand's intended motion, which moves towards the
newest target within its speed, acceleration and workspace limits; the device then follows
the hand through the real graph. A bad message is refused with a warning (one a second for
each topic and reason) and counted by topic and reason (``/diagnostics``:
``hand_targets_rejected`` and ``hand_targets_rejected_by_reason``, e.g.
``sim/hand_target.wrong_frame=1``): ``malformed``
(bytes that are no such message: both are taken raw and read here, so that they are counted
rather than dropped by the middleware), ``wrong_frame``, ``non_finite`` (position, grip),
``bad_quaternion`` (not a finite non-zero quaternion; any other is normalised),
``out_of_range`` (a grip outside [0, 1]); a target outside the workspace is moved onto its
boundary and counted (``hand_targets_clamped``). The callbacks run on the driver's executor
thread; ``set_target`` is safe against the device loop's concurrent ``intended_state`` (one
tuple replaced).
"""

from __future__ import annotations

import copy
from typing import Any

from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64

from haptic_common import contract
from haptic_common.log_throttle import ThrottledLog
from haptic_common.qos import DEPTH_OVERRIDES, INPUT_QOS
from haptic_common.validation import Rejections
from haptic_model.user import FollowedTarget, HandTargetError

TARGET_TOPIC = contract.SIM_HAND_TARGET
GRIP_TOPIC = contract.SIM_HAND_GRIP
WARNING_PERIOD_S = 1.0
"""At most one warning a second for each topic and reason (all are counted)."""


class HandTargetInput:
    """Subscriptions of ``node`` that feed ``follower``; :meth:`destroy` removes them."""

    def __init__(self, node: Any, follower: FollowedTarget, frame_id: str) -> None:
        self._node = node
        self.follower = follower
        self._frame_id = frame_id
        self.rejections = Rejections()
        # decided before rclpy's logger is called: its own throttle costs ~0.8 ms a call, and
        # these callbacks run on the SCHED_FIFO executor thread (haptic_common.log_throttle)
        self._warn = ThrottledLog(node.get_logger().warning, WARNING_PERIOD_S)
        self._subs = [
            # a copy each: rclpy writes a depth override into the profile it is given
            node.create_subscription(PoseStamped, TARGET_TOPIC, self._on_target,
                                     copy.copy(INPUT_QOS), raw=True,
                                     qos_overriding_options=DEPTH_OVERRIDES),
            node.create_subscription(Float64, GRIP_TOPIC, self._on_grip, copy.copy(INPUT_QOS),
                                     raw=True, qos_overriding_options=DEPTH_OVERRIDES),
        ]

    def _read(self, data: bytes, cls: type, topic: str) -> Any:
        try:
            return deserialize_message(data, cls)
        except Exception:  # noqa: BLE001 - rclpy raises several types for bad bytes
            self._refuse(topic, 'malformed', f'{topic}: bytes that are no {cls.__name__} refused')
            return None

    def _refuse(self, topic: str, reason: str, text: str) -> None:
        self.rejections.reject(topic, reason)
        self._warn(f'{topic}.{reason}', text)

    def _on_target(self, data: bytes) -> None:
        msg = self._read(data, PoseStamped, TARGET_TOPIC)
        if msg is None:
            return
        frame = msg.header.frame_id
        if frame and frame != self._frame_id:
            self._refuse(TARGET_TOPIC, 'wrong_frame', f"{TARGET_TOPIC} in frame '{frame}' "
                         f"refused (expected '{self._frame_id}')")
            return
        p, q = msg.pose.position, msg.pose.orientation
        try:
            self.follower.set_target((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        except HandTargetError as exc:
            self._refuse(TARGET_TOPIC, exc.reason, f'{TARGET_TOPIC} refused: {exc}')

    def _on_grip(self, data: bytes) -> None:
        msg = self._read(data, Float64, GRIP_TOPIC)
        if msg is None:
            return
        try:
            self.follower.set_grip(msg.data)
        except HandTargetError as exc:
            self._refuse(GRIP_TOPIC, exc.reason, f'{GRIP_TOPIC} refused: {exc}')

    def statistics(self) -> dict[str, int | str]:
        f = self.follower
        return {'hand_targets_accepted': f.accepted,
                'hand_targets_rejected': self.rejections.total,
                'hand_targets_rejected_by_reason': self.rejections.summary(),
                'hand_targets_clamped': f.clamped}

    def destroy(self) -> None:
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs = []
