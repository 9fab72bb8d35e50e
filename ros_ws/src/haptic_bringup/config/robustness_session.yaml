# The user's script of the robustness study (python -m haptic_bringup.robustness): the
# session's protocol (config/user_session.yaml) shortened to what decides the study -- every DoF
# out and back at 0.5 and 0.3 s per move (inertia is 34 % and 69 % of the actuator force there,
# README sec. 2.4; the 1 s moves of the demo add little to the apparent mass and cost 13 s of
# simulation per run), then touching down on the wall, pushing, and letting go, with 1.5 s
# after the release to see whether the released device comes to rest. 16.3 s per run, so that
# 20 plants x 4 strategies stay within 15 min on 2 cores. Same conventions as
# config/user_session.yaml (quintic blends, offsets from home, SI units).
intended_motion:
  reference: home
  waypoints:
    - {time: 0.5, position: [0.0, 0.0, 0.0], rpy: [0.0, 0.0, 0.0], grip: 1.0,
       active_force: [0.0, 0.0, 0.0]}                    # settle at home
    # --- free space, 0.5 s per move ---
    - {time: 1.0, position: [0.018, 0.000, 0.000]}         # +18 mm along x
    - {time: 1.5, position: [0.0, 0.0, 0.0]}               # back
    - {time: 1.6}                                          # hold 0.1 s
    - {time: 2.1, position: [0.000, 0.018, 0.000]}         # +18 mm along y
    - {time: 2.6, position: [0.0, 0.0, 0.0]}               # back
    - {time: 2.7}                                          # hold 0.1 s
    - {time: 3.2, position: [0.000, 0.000, 0.018]}         # +18 mm along z
    - {time: 3.7, position: [0.0, 0.0, 0.0]}               # back
    - {time: 3.8}                                          # hold 0.1 s
    - {time: 4.3, rpy: [0.2, 0.0, 0.0]}                    # roll +0.2 rad
    - {time: 4.8, rpy: [0.0, 0.0, 0.0]}                    # back
    - {time: 4.9}                                          # hold 0.1 s
    - {time: 5.4, rpy: [0.0, 0.2, 0.0]}                    # pitch +0.2 rad
    - {time: 5.9, rpy: [0.0, 0.0, 0.0]}                    # back
    - {time: 6.0}                                          # hold 0.1 s
    - {time: 6.5, rpy: [0.0, 0.0, 0.2]}                    # yaw +0.2 rad
    - {time: 7.0, rpy: [0.0, 0.0, 0.0]}                    # back
    - {time: 7.1}                                          # hold 0.1 s
    # --- free space, 0.3 s per move ---
    - {time: 7.4, position: [-0.018, 0.000, 0.000]}        # -18 mm along x
    - {time: 7.7, position: [0.0, 0.0, 0.0]}               # back
    - {time: 7.8}                                          # hold 0.1 s
    - {time: 8.1, position: [0.000, -0.018, 0.000]}        # -18 mm along y
    - {time: 8.4, position: [0.0, 0.0, 0.0]}               # back
    - {time: 8.5}                                          # hold 0.1 s
    - {time: 8.8, position: [0.000, 0.000, 0.018]}         # +18 mm along z
    - {time: 9.1, position: [0.0, 0.0, 0.0]}               # back
    - {time: 9.2}                                          # hold 0.1 s
    - {time: 9.5, rpy: [-0.2, 0.0, 0.0]}                   # roll -0.2 rad
    - {time: 9.8, rpy: [0.0, 0.0, 0.0]}                    # back
    - {time: 9.9}                                          # hold 0.1 s
    - {time: 10.2, rpy: [0.0, -0.2, 0.0]}                  # pitch -0.2 rad
    - {time: 10.5, rpy: [0.0, 0.0, 0.0]}                   # back
    - {time: 10.6}                                         # hold 0.1 s
    - {time: 10.9, rpy: [0.0, 0.0, -0.2]}                  # yaw -0.2 rad
    - {time: 11.2, rpy: [0.0, 0.0, 0.0]}                   # back
    - {time: 11.3}                                         # hold 0.1 s
    # --- contact with the wall 10 mm below home, push, let go ---
    - {time: 12.0, position: [0.0, 0.0, -0.008]}          # 2 mm above the surface
    - {time: 12.8, position: [0.0, 0.0, -0.010]}          # target on the surface
    - {time: 13.6, active_force: [0.0, 0.0, -4.0]}        # press 4 N
    - {time: 14.6, active_force: [0.0, 0.0, -4.0]}        # hold 1 s
    - {time: 14.8, grip: 0.0, active_force: [0.0, 0.0, 0.0]}  # let go
    - {time: 16.3}                                        # 1.5 s released
