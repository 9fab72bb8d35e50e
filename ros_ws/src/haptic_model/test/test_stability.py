"""The sampled closed-loop analysis against cases with a known answer.

* Colgate & Schenkel's sampled wall: on a heavy device with physical damping b and no delay, a
  virtual spring K (B = 0) behind a zero-order hold is stable up to K T / 2 = b.
* The continuous-time limit: at a 100 kHz sample rate the largest stable inertia-compensation
  scale along z equals that of the continuous loop (plant, amplifier, hand, and the
  estimator's transfer function), computed here independently from its characteristic
  polynomial.
* Rigid-body modes, the estimator's exact step, and the driving-point impedance of open loop
  (the device's own mass and damping).
"""

from dataclasses import replace
import math
from pathlib import Path

import numpy as np
import pytest

from haptic_model.dynamics import cartesian_terms
from haptic_model.estimators import EstimatorDesign, abg_gains, lowpass_alpha
from haptic_model.stability import (
    ControlLaw,
    LinearHand,
    LinearPlant,
    LoopModel,
    LoopTiming,
    Wall,
    grid_hand,
    load_hands,
)

HANDS = Path(__file__).resolve().parents[1] / 'config' / 'hands.yaml'
BARE = ControlLaw(strategy='open_loop', friction_compensation=0.0, back_emf_compensation=0.0)


def shipped(**overrides) -> ControlLaw:
    return ControlLaw.shipped(**overrides)


def hands():
    return load_hands(HANDS)


def test_sampled_wall_on_a_heavy_device_matches_colgate(device):
    """K_max T / 2 -> b (z: six legs of viscous friction and back-EMF) for a large mass behind
    an ideal current amplifier; the real amplifier's lag L / (g + R) and a command delay add to
    the hold's T / 2: K_max (T / 2 + delays) = b."""
    heavy = LinearHand('1 t on the tool', mass=1000.0)
    ideal = LinearPlant.from_device(device, inductance=1e-9)
    b_z = float(np.sum(ideal.viscous + ideal.electrical_damping))  # J[:, 2] = 1 at home

    def k_max(plant, delay):
        loop = LoopModel(device, plant, LoopTiming(1e-3, delay, reference_delay_periods=0))
        return loop.max_wall_stiffness(heavy, BARE, damping=0.0, low=1e3, high=1e6, steps=22)

    assert k_max(ideal, 0.0) * 0.5e-3 == pytest.approx(b_z, rel=0.002)
    real = LinearPlant.from_device(device)
    lag = float(real.inductance[0] / (real.amplifier_gain[0] + real.resistance[0]))
    assert k_max(real, 0.0) * (0.5e-3 + lag) == pytest.approx(b_z, rel=0.003)
    assert k_max(real, 1e-3) * (1.5e-3 + lag) == pytest.approx(b_z, rel=0.01)


