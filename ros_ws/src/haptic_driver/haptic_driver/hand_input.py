"""The simulated hand's live input: ``sim/hand_target`` and ``sim/hand_grip`` (sim backend).

``sim/hand_target`` (geometry_msgs/PoseStamped, frame ``base``): the TCP pose the user's hand
intends, e.g. from a browser (frontend_bridge). ``sim/hand_grip`` (std_msgs/Float64): the grip,
0 released .. 1 the firm grasp of the paper's identification. Both go to a
:class:`haptic_model.user.FollowedTarget`, the hand's intended motion, which moves towards the
newest target within its speed, acceleration and workspace limits; the device then follows
the hand through the real graph. A bad message (not finite, zero quaternion, other frame, grip
outside [0, 1]) is refused with a throttled warning and counted; a target outside the
workspace is moved onto its boundary and counted (``/diagnostics``: ``hand_targets_*``).
The callbacks run on the driver's executor thread; ``set_target`` is safe against the device
loop's concurrent ``intended_state`` (one tuple replaced).
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64

from haptic_common import contract
from haptic_common.qos import INPUT_QOS
from haptic_model.user import FollowedTarget, HandTargetError

TARGET_TOPIC = contract.SIM_HAND_TARGET
GRIP_TOPIC = contract.SIM_HAND_GRIP


class HandTargetInput:
    """Subscriptions of ``node`` that feed ``follower``; :meth:`destroy` removes them."""

    def __init__(self, node: Any, follower: FollowedTarget, frame_id: str) -> None:
        self._node = node
        self.follower = follower
        self._frame_id = frame_id
        self.wrong_frame = 0
        self._subs = [
            node.create_subscription(PoseStamped, TARGET_TOPIC, self._on_target, INPUT_QOS),
            node.create_subscription(Float64, GRIP_TOPIC, self._on_grip, INPUT_QOS),
        ]

    def _on_target(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        if frame and frame != self._frame_id:
            self.wrong_frame += 1
            self.follower.rejected += 1
            self._warn(f"{TARGET_TOPIC} in frame '{frame}' refused (expected "
                       f"'{self._frame_id}')")
            return
        p, q = msg.pose.position, msg.pose.orientation
        try:
            self.follower.set_target((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        except HandTargetError as exc:
            self._warn(f'{TARGET_TOPIC} refused: {exc}')

    def _on_grip(self, msg: Float64) -> None:
        try:
            self.follower.set_grip(msg.data)
        except HandTargetError as exc:
            self._warn(f'{GRIP_TOPIC} refused: {exc}')

    def _warn(self, text: str) -> None:
        self._node.get_logger().warning(text, throttle_duration_sec=1.0)

    def statistics(self) -> dict[str, int]:
        f = self.follower
        return {'hand_targets_accepted': f.accepted, 'hand_targets_rejected': f.rejected,
                'hand_targets_clamped': f.clamped}

    def destroy(self) -> None:
        for sub in self._subs:
            self._node.destroy_subscription(sub)
        self._subs = []
