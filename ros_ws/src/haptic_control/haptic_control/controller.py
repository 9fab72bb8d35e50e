"""ROS-free controller core of the 6-PSU haptic device (seed paper, section 4, Fig. 7).

Per ``leg_states`` sample, :meth:`Controller.step` runs: input checks, warm-started forward
kinematics, leg velocity/acceleration estimation (:mod:`haptic_control.estimation`), then the
strategy:

* ``open_loop``: ``i = J^-T Fe_platform / Kf`` (Fe = wrench the device applies to the user at
  the TCP, shifted to the platform origin), the paper's baseline without compensation;
* ``gravity_compensation``: plus ``J^-T G_s(X)`` only (what commercial devices do);
* ``computed_torque``: plus eq. (15): ``J^-T (M_s X_dd + G_s) + ff(q_d)`` (inertia, gravity,
  friction of the simplified model, and the back-EMF current loss of the amplifier);
* ``computed_torque_pi``: plus a PI loop per actuator in current space on
  ``i_des - LPF(i_measured)``, where ``i_des`` is the current that should flow to produce
  ``Fe + F`` (the feed-forward included, so the integrator never fights it). By ``J^T Kf`` this is
  the paper's force loop on ``Fe + F - Fm`` with Fm from the measured currents.

Every strategy turns actuator forces into current set-points through the device's calibration
(:class:`haptic_model.calibration.DeviceCalibration`: force constant and amplifier static gain
per leg, current-sensor zero; the friction and back-EMF that ff() compensates), identified on
the device, not read from the plant. The masses and geometry are the nominal device.yaml's.

Strategy changes are bumpless: the gravity, dynamics and PI contributions are weighted by ramps
(``transition_time``); the integrator is held at zero while the PI weight is zero.

Engagement (:meth:`Controller.set_engagement`, :mod:`haptic_common.engagement`): while the
driver does not apply the commands as computed (a start or restart of any node, a watchdog trip
and the ramp back in), the integrator stops integrating and fades out over ``transition_time``
(what it held may have wound up before the controller heard of it: a stall, a late message),
and the dynamics terms fed by the velocity and acceleration estimates (inertia, virtual
damping, friction but its constant part, back-EMF: ``W_MOTION``) ramp out over
``transition_time``; gravity and the constant friction (no
estimate in them) stay, so they come in with the driver's ramp. Once the driver applies the
commands in full, the integrator runs at once; the estimate-driven terms wait
``motion_settle_ratio`` times as long as the driver was ramping (engaging or fading), then ramp
in over ``motion_ramp_ratio`` times that (at least ``transition_time``). Why: while the driver
ramps its output in, the device's weight moves from the hand to the motors and the tool creeps
(~0.5 mm/s against the hand's damper after the default 1 s ramp, on for ~0.5 s after it); each
0.01 mm encoder count at that speed made the estimate-driven terms kick one leg by ~0.15 A, and
the hand felt a chatter of 0.3-0.8 N a cycle for the whole ramp and after it (README, issue 13).
In proportion to the ramp: a short one (a lockstep experiment's 0.1-0.2 s, a short trip) moved
little force or wants full strength soon. Safety: stroke
and workspace soft walls, singularity derating, wrench and current limits by whole-vector
scaling, stale-reference fade, non-finite guard. Every buffer is preallocated.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math

import numpy as np

from haptic_common.engagement import DISENGAGED, ENGAGED, integrator_may_run
from haptic_common.engagement import STATES as ENGAGEMENT_STATES
from haptic_common.parameter_spec import NodeParameters, spec_defaults
from haptic_control import _kernels as k
from haptic_control.estimation import ESTIMATOR_KINDS, LegEstimator, abg_gains, lowpass_alpha
from haptic_model.calibration import DeviceCalibration
from haptic_model.device import DeviceModel
from haptic_model.dynamics import cartesian_terms
from haptic_model.kinematics import characteristic_length, jacobian

CONTROL_NODE_PARAMETERS = NodeParameters.from_package('haptic_control',
                                                     'control_node_parameters.yaml')
"""Every parameter of control_node: type, default, description, range (the one declaration)."""
STRATEGIES = CONTROL_NODE_PARAMETERS['strategy'].choices
# Target weights (gravity G, dynamics M X_dd + ff, PI) of each strategy.
_STRATEGY_WEIGHTS = {
    'open_loop': (0.0, 0.0, 0.0),
    'gravity_compensation': (1.0, 0.0, 0.0),
    'computed_torque': (1.0, 1.0, 0.0),
    'computed_torque_pi': (1.0, 1.0, 1.0),
}
_WEIGHT_INDEX = (k.W_GRAVITY, k.W_DYNAMICS, k.W_PI)

# Rejection / event reasons counted by the controller.
REJECT_LEGS_NONFINITE = 'legs_nonfinite'
REJECT_CURRENT_NONFINITE = 'current_nonfinite'
REJECT_REFERENCE = 'reference_nonfinite'
REJECT_BAD_DT = 'bad_period'


GAIN_PERIOD_TOLERANCE = 0.05
"""Relative change of the sample period that recomputes the period-dependent filter gains
(the integration step itself always uses the measured period)."""


@dataclass(frozen=True)
@spec_defaults(CONTROL_NODE_PARAMETERS)
class ControllerConfig:
    """Tunable values: the parameters of control_node of the same names. Defaults, units,
    ranges and what each means: ``control_node_parameters.yaml`` next to this module."""

    strategy: str
    transition_time: float
    # Engagement: the estimate-driven dynamics terms come in after the device settled.
    motion_settle_ratio: float
    motion_ramp_ratio: float
    # Estimation (haptic_control.estimation, haptic_model.estimators).
    estimator: str
    estimator_bandwidth_hz: float
    accel_cutoff_hz: float
    # Force loop (Fig. 7).
    current_filter_hz: float
    kp: float
    ki: float
    integrator_limit: float
    # Feed-forward model switches (eq. 15), per TCP direction for the inertia term.
    inertia_compensation: float
    rotational_inertia_compensation: float
    friction_compensation: float
    friction_dead_band: float
    # In contact the Coulomb term takes the direction each leg last moved (play operator).
    friction_play: float
    contact_friction_memory: bool
    back_emf_compensation: float
    gravity_compensation: bool
    virtual_damping: float
    rotational_virtual_damping: float
    # Contact: inertia compensation and the compensation of the device's viscous friction and
    # back-EMF off while the reference says the tool touches.
    contact_force_threshold: float
    contact_torque_threshold: float
    contact_return_time: float
    # Limits.
    max_current: float
    max_force: float
    max_torque: float
    singularity_low: float
    singularity_high: float
    # Soft walls.
    stroke_margin: float
    stroke_stiffness: float
    stroke_damping: float
    workspace_radius: float
    workspace_stiffness: float
    workspace_damping: float
    # Reference.
    reference_timeout: float
    reference_fade_time: float
    # Forward kinematics.
    fk_tolerance: float
    fk_max_iterations: int
    max_period: float

    def validate(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f'strategy must be one of {STRATEGIES}, got {self.strategy!r}')
        if self.estimator not in ESTIMATOR_KINDS:
            raise ValueError(f'estimator must be one of {ESTIMATOR_KINDS}, '
                             f'got {self.estimator!r}')
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f'{f.name} must be finite')
        if not 0.0 <= self.singularity_low < self.singularity_high <= 1.0:
            raise ValueError('need 0 <= singularity_low < singularity_high <= 1')


ZERO_CAUSES = ((k.S_SINGULAR, 'singular'), (k.S_NONFINITE, 'non_finite_result'),
               (k.S_UNREACHABLE, 'unreachable'), (k.S_FK_FAILED, 'fk_failed'),
               (k.S_LEGS_NONFINITE, 'legs_non_finite'),
               (k.S_CURRENTS_NONFINITE, 'currents_non_finite'))
"""Why a cycle sent zero current: (status bit, cause as /diagnostics names it)."""


@dataclass
class CycleStats:
    """Counters and last values for diagnostics (reset by the node's reporter if it wants)."""

    cycles: int = 0
    fk_failures: int = 0
    wrench_limited: int = 0
    current_limited: int = 0
    derated: int = 0
    stroke_wall: int = 0
    workspace_wall: int = 0
    zero_current: int = 0  # cycles that sent zero current for safety
    zero_causes: dict | None = None  # why, cause -> cycles (ZERO_CAUSES)
    rejected: dict | None = None
    diag: np.ndarray | None = None  # the controller's diagnostics row (kernels.V_DIAG)

    def __post_init__(self) -> None:
        if self.rejected is None:
            self.rejected = {}
        if self.zero_causes is None:
            self.zero_causes = {}
        if self.diag is None:
            self.diag = np.zeros(6)
            self.diag[0] = self.diag[1] = 1.0

    @property
    def singularity_measure(self) -> float:
        """Inverse condition number of the scaled Jacobian, last cycle."""
        return float(self.diag[0])

    @property
    def derate(self) -> float:
        return float(self.diag[1])

    @property
    def fk_iterations(self) -> int:
        return int(self.diag[4])

    @property
    def fk_residual(self) -> float:
        return float(self.diag[5])

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1


def leg_mass_inverse(device: DeviceModel) -> np.ndarray:
    """(6, 6) inverse of the simplified model's leg-space mass matrix at home, J M_s^-1 J^T:
    the leg accelerations that unit actuator forces cause (the force observer's input)."""
    pose = device.home_pose
    mass = cartesian_terms(device, pose, np.zeros(6), 'simplified').inertia
    jac = jacobian(device, pose)
    return np.ascontiguousarray(jac @ np.linalg.solve(mass, jac.T))


class Controller:
    """Preallocated 1 kHz control cycle; no ROS. Outputs are attributes (views reused)."""

    def __init__(self, device: DeviceModel, config: ControllerConfig | None = None,
                 calibration: DeviceCalibration | None = None, *,
                 engagement: str = ENGAGED) -> None:
        """``engagement``: the driver's engagement state at the start
        (:meth:`set_engagement`); control_node starts ``disengaged`` (integrator held, no
        estimate-driven terms) until the driver reports its state."""
        self.device = device
        # Default: device.yaml's values, i.e. an uncalibrated device.
        self.calibration = (DeviceCalibration.nominal(device) if calibration is None
                            else calibration)
        self.config = config or ControllerConfig()
        self.config.validate()
        self.estimator = LegEstimator(
            self.config.estimator_bandwidth_hz, self.config.accel_cutoff_hz,
            self.config.estimator
        )
        self._leg_mass_inv = leg_mass_inverse(device)
        self.stats = CycleStats()
        # Preallocated blocks handed to the fused kernel; the public attributes are views.
        self._vec = np.zeros((k.V_COUNT, 6))
        self._geo = np.ascontiguousarray(np.vstack([device.base_points, device.platform_points]))
        self._inert = np.ascontiguousarray(np.vstack([device.platform_inertia,
                                                      device.platform_com[None, :]]))
        self._poses = np.zeros((2, 4, 4))
        self._poses[0] = device.home_pose
        self._poses[1] = device.home_pose
        self.pose = self._poses[0]
        vec = self._vec
        vec[k.V_TCP, :3] = device.tcp_offset
        vec[k.V_TCP, 3:] = device.home_tcp_position
        self._legs = vec[k.V_LEGS]
        self._current = vec[k.V_CURRENTS]
        self.reference = vec[k.V_REFERENCE]  # Fe at the TCP as last received [N, N m]
        self.integrator = vec[k.V_INTEGRATOR]  # A
        self.current_filtered = vec[k.V_CURRENT_FILTERED]  # A
        self.current_command = vec[k.V_COMMAND]  # A
        self.tcp_twist = vec[k.V_TCP_TWIST]
        self.measured_wrench = vec[k.V_MEASURED_WRENCH]  # at the TCP, filtered currents
        self.diag = vec[k.V_DIAG]
        self.diag[0] = self.diag[1] = 1.0
        self.stats.diag = self.diag
        self._reference_time = -math.inf
        self._last_time: float | None = None
        self.weights = np.zeros(k.W_COUNT)
        self._params = np.zeros(k.P_COUNT)
        if engagement not in ENGAGEMENT_STATES:
            raise ValueError(f'engagement must be one of {ENGAGEMENT_STATES}, '
                             f'got {engagement!r}')
        self._engagement = engagement
        engaged = engagement == ENGAGED
        self._engaged_s = math.inf if engaged else 0.0  # s applied as computed, since
        self._ramped_s = 0.0  # s the driver ramped (engaging, fading) before that
        self._params[k.P_HOLD_INTEGRATOR] = 0.0 if engaged else 1.0
        self._targets = _STRATEGY_WEIGHTS[self.config.strategy]
        for index, target in zip(_WEIGHT_INDEX, self._targets, strict=True):
            self.weights[index] = target
        self.weights[k.W_FREE] = 1.0
        self.weights[k.W_MOTION] = 1.0 if engaged else 0.0
        self.jacobian = np.zeros((6, 6))
        self._work6 = np.zeros((6, 6))
        self._work7 = np.zeros((6, 7))
        self.tcp_pose = np.zeros(7)  # x, y, z, qx, qy, qz, qw
        self.tcp_pose[6] = 1.0
        self.status = 0
        self._gain_dt = -1.0
        self._configure_params()

    # -- configuration -----------------------------------------------------------------

    def _configure_params(self) -> None:
        c, d, p = self.config, self.device, self._params
        p[k.P_CHAR_LENGTH] = characteristic_length(d)
        p[k.P_SING_LOW] = c.singularity_low
        p[k.P_SING_HIGH] = c.singularity_high
        p[k.P_MAX_FORCE] = c.max_force
        p[k.P_MAX_TORQUE] = c.max_torque
        p[k.P_MAX_CURRENT] = min(c.max_current, d.amplifier.max_current)
        p[k.P_COULOMB_SCALE] = d.friction.coulomb_velocity_scale
        p[k.P_COULOMB_DEAD] = c.friction_dead_band
        p[k.P_FRICTION_PLAY] = c.friction_play
        p[k.P_CONTACT_FRICTION] = 1.0 if c.contact_friction_memory else 0.0
        cal, rows = self.calibration, self._vec[k.V_CAL:k.V_CAL + k.C_COUNT]
        mid, half = cal.coulomb_levels()
        rows[k.C_FORCE_CONSTANT] = cal.force_constant
        rows[k.C_CURRENT_GAIN] = cal.current_gain
        rows[k.C_CURRENT_OFFSET] = cal.current_offset
        rows[k.C_BACK_EMF] = c.back_emf_compensation * cal.back_emf_damping
        # The constant part of asymmetric Coulomb friction acts like a load (it does not change
        # sign with the motion): compensated in full; friction_compensation scales the friction
        # that opposes the motion, which leaves (1 - scale) of it in either direction.
        rows[k.C_COULOMB_MID] = mid
        rows[k.C_COULOMB_HALF] = c.friction_compensation * half
        rows[k.C_VISCOUS_UP] = c.friction_compensation * cal.viscous_up
        rows[k.C_VISCOUS_DOWN] = c.friction_compensation * cal.viscous_down
        rows[k.C_BACK_EMF_DEVICE] = cal.back_emf_damping
        p[k.P_STROKE_LOW], p[k.P_STROKE_HIGH] = d.stroke
        p[k.P_STROKE_MARGIN] = c.stroke_margin
        p[k.P_STROKE_K] = c.stroke_stiffness
        p[k.P_STROKE_D] = c.stroke_damping
        p[k.P_WS_RADIUS] = c.workspace_radius
        p[k.P_WS_K] = c.workspace_stiffness
        p[k.P_WS_D] = c.workspace_damping
        p[k.P_KP] = c.kp
        p[k.P_KI] = c.ki
        p[k.P_INT_LIMIT] = c.integrator_limit
        p[k.P_INTEGRATOR_FADE] = c.transition_time
        p[k.P_GRAVITY] = d.gravity if c.gravity_compensation else 0.0
        p[k.P_LINK_LENGTH] = d.link_length
        p[k.P_PLATFORM_MASS] = d.platform_mass
        p[k.P_SLIDER_MASS] = d.slider_mass
        p[k.P_REFLECTED_INERTIA] = d.reflected_inertia
        p[k.P_LINK_MASS] = d.link_mass
        p[k.P_LINK_FRACTION] = d.link_mass_fraction_to_actuator
        p[k.P_FK_TOLERANCE] = c.fk_tolerance
        p[k.P_FK_MAX_ITERATIONS] = c.fk_max_iterations
        p[k.P_INERTIA_TRANSLATION] = c.inertia_compensation
        p[k.P_INERTIA_ROTATION] = c.rotational_inertia_compensation
        p[k.P_DAMPING_TRANSLATION] = c.virtual_damping
        p[k.P_DAMPING_ROTATION] = c.rotational_virtual_damping
        p[k.P_CONTACT_FORCE] = c.contact_force_threshold
        p[k.P_CONTACT_TORQUE] = c.contact_torque_threshold
        p[k.P_CONTACT_RETURN] = c.contact_return_time
        p[k.P_EST_FORCE] = 1.0 if c.estimator == 'force_observer' else 0.0
        if (c.estimator != self.estimator.kind
                or c.estimator_bandwidth_hz != self.estimator.bandwidth_hz
                or c.accel_cutoff_hz != self.estimator.accel_cutoff_hz):
            self.estimator.configure(c.estimator_bandwidth_hz, c.accel_cutoff_hz, c.estimator)
            self.estimator.initialised = False  # another filter: start it at rest
        self._set_period(1e-3)

    def _set_period(self, dt: float) -> None:
        """Gains that depend on the sample period (recomputed only when it changes by more
        than GAIN_PERIOD_TOLERANCE: wall-clock stamps jitter by microseconds, and a float
        difference of two ~1.8e9 s stamps by 0.2 us, which cost 12 us a cycle)."""
        p, c = self._params, self.config
        p[k.P_DT] = dt
        p[k.P_CURRENT_ALPHA] = lowpass_alpha(c.current_filter_hz, dt)
        p[k.P_EST_G], p[k.P_EST_H], p[k.P_EST_K] = abg_gains(c.estimator_bandwidth_hz, dt)
        p[k.P_EST_ACCEL_ALPHA] = lowpass_alpha(c.accel_cutoff_hz, dt)
        self._gain_dt = dt

    def update_config(self, **changes) -> None:
        """Change parameters at run time (validated first; nothing changes on error)."""
        candidate = replace(self.config, **changes)
        candidate.validate()
        self.config = candidate
        self._targets = _STRATEGY_WEIGHTS[candidate.strategy]
        self._configure_params()

    @property
    def integrator_held(self) -> bool:
        return bool(self._params[k.P_HOLD_INTEGRATOR] > 0.0)

    @property
    def engagement(self) -> str:
        """The driver's engagement state as last told (:meth:`set_engagement`)."""
        return self._engagement

    def hold_integrator(self, hold: bool) -> None:
        """Hold the PI integrator while the driver does not apply the commands as computed
        (haptic_common.engagement): no integration, so it never winds up, and what it holds
        fades out (time constant ``transition_time``): it may have wound up before the node
        heard of it, and a correction learned before a trip is stale after it."""
        self._params[k.P_HOLD_INTEGRATOR] = 1.0 if hold else 0.0

    def set_engagement(self, state: str) -> None:
        """The driver's engagement state (:mod:`haptic_common.engagement`). Unless
        ``engaged`` (:func:`~haptic_common.engagement.integrator_may_run`) the integrator is
        held (:meth:`hold_integrator`) and the estimate-driven dynamics terms ramp out over
        ``transition_time``; the time
        spent ``engaging`` or ``fading`` is counted. Once ``engaged`` the integrator runs and
        those terms come back after that time times ``motion_settle_ratio``, over that time
        times ``motion_ramp_ratio`` (module docstring)."""
        if state not in ENGAGEMENT_STATES:
            raise ValueError(f'engagement must be one of {ENGAGEMENT_STATES}, got {state!r}')
        engaged = integrator_may_run(state)
        was_engaged = integrator_may_run(self._engagement)
        if engaged and not was_engaged:
            self._engaged_s = 0.0
        elif was_engaged and not engaged:
            self._ramped_s = 0.0
        self._engagement = state
        self.hold_integrator(not engaged)

    def set_strategy(self, strategy: str) -> None:
        """Switch strategy; the output ramps over ``transition_time`` (bumpless)."""
        self.update_config(strategy=strategy)

    # -- inputs --------------------------------------------------------------------------

    def set_reference(self, wrench_tcp, time: float) -> bool:
        """Store Fe (6,) at the TCP received at ``time`` [s]; False (counted) if not finite."""
        for value in wrench_tcp:
            if not math.isfinite(value):
                self.stats.reject(REJECT_REFERENCE)
                return False
        self.reference[:] = wrench_tcp
        self._reference_time = time
        return True

    def reference_age(self, time: float) -> float:
        return time - self._reference_time

    # -- the cycle -----------------------------------------------------------------------

    def zero_output(self) -> None:
        """Safe output: zero current, integrator cleared."""
        self.current_command[:] = 0.0
        self.integrator[:] = 0.0
        self.stats.zero_current += 1

    def _ramp(self, index: int, target: float, step: float) -> None:
        value = self.weights[index]
        if value < target:
            value = min(target, value + step)
        elif value > target:
            value = max(target, value - step)
        self.weights[index] = value

    def step(self, time: float, legs, currents, now: float | None = None) -> bool:
        """One cycle for the sample (time [s], leg positions [m], measured currents [A]).

        ``time`` is the sample stamp (periods for the estimator); ``now`` the clock that
        :meth:`set_reference` times were taken on (defaults to ``time``). ``legs``/``currents``
        are any 6-element float buffers. Returns True when a command was computed; False when
        the sample was rejected (the command is then zero current).
        """
        stats = self.stats
        stats.cycles += 1
        self._legs[:] = legs
        self._current[:] = currents

        last = self._last_time
        self._last_time = time
        estimator = self.estimator
        if last is None:
            dt = 1e-3
            estimator.initialised = False
        else:
            dt = time - last
            if not 0.0 < dt <= self.config.max_period:
                stats.reject(REJECT_BAD_DT)
                estimator.initialised = False
                dt = 1e-3

        # Weights: stale reference fades out, strategy contributions ramp towards targets.
        c = self.config
        weights = self.weights
        age = (time if now is None else now) - self._reference_time
        target = 1.0 if age <= c.reference_timeout else 0.0
        if weights[k.W_REFERENCE] != target:
            self._ramp(k.W_REFERENCE, target, dt / max(c.reference_fade_time, 1e-9))
        targets = self._targets
        if (weights[k.W_GRAVITY] != targets[0] or weights[k.W_DYNAMICS] != targets[1]
                or weights[k.W_PI] != targets[2]):
            ramp = dt / max(c.transition_time, 1e-9)
            for index, goal in zip(_WEIGHT_INDEX, targets, strict=True):
                self._ramp(index, goal, ramp)
        engagement = self._engagement
        if engagement == ENGAGED:
            self._engaged_s += dt
            ramped = self._ramped_s
            if weights[k.W_MOTION] < 1.0 and self._engaged_s >= c.motion_settle_ratio * ramped:
                ramp_s = max(c.motion_ramp_ratio * ramped, c.transition_time, 1e-9)
                self._ramp(k.W_MOTION, 1.0, dt / ramp_s)
        else:
            if engagement != DISENGAGED:
                self._ramped_s += dt
            if weights[k.W_MOTION] > 0.0:
                self._ramp(k.W_MOTION, 0.0, dt / max(c.transition_time, 1e-9))

        p = self._params
        p[k.P_DT] = dt
        if abs(dt - self._gain_dt) > GAIN_PERIOD_TOLERANCE * self._gain_dt:
            self._set_period(dt)
        p[k.P_EST_RESET] = 0.0 if estimator.initialised else 1.0
        status = k.fused_step(self._vec, self._geo, self._inert, self._poses, estimator.state,
                              self._leg_mass_inv, p, weights, self.jacobian, self._work6,
                              self._work7, self.tcp_pose)
        self.status = status
        if status == 0:
            estimator.initialised = True
            return True
        return self._account(status)

    def _account(self, status: int) -> bool:
        stats = self.stats
        if status & k.S_LEGS_NONFINITE:
            stats.reject(REJECT_LEGS_NONFINITE)
        if status & k.S_CURRENTS_NONFINITE:
            stats.reject(REJECT_CURRENT_NONFINITE)
        if status & k.S_FK_FAILED:
            stats.fk_failures += 1
        if status & k.S_WRENCH_LIMITED:
            stats.wrench_limited += 1
        if status & k.S_CURRENT_LIMITED:
            stats.current_limited += 1
        if status & k.S_DERATED:
            stats.derated += 1
        if status & k.S_STROKE_WALL:
            stats.stroke_wall += 1
        if status & k.S_WORKSPACE_WALL:
            stats.workspace_wall += 1
        if status & k.S_ZERO:
            stats.zero_current += 1
            for bit, cause in ZERO_CAUSES:
                if status & bit:
                    stats.zero_causes[cause] = stats.zero_causes.get(cause, 0) + 1
            if not status & (k.S_LEGS_NONFINITE | k.S_CURRENTS_NONFINITE):
                self.estimator.initialised = False
            return False
        self.estimator.initialised = True
        return True
