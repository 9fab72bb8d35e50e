# The hands the controller must be stable with (issue 11): the stability analysis
# (python -m haptic_model.stability) and the closed-loop tests run each of them.
# Keys as in user.yaml (haptic_model.user.HandParameters), SI units; null = nobody holds the tool.
#
# Rotations. The paper gives translational values only. A pen grasp of a handpiece resists a
# tilt with two contact groups along the shaft -- the thumb/index pads and the middle finger
# with the web of the thumb -- about l = 25 mm apart; each carries half the translational
# impedance, at l/2 from the centre of rotation, so
#   k_r = k l^2 / 4,  d_r = d l^2 / 4,  I_h = m l^2 / 4       (l^2 / 4 = 1.5625e-4 m^2)
# Stiffness and damping scale alike, so a grip's time constant d/k is the same in rotation as
# in translation (the same tissue and muscles). Lumped second-order models identified for a
# pinch grasp on a haptic knob (Hasser & Cutkosky 2002) have this form, with stiffness and
# damping that rise with the grip force, as here from light to firm. Twisting about the shaft
# axis is
# resisted by the pads at the shaft radius (~5 mm), which would be softer; the hand model is
# isotropic, so that axis takes the same values (the controller's rz inertia is the smallest
# of the device and the least critical, haptic_model.stability).
hands:
  firm:                       # the paper's identified grasp (sec. 3, five users, held firmly)
    mass: 0.05                # kg, Mh (paper)
    damping: 1500.0           # N s/m, dh = 1.5 N s/mm (paper)
    stiffness: 14000.0        # N/m, kh = 14 N/mm (paper)
    inertia: 7.8125e-6        # kg m^2, Mh l^2/4
    rotational_damping: 0.234375    # N m s/rad, dh l^2/4
    rotational_stiffness: 2.1875    # N m/rad, kh l^2/4 (user.yaml's 2.0 N m/rad, same argument)
  light:                      # a light fingertip grip: the hard case for inertia compensation
    mass: 0.02                # kg, fingertips only (issue 11)
    damping: 5.0              # N s/m (issue 11): nearly undamped
    stiffness: 500.0          # N/m, 0.5 N/mm (issue 11)
    inertia: 3.125e-6         # kg m^2, m l^2/4
    rotational_damping: 7.8125e-4   # N m s/rad, d l^2/4
    rotational_stiffness: 0.078125  # N m/rad, k l^2/4
  released: null              # nobody holds the tool: the device must come to rest
