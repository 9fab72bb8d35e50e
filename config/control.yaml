# Parameters of haptic_control/control_node (ROS 2 params file: --ros-args --params-file this).
# SI units. "paper" = seed paper (shared/seed), section 4 and Fig. 7; "README" = the
# haptic_control README section on the controller; "device" = config/device.yaml.
control_node:
  ros__parameters:
    # --- strategy (paper sec. 5: open loop / computed torque / computed torque + force PI) ---
    strategy: computed_torque_pi    # open_loop | gravity_compensation | computed_torque |
                                    #   computed_torque_pi; switchable at run time
    transition_time: 0.05           # s, bumpless ramp of feed-forward and PI weights on a switch
    # --- leg state estimation (0.01 mm encoders at 1 kHz, paper sec. 5) ---
    estimator_bandwidth_hz: 40.0    # Hz, alpha-beta-gamma poles (all three at exp(-2 pi f T))
    accel_cutoff_hz: 30.0           # Hz, extra 1st-order low-pass of the acceleration estimate
    # --- force loop (Fig. 7), per actuator in current space ---
    current_filter_hz: 200.0        # Hz, low-pass of the measured currents (the paper's Fm filter)
    kp: 0.3                         # A/A, proportional gain on i_des - LPF(i_measured)
    ki: 150.0                       # 1/s, integral gain (about 7 ms to remove a static error)
    integrator_limit: 2.0           # A, per-leg integrator clamp (anti-windup, with conditional
                                    #   integration while the current limit is active)
    # --- feed-forward, eq. (15): F = M X_dd + ff(X_d) + G ---
    inertia_compensation: 0.25      # scale of M X_dd: with the PI loop, >= 0.4 drifts slowly in
                                    #   rotation (soft rotational grip) and > ~0.7 oscillates, by
                                    #   coupling with the lagged acceleration estimate (README)
    friction_compensation: 1.0      # scale of the friction terms of ff (device friction section)
    back_emf_compensation: 1.0      # scale of the back-EMF current loss term of ff (device amp.)
    gravity_compensation: true      # include G(X)
    # --- limits (whole vectors scaled, direction kept, counted in /diagnostics) ---
    max_current: 6.0                # A per motor; capped by device amplifier.max_current (8 A)
    max_force: 25.0                 # N, reference force at the TCP
    max_torque: 1.5                 # N m, reference torque at the TCP
    singularity_low: 0.02           # inverse condition number of J (angular cols / Rp): derate 0
    singularity_high: 0.06          #   ... and above this no derating (home: 0.42)
    # --- soft walls (passive spring + damper, only while penetrating) ---
    stroke_margin: 0.005            # m, wall zone inside each end of the 0..130 mm stroke
    stroke_stiffness: 4000.0        # N/m per leg (20 N at full margin depth)
    stroke_damping: 30.0            # N s/m per leg
    workspace_radius: 0.045         # m, TCP sphere about the home TCP (user_session: +-30/40 mm)
    workspace_stiffness: 2000.0     # N/m
    workspace_damping: 20.0         # N s/m
    # --- reference (servo_cf) ---
    reference_timeout: 0.02         # s, older servo_cf is stale (issue: default 20 ms)
    reference_fade_time: 0.05       # s, linear fade of the reference to zero (and back in)
    sync_servo_cf: false            # lockstep: wait for the servo_cf answering the last
                                    #   measured_cp before each cycle (deterministic full graph)
    sync_timeout: 0.05              # s wall time, bound of that wait
    # --- forward kinematics / housekeeping ---
    fk_tolerance: 1.0e-9            # m, Newton leg residual (warm start: 0-2 iterations)
    fk_max_iterations: 20           # per cycle, then a cold restart from home
    max_period: 0.05                # s, a longer gap between leg_states resets the estimator
    diagnostics_period: 1.0         # s, /diagnostics
    device_config: ''               # empty: the installed config/device.yaml
    calibration_file: nominal       # the device's identified actuator constants (per leg Kt/r,
                                    #   amplifier static gain, sensor zero, friction, back-EMF);
                                    #   nominal = device.yaml's values, uncalibrated
    realtime_priority: 5            # SCHED_FIFO of the whole process with wall-clock time (the
                                    #   driver's communication_priority); ignored with
                                    #   use_sim_time; 0 = normal scheduling
