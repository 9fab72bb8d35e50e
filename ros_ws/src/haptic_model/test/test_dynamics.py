"""Dynamics: power balance, energy conservation, a static case by hand, the terms of eq. (1)
and (13), the simplified model of eq. (15) against the full one, ff and bad inputs."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from haptic_model import (
    InvalidInputError,
    cartesian_force,
    cartesian_terms,
    inverse_dynamics,
    jacobian,
    joint_terms,
    velocity_compensation,
)
from haptic_model.dynamics import (
    back_emf_damping,
    forward_dynamics,
    gravity_free,
    kinetic_energy,
    leg_acceleration_bias,
    potential_energy,
)

from .conftest import random_pose

AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
AMPLITUDE = np.array([0.012, -0.010, 0.015])
OMEGA = np.array([3.0, 4.0, 5.0])


def sinusoid(device, t):
    """Pose, twist, twist_dot of a smooth motion turning about a fixed axis (exact derivatives)."""
    x = AMPLITUDE * np.sin(OMEGA * t)
    xd = AMPLITUDE * OMEGA * np.cos(OMEGA * t)
    xdd = -AMPLITUDE * OMEGA**2 * np.sin(OMEGA * t)
    angle, rate, accel = 0.2 * np.sin(3 * t), 0.6 * np.cos(3 * t), -1.8 * np.sin(3 * t)
    pose = device.home_pose.copy()
    pose[:3, 3] += x
    pose[:3, :3] = Rotation.from_rotvec(AXIS * angle).as_matrix()
    return pose, np.r_[xd, AXIS * rate], np.r_[xdd, AXIS * accel]


@pytest.mark.parametrize('t', [0.05, 0.3, 0.77, 1.4])
def test_power_balance_without_gravity(device, t):
    """d/dt kinetic energy == actuator power tau . q_dot (gravity off, free space)."""
    free = gravity_free(device)
    h = 1e-5
    dke = (
        kinetic_energy(free, *sinusoid(device, t + h)[:2])
        - kinetic_energy(free, *sinusoid(device, t - h)[:2])
    ) / (2 * h)
    pose, twist, twist_dot = sinusoid(device, t)
    tau = inverse_dynamics(free, pose, twist, twist_dot)
    power = tau @ (jacobian(device, pose) @ twist)
    assert abs(power) > 1e-3  # the check means something
    assert dke == pytest.approx(power, rel=1e-6)


@pytest.mark.parametrize('t', [0.1, 0.9])
def test_power_balance_with_gravity(device, t):
    h = 1e-5
    energy = [
        kinetic_energy(device, *sinusoid(device, s)[:2])
        + potential_energy(device, sinusoid(device, s)[0])
        for s in (t - h, t + h)
    ]
    pose, twist, twist_dot = sinusoid(device, t)
    power = inverse_dynamics(device, pose, twist, twist_dot) @ (jacobian(device, pose) @ twist)
    assert (energy[1] - energy[0]) / (2 * h) == pytest.approx(power, rel=1e-6)


def _unactuated(device, pose, twist, duration):
    """Integrate the full model with zero actuator force: y = [t, R (row-major), twist].

    DOP853 at tight tolerances; R is projected back onto SO(3) before each evaluation.
    """
    from scipy.integrate import solve_ivp

    def to_pose(y):
        u, _, vt = np.linalg.svd(y[3:12].reshape(3, 3))
        out = np.eye(4)
        out[:3, :3] = u @ vt
        out[:3, 3] = y[:3]
        return out

    def rhs(_t, y):
        p, tw = to_pose(y), y[12:]
        w = tw[3:]
        skew = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        rot_dot = skew @ p[:3, :3]
        return np.r_[tw[:3], rot_dot.ravel(), forward_dynamics(device, p, tw, np.zeros(6))]

    y0 = np.r_[pose[:3, 3], pose[:3, :3].ravel(), twist]
    sol = solve_ivp(rhs, (0.0, duration), y0, method='DOP853', rtol=1e-11, atol=1e-13)
    return to_pose(sol.y[:, -1]), sol.y[12:, -1]


def test_unactuated_motion_conserves_energy(device):
    """No actuator force, gravity on: kinetic + potential energy stays constant."""
    pose = device.home_pose.copy()
    twist = np.array([0.05, -0.03, 0.02, 0.4, -0.3, 0.6])
    before = kinetic_energy(device, pose, twist) + potential_energy(device, pose)
    end_pose, end_twist = _unactuated(device, pose, twist, 0.04)
    after = kinetic_energy(device, end_pose, end_twist) + potential_energy(device, end_pose)
    assert np.linalg.norm(end_pose[:3, 3] - pose[:3, 3]) > 1e-3  # it really moved
    assert after == pytest.approx(before, rel=1e-8)


def test_static_case_by_hand(device):
    """At home, at rest, each actuator carries a sixth of the weight of everything that rises.

    Weight = (mp + 6 ml + 6 ms) g = (0.1 + 0.21 + 0.81) * 9.81 = 10.9872 N, 1.83120 N a leg: by
    symmetry every leg carries the same vertical load, and the links' own weight splits between
    slider and platform but all of it ends up on the actuators. The motor rotors (0.385 kg of
    Table I's 0.52 kg per actuator) turn in place on the base and add no weight.
    """
    forces = inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6))
    assert float(np.sum(forces)) == pytest.approx(10.99, rel=0.005)  # issue 10's acceptance
    np.testing.assert_allclose(forces, 10.98720 / 6, rtol=1e-6)
    simplified = inverse_dynamics(
        device, device.home_pose, np.zeros(6), np.zeros(6), model='simplified'
    )
    np.testing.assert_allclose(simplified, forces, rtol=1e-12)
    no_gravity = inverse_dynamics(
        device, device.home_pose, np.zeros(6), np.zeros(6), gravity=False
    )
    np.testing.assert_allclose(no_gravity, 0.0, atol=1e-15)


def test_pure_vertical_acceleration_at_home(device):
    """Accelerating straight up at home: the actuators accelerate 1:1 with the platform."""
    accel = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0])
    forces = inverse_dynamics(device, device.home_pose, np.zeros(6), accel, gravity=False)
    # Every body moves straight up at 2 m/s^2 (links translate without turning), and every
    # rotor spins up with it: its reflected inertia is in the inertia, not in the weight.
    total_mass = device.platform_mass + 6 * (device.link_mass + device.slider_mass
                                             + device.reflected_inertia)
    np.testing.assert_allclose(forces, total_mass * 2.0 / 6, rtol=1e-9)
    for model in ('full', 'simplified'):
        terms = cartesian_terms(device, device.home_pose, np.zeros(6), model)
        assert terms.inertia[2, 2] == pytest.approx(total_mass, rel=1e-12)
        assert terms.gravity[2] == pytest.approx(device.weight, rel=1e-12)


def test_terms_recompose_the_force(device):
    rng = np.random.default_rng(4)
    for _ in range(5):
        pose = random_pose(device, rng, 0.8)
        twist, twist_dot = rng.normal(size=6) * 0.2, rng.normal(size=6)
        terms = cartesian_terms(device, pose, twist)
        total = terms.inertia @ twist_dot + terms.velocity_product + terms.gravity
        np.testing.assert_allclose(
            total, cartesian_force(device, pose, twist, twist_dot), atol=1e-12
        )
        assert np.allclose(terms.inertia, terms.inertia.T, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(terms.inertia) > 0)


def test_joint_space_terms_match_eq_13(device):
    rng = np.random.default_rng(5)
    pose = random_pose(device, rng, 0.8)
    twist, twist_dot = rng.normal(size=6) * 0.2, rng.normal(size=6)
    jac = jacobian(device, pose)
    leg_accel = jac @ twist_dot + leg_acceleration_bias(device, pose, twist)
    terms = joint_terms(device, pose, twist)
    tau = terms.inertia @ leg_accel + terms.velocity_product + terms.gravity
    np.testing.assert_allclose(tau, inverse_dynamics(device, pose, twist, twist_dot), atol=1e-10)


def test_leg_acceleration_bias_matches_finite_differences(device):
    """J_dot X_d: leg acceleration at constant twist, from IK along the motion."""
    from haptic_model import inverse_kinematics

    pose = random_pose(device, np.random.default_rng(6), 0.6)
    twist = np.array([0.05, 0.02, -0.04, 0.3, -0.2, 0.5])
    h = 1e-4

    def at(s):
        p = pose.copy()
        p[:3, 3] += twist[:3] * s
        p[:3, :3] = Rotation.from_rotvec(twist[3:] * s).as_matrix() @ pose[:3, :3]
        return inverse_kinematics(device, p)

    numeric = (at(h) - 2 * at(0.0) + at(-h)) / h**2
    np.testing.assert_allclose(leg_acceleration_bias(device, pose, twist), numeric, atol=1e-5)


def test_velocity_products_are_small_against_inertia_and_gravity(device):
    """The paper's observation (Coriolis/centrifugal < 2 % of the total) at its kind of motion."""
    pose, twist, twist_dot = sinusoid(device, 0.4)
    terms = joint_terms(device, pose, twist)
    tau = inverse_dynamics(device, pose, twist, twist_dot)
    assert np.max(np.abs(terms.velocity_product)) < 0.02 * np.max(np.abs(tau))


def test_simplified_model_follows_the_full_one(device):
    """Eq. (15) against eq. (13) along the sinusoid: within a few percent of the peak force."""
    errors, peaks = [], []
    for t in np.linspace(0, 2, 41):
        pose, twist, twist_dot = sinusoid(device, t)
        full = inverse_dynamics(device, pose, twist, twist_dot)
        simple = inverse_dynamics(device, pose, twist, twist_dot, model='simplified')
        errors.append(np.abs(full - simple))
        peaks.append(np.abs(full))
    assert np.max(errors) < 0.03 * np.max(peaks)


def test_velocity_compensation_opposes_motion(device):
    rates = np.array([-0.1, -0.01, 0.0, 0.001, 0.01, 0.1])
    ff = velocity_compensation(device, rates)
    assert ff[2] == 0.0
    assert np.all(np.sign(ff[[0, 1, 3, 4, 5]]) == np.sign(rates[[0, 1, 3, 4, 5]]))
    viscous = device.friction.viscous + back_emf_damping(device)
    assert ff[5] == pytest.approx(viscous * 0.1 + device.friction.coulomb * np.tanh(50), rel=1e-9)
    # Back-EMF: Kt/r * Ke/(r (gain + R)) = 4.975 * 4.975 / 5.149 = 4.81 N s/m.
    assert back_emf_damping(device) == pytest.approx(4.807, rel=1e-3)


def test_bad_inputs(device):
    with pytest.raises(InvalidInputError, match='model must be one of'):
        inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(6), model='fast')
    with pytest.raises(InvalidInputError, match='twist contains NaN'):
        inverse_dynamics(device, device.home_pose, [np.nan] * 6, np.zeros(6))
    with pytest.raises(InvalidInputError, match=r'twist_dot must have shape \(6,\)'):
        inverse_dynamics(device, device.home_pose, np.zeros(6), np.zeros(3))
    with pytest.raises(InvalidInputError, match='leg_velocities'):
        velocity_compensation(device, np.zeros(7))
