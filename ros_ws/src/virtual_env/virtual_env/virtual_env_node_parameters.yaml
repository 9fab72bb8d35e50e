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
