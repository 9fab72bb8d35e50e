# A 7 s version of haptic_bringup's config/user_session.yaml for the system test of the whole graph: fast
# free-space moves (x and z, each at 0.3 and 0.5 s per move, so that mass and the static
# force can be told apart), then touching down on and pushing into the wall 10 mm below home,
# and letting go. SI units.
intended_motion:
  reference: home                    # offsets from the home TCP pose
  waypoints:
    - time: 0.3                      # s: settle at home
      position: [0.0, 0.0, 0.0]      # m
      rpy: [0.0, 0.0, 0.0]           # rad
      grip: 1.0
      active_force: [0.0, 0.0, 0.0]  # N
    - {time: 0.6, position: [0.015, 0.0, 0.0]}    # 15 mm along +x in 0.3 s
    - {time: 0.9, position: [0.0, 0.0, 0.0]}      # back
    - {time: 1.4, position: [-0.015, 0.0, 0.0]}   # to -x in 0.5 s
    - {time: 1.9, position: [0.0, 0.0, 0.0]}      # back
    - {time: 2.0}                                 # hold
    - {time: 2.3, position: [0.0, 0.0, 0.015]}    # 15 mm up in 0.3 s
    - {time: 2.6, position: [0.0, 0.0, 0.0]}      # back
    - {time: 3.1, position: [0.0, 0.0, 0.015]}    # up in 0.5 s
    - {time: 3.6, position: [0.0, 0.0, 0.0]}      # back
    - {time: 4.2, position: [0.0, 0.0, -0.008]}   # 2 mm above the wall
    - {time: 4.8, position: [0.0, 0.0, -0.010]}   # target on the surface
    - {time: 5.4, active_force: [0.0, 0.0, -4.0]} # push 4 N down
    - {time: 6.2, active_force: [0.0, 0.0, -4.0]} # hold
    - {time: 6.4, grip: 0.0, active_force: [0.0, 0.0, 0.0]}  # let go
    - {time: 7.0}                                 # released
