# Every parameter of recorder_node, declared once, in generate_parameter_library's schema
# (haptic_common.parameter_spec). All are read at start (read-only).
recorder:
  output:
    type: string
    default_value: ''
    description: >-
      bag directory to create (rosbag2: metadata.yaml + storage files); empty: bags/session_<date
      and time of the start>
    read_only: true
  topics:
    type: string_array
    # every topic of the contract (haptic_common.contract.RECORDED_TOPICS; a test keeps the two
    # equal: rclpy cannot declare an empty array with its element type)
    default_value: [leg_states, current_command, servo_cf, measured_cp, measured_cv, measured_cf,
                    sim/interaction_wrench, sim/true_pose, /diagnostics]
    description: >-
      topics to record (relative names are resolved in the node's namespace); a topic of the
      contract is subscribed at once, any other once it appears on the graph
    read_only: true
    validation:
      unique<>: []
  auto_discover:
    type: bool
    default_value: false
    description: 'also record every other topic that appears on the graph'
    read_only: true
  discovery_period:
    type: double
    default_value: 0.5
    description: 's, how often the graph is searched for topics not subscribed yet'
    read_only: true
    validation:
      bounds<>: [0.01, 60.0]
  storage:
    type: string
    default_value: 'mcap'
    description: 'rosbag2 storage of the bag'
    read_only: true
    validation:
      one_of<>: [[mcap, sqlite3]]
  strategy:
    type: string
    default_value: ''
    description: >-
      control strategy of the run, stored in metadata.yaml custom_data (read by the report);
      empty: none stored
    read_only: true
  queue_depth:
    type: int
    default_value: 1000
    description: 'keep-last depth of each subscription: 1 s of a 1 kHz stream'
    read_only: true
    validation:
      bounds<>: [1, 100000]
  reliability:
    type: string
    default_value: 'auto'
    description: >-
      QoS reliability of the subscriptions. reliable: the publishers re-send what this reader
      missed, and take its acknowledgements, on the real-time threads of driver and control
      (a reader that falls behind on a saturated machine can set off a re-send storm that
      takes the haptic loop down with it); best_effort: they only send (what is lost shows as
      drops, from the publication sequence numbers); auto: reliable with use_sim_time (a
      lockstep graph waits for nobody's re-sends and its bag must be complete), best_effort
      in real time (the loop before the bag)
    read_only: true
    validation:
      one_of<>: [[auto, best_effort, reliable]]
  gap_topics:
    type: string_array
    default_value: [leg_states]
    description: >-
      topics with one message per device sample, whose header stamps are checked for gaps
      (stamp_gaps in the summary: samples the device did not produce on time; the drops are
      counted from the publication sequence numbers on every topic)
    read_only: true
