"""The statistics a campaign's numbers are reported with."""

from __future__ import annotations

import math

Z95 = 1.959963984540054  #: the normal quantile of a two-sided 95 % interval


def wilson_interval(held: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``held / n`` (Wilson 1927; Brown, Cai &
    DasGupta 2001 recommend it over the normal one, which collapses at 0 and n); (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    p = held / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)
