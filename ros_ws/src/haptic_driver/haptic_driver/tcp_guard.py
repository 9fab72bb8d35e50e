"""The driver's last line of defence at the TCP (ROS-free), independent of the controller.

Before the set-points go to the device, :class:`TcpGuard` computes from the newest leg sample
(warm-started forward kinematics of the device file's geometry) the wrench the set-points
would make at the TCP (through the device's nominal force constant and amplifier gain) and
the TCP speed. The set-points are scaled down (the whole vector, so the wrench keeps its
direction) so that the force stays within ``max_tcp_force`` and the torque within
``max_tcp_torque``; above ``max_tcp_speed`` they are scaled down further, linearly to zero at
1.5 times that speed (a runaway is not driven on). Every limited cycle is counted. If the pose
cannot be computed the set-points pass unchanged (the controller, the current limits and the
watchdog still hold) and the cycle is counted as ``tcp_guard_no_pose``.
"""

from __future__ import annotations

import math

import numpy as np

from haptic_model import DeviceModel

from ._guard_kernels import G_NOT_FINITE, G_OK, tcp_wrench_and_speed

FK_TOLERANCE_M = 1e-9
FK_MAX_ITERATIONS = 20
SPEED_FADE = 0.5
"""Above max_tcp_speed the set-points fall linearly to zero over this fraction of it."""


_F64 = np.dtype(np.float64)


def _float_array(values: np.ndarray) -> np.ndarray:
    """``values`` as a contiguous float64 array, without a call when it already is one."""
    if type(values) is np.ndarray and values.dtype == _F64 and values.flags.c_contiguous:
        return values
    return np.ascontiguousarray(values, dtype=np.float64)


class TcpGuard:
    """Wrench and speed limits at the TCP (see the module docstring); not thread-safe."""

    def __init__(self, device: DeviceModel, max_force_n: float, max_torque_nm: float,
                 max_speed_m_s: float) -> None:
        for name, value in (('max_tcp_force', max_force_n), ('max_tcp_torque', max_torque_nm),
                            ('max_tcp_speed', max_speed_m_s)):
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be finite and > 0, got {value}')
        self.max_force_n = float(max_force_n)
        self.max_torque_nm = float(max_torque_nm)
        self.max_speed_m_s = float(max_speed_m_s)
        amp = device.amplifier
        static_gain = amp.gain / (amp.gain + device.motor.winding_resistance)
        self._force_per_amp = np.full(6, static_gain * device.motor.torque_constant
                                      / device.motor.pulley_radius)
        self._device = device
        self._pose = device.home_pose.copy()
        self._work = np.zeros((4, 6, 7))
        self._kernel_constants = (self._force_per_amp, device.tcp_offset, device.base_points,
                                  device.platform_points, device.link_length, FK_TOLERANCE_M,
                                  FK_MAX_ITERATIONS)
        self.wrench_limited = 0
        self.speed_limited = 0
        self.no_pose = 0
        self.last_force_n = 0.0
        self.last_speed_m_s = 0.0

    def limit(self, setpoints_a: np.ndarray, legs_m: np.ndarray,
              leg_rates_m_s: np.ndarray) -> np.ndarray:
        """The set-points to apply (a new array; the input is not changed)."""
        # (the kernel checks that the sample is finite: no numpy reductions here, 1 kHz twice)
        status, force, torque, speed = tcp_wrench_and_speed(
            _float_array(legs_m), _float_array(leg_rates_m_s), _float_array(setpoints_a),
            *self._kernel_constants, self._pose, self._work)
        out = np.array(setpoints_a, dtype=np.float64)
        if status == G_NOT_FINITE:
            self.no_pose += 1
            return out
        if status != G_OK or not math.isfinite(force + torque + speed):
            self.no_pose += 1
            self._pose[:] = self._device.home_pose  # restart the warm start from home
            return out
        self.last_force_n, self.last_speed_m_s = force, speed
        scale = 1.0
        if force > self.max_force_n:
            scale = self.max_force_n / force
        if torque > self.max_torque_nm:
            scale = min(scale, self.max_torque_nm / torque)
        if scale < 1.0:
            self.wrench_limited += 1
        if speed > self.max_speed_m_s:
            self.speed_limited += 1
            scale *= max(0.0, 1.0 - (speed - self.max_speed_m_s)
                         / (SPEED_FADE * self.max_speed_m_s))
        if scale < 1.0:
            out *= scale
        return out

    def statistics(self) -> dict[str, float | int]:
        return {'tcp_wrench_limited': self.wrench_limited,
                'tcp_speed_limited': self.speed_limited,
                'tcp_guard_no_pose': self.no_pose,
                'tcp_force_n': round(self.last_force_n, 3),
                'tcp_speed_m_s': round(self.last_speed_m_s, 4)}
