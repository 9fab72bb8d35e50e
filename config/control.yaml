# Parameters of haptic_control/control_node (ROS 2 params file: --ros-args --params-file this).
# SI units. "paper" = seed paper (shared/seed), section 4 and Fig. 7; "README" = the
# haptic_control README section on the controller; "device" = config/device.yaml.
control_node:
  ros__parameters:
    # --- strategy (paper sec. 5: open loop / computed torque / computed torque + force PI) ---
    strategy: computed_torque_pi    # open_loop | gravity_compensation | computed_torque |
                                    #   computed_torque_pi; switchable at run time
    transition_time: 0.05           # s, bumpless ramp of feed-forward and PI weights on a switch
    # --- leg state estimation (0.01 mm encoders at 1 kHz, paper sec. 5; README "Estimation") ---
    estimator: force_observer       # force_observer: the measured actuator force is an input,
                                    #   only what the motors do not cause is estimated (no lag
                                    #   for it); alpha_beta_gamma: from the positions alone
    estimator_bandwidth_hz: 150.0   # Hz, the estimator's triple pole (exp(-2 pi f T))
    accel_cutoff_hz: 40.0           # Hz, 1st-order low-pass of the acceleration estimate: bounds
                                    #   how fast the inertia compensation feeds it back
    # --- force loop (Fig. 7), per actuator in current space ---
    current_filter_hz: 200.0        # Hz, low-pass of the measured currents (the paper's Fm filter)
    kp: 0.3                         # A/A, proportional gain on i_des - LPF(i_measured)
    ki: 150.0                       # 1/s, integral gain (about 7 ms to remove a static error)
    integrator_limit: 2.0           # A, per-leg integrator clamp (anti-windup, with conditional
                                    #   integration while the current limit is active)
    # --- feed-forward, eq. (15): F = M X_dd + ff(X_d) + G ---
    inertia_compensation: 0.8       # scale of M X_dd along the TCP's translations. Full (1.0) is
                                    #   not stable with the light grip of config/hands.yaml at
                                    #   1 kHz, nor with a released hand once the model's mass is
                                    #   a few % high; 0.8 keeps >= 10 % margin on every hand
                                    #   (python -m haptic_model.stability, README)
    rotational_inertia_compensation: 0.8  # ... along its rotations (same argument)
    friction_compensation: 0.6      # scale of the friction terms of ff (calibration): 0.4 of the
                                    #   Coulomb friction stays (~1 N along z), more than the
                                    #   weight an uncalibrated model misses on the shipped plant
                                    #   (4 % mass, 2 % amplifier gain: ~0.66 N), so a released
                                    #   device comes to rest instead of sliding down (README)
    friction_dead_band: 0.003       # m/s: no Coulomb feed-forward below this leg speed; its
                                    #   slope there (~100 N s/m a leg) would pump a stick-slip
                                    #   limit cycle at rest with the estimate's noise
    back_emf_compensation: 1.0      # scale of the back-EMF current loss term of ff (device amp.)
    gravity_compensation: true      # include G(X)
    virtual_damping: 10.0           # N s/m at the TCP: the damping a light grip needs at the
                                    #   loop's delay once the device's own (friction, back-EMF,
                                    #   ~45 N s/m along z) is compensated (haptic_model.stability)
    rotational_virtual_damping: 0.04  # N m s/rad at the TCP, the same for rotations
    # --- contact: a stiff virtual object and a device without its inertia and damping are
    #     unstable (haptic_model.stability: released on the 50 N/mm wall, K_max ~3 N/mm with
    #     them compensated, 89 N/mm without) ---
    contact_force_threshold: 0.1    # N: a reference force above this means contact: inertia
                                    #   compensation and the compensation of the device's
                                    #   viscous friction and back-EMF off at once
    contact_torque_threshold: 0.005 # N m: the same for the reference torque (the shaft)
    contact_return_time: 0.1        # s: after contact they ramp back in over this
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
    calibration_file: ''            # the device's identified actuator constants (per leg Kt/r,
                                    #   amplifier static gain, sensor zero, friction, back-EMF);
                                    #   empty: the installed config/calibration.yaml (identified
                                    #   on the default simulated device, make identify);
                                    #   nominal = device.yaml's values, uncalibrated
    realtime_priority: 5            # SCHED_FIFO of the whole process with wall-clock time (the
                                    #   driver's communication_priority); ignored with
                                    #   use_sim_time; 0 = normal scheduling
