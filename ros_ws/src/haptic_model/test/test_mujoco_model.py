"""The paper's full Lagrangian model against MuJoCo as an independent multibody engine.

The paper verified its model in Adams View (sec. 3); we use MuJoCo's recursive Newton-Euler and
its constrained forward dynamics on a closed-chain model generated from the same DeviceModel.

What is compared:

1. Inverse dynamics (exact check): on the consistent joint state of a motion (pose, twist,
   twist_dot) MuJoCo's ``mj_inverse`` on the open tree gives the joint forces; the actuator
   forces follow by least squares through the closure constraints
   (:func:`actuator_forces_from_tree_inverse`). Must equal ``inverse_dynamics(model='full')``:
   observed 1.2e-15 relative with ball link joints (the same mechanics computed independently)
   and 1e-9 with universal joints (the links' 1e-9 kg m^2 axial inertia).
2. Forward dynamics: MuJoCo's accelerations under the computed forces at a consistent state
   (soft closure constraints, impedance 0.9999, so ~2e-3 relative of the acceleration scale),
   and an open-loop simulation (RK4, 1e-4 s) driven by the computed forces tracking the
   reference trajectory (observed ~3e-9 m after 0.2 s).
3. Gravity-only static forces hold the mechanism still.
4. Unactuated, gravity off: kinetic energy conserved and equal to ``kinetic_energy``.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_model.dynamics import inverse_dynamics, kinetic_energy

from .conftest import random_pose

mujoco = pytest.importorskip('mujoco')

from haptic_model import mujoco_model as mm  # noqa: E402

AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def trajectory(device, t, frequency=2.0):
    """Smooth motion about home: sinusoids in x, y, z and a turn about a fixed tilted axis."""
    omega = 2.0 * np.pi * frequency
    amplitude = np.array([0.010, 0.008, 0.006])
    phase = np.array([0.0, 0.5, 1.0])
    position = device.home_pose[:3, 3] + amplitude * np.sin(omega * t + phase)
    velocity = amplitude * omega * np.cos(omega * t + phase)
    acceleration = -amplitude * omega**2 * np.sin(omega * t + phase)
    angle = 0.15 * np.sin(omega * t)
    rate = 0.15 * omega * np.cos(omega * t)
    angular_acceleration = -0.15 * omega**2 * np.sin(omega * t)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(AXIS * angle).as_matrix()
    pose[:3, 3] = position
    return pose, np.r_[velocity, AXIS * rate], np.r_[acceleration, AXIS * angular_acceleration]


# Exact agreement expected: ball joints (link angular velocity perpendicular to the link, as
# in the paper's model) to rounding; universal joints to the 1e-9 kg m^2 axial inertia's share.
TOLERANCE = {'ball': 1e-12, 'universal': 1e-7}


@pytest.fixture(scope='module', params=['universal', 'ball'])
def compiled(device, request):
    model, data = mm.load_model(device, link_joint=request.param)
    return model, data, mm.model_index(model)


def test_model_matches_device_at_home(device, compiled):
    model, data, index = compiled
    assert model.nu == 6 and model.neq == 6
    assert model.nv == {'universal': 24, 'ball': 30}[index.link_joint]
    assert model.opt.timestep == 1e-4
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -device.gravity])
    # Joint values at qpos0 are the actuator coordinates of the home pose.
    np.testing.assert_allclose(data.qpos[index.slide_qpos], device.home_legs, atol=1e-15)
    np.testing.assert_allclose(model.jnt_range[model.dof_jntid[index.slide_dof]],
                               np.tile(device.stroke, (6, 1)))
    assert mm.closure_error(data, index) < 1e-12
    np.testing.assert_allclose(mm.platform_pose(data, index), device.home_pose, atol=1e-15)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    # Bodies carry what has weight; the rotors are the slide joints' armature (inertia only).
    total = device.platform_mass + 6 * (device.slider_mass + device.link_mass)
    assert float(np.sum(model.body_mass)) == pytest.approx(total)
    np.testing.assert_allclose(model.dof_armature[index.slide_dof], device.reflected_inertia)
    assert np.all(np.delete(model.dof_armature, index.slide_dof) == 0.0)


def test_static_load_at_home_is_the_weight_of_what_rises(device):
    """Issue 10's acceptance: sum of actuator forces at home, at rest = 10.99 N (+-0.5 %),
    the full model and the MuJoCo plant (its own Newton-Euler through the closed chain, and
    the forces that hold it still) alike."""
    expected = (0.1 + 6 * 0.035 + 6 * 0.135) * 9.81
    assert expected == pytest.approx(10.99, rel=0.005)
    zero = np.zeros(6)
    ours = inverse_dynamics(device, device.home_pose, zero, zero, model='full')
    assert float(np.sum(ours)) == pytest.approx(expected, rel=1e-9)
    model, data = mm.load_model(device, integrator='RK4')
    index = mm.model_index(model)
    theirs, residual = mm.actuator_forces_from_tree_inverse(
        device, model, data, device.home_pose, zero, zero, index)
    assert residual < 1e-9
    assert float(np.sum(theirs)) == pytest.approx(expected, rel=1e-9)
    # Held by those forces the plant stays put; with 1 % less it sinks.
    for scale, still in ((1.0, True), (0.99, False)):
        mm.set_state(device, model, data, device.home_pose, zero, index)
        mm.apply_actuator_forces(data, index, scale * theirs)
        for _ in range(1000):  # 0.1 s
            mujoco.mj_step(model, data)
        drop = device.home_pose[2, 3] - mm.platform_pose(data, index)[2, 3]
        assert (abs(drop) < 1e-7) if still else (drop > 1e-5)


def test_extra_tool_mass_is_welded_at_the_tcp(device):
    model, data = mm.load_model(device, extra_tool_mass=0.05, extra_tool_inertia=2e-5)
    index = mm.model_index(model)
    assert index.tool_load_body >= 0
    assert model.body_mass[index.tool_load_body] == pytest.approx(0.05)
    np.testing.assert_allclose(data.xipos[index.tool_load_body], device.home_tcp_position)
    assert model.body_gravcomp[index.tool_load_body] == 1.0


@pytest.mark.parametrize('seed', range(5))
def test_set_state_is_consistent(device, compiled, seed):
    model, data, index = compiled
    rng = np.random.default_rng(seed)
    pose = random_pose(device, rng)
    twist = rng.uniform(-1, 1, 6) * np.array([0.1, 0.1, 0.1, 1.0, 1.0, 1.0])
    mm.set_state(device, model, data, pose, twist, index)
    np.testing.assert_allclose(mm.platform_pose(data, index), pose, atol=1e-14)
    np.testing.assert_allclose(mm.platform_twist(data, index), twist, atol=1e-14)
    assert mm.closure_error(data, index) < 1e-14
    # Closure velocities vanish too: link ends move with the platform joints.
    for i in range(6):
        v_end, v_joint = np.zeros(6), np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE,
                                 int(index.link_end_sites[i]), v_end, 0)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE,
                                 int(index.platform_joint_sites[i]), v_joint, 0)
        np.testing.assert_allclose(v_end[3:], v_joint[3:], atol=1e-13)
    np.testing.assert_allclose(mm.slider_positions(data, index),
                               device.inverse_kinematics(pose), atol=1e-15)


@pytest.mark.parametrize('gravity', [True, False])
def test_inverse_dynamics_matches_mujoco_along_trajectory(device, compiled, gravity):
    model, data, index = compiled
    saved = model.opt.gravity.copy()
    if not gravity:
        model.opt.gravity[:] = 0.0
    worst, worst_residual, worst_simplified = 0.0, 0.0, 0.0
    try:
        for t in np.linspace(0.0, 0.5, 41):
            pose, twist, twist_dot = trajectory(device, t)
            ours = inverse_dynamics(device, pose, twist, twist_dot, model='full', gravity=gravity)
            theirs, residual = mm.actuator_forces_from_tree_inverse(
                device, model, data, pose, twist, twist_dot, index)
            scale = np.max(np.abs(theirs))
            worst = max(worst, np.max(np.abs(ours - theirs)) / scale)
            worst_residual = max(worst_residual, residual)
            simplified = inverse_dynamics(device, pose, twist, twist_dot, model='simplified',
                                          gravity=gravity)
            worst_simplified = max(worst_simplified,
                                   np.max(np.abs(simplified - theirs)) / scale)
    finally:
        model.opt.gravity[:] = saved
    # observed ~1e-15 (ball) and ~1e-9 (universal)
    assert worst < TOLERANCE[index.link_joint]
    assert worst_residual < 1e-9  # the motion is consistent with the closed chain
    # The check has teeth: the simplified model of eq. (15) is visibly different.
    assert worst_simplified > 1e-3


@pytest.mark.parametrize('seed', range(4))
def test_gravity_static_forces_match_and_hold(device, seed):
    model, data = mm.load_model(device, integrator='RK4')
    index = mm.model_index(model)
    pose = random_pose(device, np.random.default_rng(100 + seed), reach=0.8)
    zero = np.zeros(6)
    ours = inverse_dynamics(device, pose, zero, zero, model='full')
    theirs, _ = mm.actuator_forces_from_tree_inverse(device, model, data, pose, zero, zero,
                                                     index)
    np.testing.assert_allclose(ours, theirs, rtol=1e-9, atol=1e-12)
    mm.set_state(device, model, data, pose, zero, index)
    mm.apply_actuator_forces(data, index, ours)
    for _ in range(1000):  # 0.1 s
        mujoco.mj_step(model, data)
    assert np.max(np.abs(mm.platform_pose(data, index)[:3, 3] - pose[:3, 3])) < 1e-7
    assert np.max(np.abs(mm.platform_twist(data, index))) < 1e-5
    # Without the forces it falls, at about g times weight over inertia (1.12 kg of weight
    # against 3.43 kg of inertia: ~3.2 m/s^2, the rotors spin up as it falls).
    mm.set_state(device, model, data, pose, zero, index)
    mm.apply_actuator_forces(data, index, zero)
    for _ in range(200):
        mujoco.mj_step(model, data)
    assert mm.platform_twist(data, index)[2] < -0.04


def test_forward_accelerations_under_computed_forces(device, compiled):
    model, data, index = compiled
    worst = 0.0
    for t in np.linspace(0.0, 0.5, 11):
        pose, twist, twist_dot = trajectory(device, t)
        mm.set_state(device, model, data, pose, twist, index)
        mm.apply_actuator_forces(data, index, inverse_dynamics(device, pose, twist, twist_dot))
        mujoco.mj_forward(model, data)
        d = index.free_dof
        acc = np.r_[data.qacc[d:d + 3], pose[:3, :3] @ data.qacc[d + 3:d + 6]]
        worst = max(worst, np.max(np.abs(acc - twist_dot)) / np.max(np.abs(twist_dot)))
    data.ctrl[:] = 0.0
    # Soft closure constraints (impedance 0.9999) leave ~2e-3 of the acceleration scale.
    assert worst < 5e-3


@pytest.mark.parametrize('link_joint', mm.LINK_JOINTS)
def test_open_loop_tracking_with_full_model_forces(device, link_joint):
    """Feed-forward forces of the full model make MuJoCo follow the trajectory (RK4)."""
    model, data = mm.load_model(device, integrator='RK4', link_joint=link_joint)
    index = mm.model_index(model)
    pose, twist, _ = trajectory(device, 0.0)
    mm.set_state(device, model, data, pose, twist, index)
    h = model.opt.timestep
    steps = 2000  # 0.2 s
    for k in range(steps):
        # Forces held over the step, evaluated at its midpoint (second-order accurate).
        ref = trajectory(device, (k + 0.5) * h)
        mm.apply_actuator_forces(data, index, inverse_dynamics(device, *ref))
        mujoco.mj_step(model, data)
    pose_ref, twist_ref, _ = trajectory(device, steps * h)
    reached = mm.platform_pose(data, index)
    # The motion spans +-10 mm and +-0.15 rad; observed error ~3e-9 m, 3e-8 rad.
    assert np.max(np.abs(reached[:3, 3] - pose_ref[:3, 3])) < 1e-6
    assert np.max(np.abs(reached[:3, :3] - pose_ref[:3, :3])) < 1e-5
    assert np.max(np.abs(mm.platform_twist(data, index) - twist_ref)) < 1e-4
    assert mm.closure_error(data, index) < 1e-8


@pytest.mark.parametrize('link_joint', mm.LINK_JOINTS)
def test_unactuated_motion_conserves_kinetic_energy(device, link_joint):
    model, data = mm.load_model(device, integrator='RK4', link_joint=link_joint)
    index = mm.model_index(model)
    model.opt.gravity[:] = 0.0
    model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    twist = np.array([0.05, -0.1, 0.08, 0.5, -0.3, 0.7])
    mm.set_state(device, model, data, device.home_pose, twist, index)
    initial = kinetic_energy(device, device.home_pose, twist)
    assert data.energy[1] == pytest.approx(initial, rel=1e-12)
    moved = False
    for _ in range(10):
        for _ in range(300):
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
        pose = mm.platform_pose(data, index)
        ours = kinetic_energy(device, pose, mm.platform_twist(data, index))
        assert ours == pytest.approx(data.energy[1], rel=1e-5)  # observed ~1.4e-6
        assert data.energy[1] == pytest.approx(initial, rel=1e-6)  # observed ~1e-11
        moved = moved or np.linalg.norm(pose[:3, 3] - device.home_pose[:3, 3]) > 0.01
    assert moved


def test_build_mjcf_rejects_bad_arguments(device):
    with pytest.raises(ValueError):
        mm.build_mjcf(device, integrator='verlet')
    with pytest.raises(ValueError):
        mm.build_mjcf(device, timestep=0.0)
    with pytest.raises(ValueError):
        mm.build_mjcf(device, slider_damping=-1.0)
    with pytest.raises(ValueError):
        mm.build_mjcf(device, link_joint='hinge')
