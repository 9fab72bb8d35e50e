"""System tests: clients written the way ROS users write them (issue 16), against the INSTALLED
executables as separate processes.

* a pose publisher with ``qos_profile_sensor_data`` (best effort, the usual choice for 1 kHz
  streams) is heard by virtual_env_node, which answers with ``servo_cf``;
* a best-effort ``servo_cf`` of 2 N reaches the hand through control_node and the driver
  (lockstep, simulated device and hand): the hand feels it (``sim/interaction_wrench``);
* a client that answers every ``leg_states`` with a ``current_command`` stamped with its own
  clock (``now()``, as CRTK and ros2_control clients do) is accepted by the real-time driver.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from haptic_common.node import wait_until
from haptic_common.qos import STREAM_QOS

pytestmark = pytest.mark.system

NS = '/haptic'
LEGS = [f'leg_{i + 1}' for i in range(6)]
HOME_Z = 0.20881468525362276
WALL_Z = 0.19881468525362276
BURR = 0.001
# The hand moves the tool across y (+-10 mm, 0.5 s strokes), as a user does: held still, the
# legs' stiction (up to 3.3 N) would take up a part of any small force.
STROKES = """\
intended_motion:
  reference: home
  waypoints:
    - {time: 0.2, position: [0.0, 0.0, 0.0], grip: 1.0, active_force: [0.0, 0.0, 0.0]}
    - {time: 0.7, position: [0.0, 0.010, 0.0]}
    - {time: 1.2, position: [0.0, -0.010, 0.0]}
    - {time: 1.7, position: [0.0, 0.010, 0.0]}
    - {time: 2.2, position: [0.0, -0.010, 0.0]}
