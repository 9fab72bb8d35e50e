"""Fixed-size sample windows for the nodes' diagnostics (ROS-free, no allocation per sample)."""

from __future__ import annotations

import numpy as np


class SampleWindow:
    """The last ``size`` float samples since :meth:`clear`; ``count`` counts all of them."""

    def __init__(self, size: int = 4096) -> None:
        if size < 1:
            raise ValueError('size must be >= 1')
        self.data = np.zeros(size)
        self.count = 0

    def add(self, value: float) -> None:
        self.data[self.count % self.data.shape[0]] = value
        self.count += 1

    def values(self) -> np.ndarray:
        """The samples kept (a view; oldest overwritten first once full, order not kept)."""
        return self.data[: min(self.count, self.data.shape[0])]

    def percentile(self, q: float) -> float:
        """``q``-th percentile of the samples kept, 0.0 without any."""
        v = self.values()
        return float(np.percentile(v, q)) if v.size else 0.0

    def clear(self) -> None:
        self.count = 0
