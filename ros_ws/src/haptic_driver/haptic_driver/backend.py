"""Device backend interface of the haptic driver (ROS-free).

The driver node calls :meth:`DeviceBackend.exchange` once per control period (nominally 1 ms):
it hands over the motor current set-points for the coming period and gets back the newest
sample of the six legs. Two implementations exist: the simulated device (``SimBackend``) and
the real-hardware link to the real-time board (:class:`haptic_driver.udp_backend.UdpBackend`).

Units are SI throughout: metres, metres per second, amperes, seconds.

Error contract: every failure a backend reports derives from :class:`BackendError`, so the
driver can catch one type, zero the currents and publish a diagnostic. A backend must never
leave the device energised when it raises: either it has already sent safe (zero, disabled)
set-points, or the device side has a watchdog that does so.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from haptic_common.contract import LEG_COUNT as N_LEGS


class BackendError(RuntimeError):
    """Base of every error a device backend raises."""


class BackendConfigError(BackendError, ValueError):
    """A backend configuration value is invalid (raised at construction)."""


class BackendStateError(BackendError):
    """A method was called in the wrong life-cycle state (e.g. exchange() before start())."""


class BoardTimeoutError(BackendError):
    """The device sent no new sample for longer than the configured timeout.

    The driver must zero the current set-points; the backend keeps trying, and the next
    exchange() that receives data returns normally again.
    """


_F64 = np.dtype(np.float64)
_LEGS_SHAPE = (N_LEGS,)


class InvalidSetpointError(BackendError, ValueError):
    """The set-points handed to exchange() have the wrong shape or are not finite.

    Raised after safe (zero, disabled) set-points have been sent instead.
    """


def _frozen_leg_array(name: str, value: np.ndarray) -> np.ndarray:
    if (type(value) is np.ndarray and value.dtype == _F64 and value.shape == _LEGS_SHAPE
            and not value.flags.writeable and value.base is not None
            and not value.base.flags.writeable):
        # already a read-only view of a read-only buffer (the simulator's samples): nobody
        # can write it, so it is shared rather than copied again (1 kHz, three per sample)
        return value
    array = np.array(value, dtype=np.float64)  # a private copy: the sample is immutable
    if array.shape != (N_LEGS,):
        raise ValueError(f'LegSample.{name} must have shape ({N_LEGS},), got {array.shape}')
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)  # eq=False: == on ndarray fields is ambiguous
class LegSample:
    """One sample of the six legs.

    The arrays are private read-only copies, so a backend may hand out the same sample again
    (e.g. when no new data arrived) without a consumer being able to alter it.
    """

    stamp_s: float
    """Time of sampling [s] on the device clock (board clock or simulation time); this is
    not the host clock, only differences between samples are meaningful."""
    positions_m: np.ndarray
    """(6,) leg encoder positions [m]."""
    velocities_m_s: np.ndarray
    """(6,) leg velocities [m/s] (from the board or differenced)."""
    currents_a: np.ndarray
    """(6,) measured motor currents [A]."""
    sequence: int
    """Sample counter (may wrap, e.g. at 2**32 for the UDP backend)."""

    def __post_init__(self) -> None:
        # object.__setattr__: the documented way to normalise fields of a frozen dataclass.
        for name in ('positions_m', 'velocities_m_s', 'currents_a'):
            object.__setattr__(self, name, _frozen_leg_array(name, getattr(self, name)))
        object.__setattr__(self, 'stamp_s', float(self.stamp_s))
        object.__setattr__(self, 'sequence', int(self.sequence))


class DeviceBackend(abc.ABC):
    """Interface between the driver node and the device (simulated or real)."""

    period_s: float
    """Nominal exchange period [s]."""

    advances_plant: bool = False
    """True when exchange() itself simulates the coming period and returns the state at its
    end (a simulator). The real-time driver then publishes that sample at the start of the next
    period, stamped with that time, rather than after the simulation has run: the sample is
    stamped with the time it describes, and nobody waits for the simulation. A real board
    returns a sample taken now, which is published at once. Such a backend also provides
    ``exchange_with_update(setpoints, enabled, update_setpoints, update_after_s)``: the
    driver waits for the answer to its sample, then has the period simulated with the
    command switching at its arrival time (see SimBackend)."""

    @abc.abstractmethod
    def start(self) -> None:
        """Open the link to the device; after it returns exchange() may be called."""

    @abc.abstractmethod
    def exchange(self, current_setpoints_a: np.ndarray, enabled: bool) -> LegSample:
        """Send set-points for the coming period (zeros when not enabled) and return the newest sample."""  # noqa: E501

    @abc.abstractmethod
    def close(self) -> None:
        """Leave the device safe (zero currents, disabled) and release resources; idempotent."""

    def statistics(self) -> dict[str, float | int]:
        """Counters for diagnostics (name -> value); empty when the backend keeps none."""
        return {}

    # Context-manager convenience: `with Backend(...) as backend:` starts and always closes.
    def __enter__(self) -> DeviceBackend:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()
