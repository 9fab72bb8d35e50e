"""Cost of one 1 ms period of the simulated device (budget: <= 333 us, 3x faster than real time).

One period = 10 MuJoCo substeps (0.1 ms) with the amplifier/motor model and the hand, plus the
sensor sample. Run: ``python -m pytest benchmarks/bench_sim_device.py --benchmark-enable`` or,
as a script, ``python benchmarks/bench_sim_device.py`` (prints median and p99 per period and
the split between MuJoCo and everything else).
"""

from __future__ import annotations

from pathlib import Path
import time

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
BUDGET_S = 333e-6


def _setup(hand: bool = True, script: bool = True):
    from haptic_driver.sim_device import SimConfig, SimulatedDevice
    from haptic_model import DeviceModel, default_config_path
    from haptic_model.dynamics import inverse_dynamics
    from haptic_model.user import HandParameters, IntendedMotion

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    motion = None
    if hand and script:
        motion = IntendedMotion.from_dict(
            {'reference': 'home', 'waypoints': [
                {'time': 0.0, 'position': [0.0, 0.0, 0.0]},
                {'time': 60.0, 'position': [0.010, 0.0, 0.0]},
            ]}, device.home_tcp_position, device.home_pose[:3, :3])
    sim = SimulatedDevice(device, SimConfig(), HandParameters() if hand else None, motion,
                          seed=0)
    force = inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6))
    currents = force / sim.plant.force_constant / sim.plant.static_current_gain
    for _ in range(20):  # compile the kernels, settle
        sim.step(currents)
    return sim, currents


@pytest.mark.parametrize('hand', [True, False], ids=['hand', 'no_hand'])
def test_sim_period(benchmark, hand):
    sim, currents = _setup(hand)
    benchmark(sim.step, currents, 1e-3)


def _profile(periods: int = 3000) -> None:
    import mujoco

    sim, currents = _setup(True)
    times = np.empty(periods)
    for k in range(periods):
        start = time.perf_counter()
        sim.step(currents)
        times[k] = time.perf_counter() - start
    model, data = sim.model, sim.data
    steps = np.empty(periods)
    for k in range(periods):
        start = time.perf_counter()
        for _ in range(10):
            mujoco.mj_step(model, data)
        steps[k] = time.perf_counter() - start
    median = float(np.median(times))
    print(f'period: median {median * 1e6:.1f} us, p99 {np.percentile(times, 99) * 1e6:.1f} us '
          f'(budget {BUDGET_S * 1e6:.0f} us): {1e-3 / median:.1f}x real time')
    print(f'10 x mj_step alone: median {np.median(steps) * 1e6:.1f} us')


if __name__ == '__main__':
    _profile()
