# Drilling scene: the procedural molar as a labelled, removable voxel tooth (0.1 mm voxels:
# enamel, dentine, pulp chamber, an occlusal caries lesion in the central fossa; see
# virtual_env.tissue.ToothLayers) standing 7 mm proud of a rigid gingiva/jaw block. SI units,
# base frame. Placed as the `tooth` scene's molar: mesh origin at z = 0.2018528 m, cusp tips
# 3 mm below the home TCP (0, 0, 0.20881468525362276), the TCP right above the central fossa.
name: drill_tooth
objects:
  - name: tooth
    type: volume
    procedural: molar            # virtual_env.tissue.build_molar_volume (reproducible)
    spacing: 1.0e-4              # m, voxel edge
    pose: {position: [0.0, 0.0, 0.2018528]}
    # per-tissue contact and cutting properties: virtual_env.tissue.DEFAULT_TISSUES unless
    # given here (stiffness N/m, damping N s/m, hardness Pa, threshold_force N)
  - name: gingiva
    type: box
    # top face at the volume's lowest voxel layer, 3 mm below the mesh origin
    # (z = 0.1988528 m): the crown stands 7 mm proud of it
    size: [0.030, 0.014, 0.010]
    pose: {position: [0.0, 0.0, 0.1938528]}
    stiffness: 1.0e4   # N/m, gingiva over bone: softer than enamel
    damping: 8.0       # N s/m
    forbidden: true    # touching it counts against the trainee
    color: [0.85, 0.45, 0.5, 1.0]
