"""Tests of haptic_model.user.FollowedTarget: the intended motion that follows a live target."""

import math

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from haptic_model.user import FollowedTarget, HandTargetError, TargetLimits

HOME = np.array([0.0, 0.0, 0.20881468525362276])
DT = 1e-3
LIM = TargetLimits()


def _run(follower, seconds, t0=0.0):
    """States at t0 + DT, t0 + 2 DT, ... (the simulator's calls)."""
    n = round(seconds / DT)
    return [follower.intended_state(t0 + (k + 1) * DT) for k in range(n)]


def _quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return [*(math.sin(angle / 2) * axis), math.cos(angle / 2)]


def _angle(R):
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))


def test_holds_home_with_firm_grip_until_a_target_arrives():
    f = FollowedTarget(HOME)
    states = _run(f, 0.05)
    for s in states:
        assert np.array_equal(s.position, HOME)
        assert np.array_equal(s.velocity, np.zeros(3))
        assert np.array_equal(s.R, np.eye(3))
        assert s.grip == 1.0
        assert np.array_equal(s.active_force, np.zeros(3))
    assert states[-1] is states[-2]  # at rest: the same state, the simulator skips repacking


def test_step_is_followed_within_speed_and_acceleration_limits_without_overshoot():
    f = FollowedTarget(HOME)
    f.intended_state(0.0)
    goal = HOME + [0.010, 0.0, 0.0]
    f.set_target(goal)
    states = _run(f, 0.4)
    x = np.array([s.position[0] for s in states]) - HOME[0]
    v = np.array([s.velocity for s in states])
    speed = np.linalg.norm(v, axis=1)
    assert speed.max() <= LIM.max_speed + 1e-12
    accel = np.linalg.norm(np.diff(np.vstack([np.zeros(3), v]), axis=0), axis=1) / DT
    assert accel.max() <= LIM.max_acceleration * (1 + 1e-9)
    # positions integrate the reported velocity (the hand damper sees a consistent set-point)
    assert np.allclose(np.diff(x), v[1:, 0] * DT, atol=1e-15)
    assert x.max() <= 0.010 + 1e-6  # no overshoot (a few um of discretisation at most)
    # bang-bang time for 10 mm at 2 m/s^2 is 2 sqrt(d / a) = 0.141 s; allow the braking curve
    reached = np.flatnonzero(np.abs(x - 0.010) < 1e-6)
    assert reached.size and (reached[0] + 1) * DT < 0.2
    assert np.array_equal(states[-1].position, goal)
    assert np.array_equal(states[-1].velocity, np.zeros(3))


def test_fast_long_move_cruises_at_max_speed():
    f = FollowedTarget(HOME)
    f.intended_state(0.0)
    f.set_target(HOME + [0.0, 0.0, -0.029])
    speed = [np.linalg.norm(s.velocity) for s in _run(f, 0.5)]
    assert max(speed) == pytest.approx(LIM.max_speed, rel=1e-9)


def test_targets_outside_the_workspace_are_moved_onto_its_boundary_and_counted():
    f = FollowedTarget(HOME)
    update = f.set_target(HOME + [0.1, 0.0, 0.0])
    assert update.position_clamped and not update.orientation_clamped
    assert np.linalg.norm(update.position - HOME) == pytest.approx(LIM.workspace_radius)
    assert f.clamped == 1 and f.accepted == 1
    end = _run(f, 1.0)[-1]
    assert np.linalg.norm(end.position - HOME) == pytest.approx(LIM.workspace_radius)


