# Dental scene: a procedurally generated molar crown (virtual_env.tooth, 20480 triangles,
# watertight) set into a jaw block. SI units, base frame.
# Home TCP = (0, 0, 0.20881468525362276) m. The cusp tips are 3.961853 mm above the mesh
# origin, so the mesh origin at z = 0.20881468525362276 - 0.003 - 0.003961853 = 0.2018528 m
# puts them 3 mm below the home TCP (2 mm below the bottom of a 1 mm burr); the TCP is right
# above the central fossa.
name: tooth
objects:
  - name: molar
    type: mesh
    file: ../meshes/molar.stl   # written by: python -m virtual_env.tooth meshes/molar.stl
    scale: 1.0
    pose: {position: [0.0, 0.0, 0.2018528], rpy: [0.0, 0.0, 0.0]}
    stiffness: 4.0e4   # N/m, enamel
    damping: 25.0      # N s/m (>= k T / 2 = 20 N s/m at 1 kHz)
    color: [0.96, 0.94, 0.86, 1.0]
  - name: jaw
    type: box
    # top face 1 mm below the mesh origin (z = 0.2008528), the crown stands 5.0 mm proud
    size: [0.030, 0.014, 0.010]
    pose: {position: [0.0, 0.0, 0.1958528]}
    stiffness: 1.0e4   # N/m, gingiva/bone block: softer than enamel
    damping: 8.0       # N s/m
    color: [0.85, 0.45, 0.5, 1.0]
