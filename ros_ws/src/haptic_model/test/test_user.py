"""Tests of haptic_model.user: hand parameters, intended motion, hand wrench."""

from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from haptic_model.user import (
    HandParameterError,
    HandParameters,
    IntendedMotion,
    IntendedState,
    MotionScriptError,
    UserModelError,
    felt_wrench,
    hand_wrench,
)

CONFIG = Path(__file__).resolve().parents[1] / 'config'
HOME = np.array([0.0, 0.0, 0.20881468525362276])


def _rot(rv):
    rv = np.asarray(rv, dtype=float)
    th = np.linalg.norm(rv)
    if th < 1e-15:
        return np.eye(3)
    k = rv / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _state(p=HOME, R=None, grip=1.0, force=(0, 0, 0)):
    return IntendedState(np.array(p, float), np.eye(3) if R is None else R, np.zeros(3),
                         np.zeros(3), grip, np.array(force, float))


def test_defaults_are_the_papers_values_in_si():
    p = HandParameters()
    assert (p.mass, p.damping, p.stiffness) == (0.05, 1500.0, 14000.0)


def test_config_file_matches_defaults():
    assert HandParameters.from_yaml(CONFIG / 'user.yaml') == HandParameters()


@pytest.mark.parametrize('key,value', [('mass', -1.0), ('damping', 0.0),
                                       ('stiffness', float('nan')), ('inertia', 'a'),
                                       ('rotational_stiffness', float('inf')),
                                       ('rotational_damping', True)])
def test_invalid_parameter_names_key(key, value):
    with pytest.raises(HandParameterError, match=key):
        HandParameters.from_dict({key: value})


def test_unknown_parameter_key(tmp_path):
    path = tmp_path / 'u.yaml'
    path.write_text('hand:\n  mas: 0.05\n')
    with pytest.raises(HandParameterError, match='mas'):
        HandParameters.from_yaml(path)
    assert issubclass(HandParameterError, ValueError)