def test_tilt_beyond_the_limit_is_reduced_to_the_limit_about_the_same_axis():
    f = FollowedTarget(HOME)
    update = f.set_target(HOME, _quat([1, 1, 0], 1.2))
    assert update.orientation_clamped
    assert _angle(update.R) == pytest.approx(LIM.max_tilt)
    end = _run(f, 2.0)[-1]
    assert _angle(end.R) == pytest.approx(LIM.max_tilt, abs=1e-9)
    axis = np.array([end.R[2, 1] - end.R[1, 2], end.R[0, 2] - end.R[2, 0], 0.0])
    assert axis[0] == pytest.approx(axis[1])  # still about (1, 1, 0)
    assert np.allclose(end.R @ end.R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize(('position', 'quat', 'grip', 'what', 'reason'), [
    ([math.nan, 0, 0], None, None, 'position', 'non_finite'),
    ([0, 0], None, None, 'position', 'non_finite'),
    (HOME, [0, 0, 0, 0], None, 'quaternion', 'bad_quaternion'),
    (HOME, [0, 0, math.inf, 1], None, 'quaternion', 'bad_quaternion'),
    (HOME, [1e200, 0, 0, 1], None, 'quaternion', 'bad_quaternion'),  # its norm overflows
    (HOME, None, 1.5, 'grip', 'out_of_range'),
    (HOME, None, -0.1, 'grip', 'out_of_range'),
    (HOME, None, math.nan, 'grip', 'non_finite'),
    (['a', 0, 0], None, None, 'numbers', 'not_numbers'),
])
def test_bad_targets_are_refused_and_change_nothing(position, quat, grip, what, reason):
    f = FollowedTarget(HOME)
    f.set_target(HOME + [0.005, 0, 0])
    with pytest.raises(HandTargetError, match=what) as raised:
        f.set_target(position, quat, grip)
    assert raised.value.reason == reason
    assert f.rejected == 1 and f.accepted == 1
    p, _, g = f.target
    assert np.allclose(p, HOME + [0.005, 0, 0]) and g == 1.0


def test_grip_changes_at_the_grip_rate():
    f = FollowedTarget(HOME)
    f.intended_state(0.0)
    f.set_grip(0.0)
    grips = [s.grip for s in _run(f, 0.6)]
    assert grips[99] == pytest.approx(1.0 - 0.1 * LIM.grip_rate)
    assert grips[-1] == 0.0
    assert np.all(np.diff(grips) >= -LIM.grip_rate * DT - 1e-12)


def test_home_returns_to_home_and_repeated_times_do_not_advance():
    f = FollowedTarget(HOME)
    f.intended_state(0.0)
    f.set_target(HOME + [0, 0.01, 0], _quat([0, 0, 1], 0.3), 0.5)
    _run(f, 1.0)
    f.home()
    states = _run(f, 1.5, t0=1.0)
    assert np.allclose(states[-1].position, HOME) and states[-1].grip == 1.0
    assert np.allclose(states[-1].R, np.eye(3), atol=1e-12)
    again = f.intended_state(2.5)
    assert np.array_equal(again.position, states[-1].position)


def test_limits_are_validated():
    with pytest.raises(HandTargetError, match='max_speed'):
        TargetLimits(max_speed=0.0)
    with pytest.raises(HandTargetError, match='workspace_radius'):
        TargetLimits(workspace_radius=math.nan)


@settings(max_examples=40, deadline=None)
@example([(0.0, 0.0, 0.0, 0.0, 1), (0.0, 0.0, 0.0, 1.0, 116), (0.0, 0.0, 0.0, 1.0, 116),
          (0.0, 0.05859375, 0.0, 1.0, 102)])  # turning towards a new target: tilt past the cone
@given(st.lists(st.tuples(st.floats(-0.06, 0.06), st.floats(-0.06, 0.06),
                          st.floats(-0.06, 0.06), st.floats(-1.5, 1.5),
                          st.integers(1, 120)), min_size=1, max_size=6))
def test_any_target_sequence_stays_within_the_limits(targets):
    f = FollowedTarget(HOME)
    f.intended_state(0.0)
    t = 0.0
    v_last = np.zeros(3)
    w_last = np.zeros(3)
    for x, y, z, angle, steps in targets:
        f.set_target(HOME + [x, y, z], _quat([x + 1e-3, y, 1.0], angle))
        for _ in range(steps):
            t += DT
            s = f.intended_state(t)
            r = np.linalg.norm(s.position - HOME)
            assert r <= LIM.workspace_radius + 1e-12
            assert _angle(s.R) <= LIM.max_tilt + 1e-3
            assert np.linalg.norm(s.velocity) <= LIM.max_speed + 1e-12
            if r < LIM.workspace_radius - 1e-12:  # on the boundary the outward part stops
                assert np.linalg.norm(s.velocity - v_last) \
                    <= LIM.max_acceleration * DT * (1 + 1e-9)
            assert np.linalg.norm(s.angular_velocity - w_last) \
                <= LIM.max_angular_acceleration * DT * (1 + 1e-9)
            v_last, w_last = s.velocity, s.angular_velocity
