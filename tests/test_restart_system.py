"""System test (issue 13): kill (SIGKILL, a crash) and restart control_node and
virtual_env_node while the simulated hand holds the tool in free space (and virtual_env while
it presses on the wall), and the driver with its simulated device, the real-time graph of
the INSTALLED executables. A restarted node's output flows again and the engagement returns to
``engaged``; the force the hand feels (the driver's ground truth ``sim/interaction_wrench``)
should change by at most 1 N from one device cycle to the next around each death and return.
"""

from __future__ import annotations

import signal
import threading
import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from haptic_common.cdr import parse_wrench_stamped
from haptic_common.node import wait_until
from haptic_common.qos import LATCHED_QOS, STREAM_QOS
from haptic_common.raw_intake import RawIntake

pytestmark = pytest.mark.system

NS = '/haptic'
MAX_STEP_N = 1.0
# free space at home until 1000 s (the kills in free space happen first), then down onto the
# wall 10 mm below home (2 mm into it: the hand presses with ~14 N/mm x 2 mm)
SCRIPT = """\
intended_motion:
  reference: home
  waypoints:
    - {time: 0.0, position: [0.0, 0.0, 0.0], grip: 1.0, active_force: [0.0, 0.0, 0.0]}
    - {time: %(t_free)f, position: [0.0, 0.0, 0.0]}
    - {time: %(t_contact)f, position: [0.0, 0.0, -0.012]}
"""


class Watcher:
    """The test's view of the graph. The three 1 kHz streams are taken raw by a thread of
    their own (:class:`RawIntake`), so that neither a condition check nor a diagnostics
    callback of the executor holds them up (as it did the fuzz test's peer: reports read
    50-80 s late); the executor keeps the latched ``engagement`` (and a subclass's
    diagnostics). Measured: this process used 6.0 s of CPU over the file's 38 s, 7.6 s with
    the streams taken by executor callbacks."""

    def __init__(self, domain: int) -> None:
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('restart_watcher', namespace=NS, context=self.ctx)
        self.executor = EventsExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self.felt: dict[int, np.ndarray] = {}  # stamp [ns] -> felt force [N]
        self.newest_felt_ns = 0
        self.commands = 0
        self.servo = 0
        self.engagement: list[str] = []
        # deep histories: a reader that falls behind for a moment must not lose the ramp
        deep = QoSProfile(depth=20000, reliability=STREAM_QOS.reliability)
        self.streams = RawIntake(self.node, 'streams')
        self.streams.subscribe(WrenchStamped, 'sim/interaction_wrench', deep, self._felt)
        self.streams.subscribe(JointState, 'current_command', deep, self._command)
        self.streams.subscribe(WrenchStamped, 'servo_cf', deep, self._servo)
        self.node.create_subscription(String, 'engagement',
                                      lambda m: self.engagement.append(m.data), LATCHED_QOS)
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_streams, name='streams', daemon=True)
        self._reader.start()

    def _read_streams(self) -> None:
        while not self._stop.is_set():
            self.streams.wait(0.05)

    def _felt(self, data: bytes, _received_s: float) -> None:
        sec, nanosec, _frame, values = parse_wrench_stamped(data)
        stamp_ns = sec * 1_000_000_000 + nanosec
        with self._lock:
            self.felt[stamp_ns] = np.array(values[:3])
            self.newest_felt_ns = max(self.newest_felt_ns, stamp_ns)

    def felt_after(self, stamp_ns: float) -> list[int]:
        """Stamps [ns] of the felt samples after ``stamp_ns`` (taken under the reader's lock)."""
        with self._lock:
            return [k for k in self.felt if k > stamp_ns]

    def _command(self, _data: bytes, _received_s: float) -> None:
        self.commands += 1

    def _servo(self, _data: bytes, _received_s: float) -> None:
        self.servo += 1

    def spin_until(self, condition, timeout: float) -> bool:
        return wait_until(self.executor, condition, timeout, 0.005)

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=5.0)
        self.executor.shutdown()
        self.streams.destroy()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def largest_step(felt: dict[int, np.ndarray]) -> tuple[float, float]:
    """Largest |felt force change| between consecutive device cycles [N], and when [s]."""
    keys = np.array(sorted(felt))
    forces = np.array([felt[k] for k in keys])
    gaps = np.diff(keys)
    steps = np.linalg.norm(np.diff(forces, axis=0), axis=1)
    # consecutive cycles only (a sample the watcher lost would merge two steps)
    period = np.median(gaps)
    steps = np.where(gaps < 1.5 * period, steps, 0.0)
    worst = int(np.argmax(steps))
    return float(steps[worst]), float((keys[worst + 1] - keys[0]) * 1e-9)


