"""Bounded-memory timing statistics: a log-spaced histogram (median, p99, max over a whole run
in constant memory) plus a short window of recent samples for live status."""

from __future__ import annotations

import math
from collections import deque

import numpy as np


class DurationStats:
    """Durations in seconds. Percentiles from 200 bins per decade between 1e-7 s and 1e3 s
    (1.2 % relative resolution); exact max; the last ``window`` samples kept for live p99."""

    LO, DECADES, PER_DECADE = 1e-7, 10, 200

    def __init__(self, window: int = 1000):
        self.counts = np.zeros(self.DECADES * self.PER_DECADE + 2, dtype=np.int64)
        self.n = 0
        self.max = 0.0
        self.recent: deque = deque(maxlen=window)

    def add(self, seconds: float) -> None:
        self.n += 1
        if seconds > self.max:
            self.max = seconds
        self.recent.append(seconds)
        if seconds <= self.LO:
            idx = 0
        else:
            idx = 1 + int(math.log10(seconds / self.LO) * self.PER_DECADE)
            if idx >= self.counts.size:
                idx = self.counts.size - 1
        self.counts[idx] += 1

    def percentile(self, q: float) -> float | None:
        if self.n == 0:
            return None
        target = q / 100.0 * self.n
        idx = int(np.searchsorted(np.cumsum(self.counts), target, side="left"))
        if idx == 0:
            return self.LO
        # the bin's geometric centre
        return min(self.max, self.LO * 10 ** ((idx - 0.5) / self.PER_DECADE))

    def recent_percentile(self, q: float) -> float | None:
        return float(np.percentile(np.fromiter(self.recent, float), q)) if self.recent else None

    def summary_ms(self) -> dict | None:
        if self.n == 0:
            return None
        return {"median_ms": 1e3 * self.percentile(50), "p99_ms": 1e3 * self.percentile(99), "max_ms": 1e3 * self.max,
                "n": self.n}