def test_zero_wrench_at_target():
    w = hand_wrench(HandParameters(), _state(), HOME, np.eye(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(w, 0.0, atol=1e-12)


def test_signs_pull_towards_target():
    p = HandParameters()
    # Tool 1 mm below its target, moving down at 1 mm/s: pushed up by k dz + d dv.
    w = hand_wrench(p, _state(), HOME - [0, 0, 0.001], np.eye(3), np.array([0, 0, -0.001]),
                    np.zeros(3))
    np.testing.assert_allclose(w[:3], [0, 0, 14.0 + 1.5])
    # Tool turned +0.1 rad about z: the hand turns it back (negative z torque).
    w = hand_wrench(p, _state(), HOME, _rot([0, 0, 0.1]), np.zeros(3), np.array([0, 0, 0.5]))
    np.testing.assert_allclose(w[3:], [0, 0, -0.1 * 2.0 - 0.5 * 0.02], atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
       st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3))
def test_rotation_error_is_rotvec_of_r_int_rt(a, b):
    R_int, R = _rot(a), _rot(b)
    w = hand_wrench(HandParameters(rotational_stiffness=1.0), _state(R=R_int), HOME, R,
                    np.zeros(3), np.zeros(3))
    # Turning the tool by Exp(e) about the base frame lands on the intended orientation.
    np.testing.assert_allclose(_rot(w[3:]) @ R, R_int, atol=1e-9)


def test_grip_scales_and_zero_grip_releases():
    p = HandParameters()
    args = (HOME - [0.001, 0, 0], _rot([0.1, 0, 0]), np.ones(3), np.ones(3))
    full = hand_wrench(p, _state(force=(0, 0, -3)), *args)
    half = hand_wrench(p, _state(grip=0.5, force=(0, 0, -3)), *args)
    np.testing.assert_allclose(half, 0.5 * full)
    out = np.full(6, 7.0)
    assert hand_wrench(p, _state(grip=0.0, force=(0, 0, -3)), *args, out=out) is out
    np.testing.assert_array_equal(out, 0.0)


def test_active_force_adds_and_felt_wrench_is_reaction():
    p = HandParameters()
    w = hand_wrench(p, _state(force=(0, 0, -3)), HOME, np.eye(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(w, [0, 0, -3, 0, 0, 0])
    felt = felt_wrench(p, 1.0, w, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(felt, [0, 0, 3, 0, 0, 0])
    felt = felt_wrench(p, 1.0, np.zeros(6), np.array([0, 0, 2.0]), np.array([1.0, 0, 0]))
    np.testing.assert_allclose(felt, [0, 0, 0.1, 2e-5, 0, 0])


def test_hold_without_script():
    m = IntendedMotion.from_dict(None, HOME)
    for t in (-1.0, 0.0, 3.0):
        s = m.intended_state(t)
        np.testing.assert_array_equal(s.position, HOME)
        np.testing.assert_array_equal(s.R, np.eye(3))
        assert s.grip == 1.0 and not s.velocity.any() and not s.active_force.any()


def _script():
    return IntendedMotion.from_dict({'waypoints': [
        {'time': 1.0, 'position': [0.02, 0.0, 0.0], 'orientation': [0.0, 0.0, 0.2]},
        {'time': 2.5, 'position': [0.0, -0.01, 0.03], 'rpy': [0.2, -0.1, 0.0]},
        {'time': 3.0, 'grip': 0.0, 'active_force': [0.0, 0.0, -2.0]},
    ]}, HOME)


def test_waypoints_are_reached_at_rest():
    m = _script()
    s = m.intended_state(1.0)
    np.testing.assert_allclose(s.position, HOME + [0.02, 0, 0])
    np.testing.assert_allclose(s.R, _rot([0, 0, 0.2]), atol=1e-12)
    for t in (0.0, 1.0, 2.5, 3.0, 9.0):
        s = m.intended_state(t)
        np.testing.assert_allclose(s.velocity, 0.0, atol=1e-12)
        np.testing.assert_allclose(s.angular_velocity, 0.0, atol=1e-12)
    assert m.intended_state(2.75).grip == pytest.approx(0.5)
    end = m.intended_state(10.0)
    assert end.grip == 0.0
    np.testing.assert_allclose(end.active_force, [0, 0, -2])
    np.testing.assert_allclose(end.position, HOME + [0.0, -0.01, 0.03])  # carried over


@settings(max_examples=30, deadline=None)
@given(st.floats(0.001, 2.999))
def test_motion_is_continuous_and_velocity_is_derivative(t):
    m = _script()
    h = 1e-6
    a, b, c = m.intended_state(t - h), m.intended_state(t), m.intended_state(t + h)
    np.testing.assert_allclose((c.position - a.position) / (2 * h), b.velocity, atol=1e-6)
    # Angular velocity: (R(t+h) R(t-h)^T) ~ Exp(2 h w).
    D = c.R @ a.R.T
    w = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / (4 * h)
    np.testing.assert_allclose(w, b.angular_velocity, atol=1e-5)
    np.testing.assert_allclose(b.R @ b.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.norm(c.position - a.position) < 1e-6


@pytest.mark.parametrize('script,match', [
    ({'waypoints': [{'position': [0, 0, 0]}]}, 'time'),
    ({'waypoints': [{'time': 2.0}, {'time': 1.0}]}, 'waypoint 1'),
    ({'waypoints': [{'time': 1.0, 'grip': 1.5}]}, 'grip'),
    ({'waypoints': [{'time': 1.0, 'position': [0, 0]}]}, 'position'),
    ({'waypoints': [{'time': 1.0, 'rpy': [0, 0, 0], 'orientation': [0, 0, 0]}]}, 'rpy'),
    ({'waypoints': [{'time': 1.0, 'speed': 2}]}, 'speed'),
    ({'waypoints': [{'time': 'soon'}]}, 'time'),
    ({'reference': 'world', 'waypoints': []}, 'reference'),
    ({'waypoints': [{'time': 1.0, 'orientation': [4.0, 0, 0]}]}, 'orientation'),
])
def test_script_validation(script, match):
    with pytest.raises(MotionScriptError, match=match):
        IntendedMotion.from_dict(script, HOME)


def test_script_file_errors(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('intended_motion: [1, 2\n')
    with pytest.raises(MotionScriptError, match='bad.yaml'):
        IntendedMotion.from_yaml(bad, HOME)
    with pytest.raises(UserModelError, match='missing.yaml'):
        IntendedMotion.from_yaml(tmp_path / 'missing.yaml', HOME)


def test_base_reference_is_absolute():
    m = IntendedMotion.from_dict({'reference': 'base', 'waypoints': [
        {'time': 0.0, 'position': [0.0, 0.0, 0.2]}]}, HOME)
    np.testing.assert_allclose(m.intended_state(1.0).position, [0, 0, 0.2])
