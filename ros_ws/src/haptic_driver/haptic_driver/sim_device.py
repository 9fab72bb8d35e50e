"""The simulated device plant (ROS-free): MuJoCo mechanism, motors, amplifiers, sensors, hand.

One :meth:`SimulatedDevice.step` is one control period (nominally 1 ms): the six motor current
set-points are held for the period while the plant advances ``period / timestep`` substeps
(10 at the default 0.1 ms, i.e. 10 kHz). Per substep:

* **Amplifiers and motors** (per leg): ``V = gain (i_set - i)`` clipped to the supply,
  ``L di/dt = V - R i - Ke w`` with ``w = q_dot / r`` held over the substep. The ODE is linear
  between saturation boundaries and solved exactly, boundary crossings included
  (:func:`haptic_driver._sim_kernels.amplifier_current`): the electrical time constant
  ``L / (gain + R)`` = 16 us is shorter than a substep, an explicit step would be unstable.
  The actuator force is ``Kt / r`` times the current *averaged* over the substep. So the
  current falls short of the set-point by the amplifier's static gain gain/(gain+R) = 0.94,
  by back-EMF at speed, and by the voltage limit during fast changes, as a real one does.
  Disabled: the amplifier output is open, no current flows.
* **The plant is not the nominal device**: ``SimConfig.plant`` (config/driver.yaml,
  ``sim.plant``; :mod:`haptic_driver.plant`) perturbs masses, attachment points, motor
  constants, amplifier gains and friction per leg; MuJoCo simulates that device, the caller's
  :class:`~haptic_model.device.DeviceModel` only gives the home pose and references.
* **Friction** per leg and direction: MuJoCo ``frictionloss`` (the symmetric Coulomb level)
  and ``damping`` (the symmetric viscous level) on the slide joints, plus the asymmetric
  parts as actuator force in the substep kernel (a constant (up - down) / 2 and
  (up - down) / 2 |v|), which together give exactly the lifting and lowering friction with
  stiction between them. Coulomb friction is a constraint of MuJoCo's solver (true stiction, no
  chattering, no stiff tanh to integrate), viscous damping is integrated implicitly by
  ``implicitfast``; both are stable at any value. (A tanh-smoothed Coulomb force with 2 mm/s
  width would be a stiff explicit term -- 0.4 N / 2 mm/s = 200 N s/m -- and would let the
  device creep under sub-friction loads; the controller's model keeps the tanh, a realistic
  mismatch.)
* **Hand** (haptic_model.user): its mass and inertia (times the grip) are welded to the
  platform at the TCP (gravity-compensated: the arm carries the hand); its spring-damper to the
  intended pose is applied as ``xfrc_applied`` on the platform, re-expressed about the
  platform CoM. The wrench is updated every substep from the current state (explicit in the
  hand force, at 10 kHz): with kh = 14 N/mm, dh = 1.5 N s/mm on a tool whose smallest
  effective mass at the TCP is 0.85 kg (0.80 kg of mechanism at home + the hand),
  h dh / m = 0.18 and h sqrt(kh / m) = 0.013, well inside the stability region of the
  semi-implicit Euler step (the rotational terms are smaller still: dr / I = 5 /s);
  test_sim_device checks it against a 10x finer step and for passivity.
* **Sensors** (once per period, at its end): leg positions quantised to the encoder resolution
  (nearest count); velocities either the difference of consecutive quantised positions over
  the period (default, what an encoder board does; resolution 0.01 m/s at 1 kHz) or the true
  ones; currents with a constant per-leg offset and Gaussian noise (seeded).

Ground truth per period: the TCP pose (4x4, base frame) at the end of the period and the wrench
the tool exerted on the hand averaged over the period (at the TCP, base frame):
``felt = M_h (v_tcp(end) - v_tcp(start)) / T - mean(hand wrench)`` (rotational part with the
hand inertia), Newton on the hand mass integrated over the period -- what a force sensor
between hand and tool would read through a 1 kHz anti-aliasing filter.

Determinism: MuJoCo is deterministic and the noise uses ``numpy.random.default_rng(seed)``;
the same seed and the same set-point sequence give bit-identical samples.

Speed: with ``native_loop`` (default) the whole substep loop -- kernel, then MuJoCo's C
``mj_step`` called by its symbol -- is one compiled function, cached on disk like every
kernel, so no Python runs between substeps (bit-identical to the Python loop, which remains
as the fallback).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from haptic_common import yaml_text
from haptic_driver import _sim_kernels as kern
from haptic_driver.plant import PlantConfig, PlantConfigError, PlantParameters
from haptic_model.device import DeviceModel
from haptic_model.user import HandParameters, IntendedMotion, IntendedState

N_LEGS = 6
VELOCITY_SOURCES = ('difference', 'true')


class SimConfigError(ValueError):
    """An invalid simulator configuration value."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of the simulated device; see config/driver.yaml (section ``sim``) for units.

    ``plant`` says how the simulated device differs from the nominal device.yaml (masses,
    geometry, motors, amplifiers, friction per leg: :mod:`haptic_driver.plant`); the default
    here is the nominal device, the shipped driver.yaml describes a different one.
    """

    timestep_s: float = 1e-4
    integrator: str = 'implicitfast'
    encoder_resolution_m: float = 1e-5
    velocity_source: str = 'difference'
    current_noise_std_a: float = 0.002
    current_offset_a: tuple[float, ...] = (0.003, -0.002, 0.001, -0.003, 0.002, -0.001)
    plant: PlantConfig = PlantConfig()
    clip_setpoints: bool = True
    native_loop: bool = True
    hand_enabled: bool = True
    hand_parameters_file: str = 'user.yaml'
    motion_script_file: str = ''
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ('timestep_s', 'encoder_resolution_m'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0.0
            ):
                raise SimConfigError(f'sim.{name} must be a positive number, got {value!r}')
            object.__setattr__(self, name, float(value))
        if not (isinstance(self.current_noise_std_a, (int, float))
                and not isinstance(self.current_noise_std_a, bool)
                and math.isfinite(self.current_noise_std_a)
                and self.current_noise_std_a >= 0.0):
            raise SimConfigError('sim.current_noise_std_a must be a number >= 0')
        object.__setattr__(self, 'current_noise_std_a', float(self.current_noise_std_a))
        try:
            offset = tuple(float(v) for v in self.current_offset_a)
        except (TypeError, ValueError) as err:
            raise SimConfigError(f'sim.current_offset_a must be 6 numbers: {err}') from err
        if len(offset) != N_LEGS or not all(math.isfinite(v) for v in offset):
            raise SimConfigError('sim.current_offset_a must be 6 finite numbers')
        object.__setattr__(self, 'current_offset_a', offset)
        if not isinstance(self.plant, PlantConfig):
            try:
                object.__setattr__(self, 'plant', PlantConfig.from_dict(self.plant))
            except PlantConfigError as err:
                raise SimConfigError(str(err)) from err
        if self.velocity_source not in VELOCITY_SOURCES:
            raise SimConfigError(f'sim.velocity_source must be one of {VELOCITY_SOURCES}')
        from haptic_model.mujoco_model import INTEGRATORS

        if self.integrator not in INTEGRATORS:
            raise SimConfigError(f'sim.integrator must be one of {INTEGRATORS}')
        for name in ('clip_setpoints', 'hand_enabled', 'native_loop'):
            if not isinstance(getattr(self, name), bool):
                raise SimConfigError(f'sim.{name} must be true or false')
        for name in ('hand_parameters_file', 'motion_script_file'):
            if not isinstance(getattr(self, name), str):
                raise SimConfigError(f'sim.{name} must be a string')
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise SimConfigError('sim.seed must be an integer >= 0')

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SimConfig:
        """From the mapping under ``sim:`` (or its parent); unknown keys are errors."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise SimConfigError(f'sim configuration must be a mapping, got {type(data)}')
        if 'sim' in data and isinstance(data['sim'], Mapping):
            data = data['sim']
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise SimConfigError(f'unknown sim key(s): {", ".join(map(str, unknown))}')
        try:
            return cls(**dict(data))
        except PlantConfigError as err:
            raise SimConfigError(str(err)) from err

    @classmethod
    def from_yaml(cls, path: str | Path) -> SimConfig:
        try:
            data = yaml_text.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError) as err:
            raise SimConfigError(f'{path}: {err}') from err
        if isinstance(data, Mapping):
            data = data.get('sim')
        try:
            return cls.from_dict(data)
        except SimConfigError as err:
            raise SimConfigError(f'{path}: {err}') from err

    def to_dict(self) -> dict[str, Any]:
        """YAML-ready mapping of the ``sim:`` section (inverse of :meth:`from_dict`), e.g. to
        write a driver.yaml for a drawn plant (``{'sim': config.to_dict()}``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'plant':
                value = value.to_dict()
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out


@dataclass(frozen=True, eq=False)
class SimSample:
    """Output of one period (all arrays are private copies)."""

    time_s: float  # simulation time at the end of the period
    positions_m: np.ndarray  # (6,) encoder positions, quantised
    velocities_m_s: np.ndarray  # (6,) per SimConfig.velocity_source
    currents_a: np.ndarray  # (6,) measured motor currents (offset + noise)
    true_positions_m: np.ndarray  # (6,)
    true_velocities_m_s: np.ndarray  # (6,)
    true_currents_a: np.ndarray  # (6,)
    tcp_pose: np.ndarray  # (4, 4) true TCP pose, base frame
    platform_pose: np.ndarray  # (4, 4) true platform pose, base frame
    platform_twist: np.ndarray  # (6,) true [v, w] of the platform origin, base frame
    felt_wrench: np.ndarray  # (6,) wrench the tool exerts on the hand, at the TCP, base frame
    hand_wrench: np.ndarray  # (6,) mean wrench the hand applied to the tool over the period
    closure_error_m: float  # largest MuJoCo loop-closure error (model health)
    tcp_position_quaternion: np.ndarray  # (7,) tcp_pose as [x, y, z] m, [qx, qy, qz, qw]


def _intent_vector(start: IntendedState, end: IntendedState, out: np.ndarray) -> None:
    kern.pack_intent(out, start.position, start.velocity, start.angular_velocity,
                     start.active_force, float(start.grip), start.R, end.position, end.velocity,
                     end.angular_velocity, end.active_force, float(end.grip), end.R)


class SimulatedDevice:
    """The device plant; see the module docstring. Starts at the home pose, at rest.

    ``device`` is the nominal device; the simulated one is ``config.plant`` around it
    (:attr:`plant`, :attr:`plant_device`). ``hand`` None: nobody holds the tool (``motion`` is
    then ignored). ``hand`` given and ``motion`` None: the hand holds the tool still at the
    home pose. ``seed`` None uses ``config.seed``. For the device's own identification, with
    the hand absent: ``payload_mass_kg`` clamps a calibration mass (with weight) at the TCP;
    ``inverted`` turns the base upside down (gravity along +z of the base frame).
    :attr:`model` and :attr:`data` are the MuJoCo model and state.
    """

    def __init__(
        self,
        device: DeviceModel,
        config: SimConfig | None = None,
        hand: HandParameters | None = None,
        motion: IntendedMotion | None = None,
        seed: int | None = None,
        *,
        payload_mass_kg: float = 0.0,
        inverted: bool = False,
    ) -> None:
        import mujoco

        from haptic_model import mujoco_model as mm

        self._mujoco = mujoco
        self.device = device
        self.config = config = SimConfig() if config is None else config
        self.plant = plant = PlantParameters.from_device(device, config)
        # The mechanism MuJoCo simulates: the plant's own geometry and masses. ``device``
        # (nominal) only gives the home pose and the intended motion's reference.
        self.plant_device = plant.device
        self.hand = hand
        self.inverted = bool(inverted)
        self.payload_mass_kg = float(payload_mass_kg)
        if not (math.isfinite(self.payload_mass_kg) and self.payload_mass_kg >= 0.0):
            raise SimConfigError(f'payload_mass_kg must be >= 0, got {payload_mass_kg!r}')
        if hand is not None and self.payload_mass_kg > 0.0:
            raise SimConfigError('a calibration payload is hung at the TCP with the hand absent')
        home_tcp = device.home_tcp_position
        if hand is not None and motion is None:
            motion = IntendedMotion.hold(home_tcp, device.home_pose[:3, :3])
        self.motion = motion if hand is not None else None
        fc = 2.0 * config.timestep_s
        if hand is not None:
            tool_mass, tool_inertia, tool_gravity = hand.mass, hand.inertia, False
        else:
            # A calibration mass clamped at the TCP: it has weight (and a compact body's
            # inertia, a 20 mm sphere's).
            tool_mass, tool_gravity = self.payload_mass_kg, True
            tool_inertia = 0.4 * tool_mass * 0.01**2
        # Asymmetric friction = symmetric MuJoCo friction + a bias (kernel): see PlantParameters.
        self.model = mujoco.MjModel.from_xml_string(mm.build_mjcf(
            self.plant_device,
            timestep=config.timestep_s,
            integrator=config.integrator,
            extra_tool_mass=tool_mass,
            extra_tool_inertia=tool_inertia,
            extra_tool_gravity=tool_gravity,
            slider_damping=plant.viscous_symmetric,
            slider_frictionloss=plant.coulomb_symmetric,
        ))
        if self.inverted:
            # The base turned upside down: gravity along +z of the base frame.
            self.model.opt.gravity[:] = -self.model.opt.gravity
        # Stiff Coulomb friction constraint: time constant 2 substeps (MuJoCo's floor), so
        # the creep under sub-friction loads is negligible.
        self.model.dof_solref[:, 0] = fc
        self.model.dof_solimp[:, 0] = 0.99
        self.model.dof_solimp[:, 1] = 0.9999
        self.data = mujoco.MjData(self.model)
        # The arrays the kernels work on, taken once: each attribute access of the bindings
        # builds a new numpy view (~1 us), and the buffers of one MjData never move.
        data = self.data
        self._views = (data.qpos, data.qvel, data.ctrl, data.xfrc_applied)
        self._site_xpos = data.site_xpos
        self._addresses = (self.model._address, data._address)
        self.index = mm.model_index(self.model)
        self._mm = mm
        self._rng = np.random.default_rng(config.seed if seed is None else seed)
        work = np.zeros(kern.WORK_SIZE)
        work[kern.W_MOTOR:kern.W_MOTOR + 6 * kern.MOTOR_PARAMETERS] = plant.motor_block().ravel()
        work[kern.W_FRICTION_BIAS:kern.W_FRICTION_BIAS + 6] = plant.coulomb_bias
        work[kern.W_VISCOUS_ASYMMETRY:kern.W_VISCOUS_ASYMMETRY + 6] = plant.viscous_asymmetry
        work[kern.W_TCP_OFFSET:kern.W_TCP_OFFSET + 3] = device.tcp_offset
        work[kern.W_COM:kern.W_COM + 3] = device.platform_com
        work[kern.W_TIMESTEP] = self.model.opt.timestep
        self._work = work
        # Views into the work vector (state the kernel updates in place).
        self._currents = work[kern.W_CURRENTS:kern.W_CURRENTS + N_LEGS]
        self._setpoints = work[kern.W_SETPOINTS:kern.W_SETPOINTS + N_LEGS]
        self._wrench_sum = work[kern.W_WRENCH_SUM:kern.W_WRENCH_SUM + 6]
        self._intent = work[kern.W_INTENT:kern.W_INTENT + kern.INTENT_SIZE]
        self._tcp = np.zeros(18)
        self._tcp_offset = np.array(device.tcp_offset, dtype=np.float64)
        ints = np.zeros(kern.INDEX_SIZE, dtype=np.int64)
        ints[kern.X_SLIDE_DOF:kern.X_SLIDE_DOF + 6] = self.index.slide_dof
        ints[kern.X_ACTUATORS:kern.X_ACTUATORS + 6] = self.index.actuators
        ints[kern.X_PLATFORM_BODY] = self.index.platform_body
        ints[kern.X_FREE_QPOS] = self.index.free_qpos
        ints[kern.X_FREE_DOF] = self.index.free_dof
        self._ints = ints
        self._slide_dof = np.array(self.index.slide_dof)
        self._ends = np.array(self.index.link_end_sites, dtype=np.int64)
        self._joints = np.array(self.index.platform_joint_sites, dtype=np.int64)
        self._intent_key: tuple[int, int] | None = None
        self._slide_qpos = np.array(self.index.slide_qpos, dtype=np.int64)
        self._out = np.zeros(kern.OUTPUT_SIZE)
        self._no_noise = np.zeros(N_LEGS)
        if hand is not None:
            work[kern.W_HAND:kern.W_HAND + kern.HAND_PARAMETERS] = (
                hand.stiffness, hand.damping, hand.rotational_stiffness,
                hand.rotational_damping)
            self._hand_mass, self._hand_inertia = hand.mass, hand.inertia
            self._grip_applied = 1.0
            work[kern.W_HAND_MASS] = hand.mass
            work[kern.W_HAND_INERTIA] = hand.inertia
        work[kern.W_HAS_HAND] = 1.0 if self.motion is not None else 0.0
        self._offset = np.array(config.current_offset_a)
        self._period_loop = kern.native_period_loop() if config.native_loop else None
        self.time_s = 0.0
        self._steps = 0
        self.reset()

    # -- state --------------------------------------------------------------------------------

    def reset(self, pose: np.ndarray | None = None, twist: np.ndarray | None = None) -> None:
        """Put the mechanism at ``pose`` (default home) moving with ``twist``; currents zero."""
        pose = self.device.home_pose if pose is None else pose
        self._mm.set_state(self.plant_device, self.model, self.data, pose, twist, self.index)
        self.data.ctrl[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        self._currents[:] = 0.0
        self._intent_key = None
        self._out[kern.O_LAST_ENCODER:kern.O_LAST_ENCODER + N_LEGS] = self._quantise(
            self.data.qpos[self._slide_qpos])
        self._state_start = self.motion.intended_state(self.time_s) if self.motion else None
        if self.motion is not None:
            self._set_grip(self._state_start.grip)

    def settle(self, duration_s: float, period_s: float = 1e-3) -> None:
        """Let the unpowered mechanism come to rest in the hand, then start the clock at 0.

        :meth:`reset` puts the device at home at rest with its weight not yet on the hand's
        spring; unpowered, it then drops into the hand over its first ~20 periods (felt steps
        of 2.6, 1.7, 1.1 N, ...), which a device that is already held never does. This runs
        ``duration_s`` of zero-current periods, each from the intended state at time 0 (a
        script is not advanced), then puts the clock, the step count and the intended motion
        back at 0; the measurement noise's random stream is left where it was."""
        if not (math.isfinite(duration_s) and duration_s >= 0.0):
            raise ValueError(f'duration_s must be finite and >= 0, got {duration_s!r}')
        rng_state = self._rng.bit_generator.state
        zeros = np.zeros(N_LEGS)
        for _ in range(round(duration_s / period_s)):
            self.step(zeros, period_s, enabled=False)
            self._restart_clock()
        self._restart_clock()
        self._rng.bit_generator.state = rng_state

    def _restart_clock(self) -> None:
        self._steps = 0
        self.time_s = 0.0
        self._intent_key = None
        if self.motion is not None:
            self._state_start = self.motion.intended_state(0.0)

    def _quantise(self, q: np.ndarray) -> np.ndarray:
        res = self.config.encoder_resolution_m
        return np.floor(q / res + 0.5) * res

    def _set_grip(self, grip: float) -> None:
        if grip == self._grip_applied:
            return
        body = self.index.tool_load_body
        self.model.body_mass[body] = self._hand_mass * grip
        self.model.body_inertia[body] = max(self._hand_inertia * grip, 1e-12)
        self._work[kern.W_HAND_MASS] = self._hand_mass * grip
        self._work[kern.W_HAND_INERTIA] = self._hand_inertia * grip
        self._grip_applied = grip

    @property
    def steps(self) -> int:
        return self._steps

    # -- one control period ---------------------------------------------------------------------

    def step(self, current_setpoints_a: np.ndarray, period_s: float = 1e-3,
             enabled: bool = True, *, then_setpoints_a: np.ndarray | None = None,
             then_after_s: float = 0.0) -> SimSample:
        """Hold the set-points [A] for ``period_s`` (a multiple of the timestep); sample.

        With ``then_setpoints_a``, those take over ``then_after_s`` into the period (rounded up
        to a timestep): a command that arrives during the period applies from then on.
        """
        mujoco = self._mujoco
        model, data = self.model, self.data
        h = model.opt.timestep
        n = round(period_s / h)
        if n < 1 or abs(n * h - period_s) > 1e-9 * period_s:
            raise ValueError(f'period {period_s} s is not a multiple of the timestep {h} s')
        work = self._work
        limit, clip = self.plant.max_current, self.config.clip_setpoints
        setpoints = np.asarray(current_setpoints_a, dtype=np.float64)
        if setpoints.shape != (N_LEGS,) or not kern.load_setpoints(
            setpoints, work, limit, clip, kern.W_SETPOINTS
        ):
            raise ValueError(f'set-points must be 6 finite currents, got {setpoints!r}')
        work[kern.W_SWITCH] = n  # never
        if then_setpoints_a is not None:
            later = np.asarray(then_setpoints_a, dtype=np.float64)
            if later.shape != (N_LEGS,) or not kern.load_setpoints(
                later, work, limit, clip, kern.W_NEXT_SETPOINTS
            ):
                raise ValueError(f'set-points must be 6 finite currents, got {later!r}')
            if not math.isfinite(then_after_s):
                raise ValueError(f'then_after_s must be finite, got {then_after_s!r}')
            work[kern.W_SWITCH] = min(max(math.ceil(then_after_s / h - 1e-9), 0), n)
        has_hand = self.motion is not None
        qpos, qvel, ctrl, xfrc = self._views
        ints = self._ints
        if has_hand:
            start = self._state_start
            end = self.motion.intended_state(self.time_s + period_s)
            # Holds return the same frozen state object: skip the unchanged update.
            key = (id(start), id(end))
            if key != self._intent_key or start is not end:
                _intent_vector(start, end, self._intent)
                self._intent_key = key
            self._set_grip(0.5 * (start.grip + end.grip))
            self._state_start = end
        kern.begin_period(qpos, qvel, work, ints)
        work[kern.W_ENABLED] = 1.0 if enabled else 0.0
        work[kern.W_SUBSTEPS] = n
        if self._period_loop is not None:
            self._period_loop(*self._addresses, qpos, qvel, ctrl, xfrc, work, ints, n)
        else:
            fraction, substep, mj_step = kern.W_FRACTION, kern.substep, mujoco.mj_step
            for j in range(n):
                work[fraction] = j / n
                kern.switch_setpoints(work, j)
                substep(qpos, qvel, ctrl, xfrc, work, ints)
                mj_step(model, data)
        self._steps += n
        # Time from the substep count: no drift from summing periods.
        self.time_s = self._steps * h
        return self._sample(period_s)

    def _sample(self, period_s: float) -> SimSample:
        config, out = self.config, self._out
        std = config.current_noise_std_a
        noise = self._rng.normal(0.0, std, N_LEGS) if std > 0.0 else self._no_noise
        qpos, qvel = self._views[:2]
        kern.finish_period(
            qpos, qvel, self._site_xpos, self._slide_qpos, self._ends, self._joints,
            self._work, self._ints, noise, self._offset, config.encoder_resolution_m, period_s,
            config.velocity_source == 'difference', out)
        buf = out.copy()  # one copy per sample; the fields are read-only views of it
        buf.setflags(write=False)
        return SimSample(
            time_s=self.time_s,
            positions_m=buf[kern.O_ENCODER:kern.O_ENCODER + N_LEGS],
            velocities_m_s=buf[kern.O_VELOCITY:kern.O_VELOCITY + N_LEGS],
            currents_a=buf[kern.O_MEASURED:kern.O_MEASURED + N_LEGS],
            true_positions_m=buf[kern.O_Q:kern.O_Q + N_LEGS],
            true_velocities_m_s=buf[kern.O_QD:kern.O_QD + N_LEGS],
            true_currents_a=buf[kern.O_CURRENT:kern.O_CURRENT + N_LEGS],
            tcp_pose=buf[kern.O_TCP:kern.O_TCP + 16].reshape(4, 4),
            platform_pose=buf[kern.O_PLATFORM:kern.O_PLATFORM + 16].reshape(4, 4),
            platform_twist=buf[kern.O_TWIST:kern.O_TWIST + 6],
            felt_wrench=buf[kern.O_FELT:kern.O_FELT + 6],
            hand_wrench=buf[kern.O_HAND:kern.O_HAND + 6],
            closure_error_m=float(buf[kern.O_CLOSURE]),
            tcp_position_quaternion=buf[kern.O_TCP_XYZQ:kern.O_TCP_XYZQ + 7],
        )

    def mechanical_energy(self, include_hand_spring: bool = True) -> float:
        """Kinetic + gravitational energy of the mechanism [J] (+ the hand's spring energy)."""
        mujoco = self._mujoco
        model, data = self.model, self.data
        saved = model.opt.enableflags
        model.opt.enableflags = saved | int(mujoco.mjtEnableBit.mjENBL_ENERGY)
        mujoco.mj_forward(model, data)
        model.opt.enableflags = saved
        energy = float(data.energy[0] + data.energy[1])
        if include_hand_spring and self.motion is not None:
            state = self._state_start
            kern.tcp_state(data.qpos, data.qvel, self.index.free_qpos, self.index.free_dof,
                           self._tcp_offset, self._tcp)
            dp = state.position - self._tcp[:3]
            R = self._tcp[9:].reshape(3, 3)
            err = np.empty(3)
            kern.rotation_log(np.ascontiguousarray(state.R @ R.T), err)
            energy += state.grip * 0.5 * (self.hand.stiffness * float(dp @ dp)
                                          + self.hand.rotational_stiffness * float(err @ err))
        return energy


def load_hand_and_motion(
    device: DeviceModel, config: SimConfig, config_dir: str | Path
) -> tuple[HandParameters | None, IntendedMotion | None]:
    """Hand parameters and intended motion named by ``config`` (files in ``config_dir``)."""
    if not config.hand_enabled:
        return None, None
    config_dir = Path(config_dir)
    hand = HandParameters()
    if config.hand_parameters_file:
        hand = HandParameters.from_yaml(config_dir / config.hand_parameters_file)
    home_R = device.home_pose[:3, :3]
    if config.motion_script_file:
        motion = IntendedMotion.from_yaml(config_dir / config.motion_script_file,
                                          device.home_tcp_position, home_R)
    else:
        motion = IntendedMotion.hold(device.home_tcp_position, home_R)
    return hand, motion


__all__ = [
    'PlantConfig',
    'PlantParameters',
    'SimConfig',
    'SimConfigError',
    'SimSample',
    'SimulatedDevice',
    'load_hand_and_motion',
]