def _start_control_and_wall(start_node, watcher, env_args: tuple[str, ...]):
    """control_node and virtual_env_node (the wall), once both listen to the driver's side."""
    control = start_node('haptic_control', 'control_node')
    env = start_node('virtual_env', 'virtual_env_node', *env_args)
    assert watcher.spin_until(
        lambda: watcher.node.count_subscribers(f'{NS}/leg_states') >= 1
        and watcher.node.count_subscribers(f'{NS}/measured_cp') >= 1, 90.0)
    return control, env


@pytest.mark.xfail(strict=False, reason=(
    'issue 13, not yet reliable: passed in 5 of 5 runs on the quiet machine (largest felt step '
    '0.11-0.60 N), but measured 0.5-1.15 N (limit 1 N) on a loaded one; the graph does not fit '
    '2 cores yet (issue 17) and its stalls reach the hand'))
def test_kill_and_restart_control_and_virtual_env_never_jolt(start_node, ros_domain_id,
                                                             tmp_path):
    watcher = Watcher(ros_domain_id)
    restarts: dict[str, float] = {}
    try:
        env_args = ('-p', 'scene:=wall')
        control, env = _start_control_and_wall(start_node, watcher, env_args)
        script = tmp_path / 'script.yaml'
        # the contact phase starts once the free-space kill is done (set below, in device
        # time = wall time of the real-time driver): start far ahead, re-timed by a restart
        script.write_text(SCRIPT % {'t_free': 1000.0, 't_contact': 1002.0})
        driver = start_node('haptic_driver', 'driver_node', '-p', f'user_script:={script}')
        assert watcher.spin_until(lambda: 'engaged' in watcher.engagement
                                  and len(watcher.felt) > 100, 90.0), (
            watcher.engagement, watcher.commands, len(watcher.felt), driver.log, control.log)

        kills: dict[str, int] = {}
        windows: dict[str, tuple[int, int]] = {}  # felt stamps from the kill to re-engaged

        def restart(proc, package, name, *args, wait_for):
            kills[name] = watcher.newest_felt_ns
            proc.proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=10)
            watcher.spin_until(lambda: False, 0.5)  # the graph without it
            before = wait_for()
            started = time.monotonic()
            new = start_node(package, name, *args)
            assert watcher.spin_until(lambda: wait_for() > before + 100, 90.0), new.log
            restarts[f'{name} ({len(restarts)})'] = time.monotonic() - started
            assert watcher.spin_until(lambda: watcher.engagement[-1] == 'engaged', 30.0)
            watcher.spin_until(lambda: False, 1.5)  # fully ramped in again
            windows[f'{name} ({len(windows)})'] = (kills[name] - 100_000_000,
                                                   watcher.newest_felt_ns)
            return new

        # free space: the controller dies and comes back
        control = restart(control, 'haptic_control', 'control_node',
                          wait_for=lambda: watcher.commands)
        assert driver.running(), driver.log
        # virtual_env dies and comes back (free space: nothing to feel, output must flow)
        env = restart(env, 'virtual_env', 'virtual_env_node', *env_args,
                      wait_for=lambda: watcher.servo)
        assert driver.running() and control.running() and env.running()
    finally:
        watcher.close()
    # From 0.1 s before each kill to 1.5 s after the restarted node's output flows and the
    # driver is engaged again.
    worst = {}
    for name, (begin, end) in windows.items():
        part = {k: v for k, v in watcher.felt.items() if begin <= k <= end}
        worst[name] = largest_step(part)
    print('restart -> output flowing again [s]:', restarts)
    print('largest felt force step per cycle [N], at [s] into the window:', worst)
    # In contact (not in this test, issue 13 left open on this branch): the fade of the last
    # command (gravity plus the wall's force) gave up to 1.5 N a cycle when the controller
    # died, and a virtual_env restart needs the renderer's safe start.
    assert all(step <= MAX_STEP_N for step, _at in worst.values()), worst


