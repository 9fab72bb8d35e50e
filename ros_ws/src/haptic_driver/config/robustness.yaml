# Ranges of the random plants of the robustness study (haptic_driver.plant.PlantRanges,
# drawn by haptic_driver.plant.draw_sim_config from a numpy Generator: one seed, one plant).
# Every value is drawn uniformly in its range around the nominal config/device.yaml; per-leg
# scales are drawn for each leg independently. The shipped default plant (config/driver.yaml,
# sim.plant) lies inside these ranges. SI units.
plant_ranges:
  # masses: CAD masses leave out screws, glue, grease; rotor inertia gains the capstan's
  platform_mass_scale: [0.94, 1.10]
  platform_inertia_scale: [0.92, 1.12]
  link_mass_scale: [0.94, 1.06]
  slider_mass_scale: [0.95, 1.08]
  rotor_inertia_scale: [0.97, 1.08]
  # motors and amplifiers
  torque_constant_scale: [0.95, 1.05]      # per leg: the +-5 % of a motor batch
  winding_resistance_scale: [1.00, 1.15]   # per leg: 25 C (datasheet) to +40 K warm
  winding_inductance_scale: [0.90, 1.10]
  amplifier_gain_scale: [0.70, 1.00]       # per leg: static gain 0.91-0.94
  supply_voltage_scale: [0.97, 1.02]
  # friction per leg and direction (x device.yaml 0.40 N, 1.5 N s/m): tens of percent
  coulomb_up_scale: [0.80, 1.60]
  coulomb_down_scale: [0.70, 1.30]
  viscous_up_scale: [0.80, 1.60]
  viscous_down_scale: [0.70, 1.40]
  # geometry: largest |offset| per coordinate of each attachment point [m]
  base_point_offset_m: 0.0003
  platform_point_offset_m: 0.0002
  # current sensors
  current_offset_a: 0.015                  # A, largest |offset| per leg
  current_noise_std_a: [0.001, 0.004]      # A
