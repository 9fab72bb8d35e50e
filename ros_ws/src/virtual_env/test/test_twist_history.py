"""ROS-free: the twists kept by stamp (virtual_env.twist_history)."""

import math

import numpy as np

from virtual_env.twist_history import HISTORY, TwistHistory


def test_a_twist_is_found_by_its_exact_stamp_until_it_is_overwritten():
    h = TwistHistory()
    assert h.at(1.0) is None
    for k in range(HISTORY):
        h.add(1.0 + 1e-3 * k, k, -k, 2.0 * k)
    assert np.array_equal(h.at(1.0 + 1e-3 * 2), [2.0, -2.0, 4.0])
    assert h.at(1.0005) is None  # no nearest match: the exact sample or nothing
    h.add(2.0, 9.0, 9.0, 9.0)  # the oldest goes
    assert h.at(1.0) is None
    assert np.array_equal(h.at(2.0), [9.0, 9.0, 9.0])


def test_nan_is_never_a_stamp():
    h = TwistHistory()
    assert h.at(math.nan) is None
