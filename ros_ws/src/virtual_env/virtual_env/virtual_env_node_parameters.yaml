# Every parameter of virtual_env_node, declared once (type, default, description, read-only,
# range), in generate_parameter_library's schema (haptic_common.parameter_spec). The tool's
# defaults are also virtual_env.renderer.Tool's; SI units.
virtual_env_node:
  scene:
    type: string
    default_value: 'wall'
    description: >-
      Scene: a YAML file path or a shipped scene name (wall, tooth). A bad scene set at run time
      is refused and the old one kept.
    validation:
      not_empty<>: []
  frame_id:
    type: string
    default_value: 'base'
    description: 'Frame of the input poses and of servo_cf (read at start).'
    read_only: true
  burr_radius:
    type: double
    default_value: 0.001
    description: >-
      Radius of the spherical burr [m]; its centre is the TCP (a 2 mm round burr; ISO 010-023
      sizes are 1.0-2.3 mm).
    validation:
      bounds<>: [0.0001, 0.005]
  shaft_radius:
    type: double
    default_value: 0.0005
    description: >-
      Radius of the shaft above the burr [m] (< burr_radius; the 1.6 mm shank narrows above the
      head).
    validation:
      bounds<>: [0.00005, 0.004]
  shaft_length:
    type: double
    default_value: 0.020
    description: 'Shaft length from the burr centre along tool +z [m].'
    validation:
      bounds<>: [0.001, 0.1]
  max_force:
    type: double
    default_value: 100.0
    description: 'Clamp of the output force magnitude [N].'
    validation:
      bounds<>: [0.0, 500.0]
  max_torque:
    type: double
    default_value: 2.0
    description: 'Clamp of the output torque magnitude [N m].'
    validation:
      bounds<>: [0.0, 20.0]
  passivity:
    type: bool
    default_value: true
    description: 'Enable the time-domain passivity observer/controller.'
  max_passivity_damping:
    type: double
    default_value: 300.0
    description: 'Cap of the passivity controller damping [N s/m].'
    validation:
      bounds<>: [0.0, 5000.0]
  # ---- safe start (issue 13; README, virtual environment: safe start)
  reacquire_max_depth:
    type: double
    default_value: 0.0005
    description: >-
      Deepest burr penetration [m] at which a tool found in contact with a mesh or the voxel
      tooth (at a start, a reset or a scene change) gets its proxy re-found on the surface
      and the force ramped in; deeper, or with the burr centre inside, it is released (no
      force until it has left every object). Half-spaces, boxes and spheres re-acquire at any
      depth.
    validation:
      bounds<>: [0.0, 0.005]
  engage_force_rate:
    type: double
    default_value: 50.0
    description: >-
      Ramp of the force while engaging [N/s]: a re-acquired contact's force is limited to
      rate x time (0.05 N more per 1 kHz cycle), the output of a replaced scene, tool or
      setting fades out at this rate. The torque ramps in the same time (rate x max_torque /
      max_force).
    validation:
      bounds<>: [1.0, 1000.0]
  twist_timeout:
    type: double
    default_value: 0.05
    description: 'Use measured_cv if younger than this [s], else a finite difference of the poses.'
    validation:
      bounds<>: [0.0, 1.0]
  diagnostics_rate:
    type: double
    default_value: 1.0
    description: 'Rate of /diagnostics [Hz] (read at start).'
    read_only: true
    validation:
      bounds<>: [0.1, 50.0]
  marker_rate:
    type: double
    default_value: 30.0
    description: 'Rate of contact_markers [Hz] (read at start).'
    read_only: true
    validation:
      bounds<>: [0.1, 200.0]
  # ---- drilling (a scene with a voxel tooth, e.g. drill_tooth; virtual_env.drilling)
  drill:
    type: bool
    default_value: false
    description: >-
      Drill on (the burr cuts the voxel tooth) or off; also the drill service
      (std_srvs/SetBool). Switching it on is refused on a scene without a voxel tooth; kept
      across scene changes.
  burr_speed:
    type: double
    default_value: 20943.951023931954
    description: >-
      Burr speed [rad/s] (20944 rad/s = 200 000 rpm, an electric high-speed handpiece); the
      removal rate grows with it (virtual_env.drilling's removal model).
    validation:
      bounds<>: [0.0, 100000.0]
  vibration_amplitude:
    type: double
    default_value: 0.0
    description: >-
      Spindle vibration felt while cutting [N], along the contact normal at 250 Hz (0 = off).
    validation:
      bounds<>: [0.0, 10.0]
  tooth_state_file:
    type: string
    default_value: 'tooth_state.npz'
    description: >-
      File of the save_tooth/load_tooth services (.npz; relative to the working directory).
    validation:
      not_empty<>: []
  removal_events_rate:
    type: double
    default_value: 30.0
    description: 'Rate of removal_events messages [Hz] (read at start).'
    read_only: true
    validation:
      bounds<>: [1.0, 200.0]
  removal_events_max_points:
    type: int
    default_value: 20000
    description: >-
      Most removed voxels per removal_events message; the rest follow in the next (read at
      start).
    read_only: true
    validation:
      bounds<>: [1, 1000000]
  mesh_rate:
    type: double
    default_value: 10.0
    description: >-
      Rate of tooth_mesh updates of the re-meshed chunks [Hz] (read at start; 0 = no meshes).
      Meshing runs in a thread of its own, never in the executor of the 1 kHz pose callback.
    read_only: true
    validation:
      bounds<>: [0.0, 60.0]
  realtime_priority:
    type: int
    default_value: 1
    description: >-
      SCHED_FIFO priority of the render path (the input thread that renders each measured_cp
      and the DDS threads that deliver it), set at start with wall-clock time only (ignored
      with use_sim_time); keep it below control_node's realtime_priority. The executor thread
      and the mesher stay normally scheduled. 0 = normal scheduling (read at start)
    read_only: true
    validation:
      bounds<>: [0, 99]
