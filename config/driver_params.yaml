# ROS parameters of the haptic driver node (haptic_driver driver_node), for --params-file:
#   ros2 run haptic_driver driver_node --ros-args --params-file config/driver_params.yaml
# The simulator's own settings are in config/driver.yaml (section `sim:`). SI units.
# Floating-point values must be written with a decimal point (ROS parameters are typed).
driver_node:
  ros__parameters:
    autostart: true               # configure + activate at start
    backend: sim                  # sim | udp
    mode: realtime                # realtime (wall clock) | lockstep (sim time, /clock)
    rate_hz: 1000.0               # device rate [Hz]
    command_timeout: 0.010        # s: watchdog timeout and maximum command age
    fade_time: 0.005              # s: linear fade of the currents to zero after a trip
    max_current: 8.0              # A: set-point clamp (device.yaml amplifier.max_current)
    device_config: ''             # '' = installed haptic_model config/device.yaml
    sim_config: ''                # '' = installed haptic_driver config/driver.yaml
    user_script: ''               # user_session YAML; '' = the hand holds still at home
    seed: -1                      # sensor-noise seed; -1 = sim_config's sim.seed
    publish_ground_truth: true    # sim/interaction_wrench, sim/true_pose (sim backend)
    frame_id: base
    max_steps: 0                  # exit after this many cycles; 0 = run until stopped
    duration: 0.0                 # s of device time; 0.0 = run until stopped
    lockstep_republish_period: 0.1  # s wall time between re-publications of an unanswered step
    lockstep_wait_for_subscribers: 0  # lockstep: first step only once this many leg_states
                                    #   subscribers are matched (the session uses 2)
    diagnostics_period: 1.0       # s
    busy_wait: 0.0002             # s busy-waited before each real-time deadline
    max_catch_up: 0.05            # s: later than this the loop restarts its schedule
    realtime_priority: 10         # SCHED_FIFO priority of the device loop; 0 = normal
    communication_priority: 5     # SCHED_FIFO of the executor and DDS threads (real time); give
                                  #   control_node the same realtime_priority; 0 = normal
    answer_wait: 0.0006           # s, sim in real time: wait this long at most for the answer
                                  #   to a sample before simulating the period
    executor: events              # events | single_threaded
    udp:
      board_host: 127.0.0.1
      board_port: 47801
      local_host: 127.0.0.1
      local_port: 47802
      timeout: 0.05               # s without a state packet = board timeout
      connect_timeout: 1.0        # s
      velocity_filter_hz: 0.0     # Hz; 0.0 = raw differenced velocity
