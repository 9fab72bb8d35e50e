"""Device backend on the simulated device (:class:`haptic_driver.sim_device.SimulatedDevice`).

Lockstep: every :meth:`SimBackend.exchange` applies the set-points for one period of simulated
time and returns the sample at its end (stamped with simulation time), so the driver runs as
fast as the plant and the controller allow (the driver publishes ``/clock``). The ground truth of
the last period -- true TCP pose and the wrench the tool exerted on the hand -- is in
:attr:`SimBackend.last_truth`, for ``sim/true_pose`` and ``sim/interaction_wrench``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
import time

import numpy as np

from haptic_driver.backend import (
    N_LEGS,
    BackendConfigError,
    BackendStateError,
    DeviceBackend,
    InvalidSetpointError,
    LegSample,
)
from haptic_driver.sim_device import (
    SimConfig,
    SimConfigError,
    SimSample,
    SimulatedDevice,
    load_hand_and_motion,
)
from haptic_model.device import DeviceModel
from haptic_model.user import HandParameters, IntendedMotion, UserModelError

START_SETTLE_S = 0.05
"""A device held by the simulated hand settles this long, unpowered, before its first sample
(:meth:`SimulatedDevice.settle`: it comes to rest within ~20 ms)."""


@dataclass(frozen=True, eq=False)
class SimTruth:
    """Ground truth at the end of the last period (base frame, SI)."""

    stamp_s: float  # simulation time, same clock as LegSample.stamp_s
    tcp_pose: np.ndarray  # (4, 4) true TCP pose
    felt_wrench: np.ndarray  # (6,) wrench the tool exerts on the hand, at the TCP
    hand_wrench: np.ndarray  # (6,) wrench the hand applied to the tool (period mean)
    true_positions_m: np.ndarray  # (6,)
    true_currents_a: np.ndarray  # (6,)
    tcp_position_quaternion: np.ndarray  # (7,) tcp_pose as [x, y, z] m, [qx, qy, qz, qw]


class SimBackend(DeviceBackend):
    """The simulated device behind the :class:`DeviceBackend` interface."""

    advances_plant = True  # exchange() runs the period and returns the state at its end

    def __init__(
        self,
        device: DeviceModel,
        config: SimConfig | None = None,
        hand: HandParameters | None = None,
        motion: IntendedMotion | None = None,
        seed: int | None = None,
        period_s: float = 1e-3,
    ) -> None:
        if not period_s > 0.0:
            raise BackendConfigError(f'period_s must be > 0, got {period_s}')
        config = SimConfig() if config is None else config
        steps = round(period_s / config.timestep_s)
        if steps < 1 or abs(steps * config.timestep_s - period_s) > 1e-9 * period_s:
            raise BackendConfigError(f'period {period_s} s is not a multiple of the sim '
                                     f'timestep {config.timestep_s} s')
        self.period_s = period_s
        self._args = (device, config, hand, motion, seed)
        self.sim: SimulatedDevice | None = None
        self.last_truth: SimTruth | None = None
        self.last_sample: SimSample | None = None
        self._sequence = 0
        self._closed = False
        self._wall_s = 0.0
        self._worst_wall_s = 0.0
        self._invalid = 0
        self._disabled_periods = 0
        self._worst_closure = 0.0

    @classmethod
    def from_config_files(
        cls,
        device: DeviceModel,
        driver_yaml: str | Path,
        config_dir: str | Path | None = None,
        seed: int | None = None,
        period_s: float = 1e-3,
    ) -> SimBackend:
        """Build from config/driver.yaml's ``sim`` section; hand/motion files in config_dir."""
        driver_yaml = Path(driver_yaml)
        try:
            config = SimConfig.from_yaml(driver_yaml)
            hand, motion = load_hand_and_motion(
                device, config, driver_yaml.parent if config_dir is None else config_dir)
        except (SimConfigError, UserModelError) as err:
            raise BackendConfigError(str(err)) from err
        return cls(device, config, hand, motion, seed, period_s)

    @property
    def followed_target(self):
        """The hand's intended motion when it follows a live target (a
        :class:`haptic_model.user.FollowedTarget`, fed from sim/hand_target), else None."""
        from haptic_model.user import FollowedTarget

        motion = self._args[3]
        return motion if isinstance(motion, FollowedTarget) else None

    def start(self) -> None:
        if self._closed:
            raise BackendStateError('SimBackend was closed')
        if self.sim is None:
            self.sim = SimulatedDevice(*self._args)
            if self.sim.motion is not None:
                # held by the hand: the first sample is a device at rest in it (no drop)
                self.sim.settle(START_SETTLE_S, self.period_s)

    def exchange(self, current_setpoints_a: np.ndarray, enabled: bool) -> LegSample:
        return self.exchange_with_update(current_setpoints_a, enabled)

    def exchange_with_update(
        self,
        current_setpoints_a: np.ndarray,
        enabled: bool,
        update_setpoints_a: np.ndarray | None = None,
        update_after_s: float = 0.0,
    ) -> LegSample:
        """:meth:`exchange`, with a command that arrived ``update_after_s`` into the period:
        ``update_setpoints_a`` apply from then on (rounded up to a simulation timestep), as a
        board applies a command when it arrives. The real-time driver simulates the period
        once the answer to its sample is in (or at the latest start that still ends in
        time), so the plant sees the command when a real device would."""
        sim = self.sim
        if sim is None or self._closed:
            raise BackendStateError('exchange() before start() or after close()')
        setpoints = np.asarray(current_setpoints_a, dtype=np.float64)
        update = None if update_setpoints_a is None else np.asarray(update_setpoints_a, float)
        invalid = next((given for given, values in ((current_setpoints_a, setpoints),
                                                    (update_setpoints_a, update))
                        if values is not None and not _finite_legs(values)), None)
        valid = invalid is None and math.isfinite(update_after_s)
        begin = time.perf_counter()
        if not valid or not enabled:
            sample = sim.step(np.zeros(N_LEGS), self.period_s, enabled=False)
        elif update is None:
            sample = sim.step(setpoints, self.period_s, enabled=True)
        else:
            sample = sim.step(setpoints, self.period_s, enabled=True,
                              then_setpoints_a=update, then_after_s=update_after_s)
        wall = time.perf_counter() - begin
        self._wall_s += wall
        self._worst_wall_s = max(self._worst_wall_s, wall)
        self._worst_closure = max(self._worst_closure, sample.closure_error_m)
        self.last_sample = sample
        self.last_truth = SimTruth(
            stamp_s=sample.time_s,
            tcp_pose=sample.tcp_pose,
            felt_wrench=sample.felt_wrench,
            hand_wrench=sample.hand_wrench,
            true_positions_m=sample.true_positions_m,
            true_currents_a=sample.true_currents_a,
            tcp_position_quaternion=sample.tcp_position_quaternion,
        )
        self._sequence += 1
        leg = LegSample(
            stamp_s=sample.time_s,
            positions_m=sample.positions_m,
            velocities_m_s=sample.velocities_m_s,
            currents_a=sample.currents_a,
            sequence=self._sequence,
        )
        if not valid:
            self._invalid += 1
            raise InvalidSetpointError(
                f'set-points must be {N_LEGS} finite currents, got {invalid!r} (update after '
                f'{update_after_s!r} s); the period ran with the amplifiers disabled')
        if not enabled:
            self._disabled_periods += 1
        return leg

    def close(self) -> None:
        # The simulation holds no hardware: dropping it leaves nothing energised.
        self._closed = True

    def statistics(self) -> dict[str, float | int]:
        periods = self._sequence
        return {
            'periods': periods,
            'sim_time_s': self.sim.time_s if self.sim is not None else 0.0,
            'mean_step_wall_s': self._wall_s / periods if periods else 0.0,
            'max_step_wall_s': self._worst_wall_s,
            'invalid_setpoints': self._invalid,
            'disabled_periods': self._disabled_periods,
            'max_closure_error_m': self._worst_closure,
        }


def _finite_legs(values: np.ndarray) -> bool:
    # plain floats: np.all(np.isfinite(...)) on six values cost more than the test (1 kHz)
    return values.shape == (N_LEGS,) and all(map(math.isfinite, values.tolist()))


__all__ = ['SimBackend', 'SimTruth']
