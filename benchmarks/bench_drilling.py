"""Speed of drilling on the voxel tooth: the 1 kHz cycle while cutting (proxy on the changing
surface + removal + shaft + wrench) and the dirty-region display mesh update; memory of the
volume.

Run: python -m pytest benchmarks/bench_drilling.py --benchmark-enable -s
Each case prints median/p99 of wall time and of thread CPU time (the latter excludes
preemption by other processes on a loaded machine).
"""

import time

import numpy as np
import pytest

from virtual_env import _voxel_kernels as vk
from virtual_env.drilling import RPM
from virtual_env.renderer import Renderer
from virtual_env.scene import resolve_scene
from virtual_env.surface_mesh import SurfaceMesher

HOME = np.array([0.0, 0.0, 0.20881468525362276])
EYE = np.eye(3)
ZERO = np.zeros(3)


def stats(name, wall, cpu):
    wall, cpu = np.asarray(wall) * 1e6, np.asarray(cpu) * 1e6
    print(
        f'\n{name}: wall median {np.median(wall):.1f} us, p99 {np.percentile(wall, 99):.1f} us,'
        f' max {wall.max():.1f} us; cpu median {np.median(cpu):.1f} us,'
        f' p99 {np.percentile(cpu, 99):.1f} us'
    )
    return np.median(wall), np.percentile(wall, 99)


@pytest.fixture(scope='module')
def renderer():
    r = Renderer(resolve_scene('drill_tooth'))
    mem = r.tooth.memory_bytes()
    v = r.tooth.volume
    print(f'\nvolume {v.shape} at {v.spacing * 1e3:.2f} mm, {np.prod(v.shape)} voxels; memory '
          + ', '.join(f'{k} {b / 1e6:.2f} MB' for k, b in mem.items())
          + f'; total {sum(mem.values()) / 1e6:.2f} MB')  # fmt: skip
    return r


def cutting_run(r, xy, force, n, sweep=2e-4):
    """Press at ``xy`` with ``force`` and sweep +-``sweep`` in x while cutting; time n cycles."""
    r.reset()
    r.tooth.reset()
    goal = HOME.copy()
    goal[:2] = xy
    for _ in range(20000):
        if r.render(goal, EYE, ZERO)[2] >= force:
            break
        goal[2] -= 2e-6
    r.tooth.set_drill(True, 200_000 * RPM)
    k = r.tooth.tissue_table[1, 0]
    wall, cpu = np.empty(n), np.empty(n)
    cutting = 0
    for i in range(n):
        p = r.proxy.copy()
        p[0] = xy[0] + sweep * np.sin(2 * np.pi * i / 2000)
        p[2] -= force / k
        t0, c0 = time.perf_counter(), time.thread_time()
        r.render(p, EYE, ZERO)
        c1, t1 = time.thread_time(), time.perf_counter()
        wall[i], cpu[i] = t1 - t0, c1 - c0
        cutting += r.tooth.cutting
    r.tooth.set_drill(False)
    return wall, cpu, cutting / n


@pytest.mark.parametrize('where, xy', [('fossa', (0.0, 0.0)), ('cusp', (0.0021, 0.0018)),
                                       ('ridge', (0.0035, 0.0))])  # fmt: skip
def test_cycle_while_cutting(renderer, where, xy):
    wall, cpu, share = cutting_run(renderer, np.array(xy), 1.5, 4000)
    med, p99 = stats(f'drill_tooth cutting at the {where} ({share:.0%} of cycles cut, '
                     f'{renderer.tooth.removed_mm3()})', wall, cpu)  # fmt: skip
    assert share > 0.3  # (at the fossa the burr ends in the pulp, which cuts in bursts)


def test_cycle_free_and_resting(renderer):
    renderer.reset()
    renderer.tooth.reset()
    wall = [0.0] * 3000
    cpu = [0.0] * 3000
    for i in range(3000):
        t0, c0 = time.perf_counter(), time.thread_time()
        renderer.render(HOME, EYE, ZERO)
        wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
    stats('drill_tooth free', wall, cpu)


def test_dirty_mesh_update_for_1mm3(renderer):
    """Cut about 1 mm^3 (a 1.24 mm sphere) at places over the crown; re-mesh what changed."""
    t = renderer.tooth
    t.reset()
    mesher = SurfaceMesher(t)
    t0 = time.perf_counter()
    mesher.update()
    full = time.perf_counter() - t0
    times, chunks, removed = [], [], []
    top = t.volume.origin[2] + t.volume.shape[2] * t.volume.spacing
    for x in np.linspace(-0.003, 0.003, 7):
        for y in np.linspace(-0.002, 0.002, 3):
            c = np.array([x, y, top - 1.6e-3])
            n = vk.cut_sphere(*c, 0.67e-3, t.labels, t.radii, t.slot, t.brick_count,
                              t.brick_items, t.vmeta, t.ev_lin, t.ev_lab, t.ev_head, t.removed,
                              t.dirty, t.stack)  # fmt: skip
            t0, c0 = time.perf_counter(), time.thread_time()
            out = mesher.update()
            times.append((time.perf_counter() - t0, time.thread_time() - c0))
            chunks.append(len(out))
            removed.append(n * t.volume.voxel_volume * 1e9)
    w = np.array([a for a, _ in times]) * 1e3
    c = np.array([b for _, b in times]) * 1e3
    print(f'\nmesh update after a {np.median(removed):.2f} mm^3 cut: wall median'
          f' {np.median(w):.1f} ms,'
          f' max {w.max():.1f} ms; cpu median {np.median(c):.1f} ms, max {c.max():.1f} ms;'
          f' {np.median(chunks):.0f} chunks of 16^3 (max {max(chunks)}); whole tooth'
          f' {full * 1e3:.0f} ms')  # fmt: skip
    assert 0.5 < np.median(removed) < 1.5
