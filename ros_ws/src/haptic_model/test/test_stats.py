"""SampleWindow: keeps the newest samples, counts all, percentiles of what it keeps."""

import numpy as np
import pytest

from haptic_model.stats import SampleWindow


def test_window_keeps_the_last_samples_and_counts_all():
    w = SampleWindow(4)
    assert w.values().size == 0 and w.percentile(50) == 0.0
    for v in range(10):
        w.add(float(v))
    assert w.count == 10
    assert sorted(w.values().tolist()) == [6.0, 7.0, 8.0, 9.0]
    assert w.percentile(50) == pytest.approx(7.5)
    w.clear()
    assert w.count == 0 and w.values().size == 0


def test_window_percentile_matches_numpy():
    rng = np.random.default_rng(0)
    x = rng.exponential(size=1000)
    w = SampleWindow(2000)
    for v in x:
        w.add(v)
    assert w.percentile(99) == pytest.approx(np.percentile(x, 99))


def test_window_size_must_be_positive():
    with pytest.raises(ValueError, match='size'):
        SampleWindow(0)
