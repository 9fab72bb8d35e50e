# Example override file for control_node: copy it, change what you need, and pass it with
#   ros2 run haptic_control control_node --ros-args --params-file config/control.yaml
# Every parameter -- type, default, unit, range, what it does -- is declared once, in
#   ros_ws/src/haptic_control/haptic_control/control_node_parameters.yaml
# (`ros2 param describe /control_node <name>` shows the same). List here only the values you
# change; floating-point values need a decimal point (ROS parameters are typed).
control_node:
  ros__parameters:
    strategy: computed_torque_pi    # open_loop | gravity_compensation | computed_torque |
                                    #   computed_torque_pi