class ContactWatcher(Watcher):
    """Also keeps servo_cf's force (by stamp) and virtual_env's renderer diagnostics."""

    def __init__(self, domain: int) -> None:
        self.servo_z: list[tuple[float, float]] = []  # (stamp [s], device = wall time; fz, N)
        self.renderer_status: list[dict[str, str]] = []
        super().__init__(domain)
        from diagnostic_msgs.msg import DiagnosticArray

        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 10)

    def _servo(self, data: bytes, received_s: float) -> None:
        super()._servo(data, received_s)
        sec, nanosec, _frame, values = parse_wrench_stamped(data)
        self.servo_z.append((sec + 1e-9 * nanosec, values[2]))

    def _diag(self, msg) -> None:
        for st in msg.status:
            if st.name == 'virtual_env: renderer':
                self.renderer_status.append({kv.key: kv.value for kv in st.values})


def _press_on_the_wall(start_node, watcher, env_args, tmp_path):
    """control_node, virtual_env_node (the wall) and the driver, its simulated hand free for
    1 s, then pushing 0.5 mm past the first touch (the burr's surface 0.5 mm into the wall);
    returns once the wall's force is in and has been steady for 1.5 s."""
    control, env = _start_control_and_wall(start_node, watcher, env_args)
    script = tmp_path / 'script.yaml'
    text = SCRIPT % {'t_free': 1.0, 't_contact': 3.0}
    script.write_text(text.replace('-0.012', '-0.0095'))
    driver = start_node('haptic_driver', 'driver_node', '-p', f'user_script:={script}')
    assert watcher.spin_until(lambda: watcher.servo_z and watcher.servo_z[-1][1] > 5.0,
                              90.0), (driver.log, control.log, env.log)
    watcher.spin_until(lambda: False, 1.5)
    return control, env, driver


@pytest.mark.xfail(strict=False, reason=(
    'issue 13, not yet reliable: on the quiet machine 4 of 5 runs passed (largest felt step '
    '0.48-0.63 N); in one the restart took 9.4 s and a 1.85 N step came 1.2 s after the '
    'output resumed; the in-process start in contact ramps in (test_node_safe_start)'))
def test_restart_virtual_env_while_pushing_on_the_wall_keeps_the_wall(start_node,
                                                                      ros_domain_id, tmp_path):
    """Issue 13: the simulated hand presses on the wall (2 mm into it), virtual_env is killed
    (SIGKILL) and restarted. The restarted renderer finds the tool in the wall, re-finds the
    proxy on the surface and ramps the force in: servo_cf starts near zero, never steps by
    more than 1 N, reaches the wall's force again and keeps it (no loss of the wall, the hand
    never lifts off); the force felt at the hand steps <= 1 N a cycle from the restart on."""
    watcher = ContactWatcher(ros_domain_id)
    env_args = ('-p', 'scene:=wall')
    try:
        control, env, driver = _press_on_the_wall(start_node, watcher, env_args, tmp_path)
        before = float(np.median([f for _, f in watcher.servo_z[-200:]]))
        env.proc.send_signal(signal.SIGKILL)
        env.wait(timeout=10)
        watcher.spin_until(lambda: False, 0.5)  # the graph without it: the wall is gone
        # stamps, not arrival (the stamp is the device cycle's wall time)
        started = time.time()
        env = start_node('virtual_env', 'virtual_env_node', *env_args)
        assert watcher.spin_until(lambda: watcher.servo_z[-1][0] > started, 120.0), env.log
        first = min(i for i, (t, _) in enumerate(watcher.servo_z) if t > started)
        t_first = watcher.servo_z[first][0]
        # ramped in and settled (and the watcher's backlog read)
        assert watcher.spin_until(lambda: watcher.servo_z[-1][0] > t_first + 2.5, 60.0)
        restart_s = watcher.servo_z[first][0] - started
        # the felt force from the restart on: the driver's stream, matched all along (the
        # watcher's reader can match the restarted writer after its first outputs)
        felt_from = int(started * 1e9)
        assert driver.running() and control.running() and env.running()
    finally:
        watcher.close()
    after = np.array([f for _, f in watcher.servo_z[first:]])
    t_after = np.array([t for t, _ in watcher.servo_z[first:]])
    settled = float(np.median(after[-200:]))
    ramp_end = int(np.argmax(after >= 0.95 * settled))
    full_at = float(t_after[ramp_end] - t_after[0])
    # the ramp per message, not per cycle: a restarted renderer that skips poses (a start-up,
    # a loaded machine) goes on from its last output, not by the ramp of the gap's wall time
    # (after the ramp the output follows the tool: a stalled renderer's next answer may
    # differ by what the tool moved meanwhile; the felt force is the criterion there)
    steps = np.abs(np.diff(after[:ramp_end + 1])) if ramp_end else np.zeros(1)
    felt_step, felt_at = largest_step({k: v for k, v in watcher.felt.items() if k >= felt_from})
    print(f'before the kill {before:.2f} N; restart -> output {restart_s:.2f} s; first output '
          f'{after[0]:.3f} N; largest servo_cf step {steps.max():.3f} N; settled {settled:.2f} N '
          f'after {full_at:.2f} s; largest felt step after the restart {felt_step:.3f} N '
          f'(at {felt_at:.2f} s)')
    assert steps.max() <= MAX_STEP_N
    # the wall is kept: from the first output on, never back to zero (the hand never lifted)
    assert np.all(after[1:] > 0.0)
    assert settled > 5.0
    assert felt_step <= MAX_STEP_N
    # ramped in, not stepped to the spring's force: the restarted renderer found the tool in
    # the wall and re-found the proxy on its surface (its first outputs may precede the
    # watcher's match; the felt force above covers them)
    reasons = {s.get('start_reason') for s in watcher.renderer_status}
    assert 'reacquired_on_surface' in reasons, watcher.renderer_status[-3:]


