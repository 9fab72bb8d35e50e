"""The haptic graph for ``ros2 launch``.

    ros2 launch haptic_bringup haptic.launch.py strategy:=computed_torque_pi scene:=tooth

Starts driver_node (sim backend unless backend:=udp), control_node, virtual_env_node,
frontend_bridge (frontend:=false to leave it out; the view on http://127.0.0.1:8080/) and,
with record:=true, recorder_node. With user_script:='' the simulated hand follows
sim/hand_target, i.e. the browser. Real-time mode by default; mode:=lockstep runs every node on
the driver's /clock. ``make demo`` starts the same executables without launch
(haptic_bringup.session).

Only the ``launch`` package is used (``ExecuteProcess`` of each installed executable with
``--ros-args``), not ``launch_ros``: launch_ros imports ``composition_interfaces`` (for
composable nodes, which this graph does not use), which the ros-jazzy-* wheels do not ship, so
``ros2 launch`` (launch + ros2launch + ros2cli) works with the venv set-up as well as with a
full ROS 2 install.
"""

from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression


def _node(package: str, executable: str, parameters: dict, **kwargs) -> ExecuteProcess:
    """``lib/<package>/<executable> --ros-args -r __node:=<executable> -p name:=value ...``;
    string values are YAML-quoted (an empty one stays a string)."""
    command = [str(Path(get_package_prefix(package)) / 'lib' / package / executable),
               '--ros-args', '-r', f'__node:={executable}']
    for name, (value, quoted) in parameters.items():
        quote = "'" if quoted else ''
        command += ['-p', [f'{name}:={quote}', value, quote]]
    return ExecuteProcess(cmd=command, name=executable, output='screen', **kwargs)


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
        DeclareLaunchArgument('frontend', default_value='true',
                              description='start frontend_bridge (WebSocket + browser view)'),
        DeclareLaunchArgument('frontend_host', default_value='127.0.0.1',
                              description='address of the bridge (beyond loopback only when '
                              'you mean it)'),
        DeclareLaunchArgument('frontend_port', default_value='8765'),
        DeclareLaunchArgument('frontend_http_port', default_value='8080'),
    ]
    return LaunchDescription([
        *arguments,
        _node('haptic_driver', 'driver_node',
              {'mode': (mode, False), 'backend': (LaunchConfiguration('backend'), False),
               'user_script': (LaunchConfiguration('user_script'), True)}),
        _node('haptic_control', 'control_node',
              {'strategy': (strategy, False), 'use_sim_time': (use_sim_time, False),
               'sync_servo_cf': (use_sim_time, False)}),
        _node('virtual_env', 'virtual_env_node',
              {'scene': (LaunchConfiguration('scene'), True),
               'use_sim_time': (use_sim_time, False)}),
        _node('haptic_frontend', 'frontend_bridge',
              {'host': (LaunchConfiguration('frontend_host'), True),
               'port': (LaunchConfiguration('frontend_port'), False),
               'http_port': (LaunchConfiguration('frontend_http_port'), False),
               'use_sim_time': (use_sim_time, False)},
              condition=IfCondition(LaunchConfiguration('frontend'))),
        _node('haptic_tools', 'recorder_node',
              {'output': (LaunchConfiguration('bag'), True), 'strategy': (strategy, False),
               'use_sim_time': (use_sim_time, False)},
              condition=IfCondition(LaunchConfiguration('record'))),
    ])
