# Calibration of the default simulated device (config/driver.yaml), identified by
# python -m haptic_driver.identification (haptic_driver.device_identification)
# from set-points, encoder positions and measured currents only: per leg, SI.
# Results against the plant: results/identification/device_identification.json
calibration:
  source: 'haptic_driver.device_identification: sensor zero (amplifiers off), static gain and back-EMF
    (regression), Kt/r (0.5 kg at the TCP), friction per direction (sweeps, installed and upside down)'
  force_constant_n_per_a: [5.18354, 4.76016, 5.26369, 4.79744, 5.04165, 4.72234]
  current_gain: [0.925544, 0.920667, 0.929372, 0.923218, 0.927292, 0.920803]
  current_offset_a: [0.0120458, -0.00798256, 0.0050646, -0.0150074, 0.00890466, -0.00378661]
  back_emf_damping_n_s_per_m: [6.18831, 5.54842, 6.1164, 5.53972, 5.77831, 5.37525]
  coulomb_up_n: [0.543406, 0.476601, 0.583452, 0.504998, 0.459126, 0.555798]
  coulomb_down_n: [0.423688, 0.364475, 0.45144, 0.385959, 0.350701, 0.429601]
  viscous_up_n_s_per_m: [1.99419, 1.73169, 2.15489, 1.85103, 1.68066, 2.05747]
  viscous_down_n_s_per_m: [1.69051, 1.424, 1.8642, 1.55364, 1.37363, 1.75578]