def _continuous_z_limit(device, plant: LinearPlant, hand: LinearHand, design: EstimatorDesign,
                        kf: float, current_gain: float) -> float:
    """Largest stable z scale of the continuous loop, from its characteristic polynomial.

    Per leg (z moves every leg alike): m s^2 q = Kf i - (b + d_h/6) s q - k_h/6 q, the
    amplifier L s i = g (u - i) - R i - Ke s q / r, and u = s_c m_s s^2 H(s) q / (Kf c) with
    H the estimator's continuous transfer function (triple pole w, first-order low-pass wc:
    w^3 / (s + w)^3 * wc / (s + wc)).
    """
    mass = cartesian_terms(device, device.home_pose, np.zeros(6), 'full').inertia[2, 2]
    mass_s = cartesian_terms(device, device.home_pose, np.zeros(6), 'simplified').inertia[2, 2]
    m = (mass + hand.mass) / 6
    ms = mass_s / 6
    b = plant.viscous[0] + hand.damping / 6
    k = hand.stiffness / 6
    r = device.motor.pulley_radius
    g, R, L, Ke = plant.amplifier_gain[0], plant.resistance[0], plant.inductance[0], \
        plant.back_emf_constant[0]
    kp = plant.force_constant[0]
    w = 2 * math.pi * design.bandwidth_hz
    wc = 2 * math.pi * design.accel_cutoff_hz
    P = np.polynomial.polynomial
    # (m s^2 + b s + k)(L s + g + R) + kp Ke s / r = kp g u / q ;  u / q = s_c ms s^2 H / (kf c)
    mech = P.polymul([k, b, m], [g + R, L])
    mech = P.polyadd(mech, [0.0, kp * Ke / r])
    den_h = P.polymul(P.polypow([w, 1.0], 3), [wc, 1.0])
    num_h = [w**3 * wc]

    def stable(scale: float) -> bool:
        lhs = P.polymul(mech, den_h)
        rhs = P.polymul([0.0, 0.0, kp * g * scale * ms / (kf * current_gain)], num_h)
        roots = P.polyroots(P.polysub(lhs, rhs))
        return bool(np.all(roots.real < 0.0))

    lo, hi = 0.0, 3.0
    assert stable(lo) and not stable(hi)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def test_continuous_time_limit_of_the_inertia_scale(device):
    """At 100 kHz (delay 0) the sampled loop's z limit is the continuous loop's (1 %)."""
    design = EstimatorDesign('alpha_beta_gamma', 40.0, 30.0)
    plant = LinearPlant.from_device(device)
    hand = LinearHand('grip', mass=0.05, damping=200.0, stiffness=2000.0)
    law = ControlLaw(strategy='computed_torque', estimator=design, friction_compensation=0.0,
                     back_emf_compensation=0.0, inertia_scale=(0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    loop = LoopModel(device, plant, LoopTiming(1e-5, 0.0, reference_delay_periods=0))
    cal = loop.calibration

    def sampled(scale: float) -> bool:
        return loop.is_stable(hand, replace(law, inertia_scale=(0.0, 0.0, scale, 0.0, 0.0,
                                                                 0.0)))

    lo, hi = 0.0, 3.0
    assert sampled(lo) and not sampled(hi)
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sampled(mid) else (lo, mid)
    expected = _continuous_z_limit(device, plant, hand, design, float(cal.force_constant[0]),
                                   float(cal.current_gain[0]))
    assert 1.0 < expected < 3.0  # a limit above the full scale for this damped grip
    assert lo == pytest.approx(expected, rel=0.01)


def test_estimator_step_is_the_predictor_corrector(device):
    """The linear step equals the kernel arithmetic, with and without the force input."""
    dt = 1e-3
    for kind in ('alpha_beta_gamma', 'force_observer'):
        design = EstimatorDesign(kind, 100.0, 30.0)
        ss = design.leg_state_space(dt)
        g, h, k = abg_gains(100.0, dt)
        alpha = lowpass_alpha(30.0, dt)
        rng = np.random.default_rng(1)
        e = rng.normal(size=4)
        z, a_u = 0.3, 2.0
        a = (a_u if design.uses_force else 0.0) + e[2]
        x = e[0] + dt * e[1] + 0.5 * dt * dt * a
        v = e[1] + dt * a
        res = z - x
        d = e[2] + k * res
        expected = np.array([x + g * res, v + h * res, d,
                             e[3] + alpha * ((a_u if design.uses_force else 0.0) + d - e[3])])
        np.testing.assert_allclose(ss.A @ e + ss.B_position * z + ss.B_input * a_u, expected,
                                   rtol=1e-12, atol=1e-12)


def test_released_hand_leaves_six_rigid_modes_and_a_grip_none(device):
    loop = LoopModel(device)
    known = hands()
    assert loop.analyse(known['released'], BARE).rigid_modes == 6
    assert loop.analyse(known['firm'], BARE).rigid_modes == 0
    assert loop.analyse(known['firm'], BARE).stable


def test_open_loop_impedance_is_the_device(device):
    """Driving-point impedance without control: the full model's mass at the TCP, the legs'
    viscous friction and back-EMF damping, at low frequency."""
    from haptic_model.stability import tcp_adjoint

    loop = LoopModel(device, timing=LoopTiming(1e-3, 0.0))
    z = loop.apparent_impedance(BARE, np.array([1.0]))[0]
    mass = cartesian_terms(device, device.home_pose, np.zeros(6), 'full').inertia
    ad_inv = np.linalg.inv(tcp_adjoint(device))
    tcp_mass = ad_inv.T @ mass @ ad_inv
    w = 2 * math.pi
    np.testing.assert_allclose(z.imag[2, 2] / w, tcp_mass[2, 2], rtol=0.01)
    plant = loop.plant
    assert z.real[2, 2] == pytest.approx(np.sum(plant.viscous + plant.electrical_damping),
                                         rel=0.02)


def test_grid_hand_keeps_the_template_proportions():
    light = hands()['light']
    twice = grid_hand(light, 2 * light.stiffness, 3 * light.damping)
    assert twice.rotational_stiffness == pytest.approx(2 * light.rotational_stiffness)
    assert twice.rotational_damping == pytest.approx(3 * light.rotational_damping)
    assert twice.mass == light.mass
    assert grid_hand(light, 0.0, 0.0).released


# Margin of the largest stable scale over the shipped one, per group of TCP directions and
# command delay (README "Why not full compensation"): translations are limited by the light
# grip (0.88 at a period of delay, 0.91 in lockstep, against the shipped 0.85), rotations by
# the firm grip and user.yaml's grip (0.90 / 0.84 at a period of delay against 0.8).
MARGIN = {('translation', 0.0): 1.06, ('translation', 1e-3): 1.03,
          ('rotation', 0.0): 1.06, ('rotation', 1e-3): 1.04}


def test_shipped_controller_is_stable_with_every_hand(device):
    """What control_node ships, at the lockstep simulator's timing and a board's, with the
    hands of hands.yaml and the session's hand (user.yaml, the hand make demo simulates)."""
    from haptic_model import default_config_path
    from haptic_model.user import HandParameters

    all_hands = dict(hands())
    all_hands['session'] = LinearHand.from_parameters(
        'session', HandParameters.from_yaml(default_config_path('user.yaml')))
    for delay in (0.0, 1e-3):
        loop = LoopModel(device, timing=LoopTiming(1e-3, delay))
        for strategy in ('computed_torque', 'computed_torque_pi'):
            law = shipped(strategy=strategy)
            for hand in all_hands.values():
                assert loop.analyse(hand, law).stable, (delay, strategy, hand.name)
                for axes, first in (('translation', 0), ('rotation', 3)):
                    limit = loop.max_stable_scale(hand, law, axes, steps=9)
                    assert limit > MARGIN[axes, delay] * law.inertia_scale[first], (
                        delay, strategy, hand.name, axes, limit)


def test_no_direction_is_stable_at_full_compensation_with_every_hand(device):
    """Why the default is not 1.0 (issue 11): each group of directions alone at full
    compensation, the others as shipped, is unstable with some hand at a board's timing."""
    loop = LoopModel(device, timing=LoopTiming(1e-3, 1e-3))
    law = shipped(strategy='computed_torque_pi')
    for first in (0, 1, 2, 3):  # x, y, z each alone; the rotations together
        idx = range(first, first + 1) if first < 3 else range(3, 6)
        scale = tuple(1.0 if i in idx else s for i, s in enumerate(law.inertia_scale))
        full = replace(law, inertia_scale=scale)
        assert not all(loop.is_stable(h, full) for h in hands().values()), first


def test_wall_needs_the_contact_fade(device):
    """With the inertia compensation on, a released device on a 50 N/mm wall is unstable;
    as the controller runs in contact (compensation off) it is stable (lockstep timing)."""
    loop = LoopModel(device, timing=LoopTiming(1e-3, 0.0))
    law = shipped(strategy='computed_torque_pi')
    wall = Wall(5e4, 30.0)
    released = hands()['released']
    assert not loop.is_stable(released, law, wall)
    assert loop.is_stable(released, law.in_contact(), wall)


def test_plant_from_the_nominal_calibration_is_the_nominal_plant(device):
    from haptic_model.calibration import DeviceCalibration

    a = LinearPlant.from_device(device)
    b = LinearPlant.from_calibration(device, DeviceCalibration.nominal(device))
    for name in ('force_constant', 'back_emf_constant', 'resistance', 'inductance',
                 'amplifier_gain', 'viscous'):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12)


def test_coulomb_describing_function_dissipates_what_coulomb_friction_does():
    """Over one cycle of v = V sin(w t), Coulomb friction F_c dissipates 4 F_c V / w; the
    equivalent damping b dissipates pi b V^2 / w: the same energy (integrated numerically)."""
    from haptic_model.stability import coulomb_equivalent_damping

    f_c, v_amp, w = 0.45, 0.05, 2.0 * math.pi * 30.0
    t = np.linspace(0.0, 2.0 * math.pi / w, 200001)
    v = v_amp * np.sin(w * t)
    coulomb_work = np.trapezoid(f_c * np.sign(v) * v, t)
    b = float(coulomb_equivalent_damping(f_c, v_amp))
    assert np.trapezoid(b * v * v, t) == pytest.approx(coulomb_work, rel=1e-4)
    # What a feed-forward cancels does not dissipate; per leg, vectorised.
    np.testing.assert_allclose(coulomb_equivalent_damping([f_c, 2 * f_c], v_amp, 0.6),
                               [0.4 * b, 0.8 * b])
    with pytest.raises(ValueError, match='speed_amplitude'):
        coulomb_equivalent_damping(f_c, 0.0)


def test_coulomb_friction_widens_the_zwidth(device):
    """The plant with Coulomb friction at a finite oscillation renders a stiffer wall, and the
    larger the oscillation the closer to the linear (design) limit."""
    loop = LoopModel(device, timing=LoopTiming(1e-3, 0.0))
    law = shipped(strategy='computed_torque_pi').in_contact()
    released = hands()['released']
    coulomb = np.full(6, 0.45)
    base = loop.max_wall_stiffness(released, law, 30.0, steps=8)
    limits = []
    for speed in (0.05, 0.5):
        plant = loop.plant.with_coulomb(coulomb, speed, 0.6)
        limits.append(LoopModel(device, plant, loop.timing).max_wall_stiffness(
            released, law, 30.0, steps=8))
    assert limits[0] > limits[1] > base
