# Scripted intended motion of the user's hand for the paper's experiment (sec. 5): free-space
# moves, then pushing down into the virtual wall, holding, then letting go.
# Read by haptic_model.user.IntendedMotion. SI units: s, m, rad, N.
# Scene (for reference; set elsewhere): home TCP at (0, 0, 0.20881468525362276) m in the base
# frame; horizontal wall surface at z = 0.19881468525362276 m (10 mm below home), 50 N/mm.
# Workspace: about +-30 mm in x/y, +-40 mm in z around home, +-15 deg rotations.
# Between waypoints every value follows a quintic blend (zero velocity and acceleration at each
# waypoint). A key left out of a waypoint keeps the previous waypoint's value. Before the first
# waypoint the hand holds the home pose with grip 1 and no active force.
# The hand force is grip * (kh (p_int - p) + dh (v_int - v) + active_force), so a static push
# on the wall with the target on the surface presses with active_force * 50 / (50 + 14) on it.
intended_motion:
  reference: home                    # positions/orientations are offsets from the home TCP pose
  waypoints:
    - time: 1.0                      # s: settle at home for 1 s
      position: [0.0, 0.0, 0.0]      # m, offset from home (base frame)
      orientation: [0.0, 0.0, 0.0]   # rad, rotation vector applied to the home orientation
      grip: 1.0                      # firm grasp, as when the paper identified the hand
      active_force: [0.0, 0.0, 0.0]  # N, Factive: no intentional force in free space
    # --- free-space moves (the device should feel transparent) ---
    - time: 2.0                      # s
      position: [0.020, 0.0, 0.0]    # m: 20 mm along +x
    - time: 3.0                      # s
      position: [-0.020, 0.0, 0.0]   # m: 40 mm across to -x
    - time: 4.0                      # s
      position: [0.0, 0.020, 0.0]    # m: to +y
    - time: 5.0                      # s
      position: [0.0, 0.0, 0.030]    # m: 30 mm up
      rpy: [0.1745, 0.0, 0.0]        # rad: roll 10 deg about base x
    - time: 6.0                      # s
      position: [0.0, -0.020, 0.010] # m
      rpy: [0.0, -0.1745, 0.1745]    # rad: pitch -10 deg, yaw +10 deg
    - time: 7.0                      # s: back to home, tool upright
      position: [0.0, 0.0, 0.0]      # m
      rpy: [0.0, 0.0, 0.0]           # rad
    # --- contact with the wall, 10 mm below home ---
    - time: 8.0                      # s: approach to 2 mm above the surface
      position: [0.0, 0.0, -0.008]   # m
    - time: 9.0                      # s: touch down slowly (2 mm/s mean) onto the surface
      position: [0.0, 0.0, -0.010]   # m: target on the surface (z = 0.19881 m)
    - time: 10.0                     # s: press: Factive ramps to 4 N down over 1 s
      active_force: [0.0, 0.0, -4.0] # N: -> ~3.1 N on the wall, ~0.06 mm penetration
    - time: 12.0                     # s: hold the push for 2 s (same target, same force)
      active_force: [0.0, 0.0, -4.0] # N
    # --- letting go while still pressing: the tool is released from the wall ---
    - time: 12.2                     # s: open the fingers in 0.2 s
      grip: 0.0                      # hand exerts no force (and its mass leaves the tool)
      active_force: [0.0, 0.0, 0.0]  # N: the intention to push ends with the grasp
    - time: 14.0                     # s: end of script; the hand stays released
