# The paper's experiment: a horizontal virtual wall of stiffness 50 N/mm, 10 mm below the tool
# centre point (TCP) at the device's home pose; normal +z, the user pushes down. SI units.
name: wall
objects:
  - name: wall
    type: halfspace
    normal: [0.0, 0.0, 1.0]
    # Home TCP z = home platform z 0.168815 m + tcp_offset 0.040 m = 0.20881468525362276 m
    # (base frame, haptic_model's config/device.yaml); wall surface 0.010 m below it:
    # 0.168815 + 0.040 - 0.010 = 0.19881468525362276 m.
    offset: 0.19881468525362276
    stiffness: 5.0e4   # N/m (50 N/mm, the paper's wall)
    damping: 30.0      # N s/m along the normal (>= k T / 2 = 25 N s/m at 1 kHz)
