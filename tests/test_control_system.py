"""System test: the INSTALLED driver (sim, lockstep, scripted hand) and control_node as processes.

Shows, through the real graph, what the in-process strategy tests show: computed torque lowers
the force the simulated hand feels (``sim/interaction_wrench``) in free-space motion compared
with open loop, and on an uncalibrated device (``calibration_file:=nominal``) the force PI
makes the actuator wrench from the measured currents (``measured_cf``) track a constant
``servo_cf`` plus the feed-forward, which computed torque alone misses by the amplifiers'
gain and the current sensors' zero errors. Needs ``make setup`` and the ``make test``
environment. Each run uses its own ROS_DOMAIN_ID. The test process plays virtual_env:
it publishes a constant ``servo_cf`` (with a long ``reference_timeout`` so the result does
not depend on how fast lockstep runs).
"""

from __future__ import annotations

from pathlib import Path
import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
import rclpy
from sensor_msgs.msg import JointState

from haptic_common.qos import STREAM_QOS

pytestmark = pytest.mark.system

NS = '/haptic'

FREE_MOTION = """\
intended_motion:
  reference: home
  waypoints:
    - {time: 0.3, position: [0.0, 0.0, 0.0], grip: 1.0, active_force: [0.0, 0.0, 0.0]}
    - {time: 0.7, position: [0.015, 0.0, 0.010]}
    - {time: 1.1, position: [-0.010, 0.010, -0.010]}
    - {time: 1.5, position: [0.0, 0.0, 0.0]}
"""
HOLD = """\
intended_motion:
  reference: home
  waypoints:
    - {time: 0.0, position: [0.0, 0.0, 0.0], grip: 1.0, active_force: [0.0, 0.0, 0.0]}
"""


def run_graph(start_node, ros_domain_id: int, tmp_path: Path, strategy: str, script: str,
              steps: int, fe=None, control_args: tuple[str, ...] = ()):
    """Run driver (lockstep) + control_node; return (times, felt wrenches, command count,
    measured_cf wrenches in stamp order)."""
    domain = ros_domain_id
    script_path = tmp_path / f'script_{strategy}.yaml'
    script_path.write_text(script)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('control_system_test', namespace=NS, context=ctx)
    felt: dict[int, np.ndarray] = {}
    measured: dict[int, np.ndarray] = {}
    commands = []

    def on_felt(msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        felt[key] = np.array([f.x, f.y, f.z, t.x, t.y, t.z])

    def on_measured(msg: WrenchStamped) -> None:
        f, t = msg.wrench.force, msg.wrench.torque
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        measured[key] = np.array([f.x, f.y, f.z, t.x, t.y, t.z])

    qos = STREAM_QOS  # keep every sample, as a recorder does
    node.create_subscription(WrenchStamped, 'sim/interaction_wrench', on_felt, qos)
    node.create_subscription(WrenchStamped, 'measured_cf', on_measured, qos)
    node.create_subscription(JointState, 'current_command', commands.append, qos)
    # Subscribing to leg_states lets the driver wait until this node is matched (below), so
    # the first steps' ground truth is not lost to discovery.
    node.create_subscription(JointState, 'leg_states', lambda _msg: None, qos)
    servo = node.create_publisher(WrenchStamped, 'servo_cf', 10)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    control = start_node('haptic_control', 'control_node',
                         '-p', 'use_sim_time:=true', '-p', f'strategy:={strategy}',
                         '-p', 'reference_timeout:=10.0', *control_args)
    # Let the control node come up first, so the driver's first step is answered promptly.
    deadline = time.monotonic() + 30
    while node.count_publishers(f'{NS}/current_command') == 0 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    msg = WrenchStamped()
    msg.header.frame_id = 'base'
    if fe is not None:
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = fe[:3]
        for _ in range(20):
            servo.publish(msg)
            executor.spin_once(timeout_sec=0.01)
    driver = start_node('haptic_driver', 'driver_node',
                        '-p', 'mode:=lockstep', '-p', 'backend:=sim',
                        '-p', f'max_steps:={steps}', '-p', f'user_script:={script_path}',
                        '-p', 'seed:=3',
                        # engaged within the first 0.1 s, before the windows measured here
                        '-p', 'engagement_ramp_time:=0.1',
                        '-p', 'lockstep_wait_for_subscribers:=2')  # control + this node
    try:
        last_servo = 0.0
        deadline = time.monotonic() + 120
        while driver.running() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.005)
            if fe is not None and time.monotonic() - last_servo > 0.005:
                servo.publish(msg)
                last_servo = time.monotonic()
        for _ in range(50):  # drain
            executor.spin_once(timeout_sec=0.01)
        assert driver.returncode == 0, driver.log[-3000:]
        assert control.running(), control.log
    finally:
        driver.stop()
        control.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    keys = sorted(felt)
    times = (np.array(keys) - keys[0]) * 1e-9 if keys else np.zeros(0)
    return (times, np.array([felt[k] for k in keys]), len(commands),
            np.array([measured[k] for k in sorted(measured)]))


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x**2, axis=1))))


def test_computed_torque_lowers_felt_force_in_free_space(start_node, ros_domain_id, tmp_path):
    steps = 1500
    results = {}
    for strategy in ('open_loop', 'computed_torque'):
        times, felt, commands, _measured = run_graph(start_node, ros_domain_id, tmp_path,
                                                     strategy, FREE_MOTION, steps)
        assert commands >= 0.95 * steps
        assert felt.shape[0] >= 0.95 * steps
        results[strategy] = _rms(felt[times > 0.3][:, :3])
    # Open loop: the hand carries the device (weight 11 N, inertia, friction).
    print('felt force RMS [N]', results)
    assert results['computed_torque'] < 0.3 * results['open_loop'], results


def test_force_pi_makes_the_wanted_wrench_flow(start_node, ros_domain_id, tmp_path):
    """The PI loop's job, through the graph: measured_cf -> servo_cf + G(X) (what the
    feed-forward asks for). With the hand holding the tool still, the felt force is not the
    measure of it: the legs' stiction (up to 3.3 N along z) takes up what the loop corrects."""
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.dynamics import inverse_dynamics
    from haptic_model.kinematics import shift_wrench, wrench_from_leg_forces

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    pose = device.home_pose
    gravity = inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model='simplified')
    fe = np.array([2.0, -1.0, 5.0])
    target = fe + shift_wrench(wrench_from_leg_forces(device, pose, gravity),
                               pose[:3, :3] @ device.tcp_offset)[:3]
    steps = 1000
    errors = {}
    for strategy in ('computed_torque', 'computed_torque_pi'):
        _times, _felt, _commands, measured = run_graph(
            start_node, ros_domain_id, tmp_path, strategy, HOLD, steps, fe=fe,
            # 5 N is contact: without the contact Coulomb memory the wanted wrench is Fe + G
            control_args=('-p', 'calibration_file:=nominal',
                          '-p', 'contact_friction_memory:=false'))
        tail = measured[500:, :3]
        assert tail.shape[0] > 300
        errors[strategy] = float(np.abs(tail.mean(axis=0) - target).max())
    print('constant servo_cf, measured_cf worst-axis mean error [N]', errors)
    assert errors['computed_torque'] > 0.1, errors
    assert errors['computed_torque_pi'] < 0.2 * errors['computed_torque'], errors
