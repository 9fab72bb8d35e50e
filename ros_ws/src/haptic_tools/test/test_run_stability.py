"""The stability verdict on synthetic ground truth with known answers."""

import math

import numpy as np
import pytest

from haptic_tools import run_stability

RATE = 1000.0


def run(duration, felt_fn, pos_fn=None):
    t = np.arange(1, int(duration * RATE) + 1) / RATE
    felt = np.zeros((len(t), 6))
    felt[:, 2] = felt_fn(t)
    pos = np.zeros((len(t), 3)) if pos_fn is None else pos_fn(t)
    pos[:, 2] += 0.2
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    return t, felt, pos, quat


def test_a_ring_down_is_stable_a_ring_up_is_not():
    def ring(t, rate):
        return 5.0 + 4.0 * np.exp(rate * (t - 1.0)) * np.sin(2 * math.pi * 30 * t) * (t > 1.0)

    stable = run_stability.assess(*run(3.0, lambda t: ring(t, -8.0)))
    assert stable['stable'] and not stable['growing_oscillation']
    assert stable['at_rest'] is None  # the hand never lets go
    growing = run_stability.assess(*run(3.0, lambda t: ring(t, 1.5)))
    assert growing['growing_oscillation'] and not growing['stable']
    assert growing['bounded']  # 4 N * e^3 = 80 N stays below the bound


def test_fast_moves_after_slow_ones_are_not_an_oscillation():
    """Felt force of 0.2 s moves (content up to ~10 Hz, 1.2 N above it) following a slow
    move: the excitation grows, the loop does not."""
    def felt(t):
        fast = (t > 2.0) * 6.0 * np.sin(2 * math.pi * 5 * t) ** 3
        return 0.5 * np.sin(2 * math.pi * 0.5 * t) + fast
    verdict = run_stability.assess(*run(4.0, felt))
    assert 0.5 < verdict['max_oscillation'] < run_stability.StabilityParams().oscillation_floor
    assert verdict['stable']


def test_unbounded_and_non_finite():
    big = run_stability.assess(*run(1.0, lambda t: 150.0 * (t > 0.5)))
    assert not big['bounded'] and not big['stable']
    far = run_stability.assess(*run(1.0, lambda t: 1.0 + 0 * t,
                                lambda t: np.column_stack([0.1 * t, 0 * t, 0 * t])))
    assert far['max_excursion'] == pytest.approx(0.1, abs=1e-3) and not far['stable']
    t, felt, pos, quat = run(1.0, lambda t: 1.0 + 0 * t)
    felt[100, 0] = np.nan
    bad = run_stability.assess(t, felt, pos, quat)
    assert not bad['stable'] and 'non-finite' in bad['reason']


def test_the_released_device_must_come_to_rest():
    held = lambda t: np.where(t < 1.0, 2.0, 0.0)  # noqa: E731 - released at 1 s
    resting = run_stability.assess(*run(2.0, held))
    assert resting['at_rest'] is True and resting['stable']
    drifting = run_stability.assess(*run(2.0, held, lambda t: np.column_stack(
        [0.02 * np.clip(t - 1.0, 0, None), 0 * t, 0 * t])))
    assert drifting['at_rest'] is False and not drifting['stable']
    assert drifting['rest_speed_rms'] == pytest.approx(0.02, rel=0.01)
