# A 6 s version of haptic_bringup's config/user_session.yaml for the system test of the whole graph: free-space
# moves, then touching down on and pushing into the wall 10 mm below home. SI units.
intended_motion:
  reference: home                    # offsets from the home TCP pose
  waypoints:
    - time: 0.5                      # s: settle at home
      position: [0.0, 0.0, 0.0]      # m
      grip: 1.0
      active_force: [0.0, 0.0, 0.0]  # N
    - time: 1.3                      # s: free space, 20 mm along +x
      position: [0.020, 0.0, 0.0]
    - time: 2.1                      # s: across to -y and up
      position: [0.0, -0.015, 0.010]
    - time: 2.9                      # s: back home
      position: [0.0, 0.0, 0.0]
    - time: 3.4                      # s: 2 mm above the wall
      position: [0.0, 0.0, -0.008]
    - time: 4.0                      # s: target on the surface
      position: [0.0, 0.0, -0.010]
    - time: 4.6                      # s: push 4 N down
      active_force: [0.0, 0.0, -4.0]
    - time: 6.0                      # s: hold
      active_force: [0.0, 0.0, -4.0]