@pytest.mark.xfail(strict=False, reason=(
    'issue 13, not reliable on a slow host: passed 6 of 6 at 10 MuJoCo steps in 172 us (largest '
    'felt step 0.15-0.42 N); failed once when the host had slowed to 314 us (the pressing '
    "hand's force not settled before the kill: 7.55 N against ~5 N), where the graph does not "
    'fit the 2 cores (issue 17)'))
def test_kill_control_while_pushing_on_the_wall_fades_and_ramps_back_in(start_node,
                                                                        ros_domain_id,
                                                                        tmp_path):
    """Issue 13, the controller in contact: the simulated hand presses on the wall (the burr
    0.5 mm into it) and control_node is killed (SIGKILL) and started again. The driver fades
    the last command out (the wall's force and gravity compensation with it), the new
    controller is ramped in: the force the hand feels steps <= 1 N a cycle from 0.1 s before
    the kill until 1.5 s after the graph is engaged again, and the wall is felt again."""
    watcher = ContactWatcher(ros_domain_id)
    env_args = ('-p', 'scene:=wall')
    try:
        control, env, driver = _press_on_the_wall(start_node, watcher, env_args, tmp_path)
        felt_before = watcher.felt[watcher.newest_felt_ns].copy()
        killed_ns = watcher.newest_felt_ns
        control.proc.send_signal(signal.SIGKILL)
        control.wait(timeout=10)
        watcher.spin_until(lambda: False, 0.5)  # the driver fades the last command out
        commands = watcher.commands
        started = time.time()
        control = start_node('haptic_control', 'control_node')
        assert watcher.spin_until(lambda: watcher.commands > commands + 100, 90.0), control.log
        restart_s = time.time() - started
        heard = len(watcher.engagement)
        assert watcher.spin_until(lambda: watcher.engagement[-1] == 'engaged', 30.0), (
            watcher.engagement[heard - 3:], driver.log[-2000:])
        watcher.spin_until(lambda: False, 1.5)  # fully ramped in again
        felt_after = watcher.felt[watcher.newest_felt_ns].copy()
        assert driver.running() and control.running() and env.running()
    finally:
        watcher.close()
    step, at = largest_step({k: v for k, v in watcher.felt.items() if k >= killed_ns - 100e6})
    print(f'control killed in contact: felt {felt_before.round(2)} N before, '
          f'{felt_after.round(2)} N after; restart -> commands flowing {restart_s:.2f} s; '
          f'largest felt step {step:.3f} N at {at:.2f} s into the window')
    assert step <= MAX_STEP_N
    # the wall is felt again (the hand still presses 0.5 mm past the first touch)
    assert abs(felt_after[2] - felt_before[2]) < 0.3 * abs(felt_before[2]), (felt_before,
                                                                            felt_after)


# the hand pressing on the wall from the device's first cycle on: the burr's surface 0.5 mm
# past the first touch (a restarted driver's new simulated device is there again at once)
PRESSING_SCRIPT = """\
intended_motion:
  reference: home
  waypoints:
    - {time: 0.0, position: [0.0, 0.0, -0.0095], grip: 1.0, active_force: [0.0, 0.0, 0.0]}
    - {time: 1000.0, position: [0.0, 0.0, -0.0095]}
"""


