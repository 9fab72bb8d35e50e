"""Speed of one rendering cycle (proxy solve + shaft collision + wrench) and of the node's
pose callback (message in, render, WrenchStamped published).

Run: python -m pytest benchmarks/bench_virtual_env.py --benchmark-enable -s
Besides pytest-benchmark's wall-clock table, each case prints median/p99 of wall time and of
thread CPU time (the latter excludes preemption by other processes on a loaded machine).
"""

import time

import numpy as np
import pytest

from virtual_env.renderer import Renderer
from virtual_env.scene import resolve_scene

HOME = np.array([0.0, 0.0, 0.20881468525362276])
EYE = np.eye(3)
ZERO = np.zeros(3)


def press(r, xy, force=25.0):
    """Lower the tool at ``xy`` until the contact force reaches ``force``; return the pose."""
    r.reset()
    goal = HOME.copy()
    goal[:2] = xy
    for _ in range(20000):
        w = r.render(goal, EYE, ZERO)
        if w[2] >= force:
            return goal
        goal[2] -= 2e-6
    raise AssertionError('no contact')


def report(name, fn, n=3000):
    wall, cpu = np.empty(n), np.empty(n)
    for i in range(n):
        t0, c0 = time.perf_counter(), time.thread_time()
        fn()
        c1, t1 = time.thread_time(), time.perf_counter()
        wall[i], cpu[i] = t1 - t0, c1 - c0
    wall *= 1e6
    cpu *= 1e6
    print(
        f'\n{name}: wall median {np.median(wall):.1f} us, p99 {np.percentile(wall, 99):.1f} us;'
        f' cpu median {np.median(cpu):.1f} us, p99 {np.percentile(cpu, 99):.1f} us'
    )


def sliding_cycle(r, goal):
    """A callable doing one cycle per call while sliding +-0.2 mm around ``goal``."""
    state = {'i': 0}
    offsets = 2e-4 * np.sin(np.arange(2000) * 2 * np.pi / 2000)

    def cycle():
        i = state['i'] = (state['i'] + 1) % 2000
        g = goal.copy()
        g[0] += offsets[i]
        r.render(g, EYE, ZERO)

    return cycle


@pytest.fixture(scope='module')
def tooth():
    return Renderer(resolve_scene('tooth'))


@pytest.mark.parametrize(
    'where, xy',
    [
        ('cusp_slope', (0.002, 0.002)),
        ('marginal_ridge', (0.0035, 0.0)),
        ('fossa_worst_case', (0.0, 0.0)),
    ],
)
def test_tooth_cycle_in_contact(benchmark, tooth, where, xy):
    goal = press(tooth, np.array(xy))
    cycle = sliding_cycle(tooth, goal)
    benchmark.pedantic(cycle, rounds=3000, iterations=1, warmup_rounds=200)
    assert tooth.in_contact
    report(f'tooth {where}', cycle)
    assert tooth.in_contact


def test_tooth_scan_for_the_worst_case(tooth):
    """Press at every point of a 0.75 mm grid over the crown and slide there: the slowest
    place (by median) is the worst case the speed target is about."""
    rows = []
    for x in np.arange(-0.00375, 0.0038, 0.00075):
        for y in np.arange(-0.003, 0.0031, 0.00075):
            goal = press(tooth, np.array([x, y]))
            cycle = sliding_cycle(tooth, goal)
            for _ in range(50):
                cycle()
            times = np.empty(300)
            for i in range(times.size):
                t0 = time.perf_counter()
                cycle()
                times[i] = time.perf_counter() - t0
            rows.append((np.median(times) * 1e6, np.percentile(times, 99) * 1e6, x, y))
    rows.sort(reverse=True)
    med, p99, x, y = rows[0]
    print(
        f'\ntooth scan, {len(rows)} places: slowest median {med:.1f} us (p99 {p99:.1f} us) at'
        f' x {x * 1e3:.2f} mm, y {y * 1e3:.2f} mm; median of the medians'
        f' {np.median([r[0] for r in rows]):.1f} us'
    )
    assert len(rows) > 50


def test_wall_cycle_in_contact(benchmark):
    r = Renderer(resolve_scene('wall'))
    goal = press(r, np.zeros(2))
    cycle = sliding_cycle(r, goal)
    benchmark.pedantic(cycle, rounds=3000, iterations=1, warmup_rounds=200)
    assert r.in_contact
    report('wall', cycle)


def test_tooth_cycle_free(benchmark, tooth):
    tooth.reset()
    benchmark.pedantic(
        lambda: tooth.render(HOME, EYE, ZERO), rounds=3000, iterations=1, warmup_rounds=100
    )
    report('tooth free', lambda: tooth.render(HOME, EYE, ZERO))


def test_node_pose_callback_tooth_contact(benchmark):
    """Whole node cycle in-process: raw PoseStamped callback -> render -> publish servo_cf."""
    from geometry_msgs.msg import PoseStamped
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message

    from haptic_common.cdr import RawTemplate
    from virtual_env.virtual_env_node import VirtualEnvNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=231)
    try:
        node = VirtualEnvNode(context=ctx, parameter_overrides=[Parameter('scene', value='tooth')])
        goal = press(node.renderer, np.array([0.002, 0.002]))
        node.renderer.reset()
        msg = PoseStamped()
        msg.pose.orientation.w = 1.0
        msg.pose.position.x, msg.pose.position.y = float(goal[0]), float(goal[1])
        z = HOME[2]
        while z > goal[2]:  # approach as the device would
            msg.pose.position.z = z
            node._on_pose(serialize_message(msg))
            z -= 2e-6
        msg.pose.position.z = float(goal[2])
        state = {'i': 0}

        # what arrives: raw CDR (the node subscribes raw), filled as a publisher would
        pose_raw = RawTemplate(msg, [f'pose.position.{a}' for a in 'xyz']
                               + [f'pose.orientation.{a}' for a in 'xyzw'])

        def cycle():
            state['i'] += 1
            x = float(goal[0] + 2e-4 * np.sin(state['i'] * 0.00314))
            node._on_pose(pose_raw.fill(0, (state['i'] % 1000) * 1000000,
                                        (x, float(goal[1]), float(goal[2]), 0.0, 0.0, 0.0, 1.0)))

        benchmark.pedantic(cycle, rounds=3000, iterations=1, warmup_rounds=200)
        assert node.renderer.in_contact
        report('node callback (tooth, cusp slope)', cycle)
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
