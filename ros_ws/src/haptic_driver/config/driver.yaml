# The simulated device plant (haptic_driver.sim_device.SimConfig). SI units (REP 103).
# The simulated device is a DIFFERENT device from the nominal one (haptic_model's
# config/device.yaml) that the controller uses: `plant:` below says how it differs
# (haptic_driver.plant.PlantConfig; scales multiply device.yaml's values, offsets add to its
# attachment points). The controller knows this device only through device.yaml and the
# calibration identified on it (haptic_control's config/calibration.yaml, `make identify`).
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
  current_offset_a: [0.012, -0.008, 0.005, -0.015, 0.009, -0.004]
                                  # A, constant current-sensor offset per leg (our estimate: a
                                  #   shunt amplifier's 25 uV input offset over 10 mOhm is
                                  #   2.5 mA, plus an uncalibrated ADC zero of a few LSB at
                                  #   3.9 mA each for a 12-bit +-8 A range); sensor only, the
                                  #   amplifier regulates the true current
  plant:
    # --- masses (x device.yaml inertia / motor.rotor_inertia) ---
    platform_mass_scale: 1.06     # screws of the six universal-joint clamps and the handpiece
                                  #   adapter are not in the 0.1 kg of Table I: +6 g
    platform_inertia_scale: 1.08  # the same parts sit at the rim (55 mm): more than pro rata
    link_mass_scale: 0.96         # links and their transverse inertia: carbon tube wall
                                  #   tolerance (+-0.05 mm on a 0.5 mm wall) and end-fitting glue
    slider_mass_scale: 1.05       # cable clamp, its screws and bearing grease on the carriage:
                                  #   +7 g over the 135 g of Table I
    rotor_inertia_scale: 1.04     # what turns with the rotor: the capstan drum (aluminium,
                                  #   6 mm radius, 10 mm long: 0.6 g cm^2) and its clamp hub
                                  #   (~5 g cm^2) add ~4 % to the rotor's 142 g cm^2
    # --- motors and amplifiers ---
    torque_constant_scale: [1.031, 0.962, 1.048, 0.975, 1.012, 0.953]
                                  # per leg, x motor.torque_constant: motor-to-motor spread of
                                  #   the magnets; the datasheet value is nominal, +-5 % (the
                                  #   issue's figure) covers a batch. The back-EMF constant
                                  #   follows it (Ke = Kt in SI: the same magnet and winding)
    winding_resistance_scale: [1.07, 1.09, 1.06, 1.08, 1.07, 1.10]
                                  # per leg, x motor.winding_resistance: the datasheet gives
                                  #   it at 25 C; copper at +15..25 K in use is +6..10 %
                                  #   (0.39 %/K), brush contact spread on top
    winding_inductance_scale: 1.0 # x motor.winding_inductance (sets the bandwidth only)
    amplifier_gain_scale: [0.82, 0.78, 0.86, 0.80, 0.84, 0.79]
                                  # per leg, x amplifier.gain: analogue amplifiers trimmed by
                                  #   hand below the design gain for a quiet current loop (our
                                  #   estimate, 14-22 % low). With the warm windings the static
                                  #   gain gain / (gain + R) is 0.921-0.929 per leg, where
                                  #   device.yaml predicts 0.942
    supply_voltage_scale: 1.0     # x amplifier.supply_voltage (a regulated 24 V supply)
    # --- friction per leg and direction (x friction.coulomb 0.40 N, friction.viscous 1.5) ---
    # Carriages of one linear-guide size differ by tens of percent in seal and preload
    # friction; lifting costs more than lowering because the cable's loaded strand (preload
    # plus the slider's load) runs onto the capstan in one direction only (our estimate,
    # +25..35 %). Coulomb: 0.46-0.58 N lifting, 0.35-0.45 N lowering.
    coulomb_up_scale: [1.35, 1.20, 1.45, 1.28, 1.15, 1.40]
    coulomb_down_scale: [1.05, 0.92, 1.12, 0.98, 0.88, 1.08]
    # Viscous: grease in guides and motor bearings at room temperature, stiffer than the
    # 1.5 N s/m estimate, again more when lifting: 1.65-2.1 N s/m up, 1.35-1.8 down.
    viscous_up_scale: [1.30, 1.15, 1.40, 1.22, 1.10, 1.35]
    viscous_down_scale: [1.10, 0.95, 1.20, 1.02, 0.90, 1.15]
    # --- geometry: attachment points off the drawing by a few tenths of a millimetre ---
    # Base points (spherical joint centres, base frame) [m]: guide mounting holes +-0.1 mm,
    # rail position and joint centre uncertainty; z also carries the encoder index (zero)
    # error of each leg.
    base_point_offsets_m:
      - [0.00021, -0.00013, 0.00030]
      - [-0.00017, 0.00024, -0.00022]
      - [0.00008, 0.00019, 0.00015]
      - [-0.00026, -0.00009, -0.00028]
      - [0.00014, -0.00022, 0.00011]
      - [-0.00005, 0.00016, -0.00018]
    # Platform points (universal joint centres, platform frame) [m]: the machined platform
    # holds them to +-0.05 mm, the joints' own centre error adds ~0.1 mm.
    platform_point_offsets_m:
      - [-0.00012, 0.00008, 0.00005]
      - [0.00009, -0.00015, -0.00007]
      - [0.00016, 0.00004, 0.00010]
      - [-0.00007, -0.00011, -0.00004]
      - [0.00003, 0.00013, 0.00008]
      - [-0.00014, -0.00006, -0.00009]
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
