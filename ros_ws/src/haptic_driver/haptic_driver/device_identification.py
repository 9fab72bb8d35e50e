"""The device's own identification, the hand absent: what its controller's calibration is made of.

A user of a real device can measure only what the device measures -- encoder positions and
motor currents -- and what they command. This procedure uses nothing else (the analysis,
:func:`identify`, sees :class:`SessionRecord` s of commanded set-points, encoder positions
and measured currents, never the simulator's state); the simulated device just plays the part
of the real one. Three sessions, each one a thing a user can do with a real device:

1. **As installed** (base on the bench, z up). First the amplifiers stay disabled for
   ``offset_time_s``: no current flows, so the mean measured current is the current sensor's
   zero. Then a joint-space PD loop on the encoders (feed-forward: device.yaml's static load
   at home) lifts the device to home and moves all six legs together -- a pure vertical
   translation, so every leg sees the same motion and a constant static load -- in constant
   speed sweeps up and down at several speeds, and in vertical sinusoids (accelerations up to
   ~5 m/s^2) for the moving mass.
2. **With a calibration mass** (``payload_mass_kg``, e.g. a 0.5 kg class M1 weight in a
   holder whose centre of mass is at the TCP, clamped where the handpiece goes): the slow
   sweeps again. Per leg, the mean current on each constant-speed plateau rises by
   ``Delta F / (Kt / r)`` where ``Delta F`` is the known weight through the nominal
   Jacobian; friction, speed and direction are the same in both sessions and cancel. This is
   how a user gets the motor constant of each leg without trusting a datasheet.
3. **Upside down** (the base clamped under the bench top): the sweeps and sinusoids again.
   Gravity now pulls the legs the other way. The part of Coulomb friction that does not
   change sign with the speed, (up - down) / 2, is a constant force along the leg exactly
   like the sliders' weight; in one orientation only their sum can be measured. With both
   orientations the weight flips and the friction does not: lifting and lowering friction
   separate, and the static load per leg is measured too. (A user who cannot turn the device
   over gets the sum of both Coulomb levels and the static load; the controller needs no more,
   see :meth:`haptic_model.calibration.DeviceCalibration.coulomb_levels`.)

The analysis per leg: the current-sensor zero (session 1, disabled); the amplifier's static
gain and back-EMF loss from ``i_measured - zero = gain * i_set - beta * v`` over every enabled
sample (v from the encoders); ``Kt / r`` from session 2; then with the force
``F = (Kt / r) (i_measured - zero)`` the regression, on sliding samples (|v| > ``min_speed``)
of sessions 1 and 3, ``F = m a + s w + c_up [v > 0] - c_down [v < 0] + b_up v [v > 0] +
b_down v [v < 0]`` with ``s`` = +1 (as installed) / -1 (upside down): moving mass ``m`` and
static load ``w`` seen by the leg in vertical translation, and the four friction values.
Velocity and acceleration come from the encoder positions through a zero-phase low-pass (the
same filter on the force, so the regression stays exact for the linear terms).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math

import numpy as np

from haptic_model.calibration import DeviceCalibration
from haptic_model.device import LEG_COUNT, DeviceModel
from haptic_model.dynamics import cartesian_terms, inverse_dynamics
from haptic_model.kinematics import jacobian, leg_forces_for_wrench

PERIOD_S = 1e-3
# Segment kinds of a session's reference (per sample).
DISABLED, MOVE, PLATEAU, SINE, HOLD = 0, 1, 2, 3, 4


class DeviceIdentificationError(RuntimeError):
    """The records do not allow the identification (too short, not excited, unstable)."""


@dataclass(frozen=True)
class IdentificationSettings:
    """What the procedure does; defaults take ~35 s of device time in all."""

    offset_time_s: float = 0.3  # amplifiers disabled: current-sensor zero
    lift_time_s: float = 1.0  # from the rest position to home
    sweep_half_range_m: float = 0.010  # sweeps from home - this to home + this
    sweep_speeds_m_s: tuple[float, ...] = (0.01, 0.02, 0.04, 0.08)
    payload_speeds_m_s: tuple[float, ...] = (0.01, 0.02, 0.04)
    acceleration_m_s2: float = 1.0  # of the sweeps' ramps
    sine_frequencies_hz: tuple[float, ...] = (2.0, 4.0)
    sine_amplitude_m: float = 0.005
    sine_time_s: float = 1.5
    dwell_s: float = 0.15
    payload_mass_kg: float = 0.5  # calibration mass at the TCP (known to +-25 mg)
    stiffness_n_m: float = 2500.0  # PD loop per leg
    damping_n_s_m: float = 45.0
    velocity_filter_hz: float = 100.0  # of the PD loop's encoder velocity
    analysis_filter_hz: float = 30.0  # zero-phase low-pass of the encoder positions
    min_speed_m_s: float = 0.004  # sliding samples only (stiction below)
    reversal_margin_s: float = 0.02  # and not this close to a reversal (breakaway)
    plateau_trim: float = 0.2  # fraction of each plateau dropped at both ends

    def __post_init__(self) -> None:
        for name in ('offset_time_s', 'lift_time_s', 'sweep_half_range_m',
                     'acceleration_m_s2', 'sine_amplitude_m', 'sine_time_s', 'dwell_s',
                     'payload_mass_kg', 'stiffness_n_m', 'damping_n_s_m',
                     'velocity_filter_hz', 'analysis_filter_hz', 'min_speed_m_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be > 0, got {value!r}')
        if not self.sweep_speeds_m_s or not self.payload_speeds_m_s:
            raise ValueError('need at least one sweep speed (and one with the payload)')
        if not 0.0 <= self.plateau_trim < 0.5:
            raise ValueError('plateau_trim must be in [0, 0.5)')


@dataclass(frozen=True, eq=False)
class Reference:
    """The common reference of all six legs: offset from home [m] and its derivatives."""

    position: np.ndarray  # (n,)
    velocity: np.ndarray  # (n,)
    acceleration: np.ndarray  # (n,)
    kind: np.ndarray  # (n,) int, DISABLED / MOVE / PLATEAU / SINE / HOLD
    plateau: np.ndarray  # (n,) int, index of the constant-speed plateau, -1 elsewhere
    plateau_speeds: tuple[float, ...]  # signed speed [m/s] of each plateau


def _trapezoid(start: float, end: float, speed: float, accel: float):
    """Samples (p, v, a) of a trapezoidal move, and the slice that runs at full speed."""
    distance = abs(end - start)
    sign = 1.0 if end >= start else -1.0
    ramp = speed / accel
    if accel * ramp * ramp > distance:  # triangle: never reaches the speed
        ramp = math.sqrt(distance / accel)
        speed = accel * ramp
    cruise = max(distance - accel * ramp * ramp, 0.0) / speed
    total = 2.0 * ramp + cruise
    t = np.arange(1, int(math.ceil(total / PERIOD_S)) + 1) * PERIOD_S
    t = np.minimum(t, total)
    a = np.where(t < ramp, accel, np.where(t < ramp + cruise, 0.0, -accel))
    v = np.where(t < ramp, accel * t, np.where(t < ramp + cruise, speed,
                                                  speed - accel * (t - ramp - cruise)))
    d = np.where(t < ramp, 0.5 * accel * t * t,
                 np.where(t < ramp + cruise, 0.5 * accel * ramp**2 + speed * (t - ramp),
                          distance - 0.5 * accel * (total - t) ** 2))
    v = np.maximum(v, 0.0)
    full = (t > ramp) & (t <= ramp + cruise)
    return start + sign * d, sign * v, sign * a, full


def _quintic(start: float, end: float, duration: float):
    t = np.arange(1, int(round(duration / PERIOD_S)) + 1) * PERIOD_S
    u = t / duration
    s = u**3 * (10 - 15 * u + 6 * u * u)
    ds = 30 * u * u * (1 - u) ** 2 / duration
    dds = 60 * u * (1 - u) * (1 - 2 * u) / duration**2
    return start + (end - start) * s, (end - start) * ds, (end - start) * dds


def _sine(amplitude: float, frequency: float, duration: float, fade: float = 0.25):
    """A * env(t) sin(w t), env a cos^2 fade in and out: starts and ends at rest."""
    t = np.arange(1, int(round(duration / PERIOD_S)) + 1) * PERIOD_S
    w = 2.0 * math.pi * frequency
    edge = np.clip(np.minimum(t, duration - t) / fade, 0.0, 1.0)
    env = 0.5 - 0.5 * np.cos(np.pi * edge)
    denv = np.where((t < fade) | (t > duration - fade),
                    0.5 * np.pi / fade * np.sin(np.pi * edge)
                    * np.where(t < fade, 1.0, -1.0), 0.0)
    ddenv = np.where((t < fade) | (t > duration - fade),
                     0.5 * (np.pi / fade) ** 2 * np.cos(np.pi * edge), 0.0)
    s, c = np.sin(w * t), np.cos(w * t)
    p = amplitude * env * s
    v = amplitude * (denv * s + env * w * c)
    a = amplitude * (ddenv * s + 2.0 * denv * w * c - env * w * w * s)
    return p, v, a


def session_reference(settings: IdentificationSettings, start_offset_m: float, sweeps: bool = True,
                      speeds: tuple[float, ...] | None = None, sines: bool = True) -> Reference:
    """The reference of one session: disabled, lift from ``start_offset_m`` to home, sweeps
    at ``speeds`` (default: all), sinusoids, back to home."""
    s = settings
    speeds = s.sweep_speeds_m_s if speeds is None else speeds
    pos, vel, acc, kind, plateau = [], [], [], [], []
    plateau_speeds: list[float] = []

    def add(p, v, a, k, plate=None):
        pos.append(np.asarray(p, float))
        vel.append(np.asarray(v, float))
        acc.append(np.asarray(a, float))
        kind.append(np.full(len(p), k, dtype=int) if plate is None else
                    np.where(plate, PLATEAU, MOVE))
        plateau.append(np.full(len(p), -1, dtype=int) if plate is None else
                       np.where(plate, len(plateau_speeds), -1))

    def hold(at, duration):
        n = int(round(duration / PERIOD_S))
        add(np.full(n, at), np.zeros(n), np.zeros(n), HOLD)

    n = int(round(s.offset_time_s / PERIOD_S))
    add(np.full(n, start_offset_m), np.zeros(n), np.zeros(n), DISABLED)
    add(*_quintic(start_offset_m, 0.0, s.lift_time_s), MOVE)
    hold(0.0, s.dwell_s)
    half = s.sweep_half_range_m
    if sweeps:
        add(*_trapezoid(0.0, -half, 0.02, s.acceleration_m_s2)[:3], MOVE)
        for speed in speeds:
            for a, b in ((-half, half), (half, -half)):
                hold(a, s.dwell_s)
                p, v, acc_, full = _trapezoid(a, b, speed, s.acceleration_m_s2)
                add(p, v, acc_, MOVE, full)
                plateau_speeds.append(math.copysign(speed, b - a))
        hold(-half, s.dwell_s)
        add(*_trapezoid(-half, 0.0, 0.02, s.acceleration_m_s2)[:3], MOVE)
        hold(0.0, s.dwell_s)
    if sines:
        for frequency in s.sine_frequencies_hz:
            add(*_sine(s.sine_amplitude_m, frequency, s.sine_time_s), SINE)
            hold(0.0, s.dwell_s)
    return Reference(np.concatenate(pos), np.concatenate(vel), np.concatenate(acc),
                     np.concatenate(kind), np.concatenate(plateau), tuple(plateau_speeds))


@dataclass(frozen=True, eq=False)
class SessionRecord:
    """What one session measured (and commanded), one row per 1 ms period.

    ``setpoints_a[k]`` was applied during period k; ``positions_m[k]`` and ``currents_a[k]``
    are the encoder positions and measured currents at its end.
    """

    name: str  # 'installed', 'payload', 'inverted'
    gravity_sign: float  # +1 as installed, -1 upside down
    payload_mass_kg: float  # calibration mass at the TCP (known)
    reference: Reference
    setpoints_a: np.ndarray  # (n, 6)
    enabled: np.ndarray  # (n,) bool
    positions_m: np.ndarray  # (n, 6) encoders
    currents_a: np.ndarray  # (n, 6) measured


class MeasuredDevice:
    """What a real device gives the procedure: set-points in, encoders and currents out.

    Wraps the simulated device so that the identification cannot read anything else.
    """

    def __init__(self, sim) -> None:
        self._sim = sim

    def exchange(self, setpoints_a: np.ndarray, enabled: bool) -> tuple[np.ndarray, np.ndarray]:
        sample = self._sim.step(setpoints_a, PERIOD_S, enabled=enabled)
        return sample.positions_m, sample.currents_a


def run_session(device: DeviceModel, measured: MeasuredDevice, reference: Reference,
                settings: IdentificationSettings, name: str, gravity_sign: float,
                payload_mass_kg: float = 0.0, start_legs: np.ndarray | None = None,
                ) -> SessionRecord:
    """Drive ``measured`` along ``reference`` with a joint-space PD loop; record everything.

    The loop's model is the nominal one (device.yaml): its static load at home (sign per
    orientation, plus the known calibration mass) as feed-forward, Kt/r and the static gain
    it predicts to turn force into set-points. Its errors only move the legs off the
    reference by a fraction of a millimetre; the analysis uses what was measured.
    """
    s = settings
    n = reference.position.size
    home = device.home_legs
    load = inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6))
    if payload_mass_kg > 0.0:
        load = load + _payload_forces(device, payload_mass_kg)
    load = gravity_sign * load
    per_newton = 1.0 / (device.motor.force_constant * _nominal_gain(device))
    leg_mass = _leg_moving_mass(device)
    setpoints = np.zeros((n, LEG_COUNT))
    positions = np.zeros((n, LEG_COUNT))
    currents = np.zeros((n, LEG_COUNT))
    enabled = reference.kind != DISABLED
    alpha = 1.0 - math.exp(-2.0 * math.pi * s.velocity_filter_hz * PERIOD_S)
    last = home.copy() if start_legs is None else np.asarray(start_legs, float).copy()
    velocity = np.zeros(LEG_COUNT)
    command = np.zeros(LEG_COUNT)
    lift_from = None
    first = int(np.argmax(enabled))
    for k in range(n):
        if enabled[k]:
            if lift_from is None:  # first enabled period: the lift starts where the legs are
                lift_from = last - home - reference.position[k]
            # The lift's reference starts at the measured rest position and blends into home.
            blend = lift_from * max(0.0, 1.0 - (k - first) * PERIOD_S / s.lift_time_s)
            target = home + reference.position[k] + blend
            force = (load + leg_mass * reference.acceleration[k]
                     + s.stiffness_n_m * (target - last)
                     + s.damping_n_s_m * (reference.velocity[k] - velocity))
            command = force * per_newton
        else:
            command = np.zeros(LEG_COUNT)
        q, i = measured.exchange(command, bool(enabled[k]))
        velocity += alpha * ((q - last) / PERIOD_S - velocity)
        last = np.array(q, dtype=float)
        setpoints[k], positions[k], currents[k] = command, q, i
        low, high = device.stroke
        if not np.all(np.isfinite(q)) or np.any(q < low - 1e-3) or np.any(q > high + 1e-3):
            raise DeviceIdentificationError(f'{name}: the legs left the stroke at '
                                            f'{k * PERIOD_S:.3f} s')
    return SessionRecord(name, gravity_sign, payload_mass_kg, reference, setpoints, enabled,
                         positions, currents)


def _nominal_gain(device: DeviceModel) -> float:
    amp = device.amplifier
    return amp.gain / (amp.gain + device.motor.winding_resistance)


def _leg_moving_mass(device: DeviceModel) -> np.ndarray:
    """Nominal per-leg force per vertical acceleration at home [kg] (vertical translation)."""
    inertia = cartesian_terms(device, device.home_pose, np.zeros(6)).inertia
    return np.linalg.solve(jacobian(device, device.home_pose).T, inertia[:, 2])


def _payload_forces(device: DeviceModel, mass_kg: float, pose: np.ndarray | None = None,
                    ) -> np.ndarray:
    """Leg forces [N] that carry a mass at the TCP (its weight through the Jacobian)."""
    pose = device.home_pose if pose is None else pose
    force = np.array([0.0, 0.0, mass_kg * device.gravity])
    lever = pose[:3, :3] @ device.tcp_offset
    wrench = np.r_[force, np.cross(lever, force)]
    return leg_forces_for_wrench(device, pose, wrench)


def run_procedure(device: DeviceModel, sim_config, settings: IdentificationSettings | None = None,
                  seed: int = 0) -> list[SessionRecord]:
    """The three sessions on the simulated device ``sim_config`` (nominal model ``device``).

    Each session starts from the device's rest on its stroke ends (where an unpowered device
    lies); only :class:`MeasuredDevice` is handed to the loop.
    """
    from haptic_driver.sim_device import SimulatedDevice

    s = IdentificationSettings() if settings is None else settings
    records = []
    plans = (('installed', 1.0, 0.0, None), ('payload', 1.0, s.payload_mass_kg,
                                             s.payload_speeds_m_s),
             ('inverted', -1.0, 0.0, None))
    for index, (name, sign, payload, speeds) in enumerate(plans):
        sim = SimulatedDevice(device, sim_config, None, None, seed=seed + index,
                              payload_mass_kg=payload, inverted=sign < 0.0)
        measured = MeasuredDevice(sim)
        # Unpowered the device rests on its stroke ends: let it settle there first (the
        # user switches the amplifiers on with the device lying at rest).
        for _ in range(400):
            rest, _ = measured.exchange(np.zeros(LEG_COUNT), False)
        start = float(np.mean(rest - device.home_legs))
        reference = session_reference(s, start, speeds=speeds, sines=name != 'payload')
        records.append(run_session(device, measured, reference, s, name, sign, payload,
                                   start_legs=rest))
    return records


# -- analysis: measured signals only ------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DeviceIdentification:
    """The identified device: the controller's calibration and what else was measured."""

    calibration: DeviceCalibration
    moving_mass_kg: np.ndarray  # (6,) per leg, vertical translation at home
    static_load_n: np.ndarray  # (6,) per leg at home, as installed
    back_emf_current_per_speed: np.ndarray  # (6,) A per m/s
    fit_rms_n: np.ndarray  # (6,) residual of the friction regression
    samples: dict[str, int] = field(default_factory=dict)

    @property
    def total_moving_mass_kg(self) -> float:
        """Inertial mass of the mechanism along z (sum over the legs)."""
        return float(np.sum(self.moving_mass_kg))

    def weight_mass_kg(self, gravity: float) -> float:
        """Mass that has weight (static load / g, summed)."""
        return float(np.sum(self.static_load_n)) / gravity

    def reflected_inertia_kg(self, gravity: float) -> float:
        """Per leg: (inertial - weighing mass) / 6 = the rotors' J / r^2, measured."""
        return (self.total_moving_mass_kg - self.weight_mass_kg(gravity)) / LEG_COUNT


