"""Actuator limits: what the airship's propulsion can deliver, applied to every command before
it leaves the controller.

Per body axis (FRD): a magnitude limit (N on force axes, N·m on torque axes) and a rate limit
(N/s, N·m/s) on the change from the previous *applied* wrench. The rate limit is applied first
and the magnitude limit last, so the applied wrench is always inside the magnitude limits.
The controller hands the applied (limited) wrench to the observer: the disturbance estimate
then sees what really acted on the vehicle, and saturation does not corrupt it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airship_fc.errors import ParameterError
from airship_fc.validate import known_keys, numbers

INF = math.inf
AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def _axes(value, key: str) -> tuple[float, ...]:
    """Three positive numbers (or ``inf``) for a force or torque triple (body x, y, z)."""
    if value is None:
        return (INF, INF, INF)
    return numbers(value, key, 3, gt=0, finite=False, expected="a list of 3 numbers > 0 (body x, y, z)")


@dataclass(frozen=True)
class WrenchLimits:
    """``[limits]`` of a scenario: ``force_n``, ``torque_n_m``, ``force_rate_n_s``,
    ``torque_rate_n_m_s``, each three per-axis values in body FRD; a missing one is unlimited."""

    magnitude: tuple[float, ...] = (INF,) * 6
    rate_per_s: tuple[float, ...] = (INF,) * 6

    @classmethod
    def from_table(cls, table: dict | None, section: str = "limits") -> "WrenchLimits":
        table = dict(table or {})
        known = ("force_n", "torque_n_m", "force_rate_n_s", "torque_rate_n_m_s")
        known_keys(table, known, section)
        get = {k: _axes(table.get(k), f"{section}.{k}") for k in known}
        return cls(get["force_n"] + get["torque_n_m"], get["force_rate_n_s"] + get["torque_rate_n_m_s"])

    def __post_init__(self):
        for name, values in (("magnitude", self.magnitude), ("rate_per_s", self.rate_per_s)):
            if len(values) != 6 or not all(isinstance(v, (int, float)) and v > 0 for v in values):
                raise ParameterError(f"expected 6 numbers > 0 (or inf), got {values!r}", key=f"limits.{name}")

    @property
    def unlimited(self) -> bool:
        return all(math.isinf(v) for v in self.magnitude + self.rate_per_s)


class WrenchLimiter:
    """Applies :class:`WrenchLimits` at a fixed period ``dt``. ``apply(tau)`` returns the
    applied wrench (a new list) and sets ``saturated`` (a tuple of axis names that were cut)."""

    def __init__(self, limits: WrenchLimits, dt: float):
        self.limits = limits
        self._mag = limits.magnitude
        self._step = tuple(r * dt for r in limits.rate_per_s)
        self._rate_limited = not all(math.isinf(r) for r in limits.rate_per_s)
        self.previous: list[float] = [0.0] * 6
        self.saturated: tuple[str, ...] = ()
        self.saturated_periods = 0

    def reset(self, previous=None) -> None:
        """Start the rate limit from ``previous`` (6 floats: the wrench the vehicle holds now;
        default zero, which a vehicle holds before its first setpoint and after its setpoint
        timeout)."""
        self.previous = [0.0] * 6 if previous is None else [float(v) for v in previous]
        self.saturated = ()

    def apply(self, tau) -> list[float]:
        out = [float(v) for v in tau]
        cut = []
        prev = self.previous
        if self._rate_limited:
            for i in range(6):
                lo, hi = prev[i] - self._step[i], prev[i] + self._step[i]
                if out[i] < lo:
                    out[i] = lo
                    cut.append(AXES[i])
                elif out[i] > hi:
                    out[i] = hi
                    cut.append(AXES[i])
        for i in range(6):
            m = self._mag[i]
            if out[i] > m:
                out[i] = m
                cut.append(AXES[i])
            elif out[i] < -m:
                out[i] = -m
                cut.append(AXES[i])
        self.previous = out
        self.saturated = tuple(dict.fromkeys(cut))
        if cut:
            self.saturated_periods += 1
        return out
