# Every parameter of control_node, declared once (type, default, description, read-only,
# range, choices), in generate_parameter_library's schema: haptic_common.parameter_spec reads
# it for the node (descriptors, `ros2 param describe`) and for ControllerConfig's defaults.
# SI units. "paper" = the seed paper (shared/seed), section 4 and Fig. 7; "README" = the
# controller section of the top-level README.
control_node:
  strategy:
    type: string
    default_value: 'computed_torque_pi'
    description: >-
      control strategy of the paper's experiment (sec. 5); switchable at run time, bumpless over
      transition_time
    validation:
      one_of<>: [[open_loop, gravity_compensation, computed_torque, computed_torque_pi]]
  transition_time:
    type: double
    default_value: 0.05
    description: 's, ramp of feed-forward/PI weights on a strategy change'
    validation:
      bounds<>: [0.0, 2.0]
  motion_settle_ratio:
    type: double
    default_value: 0.3
    description: >-
      once the driver reports engaged (after a start, a restart of any node, a watchdog trip),
      the dynamics terms fed by the velocity and acceleration estimates (inertia, virtual
      damping, friction but its constant part, back-EMF) stay out this many times as long as
      the driver was ramping its output (engaging, fading): the tool creeps on after the
      driver's force ramp (the hand's damper), and each 0.01 mm encoder count would kick those
      terms by ~0.15 A on one leg (README, issue 13); 0.3 s after the default 1 s ramp
    validation:
      bounds<>: [0.0, 10.0]
  motion_ramp_ratio:
    type: double
    default_value: 1.0
    description: >-
      then those terms ramp in over this many times as long as the driver was ramping (at least
      transition_time; out again over transition_time whenever the driver is not engaged)
    validation:
      bounds<>: [0.0, 10.0]
  estimator:
    type: string
    default_value: 'force_observer'
    description: >-
      leg estimator (0.01 mm encoders at 1 kHz): force_observer takes the measured actuator
      force as an input, so only what the motors do not cause is estimated from the positions;
      alpha_beta_gamma estimates everything from the positions (README "Estimation")
    validation:
      one_of<>: [[force_observer, alpha_beta_gamma]]
  estimator_bandwidth_hz:
    type: double
    default_value: 150.0
    description: >-
      Hz, triple pole of the leg estimator (exp(-2 pi f T)); with the force observer 150 Hz
      keeps the loop's lag small enough for inertia_compensation (python -m
      haptic_model.stability)
    validation:
      bounds<>: [1.0, 300.0]
  accel_cutoff_hz:
    type: double
    default_value: 40.0
    description: >-
      Hz, first-order low-pass on the acceleration estimate (the observer's whole estimate): it
      bounds how fast the inertia compensation feeds the estimate back as force
    validation:
      bounds<>: [1.0, 500.0]
  current_filter_hz:
    type: double
    default_value: 200.0
    description: 'Hz, low-pass of the measured currents (Fm of Fig. 7)'
    validation:
      bounds<>: [1.0, 500.0]
  kp:
    type: double
    default_value: 0.3
    description: 'A/A, proportional gain of the per-actuator current PI'
    validation:
      bounds<>: [0.0, 5.0]
  ki:
    type: double
    default_value: 150.0
    description: '1/s, integral gain of the current PI'
    validation:
      bounds<>: [0.0, 2000.0]
  integrator_limit:
    type: double
    default_value: 2.0
    description: 'A, clamp of each PI integrator (anti-windup)'
    validation:
      bounds<>: [0.0, 8.0]
  inertia_compensation:
    type: double
    default_value: 0.85
    description: >-
      scale of the inertia term M X_dd of eq. (15) along the TCP's translations. Full (1.0) is
      not stable with the light grip of hands.yaml at 1 kHz (largest stable scale 0.88 along
      x and y at a period of command delay, 0.91 in lockstep; z 0.91 / 0.92); 0.85 keeps
      3 % / 6 % of margin there and 13 % with a released hand, and brings the apparent mass
      below 30 % of open loop's along x and y (python -m haptic_model.stability, README)
    validation:
      bounds<>: [0.0, 1.5]
  rotational_inertia_compensation:
    type: double
    default_value: 0.8
    description: >-
      scale of M X_dd along the rotations about the TCP: full (1.0) is not stable with the
      firm grip at a period of delay (largest stable scale 0.91) nor with user.yaml's grip,
      stiff but little damped in rotation (0.84 with rotational_virtual_damping 0.03, README)
    validation:
      bounds<>: [0.0, 1.5]
  friction_compensation:
    type: double
    default_value: 0.6
    description: >-
      scale of the friction that opposes the motion in ff() (Coulomb and viscous, calibrated
      values; the constant part of asymmetric Coulomb friction is compensated in full): 0.4 of
      it stays, more than the weight an uncalibrated model misses on the shipped plant (~0.66
      N along z), so a released device comes to rest instead of sliding (README)
    validation:
      bounds<>: [0.0, 1.5]
  friction_dead_band:
    type: double
    default_value: 0.003
    description: >-
      m/s, leg speed below which no Coulomb feed-forward acts out of contact: near rest its
      slope (~100 N s/m a leg) would pump a stick-slip limit cycle with the estimate's noise;
      the legs' stiction holds the rest
    validation:
      bounds<>: [0.0, 0.1]
  friction_play:
    type: double
    default_value: 3.0e-5
    description: >-
      m, leg travel over which the contact Coulomb feed-forward (contact_friction_memory)
      reverses after the leg reverses
      (a play operator on the encoder position: it keeps the direction the leg last moved, also
      at rest, and needs no speed estimate)
    validation:
      bounds<>: [1.0e-6, 0.01]
  contact_friction_memory:
    type: bool
    default_value: true
    description: >-
      in contact with a virtual object the Coulomb feed-forward (friction_compensation of the
      calibrated level) takes the direction each leg last moved (friction_play) instead of the
      leg speed, which is ~0 while a push is held: the stiction then holds less of the push
      (README "Contact and friction"); false: the speed law also in contact
  back_emf_compensation:
    type: double
    default_value: 1.0
    description: 'scale of the back-EMF term of ff()'
    validation:
      bounds<>: [0.0, 1.5]
  gravity_compensation:
    type: bool
    default_value: true
    description: 'include G(X) of eq. (15) in the feed-forward'
  virtual_damping:
    type: double
    default_value: 10.0
    description: >-
      N s/m, damping of the TCP velocity (a dynamics term): what a light grip needs at the
      loop's delay once the device's own (friction, back-EMF, ~45 N s/m along z) is compensated
      (python -m haptic_model.stability)
    validation:
      bounds<>: [0.0, 500.0]
  rotational_virtual_damping:
    type: double
    default_value: 0.03
    description: >-
      N m s/rad, damping of the TCP angular velocity: a grip stiff but little damped in
      rotation (user.yaml: 2 N m/rad, 0.02 N m s/rad) leaves an 8 Hz rz mode that 0.8 of
      rotational inertia compensation destabilises with 0.01 (largest stable scale 0.77);
      0.03 raises it to 0.84 (python -m haptic_model.stability, README); it also helps a
      released device stop turning
    validation:
      bounds<>: [0.0, 10.0]
  contact_force_threshold:
    type: double
    default_value: 0.1
    description: >-
      N, reference force that means contact with a virtual object: the inertia compensation and
      the compensation of the device's viscous friction and back-EMF are off at once (a stiff
      object on a device without its inertia and damping is unstable: Z-width ~3 N/mm with
      them, ~90 N/mm without, haptic_model.stability)
    validation:
      bounds<>: [0.0, 100.0]
  contact_torque_threshold:
    type: double
    default_value: 0.005
    description: 'N m, reference torque that means contact (the shaft of the drill)'
    validation:
      bounds<>: [0.0, 10.0]
  contact_return_time:
    type: double
    default_value: 0.1
    description: 's, after a contact those compensations ramp back in over this'
    validation:
      bounds<>: [0.0, 5.0]
  max_current:
    type: double
    default_value: 6.0
    description: >-
      A, current vector scaled so that no |i| exceeds this (capped by device amplifier.max_current)
    validation:
      bounds<>: [0.0, 8.0]
  max_force:
    type: double
    default_value: 25.0
    description: 'N, reference force limit at the TCP (whole wrench scaled)'
    validation:
      bounds<>: [0.0, 100.0]
  max_torque:
    type: double
    default_value: 1.5
    description: 'N m, reference torque limit (whole wrench scaled)'
    validation:
      bounds<>: [0.0, 10.0]
  singularity_low:
    type: double
    default_value: 0.02
    description: >-
      inverse condition number of the scaled Jacobian at which forces are fully derated
    validation:
      bounds<>: [0.0, 1.0]
  singularity_high:
    type: double
    default_value: 0.06
    description: 'inverse condition number above which forces are not derated'
    validation:
      bounds<>: [0.0, 1.0]
  stroke_margin:
    type: double
    default_value: 0.005
    description: 'm, soft-wall zone inside each stroke end'
    validation:
      bounds<>: [0.0, 0.03]
  stroke_stiffness:
    type: double
    default_value: 4000.0
    description: 'N/m, stroke soft-wall spring per leg'
    validation:
      bounds<>: [0.0, 50000.0]
  stroke_damping:
    type: double
    default_value: 30.0
    description: 'N s/m, stroke soft-wall damper per leg'
    validation:
      bounds<>: [0.0, 500.0]
  workspace_radius:
    type: double
    default_value: 0.045
    description: 'm, TCP workspace sphere about the home TCP'
    validation:
      bounds<>: [0.001, 0.2]
  workspace_stiffness:
    type: double
    default_value: 2000.0
    description: 'N/m, workspace soft-wall spring'
    validation:
      bounds<>: [0.0, 50000.0]
  workspace_damping:
    type: double
    default_value: 20.0
    description: 'N s/m, workspace soft-wall damper'
    validation:
      bounds<>: [0.0, 500.0]
  reference_timeout:
    type: double
    default_value: 0.02
    description: 's, servo_cf older than this is stale and fades out'
    validation:
      bounds<>: [0.0, 10.0]
  reference_fade_time:
    type: double
    default_value: 0.05
    description: 's, ramp of the reference to zero when stale (and back)'
    validation:
      bounds<>: [0.0, 5.0]
  fk_tolerance:
    type: double
    default_value: 1.0e-9
    description: 'm, forward-kinematics leg residual tolerance'
    validation:
      bounds<>: [1.0e-13, 1.0e-5]
  fk_max_iterations:
    type: int
    default_value: 20
    description: 'Newton iterations allowed per cycle'
    validation:
      bounds<>: [1, 100]
  max_period:
    type: double
    default_value: 0.05
    description: 's, longer gaps between leg_states re-initialise the estimator'
    validation:
      bounds<>: [0.002, 10.0]
  device_config:
    type: string
    default_value: ''
    description: 'path of device.yaml; empty = the installed config/device.yaml'
    read_only: true
  calibration_file:
    type: string
    default_value: ''
    description: >-
      the device's calibration (force constant, amplifier static gain, current-sensor zero,
      friction and back-EMF per leg, haptic_model.calibration) as written by python -m
      haptic_driver.identification; empty = haptic_control's installed config/calibration.yaml
      (identified on the default simulated device); "nominal" = device.yaml's values (an
      uncalibrated device)
    read_only: true
  stamp_tolerance:
    type: double
    default_value: 1.0
    description: >-
      s: a leg_states or servo_cf stamp later than the local clock (system time, or /clock with
      use_sim_time) by more than this is rejected as future; a servo_cf stamp older than the
      newest sample by more than this as stale (haptic_common.validation)
    read_only: true
    validation:
      bounds<>: [0.001, 1000000.0]
  sync_servo_cf:
    type: bool
    default_value: false
    description: >-
      lockstep: before a cycle wait (bounded) for the servo_cf whose stamp equals the previous
      measured_cp stamp
  sync_timeout:
    type: double
    default_value: 0.05
    description: 's wall time, longest wait for the matching servo_cf'
    validation:
      bounds<>: [0.0, 5.0]
  diagnostics_period:
    type: double
    default_value: 1.0
    description: 's, period of /diagnostics'
    validation:
      bounds<>: [0.05, 60.0]
  realtime_priority:
    type: int
    default_value: 5
    description: >-
      SCHED_FIFO priority of the whole process (DDS threads included), set at start, with wall-
      clock time only (ignored with use_sim_time); match the driver's communication_priority; 0 =
      normal scheduling
    read_only: true
    validation:
      bounds<>: [0, 99]
  cpu_affinity:
    type: string
    default_value: ''
    description: >-
      CPUs of the whole process, set at start with wall-clock time only ('1', '0,2-3' as taskset
      -c writes them; 'last' = the highest-numbered CPU it may use; '' = inherited, every CPU);
      the same as the driver's cpu_affinity keeps the round trip driver -> control -> driver on
      one core
    read_only: true
