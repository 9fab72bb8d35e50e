"""Cost of one control cycle and the control loop's latency through the ROS graph.

pytest-benchmark (``make bench`` or ``python -m pytest benchmarks/bench_control.py
--benchmark-enable``): the controller core step and the node's whole cycle (message in ->
messages out). As a script, with the workspace environment sourced::

    python benchmarks/bench_control.py cycle        # median/p99 of node cycles, in-process
    python benchmarks/bench_control.py noise        # estimator residuals, quantised sines
    python benchmarks/bench_control.py strategies   # felt force with the simulated device
    python benchmarks/bench_control.py graph [--executor events|single] [--real-driver]

``graph`` starts the INSTALLED control_node as its own process and either drives it from a
small fake driver in this process (publishes leg_states at 1 kHz stamped with the system
clock, measures when the matching current_command arrives) or, with ``--real-driver``, starts
the installed driver_node (sim backend, real-time mode) and reads the driver's own measurement
from /diagnostics: the delay from each leg_states stamp to the driver receiving the matching
current_command (``command_latency_*``, per diagnostics window), next to the control node's
share (stamp -> command published). This process then subscribes nothing at 1 kHz, so it
adds no load to the graph it measures.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import sys
import time

import numpy as np

from haptic_common.domain import reserve_domain_id

REPO = Path(__file__).resolve().parents[1]
CONTROL_EXE = REPO / 'ros_ws/install/haptic_control/lib/haptic_control/control_node'
DRIVER_EXE = REPO / 'ros_ws/install/haptic_driver/lib/haptic_driver/driver_node'


def _device():
    from haptic_model import DeviceModel, default_config_path

    return DeviceModel.from_yaml(default_config_path('device.yaml'))


def trajectory(device, cycles: int, period: float = 1e-3):
    """Quantised leg positions of a smooth 3-D TCP motion (10 mm, 1-2 Hz, small rotations)."""
    from scipy.spatial.transform import Rotation

    from haptic_model import inverse_kinematics

    legs = np.empty((cycles, 6))
    for n in range(cycles):
        t = n * period
        pose = device.home_pose.copy()
        pose[:3, 3] += [0.01 * np.sin(2 * np.pi * t), 0.008 * np.sin(2 * np.pi * 1.3 * t),
                        0.006 * np.sin(2 * np.pi * 1.7 * t)]
        pose[:3, :3] = Rotation.from_rotvec([0.05 * np.sin(2 * np.pi * 0.9 * t), 0.0,
                                             0.08 * np.sin(2 * np.pi * 1.1 * t)]).as_matrix()
        legs[n] = inverse_kinematics(device, pose)
    return np.round(legs / 1e-5) * 1e-5


# -- pytest-benchmark ---------------------------------------------------------------------


def test_controller_step(benchmark, device):
    from haptic_control.controller import Controller, ControllerConfig

    ctrl = Controller(device, ControllerConfig(strategy='computed_torque_pi'))
    legs = trajectory(device, 2000)
    currents = np.full(6, 1.0)
    fe = np.array([1.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    state = {'n': 0}

    def one():
        n = state['n']
        state['n'] = n + 1
        t = n * 1e-3
        ctrl.set_reference(fe, t)
        ctrl.step(t, legs[n % 2000], currents)

    for _ in range(200):
        one()
    benchmark.pedantic(one, rounds=5000, iterations=1, warmup_rounds=100)


def test_node_cycle(benchmark, device):
    node, ctx, msgs = _node_and_messages(device, 2000)
    state = {'n': 0}

    def one():
        n = state['n']
        state['n'] = n + 1
        node._cycle(msgs[n % len(msgs)])

    try:
        for _ in range(200):
            one()
        benchmark.pedantic(one, rounds=5000, iterations=1, warmup_rounds=100)
    finally:
        _close(node, ctx)


# -- in-process node cycle -------------------------------------------------------------------


def _node_and_messages(device, cycles):
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from haptic_common.contract import LEG_NAMES
    from haptic_control.control_node import ControlNode

    ctx = rclpy.context.Context()
    _RESERVATIONS[id(ctx)] = reservation = reserve_domain_id()
    rclpy.init(context=ctx, domain_id=reservation.domain_id)
    node = ControlNode(context=ctx, parameter_overrides=[
        Parameter('strategy', value='computed_torque_pi')])
    node.controller.set_reference(np.array([1.0, 0.0, 3.0, 0.0, 0.0, 0.0]), 0.0)
    node.controller.update_config(reference_timeout=1e9)
    msgs = []
    for n, legs in enumerate(trajectory(device, cycles)):
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(1_000_000_000 + n * 1_000_000,
                                                                1_000_000_000)
        msg.name = list(LEG_NAMES)
        msg.position = legs.tolist()
        msg.velocity = [0.0] * 6
        msg.effort = [1.0, 1.1, 0.9, 1.0, 1.05, 0.95]
        msgs.append(serialize_message(msg))  # the node subscribes raw (serialised) messages
    return node, ctx, msgs


_RESERVATIONS = {}  # context -> its domain reservation, released in _close


def _close(node, ctx):
    import rclpy

    node.destroy_node()
    rclpy.shutdown(context=ctx)
    _RESERVATIONS.pop(id(ctx)).release()


def bench_cycle(cycles: int = 20000) -> dict:
    device = _device()
    node, ctx, msgs = _node_and_messages(device, 4000)
    times = np.empty(cycles)
    cpu = np.empty(cycles)
    core = np.empty(cycles)
    ctrl = node.controller
    try:
        for n in range(500):
            node._cycle(msgs[n % len(msgs)])
        for n in range(cycles):
            msg = msgs[n % len(msgs)]
            c0 = time.thread_time_ns()
            t0 = time.perf_counter()
            node._cycle(msg)
            times[n] = time.perf_counter() - t0
            cpu[n] = (time.thread_time_ns() - c0) * 1e-9
        legs = trajectory(device, 4000)
        currents = np.array([1.0, 1.1, 0.9, 1.0, 1.05, 0.95])
        for n in range(cycles):
            t = 2.0 + n * 1e-3
            t0 = time.perf_counter()
            ctrl.step(t, legs[n % 4000], currents)
            core[n] = time.perf_counter() - t0
    finally:
        _close(node, ctx)
    out = {
        'node_cycle_median_us': 1e6 * float(np.median(times)),
        'node_cycle_p99_us': 1e6 * float(np.percentile(times, 99)),
        'node_cycle_max_us': 1e6 * float(times.max()),
        # CPU time of this thread: excludes preemption by other processes on a loaded machine.
        'node_cycle_cpu_median_us': 1e6 * float(np.median(cpu)),
        'node_cycle_cpu_p99_us': 1e6 * float(np.percentile(cpu, 99)),
        'load_average_1min': os.getloadavg()[0],
        'core_step_median_us': 1e6 * float(np.median(core)),
        'core_step_p99_us': 1e6 * float(np.percentile(core, 99)),
        'fk_iterations_last': ctrl.stats.fk_iterations,
    }
    return out


# -- estimator residuals ---------------------------------------------------------------------


def _rms_settled(x, settle=1000):
    return float(np.sqrt(np.mean(x[settle:] ** 2)))


def bench_noise() -> list[dict]:
    from haptic_control.estimation import LegEstimator

    rows = []
    period = 1e-3
    for amplitude, freq in ((0.0005, 0.2), (0.002, 1.0), (0.010, 1.0), (0.002, 5.0)):
        t = np.arange(0.0, 5.0, period)
        w = 2 * np.pi * freq
        q = 0.065 + amplitude * np.sin(w * t)
        v = amplitude * w * np.cos(w * t)
        a = -amplitude * w * w * np.sin(w * t)
        z = np.round(q / 1e-5) * 1e-5
        est = LegEstimator()
        ve, ae = np.empty(len(t)), np.empty(len(t))
        legs = np.empty(6)
        for n in range(len(t)):
            legs[:] = z[n]
            est.update(legs, period)
            ve[n], ae[n] = est.velocity[0], est.acceleration[0]
        raw_v = np.diff(z, prepend=z[0]) / period
        raw_a = np.diff(raw_v, prepend=raw_v[0]) / period
        rows.append({
            'motion': f'{amplitude * 1e3:g} mm at {freq:g} Hz',
            'v_peak_mm_s': amplitude * w * 1e3,
            'a_peak_m_s2': amplitude * w * w,
            'v_rms_err_mm_s': 1e3 * _rms_settled(ve - v),
            'a_rms_err_m_s2': _rms_settled(ae - a),
            'raw_diff_v_rms_err_mm_s': 1e3 * _rms_settled(raw_v - v),
            'raw_diff_a_rms_err_m_s2': _rms_settled(raw_a - a),
            'a_force_noise_mN_per_leg': 1e3 * _rms_settled(ae - a) * 0.5375,
        })
    return rows


# -- closed loop with the simulated device ---------------------------------------------------


def bench_strategies() -> dict:
    import importlib.util

    path = REPO / 'ros_ws/src/haptic_control/test/test_strategies_sim.py'
    spec = importlib.util.spec_from_file_location('test_strategies_sim', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    FREE_MOTION, closed_loop, rms = module.FREE_MOTION, module.closed_loop, module.rms

    device = _device()
    out = {}
    for strategy in ('open_loop', 'computed_torque', 'computed_torque_pi'):
        felt, _c, _m = closed_loop(device, strategy, np.zeros(6), FREE_MOTION)
        tail = felt[300:, :3]
        out[f'free_{strategy}_felt_rms_N'] = rms(tail)
        out[f'free_{strategy}_felt_dynamic_rms_N'] = rms(tail - tail.mean(axis=0))
    fe = np.array([2.0, -1.0, 5.0, 0.0, 0.0, 0.0])
    for strategy in ('open_loop', 'computed_torque', 'computed_torque_pi'):
        felt, _c, _m = closed_loop(device, strategy, fe, duration=1.0)
        out[f'const_{strategy}_max_axis_err_N'] = float(
            np.abs(felt[500:].mean(axis=0) - fe)[:3].max())
    return out


# -- through the ROS graph ---------------------------------------------------------------


def _start(exe, domain, *args):
    from haptic_common.processes import NodeProcess

    return NodeProcess([exe, *args], domain_id=domain, log_path=Path(os.devnull))


def _stop(proc):
    proc.stop(timeout=10)


def bench_graph(seconds: float = 10.0, executor: str = 'events', real_driver: bool = False):
    if real_driver:
        return _bench_graph_real_driver(seconds, executor)
    import rclpy
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from haptic_common.contract import LEG_NAMES
    from haptic_common.node import make_executor

    reservation = reserve_domain_id()
    domain = reservation.domain_id
    ctl = _start(CONTROL_EXE, domain, f'--executor={executor}', '--ros-args', '-p',
                 'strategy:=computed_torque_pi', '-p', 'reference_timeout:=10.0')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_control_graph', context=ctx)
    qos = QoSProfile(depth=10)
    sent = {}
    latencies = []

    def on_cmd(msg):
        now = time.time_ns()
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if key in sent:
            latencies.append((now - sent.pop(key)) * 1e-9)

    node.create_subscription(JointState, 'current_command', on_cmd, qos)
    pub = node.create_publisher(JointState, 'leg_states', qos)
    ex = make_executor('events', ctx)
    ex.add_node(node)
    legs = trajectory(_device(), 4000)
    msg = JointState()
    msg.name = list(LEG_NAMES)
    msg.velocity = [0.0] * 6
    msg.effort = [0.0] * 6
    n = 0
    next_t = time.perf_counter()

    def run_for(duration):
        nonlocal n, next_t
        t_end = time.perf_counter() + duration
        while time.perf_counter() < t_end:
            now = time.perf_counter()
            if now >= next_t:
                stamp = time.time_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.position = legs[n % 4000].tolist()
                sent[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = stamp
                pub.publish(msg)
                n += 1
                next_t += 1e-3
                if now - next_t > 0.05:
                    next_t = now
            ex.spin_once(timeout_sec=max(0.0, min(next_t - time.perf_counter(), 0.0005)))

    try:
        deadline = time.monotonic() + 60  # graph up, numba caches loaded, first answers
        while not latencies and time.monotonic() < deadline:
            run_for(0.1)
        run_for(2.0)
        latencies.clear()
        sent_before = n
        run_for(seconds)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        _stop(ctl)
        reservation.release()
    lat = np.array(latencies)
    result = {'executor': executor, 'driver': 'fake (this process)', 'commands': int(lat.size),
              'sent': n - sent_before, 'answered_fraction': lat.size / max(n - sent_before, 1)}
    if lat.size:
        result['latency_median_ms'] = 1e3 * float(np.median(lat))
        result['latency_p99_ms'] = 1e3 * float(np.percentile(lat, 99))
        result['latency_max_ms'] = 1e3 * float(lat.max())
    return result


WINDOW_S = 5.0


def _bench_graph_real_driver(seconds: float, executor: str) -> dict:
    """Driver (sim, real time) and control as processes; their /diagnostics windows."""
    from diagnostic_msgs.msg import DiagnosticArray
    import rclpy

    from haptic_common.node import make_executor

    reservation = reserve_domain_id()
    domain = reservation.domain_id
    ctl = _start(CONTROL_EXE, domain, f'--executor={executor}', '--ros-args', '-p',
                 'strategy:=computed_torque_pi', '-p', 'reference_timeout:=10.0')
    drv = None
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_control_graph', context=ctx)
    windows = {'driver': [], 'control': []}

    def on_diagnostics(msg):
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'command_latency_median_s' in values:
                windows['driver'].append(values)
            elif 'command_latency_median_ms' in values:
                windows['control'].append(values)

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, 50)
    ex = make_executor('events', ctx)
    ex.add_node(node)

    def spin_for(duration):
        t_end = time.monotonic() + duration
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)

    try:
        spin_for(3.0)  # the control node compiles/loads its kernels first
        # 5 s diagnostics windows: each p99 is over 5000 commands
        drv = _start(DRIVER_EXE, domain, '--ros-args', '-p', 'mode:=realtime', '-p',
                     'backend:=sim', '-p', f'diagnostics_period:={WINDOW_S}')
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(
            float(w.get('commands_accepted', 0)) > 0 for w in windows['driver']
        ):
            spin_for(0.2)
        spin_for(WINDOW_S + 0.5)  # one more window of warm-up
        for w in windows.values():
            w.clear()
        spin_for(max(seconds, WINDOW_S) + 0.5)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        for proc in (drv, ctl):
            if proc is not None:
                _stop(proc)
        reservation.release()
    drv_w = [w for w in windows['driver'] if float(w.get('commands_accepted', 0)) > 0]
    ctl_w = windows['control']

    def column(rows, key, scale=1.0):
        return np.array([float(r[key]) * scale for r in rows if key in r])

    result = {'executor': executor, 'driver': 'real (sim, realtime)', 'windows': len(drv_w)}
    if drv_w:
        med = column(drv_w, 'command_latency_median_s', 1e3)
        p99 = column(drv_w, 'command_latency_p99_s', 1e3)
        last = drv_w[-1]
        result.update({
            'latency_median_ms': float(np.median(med)),
            'latency_p99_ms_median_window': float(np.median(p99)),
            'latency_p99_ms_worst_window': float(p99.max()),
            'latency_max_ms': float(column(drv_w, 'command_latency_max_s', 1e3).max()),
            'driver_rate_hz': float(np.median(column(drv_w, 'rate_hz'))),
            'late_answers': last.get('late_answers'),
            'cycles': last.get('cycles'),
            'commands_rejected': last.get('commands_rejected'),
        })
    if ctl_w:
        result['control_stamp_to_command_published_median_ms'] = float(
            np.median(column(ctl_w, 'command_latency_median_ms')))
        result['control_stamp_to_command_published_p99_ms'] = float(
            np.median(column(ctl_w, 'command_latency_p99_ms')))
        result['control_compute_median_us'] = float(np.median(column(ctl_w, 'compute_median_us')))
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('what', choices=('cycle', 'noise', 'strategies', 'graph', 'all'))
    parser.add_argument('--executor', default='events', choices=('events', 'single'))
    parser.add_argument('--real-driver', action='store_true')
    parser.add_argument('--seconds', type=float, default=10.0)
    args = parser.parse_args(argv)
    if args.what in ('cycle', 'all'):
        print(bench_cycle())
    if args.what in ('noise', 'all'):
        for row in bench_noise():
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})
    if args.what in ('strategies', 'all'):
        print({k: round(v, 3) for k, v in bench_strategies().items()})
    if args.what in ('graph', 'all'):
        print(bench_graph(args.seconds, args.executor, args.real_driver))
    return 0


if __name__ == '__main__':
    sys.exit(main())
