"""Compile every numba kernel of the workspace once, right after the build.

    python -m haptic_bringup.warmup

The kernels are cached on disk next to the installed modules (``cache=True``), so a node's
first start only loads them. Without this step the first run after a fresh build spends
30-60 s compiling in every process at once (driver, control, virtual_env), which a demo or a
system test would otherwise pay. ``make setup`` runs it after ``colcon build``. Building the
shipped scenes' renderers also fills the mesh cache (:mod:`virtual_env.mesh_cache`), so that
a node's first start with the tooth does not import trimesh either.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def warm_up() -> dict[str, float]:
    """Exercise each package's compiled paths; returns seconds spent per package."""
    spent: dict[str, float] = {}

    start = time.monotonic()
    from haptic_model import (
        DeviceModel,
        default_config_path,
        inverse_dynamics,
        inverse_kinematics,
        jacobian,
        singularity_measure,
        solve_forward_kinematics,
    )

    device = DeviceModel.from_yaml(default_config_path('device.yaml'))
    pose = device.home_pose
    solve_forward_kinematics(device, inverse_kinematics(device, pose), pose)
    jacobian(device, pose)
    singularity_measure(device, pose)
    for model in ('full', 'simplified'):
        inverse_dynamics(device, pose, np.zeros(6), np.zeros(6), model=model)
    spent['haptic_model'] = time.monotonic() - start

    start = time.monotonic()
    from haptic_control.controller import Controller, ControllerConfig

    for strategy in ('open_loop', 'computed_torque', 'computed_torque_pi'):
        controller = Controller(device, ControllerConfig(strategy=strategy))
        for n in range(3):
            controller.step(n * 1e-3, device.home_legs, np.zeros(6))
    spent['haptic_control'] = time.monotonic() - start

    start = time.monotonic()
    from haptic_driver.sim_device import SimulatedDevice
    from haptic_driver.tcp_guard import TcpGuard
    from haptic_model.user import HandParameters

    sim = SimulatedDevice(device, hand=HandParameters())
    for _ in range(3):
        sim.step(np.zeros(6))
    TcpGuard(device, 100.0, 5.0, 2.0).limit(np.ones(6), device.home_legs, np.zeros(6))
    spent['haptic_driver'] = time.monotonic() - start

    start = time.monotonic()
    from virtual_env.renderer import Renderer
    from virtual_env.scene import resolve_scene

    for name in ('wall', 'tooth', 'drill_tooth'):
        Renderer(resolve_scene(name))  # compiles and exercises its kernels on construction
    spent['virtual_env'] = time.monotonic() - start
    return spent


def main() -> int:
    spent = warm_up()
    print('numba kernels ready: ' + ', '.join(f'{k} {v:.1f} s' for k, v in spent.items()))
    return 0


if __name__ == '__main__':
    sys.exit(main())
