# Every parameter of driver_node, declared once (type, default, description, read-only,
# range, choices), in generate_parameter_library's schema (haptic_common.parameter_spec).
# The simulated plant's own settings are in config/driver.yaml (section `sim:`). SI units.
# max_current: the default declared at start is amplifier.max_current of device_config (the
# value below is that of the shipped device.yaml, used when the file cannot be read).
driver_node:
  autostart:
    type: bool
    default_value: true
    description: 'configure and activate at start (so a plain ros2 run drives)'
  backend:
    type: string
    default_value: 'sim'
    description: 'device backend: ''sim'' (simulated device) or ''udp'' (real board)'
    validation:
      one_of<>: [[sim, udp]]
  mode:
    type: string
    default_value: 'realtime'
    description: '''realtime'' (wall clock, rate_hz) or ''lockstep'' (sim time, /clock)'
    validation:
      one_of<>: [[realtime, lockstep]]
  rate_hz:
    type: double
    default_value: 1000.0
    description: 'device rate [Hz] (period of the loop and of the simulation)'
    validation:
      bounds<>: [1.0, 10000.0]
  command_timeout:
    type: double
    default_value: 0.01
    description: >-
      watchdog: currents fade when no valid command for this [s]; commands older than this vs the
      newest sample are rejected
    validation:
      bounds<>: [0.0005, 1.0]
  clock_skew_tolerance:
    type: double
    default_value: 0.002
    description: >-
      realtime: a command stamped by the client's own clock is accepted up to this much later
      than the local clock at its arrival [s] (clock offset between machines); lockstep matches
      stamps exactly
    validation:
      bounds<>: [0.0, 0.1]
  engagement_ramp_time:
    type: double
    default_value: 1.0
    description: >-
      the applied set-points are ramped in from zero over this [s] after a start, a restart of
      any node or a watchdog trip (haptic_common.engagement; 1 s: the device's 34 N weight at
      34 N/s); 0 = applied at once
    validation:
      bounds<>: [0.0, 10.0]
  fade_time:
    type: double
    default_value: 0.1
    description: >-
      watchdog: linear ramp of the currents to zero [s] (100 ms: the felt force changes by under
      1 N a cycle when the controller dies holding the device's 34 N weight; a short gap in
      the commands costs a fraction of the ramp-in, not all of it)
    validation:
      bounds<>: [0.0, 1.0]
  max_current:
    type: double
    default_value: 8.0
    description: >-
      set-points are clamped to +-this [A] (default: amplifier.max_current of device_config, the
      motor rating, which no value may exceed: configure fails)
    validation:
      bounds<>: [0.0, 50.0]
  max_tcp_force:
    type: double
    default_value: 100.0
    description: >-
      N: the set-points are scaled down (whole vector) so that the force they make at the TCP
      stays within this (haptic_driver.tcp_guard, independent of the controller)
    validation:
      bounds<>: [1.0, 1000.0]
  max_tcp_torque:
    type: double
    default_value: 5.0
    description: 'N m: the same for the torque at the TCP'
    validation:
      bounds<>: [0.01, 100.0]
  max_tcp_speed:
    type: double
    default_value: 2.0
    description: >-
      m/s: above this TCP speed the set-points fall linearly to zero at 1.5 times it (a runaway
      is not driven on)
    validation:
      bounds<>: [0.01, 20.0]
  device_config:
    type: string
    default_value: ''
    description: 'device.yaml path (empty: installed haptic_model config/device.yaml)'
  sim_config:
    type: string
    default_value: ''
    description: >-
      driver.yaml with the 'sim:' section (empty: installed haptic_driver config/driver.yaml)
  user_script:
    type: string
    default_value: ''
    description: >-
      user_session YAML of the scripted hand motion (sim; empty: the hand holds still at home)
  seed:
    type: int
    default_value: -1
    description: 'seed of the simulator''s sensor noise; -1 = sim_config''s sim.seed'
    validation:
      bounds<>: [-1, 2147483647]
  publish_ground_truth:
    type: bool
    default_value: true
    description: 'publish sim/interaction_wrench and sim/true_pose (sim)'
  hand_follows_target:
    type: bool
    default_value: true
    description: >-
      sim without user_script: the hand follows sim/hand_target (PoseStamped) and sim/hand_grip
      (Float64), rate- and workspace-limited (haptic_model.user.FollowedTarget), holding home
      until the first target
  frame_id:
    type: string
    default_value: 'base'
    description: 'frame of the ground-truth pose and wrench'
  max_steps:
    type: int
    default_value: 0
    description: 'exit (status 0) after this many device cycles; 0 = unlimited'
    validation:
      bounds<>: [0, 4611686018427387904]
  duration:
    type: double
    default_value: 0.0
    description: 'exit (status 0) after this much device time [s]; 0 = unlimited'
    validation:
      bounds<>: [0.0, 10000000.0]
  lockstep_republish_period:
    type: double
    default_value: 0.1
    description: >-
      lockstep: re-publish the current step while no command answers it, every this [s] of wall
      time
    validation:
      bounds<>: [0.005, 10.0]
  lockstep_wait_for_subscribers:
    type: int
    default_value: 0
    description: >-
      lockstep: publish the first step only once this many subscribers of leg_states are matched
      (e.g. control + recorder = 2, so no step goes unrecorded); 0 = do not wait
    validation:
      bounds<>: [0, 100]
  diagnostics_period:
    type: double
    default_value: 1.0
    description: 'period of /diagnostics [s] (wall time)'
    validation:
      bounds<>: [0.05, 60.0]
  answer_wait:
    type: double
    default_value: 0.0006
    description: >-
      realtime, simulated device: after publishing a sample, wait at most this long for its answer
      before simulating the period (the command then applies from its arrival; a later one from the
      next period) [s]; shortened so the simulation still ends by the next deadline
    validation:
      bounds<>: [0.0, 0.01]
  busy_wait:
    type: double
    default_value: 0.0002
    description: >-
      realtime: busy-wait at most this long before each deadline [s] (all of it without
      busy_wait_adaptive)
    validation:
      bounds<>: [0.0, 0.005]
  busy_wait_adaptive:
    type: bool
    default_value: true
    description: >-
      realtime: sleep until the 90th percentile of the sleep's own overshoot before the deadline
      (at most busy_wait), then spin: the spin is as short as this machine's timer needs
  max_catch_up:
    type: double
    default_value: 0.05
    description: >-
      realtime: a loop late by more than this [s] restarts its schedule instead of catching up in a
      burst
    validation:
      bounds<>: [0.0, 10.0]
  realtime_priority:
    type: int
    default_value: 10
    description: >-
      realtime: SCHED_FIFO priority of the loop thread; 0 = normal scheduling (a warning is logged
      when not permitted)
    validation:
      bounds<>: [0, 99]
  communication_priority:
    type: int
    default_value: 5
    description: >-
      realtime: SCHED_FIFO priority of the other threads (executor, DDS), set at start, so that
      commands are received while other nodes run; keep it below realtime_priority and give the
      controller's process the same (control_node realtime_priority); 0 = normal scheduling
    validation:
      bounds<>: [0, 99]
  cpu_affinity:
    type: string
    default_value: ''
    description: >-
      realtime: CPUs of the whole driver process, set at start ('1', '0,2-3' as taskset -c writes
      them; 'last' = the highest-numbered CPU it may use; '' = inherited, every CPU); give the
      control node the same, so the sequential round trip driver -> control -> driver shares one
      core and the normally scheduled nodes keep the others (README, bench_graph)
  executor:
    type: string
    default_value: 'events'
    description: >-
      executor of main(): 'events' (rclpy EventsExecutor, spin_once) or 'single_threaded'
    validation:
      one_of<>: [[events, single_threaded]]
  udp:
    board_host:
      type: string
      default_value: '127.0.0.1'
      description: 'board IP address or host name'
    board_port:
      type: int
      default_value: 47801
      description: 'board UDP port (commands)'
      validation:
        bounds<>: [1, 65535]
    local_host:
      type: string
      default_value: '127.0.0.1'
      description: 'local address to bind (0.0.0.0: any)'
    local_port:
      type: int
      default_value: 47802
      description: 'local UDP port (state packets); 0 = any free'
      validation:
        bounds<>: [0, 65535]
    timeout:
      type: double
      default_value: 0.05
      description: 'no new state packet for this long is a board timeout [s]'
      validation:
        bounds<>: [0.001, 10.0]
    connect_timeout:
      type: double
      default_value: 1.0
      description: 'wait this long for the first state packet [s]'
      validation:
        bounds<>: [0.01, 60.0]
    velocity_filter_hz:
      type: double
      default_value: 0.0
      description: 'low-pass cut-off of the differenced velocity [Hz]; 0 = raw'
      validation:
        bounds<>: [0.0, 10000.0]
