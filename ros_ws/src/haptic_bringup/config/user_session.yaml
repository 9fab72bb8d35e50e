# Scripted intended motion of the user's hand for the paper's experiment (sec. 5): free-space
# moves that exercise the device's dynamics, then pushing down into the virtual wall, holding,
# then letting go. Read by haptic_model.user.IntendedMotion. SI units: s, m, rad, N.
# Scene (for reference; set elsewhere): home TCP at (0, 0, 0.20881468525362276) m in the base
# frame; horizontal wall surface at z = 0.19881468525362276 m (10 mm below home), 50 N/mm.
# Workspace: about +-30 mm in x/y, +-40 mm in z around home, +-15 deg rotations.
# Between waypoints every value follows a quintic blend (zero velocity and acceleration at each
# waypoint). A key left out of a waypoint keeps the previous waypoint's value. Before the first
# waypoint the hand holds the home pose with grip 1 and no active force.
# The hand force is grip * (kh (p_int - p) + dh (v_int - v) + active_force), so a static push
# on the wall with the target on the surface presses with active_force * 50 / (50 + 14) on it.
#
# Free space: every DoF out and back at 1, 0.5 and 0.3 s per move. In the dynamic analysis of
# sec. 2.4 (README) inertia is 9 %, 34 % and 69 % of the worst actuator's RMS force at these
# durations; the slow 1-2 s moves of the old script left it at 1-5 %. Translations 18 mm (peak
# acceleration 5.77 * 18 mm / T^2: 0.10, 0.42, 1.15 m/s^2), rotations 0.2 rad = 11.5 deg about
# the TCP (the legs move about as far as in a translation; peak 1.2, 4.6, 12.8 rad/s^2). z only
# upwards: the wall is 10 mm below home. Signs alternate between the speeds to use both sides
# of the workspace. Each DoF ends back at home and holds 0.1 s before the next. The report
# finds the moves in the true motion, not in this file (held-out scripts work the same way).
intended_motion:
  reference: home                    # positions/orientations are offsets from the home TCP pose
  waypoints:
    - time: 1.0                      # s: settle at home for 1 s
      position: [0.0, 0.0, 0.0]      # m, offset from home (base frame)
      rpy: [0.0, 0.0, 0.0]           # rad, roll/pitch/yaw applied to the home orientation
      grip: 1.0                      # firm grasp, as when the paper identified the hand
      active_force: [0.0, 0.0, 0.0]  # N, Factive: no intentional force in free space
    # --- free space, 1 s per move ---
    - {time: 2.0, position: [0.018, 0.000, 0.000]}         # m: +18 mm along x
    - {time: 3.0, position: [0.0, 0.0, 0.0]}               # back to home
    - {time: 3.1}                                          # hold 0.1 s
    - {time: 4.1, position: [0.000, 0.018, 0.000]}         # m: +18 mm along y
    - {time: 5.1, position: [0.0, 0.0, 0.0]}               # back to home
    - {time: 5.2}                                          # hold 0.1 s
    - {time: 6.2, position: [0.000, 0.000, 0.018]}         # m: +18 mm along z
    - {time: 7.2, position: [0.0, 0.0, 0.0]}               # back to home
    - {time: 7.3}                                          # hold 0.1 s
    - {time: 8.3, rpy: [0.2, 0.0, 0.0]}                    # rad: roll +0.2 rad
    - {time: 9.3, rpy: [0.0, 0.0, 0.0]}                    # back to home
    - {time: 9.4}                                          # hold 0.1 s
    - {time: 10.4, rpy: [0.0, 0.2, 0.0]}                   # rad: pitch +0.2 rad
    - {time: 11.4, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 11.5}                                         # hold 0.1 s
    - {time: 12.5, rpy: [0.0, 0.0, 0.2]}                   # rad: yaw +0.2 rad
    - {time: 13.5, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 13.6}                                         # hold 0.1 s
    # --- free space, 0.5 s per move ---
    - {time: 14.1, position: [-0.018, 0.000, 0.000]}       # m: -18 mm along x
    - {time: 14.6, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 14.7}                                         # hold 0.1 s
    - {time: 15.2, position: [0.000, -0.018, 0.000]}       # m: -18 mm along y
    - {time: 15.7, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 15.8}                                         # hold 0.1 s
    - {time: 16.3, position: [0.000, 0.000, 0.018]}        # m: +18 mm along z
    - {time: 16.8, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 16.9}                                         # hold 0.1 s
    - {time: 17.4, rpy: [-0.2, 0.0, 0.0]}                  # rad: roll -0.2 rad
    - {time: 17.9, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 18.0}                                         # hold 0.1 s
    - {time: 18.5, rpy: [0.0, -0.2, 0.0]}                  # rad: pitch -0.2 rad
    - {time: 19.0, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 19.1}                                         # hold 0.1 s
    - {time: 19.6, rpy: [0.0, 0.0, -0.2]}                  # rad: yaw -0.2 rad
    - {time: 20.1, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 20.2}                                         # hold 0.1 s
    # --- free space, 0.3 s per move ---
    - {time: 20.5, position: [0.018, 0.000, 0.000]}        # m: +18 mm along x
    - {time: 20.8, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 20.9}                                         # hold 0.1 s
    - {time: 21.2, position: [0.000, 0.018, 0.000]}        # m: +18 mm along y
    - {time: 21.5, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 21.6}                                         # hold 0.1 s
    - {time: 21.9, position: [0.000, 0.000, 0.018]}        # m: +18 mm along z
    - {time: 22.2, position: [0.0, 0.0, 0.0]}              # back to home
    - {time: 22.3}                                         # hold 0.1 s
    - {time: 22.6, rpy: [0.2, 0.0, 0.0]}                   # rad: roll +0.2 rad
    - {time: 22.9, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 23.0}                                         # hold 0.1 s
    - {time: 23.3, rpy: [0.0, 0.2, 0.0]}                   # rad: pitch +0.2 rad
    - {time: 23.6, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 23.7}                                         # hold 0.1 s
    - {time: 24.0, rpy: [0.0, 0.0, 0.2]}                   # rad: yaw +0.2 rad
    - {time: 24.3, rpy: [0.0, 0.0, 0.0]}                   # back to home
    - {time: 24.4}                                         # hold 0.1 s
    # --- contact with the wall, 10 mm below home ---
    - time: 25.4                     # s: approach to 2 mm above the surface
      position: [0.0, 0.0, -0.008]   # m
    - time: 26.4                     # s: touch down slowly (2 mm/s mean) onto the surface
      position: [0.0, 0.0, -0.010]   # m: target on the surface (z = 0.19881 m)
    - time: 27.4                     # s: press: Factive ramps to 4 N down over 1 s
      active_force: [0.0, 0.0, -4.0] # N: -> ~3.1 N on the wall, ~0.06 mm penetration
    - time: 29.4                     # s: hold the push for 2 s (same target, same force)
      active_force: [0.0, 0.0, -4.0] # N
    # --- letting go while still pressing: the tool is released from the wall ---
    - time: 29.6                     # s: open the fingers in 0.2 s
      grip: 0.0                      # hand exerts no force (and its mass leaves the tool)
      active_force: [0.0, 0.0, 0.0]  # N: the intention to push ends with the grasp
    - time: 31.4                     # s: end of script; the hand stays released