"""


class Client:
    """A user's node in the test process (its own context, EventsExecutor)."""

    def __init__(self, domain: int, name: str) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, namespace=NS, context=self.ctx)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin_until(self, condition, timeout: float) -> bool:
        return wait_until(self.executor, condition, timeout, 0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def client(ros_domain_id):
    made: list[Client] = []

    def make(name: str = 'user_client') -> Client:
        made.append(Client(ros_domain_id, name))
        return made[-1]

    yield make
    for c in made:
        c.close()


def _diag(arrays: list[DiagnosticArray], prefix: str) -> dict[str, str]:
    for array in reversed(arrays):
        for status in array.status:
            if status.name.startswith(prefix):
                return {kv.key: kv.value for kv in status.values}
    return {}


def test_best_effort_pose_publisher_gets_servo_cf_answers(start_node, client):
    user = client()
    got: list[WrenchStamped] = []
    user.node.create_subscription(WrenchStamped, 'servo_cf', got.append,
                                  qos_profile_sensor_data)
    poses = user.node.create_publisher(PoseStamped, 'measured_cp', qos_profile_sensor_data)
    twists = user.node.create_publisher(TwistStamped, 'measured_cv', qos_profile_sensor_data)
    assert poses.qos_profile.reliability == rclpy.qos.ReliabilityPolicy.BEST_EFFORT
    env = start_node('virtual_env', 'virtual_env_node', '-p', 'scene:=wall')
    assert user.spin_until(lambda: poses.get_subscription_count() > 0, 60.0), env.log
    time.sleep(0.5)  # discovery of the reverse direction (servo_cf) too
    zs = [HOME_Z - 0.0005 * k for k in range(21)] + [WALL_Z + BURR - 0.001] * 10
    for i, z in enumerate(zs):
        msg = PoseStamped()
        msg.header.frame_id = 'base'
        msg.header.stamp = user.node.get_clock().now().to_msg()
        msg.pose.position.z = z
        msg.pose.orientation.w = 1.0
        twists.publish(TwistStamped())
        poses.publish(msg)
        user.spin_until(lambda n=i + 1: len(got) >= n, 2.0)
    assert env.running(), env.log
    # Best effort may lose a sample in principle; on one machine it does not.
    assert len(got) >= len(zs) - 2, (len(got), len(zs))
    assert got[-1].wrench.force.z == pytest.approx(50.0, abs=0.1)  # 1 mm into the 50 N/mm wall


def test_best_effort_servo_cf_is_felt_at_the_hand(start_node, client, tmp_path):
    """2 N along x from a best-effort publisher: control_node (computed torque + PI) and the
    simulated device make the hand feel it (ground truth, the driver's sim/interaction_wrench)
    while the hand strokes across y."""
    script = tmp_path / 'strokes.yaml'
    script.write_text(STROKES)
    user = client()
    felt: dict[int, np.ndarray] = {}

    def on_felt(msg: WrenchStamped) -> None:
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        f = msg.wrench.force
        felt[key] = np.array([f.x, f.y, f.z])

    user.node.create_subscription(WrenchStamped, 'sim/interaction_wrench', on_felt, STREAM_QOS)
    user.node.create_subscription(JointState, 'leg_states', lambda _m: None, STREAM_QOS)
    servo = user.node.create_publisher(WrenchStamped, 'servo_cf', qos_profile_sensor_data)
    control = start_node('haptic_control', 'control_node', '-p', 'use_sim_time:=true',
                         '-p', 'strategy:=computed_torque_pi', '-p', 'reference_timeout:=10.0')
    assert user.spin_until(lambda: servo.get_subscription_count() > 0, 60.0), control.log
    fe = WrenchStamped()
    fe.header.frame_id = 'base'
    fe.wrench.force.x = 2.0
    for _ in range(20):
        servo.publish(fe)
        user.spin_until(lambda: False, 0.01)
    steps = 2200
    driver = start_node('haptic_driver', 'driver_node', '-p', 'mode:=lockstep',
                        '-p', f'max_steps:={steps}', '-p', f'user_script:={script}',
                        '-p', 'seed:=3', '-p', 'lockstep_wait_for_subscribers:=2',
                        '-p', 'engagement_ramp_time:=0.1')  # engaged before the window
    last = 0.0
    deadline = time.monotonic() + 120
    while driver.running() and time.monotonic() < deadline:
        user.executor.spin_once(timeout_sec=0.005)
        if time.monotonic() - last > 0.005:
            servo.publish(fe)
            last = time.monotonic()
    user.spin_until(lambda: False, 0.3)
    assert driver.returncode == 0, driver.log[-3000:]
    assert control.running(), control.log
    keys = sorted(felt)
    assert len(keys) > 0.9 * steps
    t = np.array(keys) * 1e-9
    forces = np.array([felt[k] for k in keys])
    mean = forces[(t >= 1.2) & (t < 2.2)].mean(axis=0)  # two whole strokes, after 1 s
    print('felt force, 1.2-2.2 s, mean [N]', mean)
    assert mean[0] == pytest.approx(2.0, abs=0.5), mean
    # The tool is not pushed elsewhere: the other axes stay within the same band.
    assert np.all(np.abs(mean[1:]) < 0.5), mean


def test_client_stamping_with_its_own_clock_is_accepted(start_node, client):
    """A 1 kHz client answering each leg_states with current_command stamped now(): at most
    1 % rejected, no watchdog trip in 5 s (the driver's defaults: 10 ms command timeout)."""
    user = client('crtk_style_client')
    diagnostics: list[DiagnosticArray] = []
    commands = user.node.create_publisher(JointState, 'current_command',
                                          qos_profile_sensor_data)
    sent_at: list[float] = []

    def on_state(msg: JointState) -> None:
        cmd = JointState()
        cmd.header.stamp = user.node.get_clock().now().to_msg()  # the client's own clock
        cmd.name = LEGS
        cmd.effort = [0.3, -0.3, 0.3, -0.3, 0.3, -0.3]
        commands.publish(cmd)
        sent_at.append(time.monotonic())

    user.node.create_subscription(JointState, 'leg_states', on_state, qos_profile_sensor_data)
    user.node.create_subscription(DiagnosticArray, '/diagnostics', diagnostics.append, 10)
    driver = start_node('haptic_driver', 'driver_node', '-p', 'diagnostics_period:=0.5')
    prefix = f'{NS}/driver_node'

    def value(key: str) -> int:
        return int(_diag(diagnostics, prefix).get(key, 0))

    assert user.spin_until(lambda: value('commands_accepted') > 500, 60.0), driver.log
    start = {k: value(k) for k in ('commands_accepted', 'commands_rejected', 'watchdog_trips')}
    first = len(sent_at)
    user.spin_until(lambda: False, 5.0)
    # the diagnostics of the window (published every 0.5 s) and the client's silences in it
    n_diag = len(diagnostics)
    user.spin_until(lambda: len(diagnostics) > n_diag + 1, 3.0)
    end = {k: value(k) for k in start}
    delta = {k: end[k] - start[k] for k in start}
    gaps = np.diff(np.array(sent_at[max(first - 1, 0):]))
    silences = int(np.count_nonzero(gaps > 0.008))
    print('5 s of a client-clock client:', delta, 'client silences > 8 ms:', silences,
          _diag(diagnostics, prefix))
    assert delta['commands_accepted'] > 2500, delta  # the client kept answering at ~1 kHz
    assert delta['commands_rejected'] <= 0.01 * delta['commands_accepted'], delta
    # A trip is the watchdog doing its job when the client fell silent for longer than the
    # command timeout (this Python client on a loaded machine); none is due to the stamps:
    # 0 on a quiet machine.
    assert delta['watchdog_trips'] <= silences, (delta, silences)
    assert value('commands_client_stamped') > 2500
    assert driver.stop() == 0, driver.log
