# The user's hand holding the tool: impedance of eq. (14) of the seed paper (sec. 3),
# Mh x'' + dh x' + kh x = Factive + Fa, applied per Cartesian axis (isotropic), plus a
# rotational analogue. SI units throughout (REP 103). Read by haptic_model.user.HandParameters.
# "paper" = identified in the seed paper for five users holding the tool firmly;
# "estimate" = not in the paper, our order-of-magnitude value for a pen (precision) grasp.
hand:
  mass: 0.05                  # kg, Mh (paper: 0.05 kg); added rigidly to the tool by the simulator
  damping: 1500.0             # N s / m, dh (paper: 1.5 N s/mm)
  stiffness: 14000.0          # N / m, kh (paper: 14 N/mm)
  # Rotations are held by the fingertip pads ~10 mm apart on the handpiece, each ~10 N/mm:
  # k_r ~ k_pad r^2 ~ 1-3 N m/rad (low end of reported wrist stiffness; a relaxed pen grasp).
  rotational_stiffness: 2.0   # N m / rad (estimate): 15 deg of error -> 0.52 N m
  rotational_damping: 0.02    # N m s / rad (estimate): d_r / k_r = 10 ms, about critical with:
  inertia: 2.0e-5             # kg m^2 (estimate): ~0.05 kg of fingers at ~20 mm from the axis
