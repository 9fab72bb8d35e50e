# The 6-PSU haptic device: geometry, masses, motors, friction. SI units throughout (REP 103):
# metres, kilograms, seconds, radians, newtons, amperes, volts, ohms, henries.
# Base frame: origin at the centre of the base circle, z up; gravity along -z.
# "Table I" = Table I of the seed paper (shared/seed), "issue 2" = the issue that fixed a value
# the paper does not give.
geometry:
  base_radius: 0.100              # m, circle of the actuator axes (not in the paper; issue 2)
  base_pair_half_angle: 0.17453292519943295  # rad (10 deg) of each leg about its pair centre (issue 2)
  base_pair_centres: [0.0, 2.0943951023931953, 4.1887902047863905]  # rad (0, 120, 240 deg)
  platform_radius: 0.055          # m, Rp (Table I)
  platform_pair_half_angle: 0.17453292519943295  # rad (10 deg), as on the base (issue 2)
  platform_pair_rotation: 1.0471975511965976  # rad (60 deg) platform pairs vs base pairs (sec. 2.1)
  link_length: 0.124              # m, proximal link lpli (Table I)
  stroke: [0.0, 0.130]            # m, actuator coordinate range, la = 130 mm (Table I)
  home_actuator_position: 0.065   # m, all six legs at mid-stroke define the home pose (issue 2)
  tcp_offset: [0.0, 0.0, 0.040]   # m, tool centre point (burr centre) in the platform frame;
                                  #   40 mm above the platform plate (our choice of handpiece)
inertia:
  platform_mass: 0.1              # kg, mp (Table I)
  platform_com: [0.0, 0.0, 0.0]   # m, platform frame: "mass acting at the geometrical centre" (2.2.1)
  # Platform inertia about its CoM, platform frame [kg m^2]: a thin disc of radius Rp (2.2.1):
  # Ixx = Iyy = mp Rp^2 / 4 = 7.5625e-5, Izz = mp Rp^2 / 2 = 1.5125e-4.
  platform_inertia_diagonal: [7.5625e-5, 7.5625e-5, 1.5125e-4]
  slider_mass: 0.135              # kg per leg: slider, carriage and cable clamp (Table I's 0.135 of
                                  #   "0.135 + 0.385 kg"). The only actuator mass that has weight:
                                  #   the motors sit on the base (sec. 2.1), so the other 0.385 kg
                                  #   is the rotor's inertia reflected through the capstan
                                  #   (motor.rotor_inertia / motor.pulley_radius^2), inertia only
  link_mass: 0.035                # kg, mpli (Table I)
  link_com_distance: 0.062        # m from the platform joint towards the slider: mid-link (issue 2)
  link_inertia_transverse: 4.4846666666666667e-5  # kg m^2, slender rod m L^2 / 12 (issue 2)
  gravity: 9.81                   # m/s^2 (Table I: 9800 mm/s^2)
simplified_model:
  # Eq. (15): link mass lumped into the actuators, Coriolis/centrifugal terms dropped. Fraction of
  # each link's mass added to its actuator; the rest rides on the platform. 0.5 splits the link
  # at its centre of mass; tuned by the dynamics analysis (python -m haptic_model.analysis).
  link_mass_fraction_to_actuator: 0.5  # 0.5 keeps gravity exact; the analysis' least-squares fit
                                       # (0.56) changes the simplified-model error by < 0.1 %
motor:
  # Maxon RE 40 (24 V, 148866) values: its rotor inertia 142 g cm^2 through the pulley radius
  # below reflects to 1.42e-5 / 0.00607^2 = 0.385 kg, the motor share of Table I's actuator mass.
  # The model derives that reflected inertia (DeviceModel.reflected_inertia); it enters the
  # inertia matrix of the dynamics, never the gravity term.
  rotor_inertia: 1.42e-5          # kg m^2, rotor moment of inertia (datasheet: 142 g cm^2)
  torque_constant: 0.0302         # N m / A (datasheet)
  back_emf_constant: 0.0302       # V s / rad (= torque constant in SI)
  winding_resistance: 0.299       # ohm (datasheet)
  winding_inductance: 8.2e-5      # H (datasheet)
  pulley_radius: 0.00607          # m, cable capstan radius (chosen to match Table I's 0.385 kg)
amplifier:
  # Analogue proportional current amplifier: V = gain (i_set - i), clipped to the supply.
  # Closed-loop bandwidth (gain + R) / L = 6.3e4 rad/s (10 kHz); static gain gain / (gain + R) = 0.94;
  # back-EMF lowers the current by Ke w / (gain + R): what ff() compensates.
  gain: 4.85                      # V / A
  supply_voltage: 24.0            # V
  max_current: 8.0                # A, peak set-point accepted by the driver
friction:
  # Per actuator, along its axis: cable capstan, linear guide and motor brushes (our estimate;
  # the paper neglects friction in simulation and compensates it in control, sec. 2.2 and 4).
  coulomb: 0.40                   # N
  viscous: 1.5                    # N s / m
  coulomb_velocity_scale: 0.002   # m/s, tanh smoothing of the Coulomb term around zero speed
