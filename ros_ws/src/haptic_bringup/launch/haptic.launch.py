"""The haptic graph for users with a full ROS 2 install.

    ros2 launch haptic_bringup haptic.launch.py strategy:=computed_torque_pi scene:=tooth

Starts driver_node (sim backend unless backend:=udp), control_node, virtual_env_node and,
with record:=true, recorder_node. Real-time mode by default; mode:=lockstep runs every node on
the driver's /clock. ``make demo`` starts the same executables without launch
(haptic_bringup.session), because no launch wheel exists for the venv set-up.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    config = Path(get_package_share_directory('haptic_bringup')) / 'config'
    strategy = LaunchConfiguration('strategy')
    mode = LaunchConfiguration('mode')
    use_sim_time = PythonExpression(["'", mode, "' == 'lockstep'"])
    arguments = [
        DeclareLaunchArgument('strategy', default_value='computed_torque_pi',
                              choices=['open_loop', 'gravity_compensation', 'computed_torque',
                                       'computed_torque_pi']),
        DeclareLaunchArgument('mode', default_value='realtime', choices=['realtime', 'lockstep']),
        DeclareLaunchArgument('backend', default_value='sim', choices=['sim', 'udp']),
        DeclareLaunchArgument('scene', default_value='wall',
                              description='virtual_env scene name or YAML path'),
        DeclareLaunchArgument('user_script', default_value=str(config / 'user_session.yaml'),
                              description="simulated user's intended motion ('' = hold still)"),
        DeclareLaunchArgument('record', default_value='false'),
        DeclareLaunchArgument('bag', default_value='haptic_session',
                              description='bag directory for record:=true'),
    ]
    return LaunchDescription([
        *arguments,
        Node(package='haptic_driver', executable='driver_node', name='driver_node',
             output='screen',
             parameters=[{'mode': mode, 'backend': LaunchConfiguration('backend'),
                          'user_script': LaunchConfiguration('user_script')}]),
        Node(package='haptic_control', executable='control_node', name='control_node',
             output='screen',
             parameters=[{'strategy': strategy, 'use_sim_time': use_sim_time,
                          'sync_servo_cf': use_sim_time}]),
        Node(package='virtual_env', executable='virtual_env_node', name='virtual_env_node',
             output='screen',
             parameters=[{'scene': LaunchConfiguration('scene'), 'use_sim_time': use_sim_time}]),
        Node(package='haptic_tools', executable='recorder_node', name='recorder_node',
             output='screen', condition=IfCondition(LaunchConfiguration('record')),
             parameters=[{'output': LaunchConfiguration('bag'), 'strategy': strategy,
                          'use_sim_time': use_sim_time}]),
    ])
