# Example override file for driver_node: copy it, change what you need, and pass it with
#   ros2 run haptic_driver driver_node --ros-args --params-file config/driver_params.yaml
# Every parameter -- type, default, unit, range, what it does -- is declared once, in
#   ros_ws/src/haptic_driver/haptic_driver/driver_node_parameters.yaml
# (`ros2 param describe /driver_node <name>` shows the same); the simulated plant's settings
# are in ros_ws/src/haptic_driver/config/driver.yaml. List here only the values you change;
# floating-point values need a decimal point (ROS parameters are typed).
driver_node:
  ros__parameters:
    backend: sim                  # sim | udp (the real-time board, docs/udp_protocol.md)
    mode: realtime                # realtime (wall clock) | lockstep (sim time, /clock)
    # for the real device, e.g.:
    # backend: udp
    # udp:
    #   board_host: 192.168.1.20  # the board's address