@pytest.mark.parametrize('hand', [
    'free',
    pytest.param('pressing', marks=pytest.mark.xfail(strict=False, reason=(
        'issue 13, not reliable on a slow host: passed 6 of 6 at 10 MuJoCo steps in 172 us '
        '(largest felt step 0.13-0.31 N); a 1.50 N step once the host had slowed to 314 us, '
        'where the graph does not fit the 2 cores (issue 17)'))),
])
def test_kill_and_restart_the_driver_ramps_the_new_device_in(start_node, ros_domain_id,
                                                             tmp_path, hand):
    """Issue 13, the third node: the driver (with it the simulated device) is killed and
    started again while control_node and virtual_env_node run on, the hand holding the tool
    in free space or pressing it on the wall. They survive it; the new driver starts
    disengaged and ramps the controller's commands in (no wound-up integrator, no latched
    state from the old driver): the force at the new device's hand steps <= 1 N a cycle from
    its first sample on, the graph is engaged again, and a pressing hand feels the wall
    again."""
    watcher = ContactWatcher(ros_domain_id)
    try:
        control, env = _start_control_and_wall(start_node, watcher, ('-p', 'scene:=wall'))
        script = tmp_path / 'script.yaml'
        script.write_text(PRESSING_SCRIPT if hand == 'pressing'
                          else SCRIPT % {'t_free': 1000.0, 't_contact': 1002.0})
        pressing = (lambda: watcher.servo_z and watcher.servo_z[-1][1] > 5.0) \
            if hand == 'pressing' else (lambda: True)
        driver = start_node('haptic_driver', 'driver_node', '-p', f'user_script:={script}')
        assert watcher.spin_until(lambda: 'engaged' in watcher.engagement
                                  and len(watcher.felt) > 100 and pressing(), 90.0), (
            watcher.engagement, driver.log, control.log)
        watcher.spin_until(lambda: False, 1.0)  # settled
        felt_before = watcher.felt[watcher.newest_felt_ns].copy()
        driver.proc.send_signal(signal.SIGKILL)
        driver.wait(timeout=10)
        watcher.spin_until(lambda: False, 1.0)  # the graph without a device
        assert control.running() and env.running(), (control.log, env.log)
        commands, heard = watcher.commands, len(watcher.engagement)
        started = time.time()
        driver = start_node('haptic_driver', 'driver_node', '-p', f'user_script:={script}')
        new_samples = lambda: watcher.felt_after(started * 1e9)  # noqa: E731
        assert watcher.spin_until(lambda: len(new_samples()) > 10, 90.0), driver.log
        restart_s = min(new_samples()) * 1e-9 - started
        assert watcher.spin_until(lambda: watcher.engagement[-1] == 'engaged'
                                  and watcher.commands > commands + 500, 30.0), (
            watcher.engagement[heard:], watcher.commands - commands, control.log)
        watcher.spin_until(lambda: False, 1.5)  # fully ramped in
        felt_after = watcher.felt[watcher.newest_felt_ns].copy()
        assert driver.running() and control.running() and env.running()
    finally:
        watcher.close()
    states = watcher.engagement[heard:]
    new = {k: v for k, v in watcher.felt.items() if k > started * 1e9}
    # (the new simulated device starts at rest in the hand: SimBackend settles it first)
    step, at = largest_step(new)
    print(f'driver restart ({hand}) -> first sample {restart_s:.2f} s; engagement after it '
          f'{states}; largest felt step {step:.3f} N at {at:.2f} s; felt {felt_before.round(2)} '
          f'N before, {felt_after.round(2)} N after')
    # the new driver begins disengaged and ramps in; no step at the new device's hand
    # ramped in, then engaged (once: a loaded machine's late command may trip it again later,
    # issue 17); the watcher's reader may match the new driver's latched writer after its
    # first 'disengaged' (then its first sample is later, too: the settling window shrinks)
    assert 'engaging' in states, states
    assert 'engaged' in states[states.index('engaging'):], states
    assert step <= MAX_STEP_N
    if hand == 'pressing':  # the wall is felt again, as before the kill
        assert abs(felt_after[2] - felt_before[2]) < 0.3 * abs(felt_before[2]), (felt_before,
                                                                                felt_after)
