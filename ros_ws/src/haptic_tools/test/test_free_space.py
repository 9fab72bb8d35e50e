"""Free-space analysis from ground truth: kinematics, moves, apparent dynamics.

Synthetic series with known answers (exact period means of a mass-damper-Coulomb-spring
signal), and the simulated plant in open loop against the Cartesian mass matrix of the full
Lagrangian model (an independent reference: the fit only sees the felt force and the motion).
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_tools import free_space as fs

RATE = 1000.0
DT = 1.0 / RATE


def quintic(tau):
    tau = np.clip(tau, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2
    dds = 60 * tau - 180 * tau**2 + 120 * tau**3
    return s, ds, dds


def trajectory(moves, t):
    """Coordinates (n, 6), rates, accelerations of a sum of quintic moves
    (dof, start [s], duration [s], distance [m or rad])."""
    x, v, a = (np.zeros((len(t), 6)) for _ in range(3))
    for dof, start, dur, dist in moves:
        s, ds, dds = quintic((t - start) / dur)
        x[:, dof] += dist * s
        inside = (t > start) & (t < start + dur)
        v[:, dof] += np.where(inside, dist * ds / dur, 0.0)
        a[:, dof] += np.where(inside, dist * dds / dur**2, 0.0)
    return x, v, a


SCRIPT = []  # every DoF out and back at 1, 0.5 and 0.3 s
_t = 0.3
for _dur in (1.0, 0.5, 0.3):
    for _dof in range(6):
        _d = 0.018 if _dof < 3 else 0.2
        SCRIPT += [(_dof, _t, _dur, _d), (_dof, _t + _dur, _dur, -_d)]
        _t += 2 * _dur + 0.1
DURATION = _t + 0.3
MASS = np.array([0.85, 0.9, 3.4, 5e-3, 5.5e-3, 4e-3])
DAMPING = np.array([8.0, 9.0, 38.0, 0.05, 0.06, 0.04])
COULOMB = np.array([0.5, 0.6, 2.4, 0.01, 0.012, 0.008])
STIFFNESS = np.array([300.0, 320.0, 0.0, 1.5, 2.0, 1.6])


def synthetic(moves=SCRIPT, duration=DURATION, sub=20, noise=0.0, seed=0):
    """Stamps, true poses (position, quaternion) and the felt wrench as the simulator reports
    it: the mean over the period that ends at the stamp."""
    t = np.arange(1, int(round(duration * RATE)) + 1) * DT
    x, _, _ = trajectory(moves, t)
    fine = (np.arange(len(t))[:, None] + (np.arange(sub) + 0.5)[None, :] / sub) * DT
    xf, vf, af = trajectory(moves, fine.ravel())
    width = np.array([0.002] * 3 + [0.02] * 3)
    force = -(MASS * af + DAMPING * vf + COULOMB * np.tanh(vf / width) + STIFFNESS * xf + 1.0)
    felt = force.reshape(len(t), sub, 6).mean(axis=1)
    if noise:  # N on the forces, 1/40 of it in N m on the torques
        felt += (np.random.default_rng(seed).normal(0.0, noise, felt.shape)
                 * np.array([1, 1, 1, 0.025, 0.025, 0.025]))
    home = np.array([0.0, 0.0, 0.2])
    quat = Rotation.from_rotvec(x[:, 3:]).as_quat()  # small rotations: rotvec ~ coordinates
    return t, home + x[:, :3], quat, felt


def analyse(t, pos, quat, felt, p=None):
    p = p or fs.FreeSpaceParams()
    kin = fs.tcp_kinematics(t, pos, quat)
    moves = fs.find_moves(kin, np.ones(len(t), bool), p)
    return kin, moves, fs.fit_apparent_dynamics(kin, felt, moves, p)


# --- kinematics ------------------------------------------------------------------------------

def test_period_mean_kinematics_are_exact_for_polynomials():
    t = np.arange(0, 200) * DT
    pos = np.column_stack([0.1 + 0.05 * t, 0.3 * t**2, np.zeros_like(t)])
    quat = Rotation.from_rotvec(np.outer(1.5 * t, [0, 0, 1])).as_quat()
    kin = fs.tcp_kinematics(t, pos, quat)
    ok = kin.valid
    assert ok[2:-1].all() and not ok[:2].any()
    np.testing.assert_allclose(kin.twist[ok, 0], 0.05, rtol=1e-9)
    # Mean velocity over (t_k-1, t_k] of 0.3 t^2 is 0.3 (t_k + t_k-1).
    np.testing.assert_allclose(kin.twist[1:, 1], 0.3 * (t[1:] + t[:-1]), rtol=1e-9)
    np.testing.assert_allclose(kin.accel[ok, 1], 0.6, rtol=1e-6)
    np.testing.assert_allclose(kin.twist[ok, 5], 1.5, rtol=1e-9)
    np.testing.assert_allclose(kin.accel[ok, :], np.c_[0 * t, 0.6 + 0 * t, 0 * t, 0 * t,
                                                       0 * t, 0 * t][ok], atol=1e-6)


def test_gaps_and_bad_stamps():
    t = np.r_[np.arange(0, 50), np.arange(60, 100)] * DT
    pos = np.column_stack([t, t, t])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    kin = fs.tcp_kinematics(t, pos, quat)
    assert not kin.valid[49:52].any() and kin.valid[52:-1].all()
    with pytest.raises(fs.FreeSpaceError, match='strictly increasing'):
        fs.tcp_kinematics(t[::-1], pos, quat)
    with pytest.raises(fs.FreeSpaceError, match='quaternions'):
        fs.tcp_kinematics(t, pos, quat[:, :3])


# --- moves -----------------------------------------------------------------------------------

def test_moves_are_found_in_the_motion_with_their_durations():
    t, pos, quat, felt = synthetic()
    kin, moves, _ = analyse(t, pos, quat, felt)
    assert len(moves) == len(SCRIPT)
    for move, (dof, start, dur, _d) in zip(moves, SCRIPT, strict=True):
        assert move.axes == (fs.AXES[dof],)
        assert move.duration == pytest.approx(dur, rel=0.03)
        assert move.start == pytest.approx(start, abs=0.1 * dur)
    assert {m.speed_class for m in moves} == {'under 0.4 s', '0.4-0.75 s', '0.75-1.5 s'}


def test_diagonal_moves_count_for_both_axes_and_ringing_and_coupling_do_not():
    moves = [(0, 0.2, 0.5, 0.015), (1, 0.2, 0.5, 0.012),   # diagonal x-y
             (2, 1.0, 0.4, 0.015), (4, 1.0, 0.4, 0.03),    # z with a small coupled tilt
             (0, 1.6, 0.4, 0.015)]
    t, pos, quat, felt = synthetic(moves, 2.4)
    ring = (t > 2.0) & (t < 2.3)
    pos[ring, 0] += 0.0015 * np.sin(2 * math.pi * 20 * (t[ring] - 2.0))  # ringing after it
    kin = fs.tcp_kinematics(t, pos, quat)
    found = fs.find_moves(kin, np.ones(len(t), bool), fs.FreeSpaceParams())
    assert [m.axes[0] for m in found] == ['x', 'y', 'z', 'x']
    assert [m.pure for m in found] == [False, False, True, True]
    fits = fs.fit_apparent_dynamics(kin, felt, found, fs.FreeSpaceParams())
    assert fits['y'].mass is None and 'together with another DoF' in fits['y'].reason
    free = t < 1.5
    assert [m.axes[0] for m in fs.find_moves(kin, free, fs.FreeSpaceParams())] == \
        ['x', 'y', 'z']


# --- apparent dynamics -----------------------------------------------------------------------

def test_fit_recovers_a_known_mass_damper_per_axis():
    t, pos, quat, felt = synthetic(noise=0.02)
    _, _, fits = analyse(t, pos, quat, felt)
    for i, ax in enumerate(fs.AXES):
        fit = fits[ax]
        assert fit.reason is None, fit.reason
        assert fit.mass == pytest.approx(MASS[i], rel=0.01), ax
        assert fit.damping == pytest.approx(DAMPING[i], rel=0.05), ax
        assert fit.coulomb == pytest.approx(COULOMB[i], rel=0.1), ax
        assert fit.r2 > 0.99
        assert fit.mass_stderr < 0.01 * MASS[i]
    metrics, why = fs.apparent_metrics(fits)
    assert metrics['apparent_mass'] == {ax: fits[ax].mass for ax in 'xyz'}
    assert set(metrics['apparent_inertia']) == {'rx', 'ry', 'rz'} and not why


def test_unexcited_and_slow_axes_are_null_with_a_reason():
    moves = [(0, 0.2, 0.3, 0.015), (0, 0.5, 0.5, -0.015), (0, 1.1, 0.3, 0.015),
             (1, 1.5, 3.0, 0.02)]  # y: slow, little acceleration (peak 0.013 m/s^2)
    t, pos, quat, felt = synthetic(moves, 4.7, noise=0.2)
    _, _, fits = analyse(t, pos, quat, felt)
    assert fits['x'].mass == pytest.approx(MASS[0], rel=0.15)  # 3 standard errors
    assert fits['z'].mass is None and 'not excited' in fits['z'].reason
    assert fits['y'].mass is None and 'not identifiable' in fits['y'].reason
    metrics, why = fs.apparent_metrics(fits)
    assert metrics['apparent_mass']['y'] is None and 'apparent_mass.y' in why
    assert metrics['apparent_damping']['z'] is None and 'apparent_damping.z' in why


def test_one_speed_cannot_tell_mass_from_a_spring():
    moves = [(0, 0.2, 0.3, 0.015), (0, 0.5, 0.3, -0.015)]
    t, pos, quat, felt = synthetic(moves, 1.0)
    _, _, fits = analyse(t, pos, quat, felt)
    assert fits['x'].mass is None and 'more than one speed' in fits['x'].reason
    assert fits['x'].inflation > 10


def test_felt_by_speed_classes():
    t, pos, quat, felt = synthetic()
    _, moves, _ = analyse(t, pos, quat, felt)
    by = fs.felt_by_speed(felt, moves)
    assert set(by) == {'under 0.4 s', '0.4-0.75 s', '0.75-1.5 s'}
    assert all(v['moves'] == 12 for v in by.values())
    # Faster moves need more force along z (no spring there): inertia grows with 1/T^2.
    assert by['under 0.4 s']['axis']['z'] > by['0.4-0.75 s']['axis']['z'] > \
        by['0.75-1.5 s']['axis']['z']
    sel = fs.move_mask(len(t), moves, 'z', '0.4-0.75 s')
    assert by['0.4-0.75 s']['axis']['z'] == pytest.approx(np.sqrt(np.mean(felt[sel, 2] ** 2)))
    with pytest.raises(fs.FreeSpaceError):
        fs.speed_class(float('nan'))


def test_scene_contact_from_the_wall_geometry():
    from virtual_env.scene import resolve_scene

    scene = resolve_scene('wall')
    wall = next(o for o in scene.objects if hasattr(o, 'offset'))
    burr = 0.001
    z = wall.offset + burr + np.array([0.02, 0.002, 0.0003, -0.0005])
    pos = np.column_stack([np.zeros(4), np.zeros(4), z])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
    assert fs.scene_contact(pos, quat, scene, 0.0005).tolist() == [False, False, True, True]
    t = np.arange(10) * 0.01
    mask = np.zeros(10, bool)
    mask[5] = True
    assert fs.dilate(mask, t, 0.025).tolist() == [False] * 3 + [True] * 5 + [False] * 2


# --- against the physics ---------------------------------------------------------------------

def test_open_loop_apparent_mass_is_the_plants_cartesian_mass(device):
    """The simulated device with zero current (open loop without a reference): what the hand
    feels is the plant itself, so the fit must find its Cartesian mass matrix at the TCP
    (full Lagrangian model, checked against MuJoCo elsewhere)."""
    sim_device = pytest.importorskip('haptic_driver.sim_device')
    from haptic_model.dynamics import cartesian_terms
    from haptic_model.user import HandParameters, IntendedMotion

    waypoints, t = [{'time': 0.3, 'position': [0, 0, 0], 'rpy': [0, 0, 0]}], 0.3
    for key, value in (('position', [0.016, 0, 0]), ('position', [0, 0, 0.016]),
                       ('rpy', [0, 0, 0.2])):
        for dur in (0.3, 0.5):
            t += dur
            waypoints.append({'time': round(t, 3), key: value})
            t += dur
            waypoints.append({'time': round(t, 3), key: [0, 0, 0]})
            t += 0.1
            waypoints.append({'time': round(t, 3)})
    motion = IntendedMotion.from_dict({'intended_motion': {'waypoints': waypoints}},
                                      device.home_tcp_position, device.home_pose[:3, :3])
    sim = sim_device.SimulatedDevice(device, hand=HandParameters(), motion=motion, seed=3)
    n = int(t * 1000)
    stamps, pos, quat, felt = np.empty(n), np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 6))
    for k in range(n):
        s = sim.step(np.zeros(6))
        stamps[k], pos[k], felt[k] = s.time_s, s.tcp_pose[:3, 3], s.felt_wrench
        quat[k] = Rotation.from_matrix(s.tcp_pose[:3, :3]).as_quat()
    _, _, fits = analyse(stamps, pos, quat, felt)
    M = cartesian_terms(device, device.home_pose, np.zeros(6)).inertia
    offset = device.home_pose[:3, :3] @ device.tcp_offset
    A = np.eye(6)  # platform twist = A @ TCP twist: v_p = v_tcp - w x offset
    A[:3, 3:] = np.array([[0, -offset[2], offset[1]], [offset[2], 0, -offset[0]],
                          [-offset[1], offset[0], 0]])
    M_tcp = A.T @ M @ A
    for i, ax in ((0, 'x'), (2, 'z'), (5, 'rz')):
        assert fits[ax].mass == pytest.approx(M_tcp[i, i], rel=0.08), ax
    assert fits['y'].mass is None  # not moved
