# The simulated device plant (haptic_driver.sim_device.SimConfig). SI units (REP 103).
# The "true plant" motor, amplifier and friction values are config/device.yaml's; the *_scale
# factors below multiply them to model a mismatch between the controller's model and the plant
# (1.0 = the plant is exactly what device.yaml says).
sim:
  timestep_s: 1.0e-4              # s, MuJoCo step: 10 substeps per 1 ms period (10 kHz); with
                                  #   the hand coupling (kh 14 N/mm, dh 1.5 N s/mm) the TCP path
                                  #   is within 7e-4 and the felt force within 0.3 % of a 10x
                                  #   finer step (test_sim_device)
  integrator: implicitfast        # MuJoCo integrator: viscous friction implicit, one mj_step per
                                  #   substep (RK4 costs 4x; see haptic_model.mujoco_model)
  encoder_resolution_m: 1.0e-5    # m, leg encoder quantisation: 0.01 mm per count (brief)
  velocity_source: difference     # 'difference': quantised encoder difference / period (what an
                                  #   encoder board reports, 0.01 m/s resolution at 1 kHz);
                                  #   'true': the simulator's exact leg velocities
  current_noise_std_a: 0.002      # A, Gaussian current-sensor noise per sample (our estimate:
                                  #   ~0.03 % of the 8 A range, a 12-bit ADC behind a shunt amp)
  current_offset_a: [0.003, -0.002, 0.001, -0.003, 0.002, -0.001]
                                  # A, constant current-sensor offset per leg (our estimate,
                                  #   a few mA of uncalibrated zero error); sensor only, the
                                  #   amplifier regulates the true current
  torque_constant_scale: 1.0      # x device.yaml motor.torque_constant (plant Kt)
  back_emf_constant_scale: 1.0    # x motor.back_emf_constant (plant Ke)
  winding_resistance_scale: 1.0   # x motor.winding_resistance (e.g. 1.3 for a hot winding)
  winding_inductance_scale: 1.0   # x motor.winding_inductance
  amplifier_gain_scale: 1.0       # x amplifier.gain
  supply_voltage_scale: 1.0       # x amplifier.supply_voltage
  coulomb_friction_scale: 1.0     # x friction.coulomb (MuJoCo frictionloss on the slide joints)
  viscous_friction_scale: 1.0     # x friction.viscous (MuJoCo joint damping, implicit)
  actuator_mass_scale: 1.0        # x inertia.actuator_mass (slider + reflected rotor inertia)
  clip_setpoints: true            # clip set-points to +-amplifier.max_current (its input range)
  native_loop: true               # run the 10 substeps in one compiled loop calling MuJoCo's C
                                  #   mj_step (no Python between substeps, ~40 us less per 1 ms
                                  #   period, bit-identical); false: plain Python loop
  hand_enabled: true              # a simulated hand holds the tool (haptic_model.user)
  hand_parameters_file: user.yaml # hand impedance: next to this file, else haptic_model's config
  motion_script_file: ''          # intended-motion script (e.g. user_session.yaml); '' = hold
                                  #   the tool still at the home pose
  seed: 0                         # seed of the current-noise generator (same seed and
                                  #   set-points -> bit-identical samples)
