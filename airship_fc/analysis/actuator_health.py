"""What a flight does to its actuators and its power budget (docs/metrics.md, "Actuator health").

An airship team reads a flight's wear and energy before its tracking: fins driven from stop to
stop at their rate limit for hours, swivels sweeping ±90° over and over, or propellers at full
power fighting each other wear the drives out and empty the batteries, whatever the tracking.
From the recorded true positions (what the actuators did) and commands (what the allocation
asked), one row per control period:

- fin deflection rate RMS (rad/s): of the true positions, all fins together; and of the
  commands (the allocation's chatter, which the fins' rate limit hides in their motion);
- tilt travel per hour (rad/h): Σ|Δλ| of each swivelling propeller's true tilt over the flight,
  per hour of flight;
- the share of periods each command's true position is at a limit (within 1 % of its range);
- mean and peak electric power of the propulsion (W).
"""

from __future__ import annotations

import numpy as np

#: a position within this fraction of its command's range from a limit is "at the limit"
AT_LIMIT_FRACTION = 0.01


def _rate_rms(a: np.ndarray, dt: float) -> float | None:
    if a.shape[1] == 0 or a.shape[0] < 2:
        return None
    d = np.diff(a, axis=0) / dt
    return float(np.sqrt(np.mean(d * d)))


def actuator_health(t: np.ndarray, commands: np.ndarray, positions: np.ndarray, power_w: np.ndarray,
                    names: list[str], limits: tuple[list, list] | None) -> dict:
    """The health metrics of one flight (module docstring). ``commands``, ``positions`` (n, n_c)
    named by ``names`` (``port.tilt_rad``, ``upper.deflection_rad``, ...), ``power_w`` (n,),
    ``limits`` the commands' (lower, upper) or None (then no at-limit shares)."""
    n = t.shape[0]
    dt = float(t[1] - t[0]) if n > 1 else 0.0
    hours = n * dt / 3600.0
    fins = [i for i, s in enumerate(names) if s.endswith(".deflection_rad")]
    tilts = [i for i, s in enumerate(names) if s.endswith(".tilt_rad")]
    out = {
        "fin_rate_rms_rad_s": _rate_rms(positions[:, fins], dt) if dt > 0 else None,
        "fin_command_rate_rms_rad_s": _rate_rms(commands[:, fins], dt) if dt > 0 else None,
        "tilt_travel_rad_per_h": {names[i].split(".")[0]: (float(np.abs(np.diff(positions[:, i])).sum() / hours)
                                                           if hours > 0 else None) for i in tilts},
        "power_mean_w": float(np.mean(power_w)) if n else None,
        "power_peak_w": float(np.max(power_w)) if n else None,
    }
    travel = [v for v in out["tilt_travel_rad_per_h"].values() if v is not None]
    out["tilt_travel_mean_rad_per_h"] = float(np.mean(travel)) if travel else None
    if limits is not None and n:
        lo, hi = np.asarray(limits[0], float), np.asarray(limits[1], float)
        margin = AT_LIMIT_FRACTION * (hi - lo)
        at = (positions <= lo + margin) | (positions >= hi - margin)
        out["at_limit_fraction"] = {s: float(np.mean(at[:, i])) for i, s in enumerate(names)}
        out["fins_at_limit_fraction"] = float(np.mean(at[:, fins])) if fins else None
    return out