def _lowpass(x: np.ndarray, cutoff_hz: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, cutoff_hz, fs=1.0 / PERIOD_S, output='sos')
    return sosfiltfilt(sos, x, axis=0)


def _kinematics(record: SessionRecord, cutoff_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Leg velocity and acceleration (n, 6) from the encoders (zero-phase, central)."""
    q = _lowpass(record.positions_m, cutoff_hz)
    v = np.gradient(q, PERIOD_S, axis=0)
    return v, np.gradient(v, PERIOD_S, axis=0)


def _period_mean(x: np.ndarray) -> np.ndarray:
    """Samples at the end of each period -> the period's middle (mean of both ends).

    A period's set-point is constant and the amplifier settles within microseconds, so the
    current sampled at the period's end is the current, and Kt/r times it the force, of the
    whole period: its time is the period's middle. Regressing it on kinematics at the end
    would lag it by T/2, which in a sinusoid of frequency f looks like m (2 pi f)^2 T / 2 of
    extra viscous friction (0.19 N s/m at 4 Hz, +12 %).
    """
    out = x.copy()
    out[1:] = 0.5 * (x[1:] + x[:-1])
    return out


def _away_from_reversals(velocity: np.ndarray, margin_s: float) -> np.ndarray:
    """False within ``margin_s`` of a change of the velocity's sign: stiction and the
    breakaway there are not the sliding friction the model describes."""
    sign = np.sign(velocity)
    changes = np.flatnonzero(sign[1:] * sign[:-1] <= 0.0)
    keep = np.ones(velocity.size, dtype=bool)
    width = int(round(margin_s / PERIOD_S))
    for k in changes:
        keep[max(k - width, 0):k + width + 1] = False
    return keep


def _settled(record: SessionRecord) -> np.ndarray:
    """Enabled samples after the lift (the lift starts from a stroke end, with a bump)."""
    kind = record.reference.kind
    first = int(np.argmax(kind == HOLD))
    mask = np.zeros(kind.size, dtype=bool)
    mask[first:] = True
    # The zero-phase filter's edges and the switch-on transient are not used either.
    return mask & record.enabled


def identify(records: list[SessionRecord], device: DeviceModel,
             settings: IdentificationSettings | None = None) -> DeviceIdentification:
    """The calibration from the records (see the module docstring). ``device`` (nominal)
    provides only the Jacobian that maps the known calibration mass to leg forces."""
    s = IdentificationSettings() if settings is None else settings
    by_name = {r.name: r for r in records}
    missing = {'installed', 'payload', 'inverted'} - set(by_name)
    if missing:
        raise DeviceIdentificationError(f'missing session(s): {", ".join(sorted(missing))}')
    installed, payload, inverted = (by_name[n] for n in ('installed', 'payload', 'inverted'))

    # 1. Current-sensor zero: amplifiers disabled, no current flows (skip the first 20 ms).
    off = installed.currents_a[20:][~installed.enabled[20:]]
    if off.shape[0] < 50:
        raise DeviceIdentificationError('too few disabled samples for the sensor zero')
    zero = off.mean(axis=0)

    # 2. Amplifier static gain and back-EMF loss: i - zero = gain i_set - beta v.
    rows_i, rows_set, rows_v = [], [], []
    kin = {}
    for record in records:
        v, a = _kinematics(record, s.analysis_filter_hz)
        kin[record.name] = (v, a)
        mask = _settled(record)
        rows_i.append(record.currents_a[mask] - zero)
        rows_set.append(record.setpoints_a[mask])
        rows_v.append(v[mask])
    i_meas, i_set, speed = (np.concatenate(x) for x in (rows_i, rows_set, rows_v))
    gain, beta = np.empty(LEG_COUNT), np.empty(LEG_COUNT)
    for leg in range(LEG_COUNT):
        A = np.column_stack([i_set[:, leg], -speed[:, leg]])
        gain[leg], beta[leg] = np.linalg.lstsq(A, i_meas[:, leg], rcond=None)[0]

    # 3. Kt / r from the calibration mass: plateau means with and without it.
    delta_i = _plateau_difference(installed, payload, zero, s)
    delta_f = _payload_forces(device, payload.payload_mass_kg)
    force_constant = delta_f / delta_i

    # 4. Friction, moving mass and static load from both orientations.
    cols, rhs = [[] for _ in range(LEG_COUNT)], [[] for _ in range(LEG_COUNT)]
    for record in (installed, inverted):
        v, a = (_period_mean(x) for x in kin[record.name])
        # The force is not filtered: a low-pass would smear each Coulomb step at a reversal
        # over ~1 / f_c and bias viscous up and Coulomb down; its noise is uncorrelated with
        # the (filtered) regressors.
        force = (record.currents_a - zero) * force_constant
        mask = _settled(record)
        for leg in range(LEG_COUNT):
            vl, al = v[:, leg], a[:, leg]
            sliding = mask & (np.abs(vl) > s.min_speed_m_s) & _away_from_reversals(
                vl, s.reversal_margin_s)
            up, down = (vl > 0.0) & sliding, (vl < 0.0) & sliding
            A = np.column_stack([al, np.full(vl.size, record.gravity_sign), up, -1.0 * down,
                                 vl * up, vl * down])
            cols[leg].append(A[sliding])
            rhs[leg].append(force[sliding, leg])
    params = np.empty((LEG_COUNT, 6))
    rms = np.empty(LEG_COUNT)
    count = 0
    for leg in range(LEG_COUNT):
        A, b = np.concatenate(cols[leg]), np.concatenate(rhs[leg])
        count = A.shape[0]
        if count < 200 or np.linalg.matrix_rank(A) < 6:
            raise DeviceIdentificationError(f'leg_{leg + 1}: the sweeps do not excite every '
                                            'friction and mass term')
        params[leg] = np.linalg.lstsq(A, b, rcond=None)[0]
        rms[leg] = float(np.sqrt(np.mean((A @ params[leg] - b) ** 2)))
    mass, load, c_up, c_down, b_up, b_down = params.T
    for name, values in (('coulomb up', c_up), ('coulomb down', c_down),
                         ('viscous up', b_up), ('viscous down', b_down)):
        if np.any(values < 0.0):
            raise DeviceIdentificationError(f'{name} friction came out negative: {values}')
    calibration = DeviceCalibration(
        force_constant=force_constant, current_gain=gain, current_offset=zero,
        back_emf_damping=np.maximum(force_constant * beta, 0.0), coulomb_up=c_up,
        coulomb_down=c_down, viscous_up=b_up, viscous_down=b_down,
        source=('haptic_driver.device_identification: sensor zero (amplifiers off), static '
                f'gain and back-EMF (regression), Kt/r ({payload.payload_mass_kg:g} kg at the '
                'TCP), friction per direction (sweeps, installed and upside down)'))
    return DeviceIdentification(
        calibration=calibration, moving_mass_kg=mass, static_load_n=load,
        back_emf_current_per_speed=beta, fit_rms_n=rms,
        samples={'gain_regression': int(i_meas.shape[0]), 'friction_regression_per_leg': count,
                 'sensor_zero': int(off.shape[0])})


def _plateau_difference(installed: SessionRecord, payload: SessionRecord, zero: np.ndarray,
                        s: IdentificationSettings) -> np.ndarray:
    """Mean over matching plateaus (same speed and direction) of the current rise [A]."""
    speeds_a = installed.reference.plateau_speeds
    speeds_b = payload.reference.plateau_speeds
    diffs = []
    for j, speed in enumerate(speeds_b):
        if speed not in speeds_a:
            continue
        i = speeds_a.index(speed)
        means = []
        for record, index in ((installed, i), (payload, j)):
            rows = np.flatnonzero(record.reference.plateau == index)
            trim = int(s.plateau_trim * rows.size)
            rows = rows[trim:rows.size - trim]
            means.append((record.currents_a[rows] - zero).mean(axis=0))
        diffs.append(means[1] - means[0])
    if not diffs:
        raise DeviceIdentificationError('no plateau speed common to the sessions with and '
                                        'without the calibration mass')
    diffs = np.array(diffs)
    # Up and down plateaus of a speed come in pairs: friction cancels within each session,
    # the mean over both directions cancels what is left of it.
    return diffs.mean(axis=0)


# -- the truth, for the report: never used by the identification ----------------------------


def plant_truth(device: DeviceModel, sim_config) -> dict[str, np.ndarray | float]:
    """The simulated plant's true values of everything :func:`identify` estimates."""
    from haptic_driver.plant import PlantParameters

    plant = PlantParameters.from_device(device, sim_config)
    true = plant.device
    pose = device.home_pose
    inertia = cartesian_terms(true, pose, np.zeros(6)).inertia
    mass = np.linalg.solve(jacobian(true, pose).T, inertia[:, 2])
    load = inverse_dynamics(true, pose, np.zeros(6), np.zeros(6))
    return {
        'force_constant': plant.force_constant,
        'current_gain': plant.static_current_gain,
        'current_offset': np.asarray(sim_config.current_offset_a),
        'back_emf_damping': plant.back_emf_damping,
        'coulomb_up': plant.coulomb_up,
        'coulomb_down': plant.coulomb_down,
        'viscous_up': plant.viscous_up,
        'viscous_down': plant.viscous_down,
        'moving_mass': mass,
        'static_load': load,
        'reflected_inertia': true.reflected_inertia,
        'total_moving_mass': float(np.sum(mass)),
        'weight_mass': true.weight / true.gravity,
    }


__all__ = [
    'DeviceIdentification',
    'DeviceIdentificationError',
    'IdentificationSettings',
    'MeasuredDevice',
    'SessionRecord',
    'identify',
    'plant_truth',
    'run_procedure',
    'run_session',
    'session_reference',
]
