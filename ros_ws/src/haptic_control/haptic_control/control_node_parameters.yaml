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
  estimator_bandwidth_hz:
    type: double
    default_value: 40.0
    description: 'Hz, pole frequency of the alpha-beta-gamma leg estimator'
    validation:
      bounds<>: [1.0, 300.0]
  accel_cutoff_hz:
    type: double
    default_value: 30.0
    description: 'Hz, extra first-order low-pass on the acceleration estimate'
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
    default_value: 0.25
    description: >-
      scale of the inertia term M X_dd of eq. (15); with the hand attached, > ~0.7 destabilises
      (README)
    validation:
      bounds<>: [0.0, 1.5]
  friction_compensation:
    type: double
    default_value: 1.0
    description: 'scale of the friction terms of ff() (1 = model values)'
    validation:
      bounds<>: [0.0, 1.5]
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
