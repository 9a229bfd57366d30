"""Roll trim: the roll reference lets the hull hang where its weight holds it.

A buoyant hull whose centre of gravity hangs ``z_G`` below its centre of volume is a pendulum in
roll: rolled by φ it feels ``−W z_G sin φ`` (eq. 14; W its weight). A steady roll moment that the
nominal model does not know is held by that pendulum at ``φ_eq = D / (W z_G)``. The moment may be
a CG off the centre line, a fin's or a gondola's lift, or the attitude sensor's bias, which looks
like a moment from the controller's side. A law that holds roll at the trajectory's zero spends
fins and propellers on D for the whole flight. On stratosphere_wind.toml that was 18 kN·m of
roll in one flight, from the AHRS's attitude error (a Gauss–Markov bias of 0.3° σ and 100 s,
docs/model.md "Sensors", at 0.75° then): 40 % of the fins' roll authority at 8 m/s. Airship
autopilots leave roll to the pendulum altogether (ArduPilot's Blimp flies x, y, z and yaw only).
This keeps the six-axis law and its bounds and moves the roll reference to the pendulum's
equilibrium:

    ṁ = ω (δ̂_roll − m)                    (δ̂ the observer's moment, of the previous period)
    φ_t = clamp(m / (W z_G), ±max_rad)
    φ̈ = ω² (φ_t − φ) − 2 ζ ω φ̇            (a critically damped command filter)

and the reference's roll row becomes the trajectory's plus (φ, φ̇, φ̈). The derivatives are
consistent ones, as in command-filtered backstepping (Farrell et al., IEEE TAC 2009), and no
derivative of the noisy δ̂ is taken. The first-order filter m is needed. φ̈ enters the law's
model term F (eq. 24), and so δ̂, within the period. Driven by δ̂ directly, the trim chattered at
half the control rate with the paper's gains (measured, ±0.4 MN·m), and m makes that loop ω·dt
times weaker. At the equilibrium the law's moment and δ̂ cancel, so the actuators hold nothing.
With a sensor bias b the truth hangs level and the estimate at b. The truth's error against the
reference is then b, as it was before.

Roll only. In pitch the hull's Munk moment, (m₃₃ − m₁₁) u² per radian at airspeed u, opposes the
pendulum. At 8 m/s that is 1.36 MN·m/rad against W z_G = 1.33 MN·m/rad on the 19 km airship:
neutral. The pendulum alone does not hold a pitch moment in flight, and the paper's flight with a
pitch trim was measured still to hold 86 % of the moment by the law.

Off (``on`` False, every scenario without ``[controller.trim]``): the reference as it is. The
paper's reproduction is untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from airship_fc.core.weathervane import command_filter
from airship_fc.errors import ScenarioError
from airship_fc.validate import Number, check, check_fields


class TrimRecord(NamedTuple):
    """The trim as the control step takes it: ``on``, the filter's ω (rad/s) and ζ, the largest
    trim ``max_rad``, the pendulum's stiffness ``W z_G`` (N·m/rad; from the nominal model);
    its state: the filtered moment m, the trim angle and rate, ``has`` (started)."""

    on: bool
    bandwidth_rad_s: float
    damping: float
    max_rad: float
    stiffness: float
    moment: np.ndarray  # (1,) N·m
    angle: np.ndarray  # (1,) rad
    rate: np.ndarray  # (1,) rad/s
    has: np.ndarray  # (1,) bool


def trim_record(on: bool = False, bandwidth_rad_s: float = 0.05, damping: float = 1.0, max_rad: float = 0.035,
                stiffness: float = 0.0) -> TrimRecord:
    return TrimRecord(bool(on), float(bandwidth_rad_s), float(damping), float(max_rad), float(stiffness), np.zeros(1),
                      np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.bool_))


def trim_reset(t: TrimRecord) -> None:
    """Start again from no trim at the next step (a (re)started tracking)."""
    t.has[0] = False


def pendulum_trim(t: TrimRecord, ref, delta_hat, dt: float) -> None:
    """One period: the roll row of ``ref`` (3, 6: y_c, ẏ_c, ÿ_c) plus the filter's (φ, φ̇, φ̈)
    toward ``delta_hat``'s roll moment over the stiffness (module docstring)."""
    if not t.has[0]:
        t.moment[0], t.angle[0], t.rate[0] = 0.0, 0.0, 0.0
        t.has[0] = True
    w, top = t.bandwidth_rad_s, t.max_rad
    m = t.moment[0] + dt * w * (delta_hat[3] - t.moment[0])
    target = min(max(m / t.stiffness, -top), top)
    a, r, acc = command_filter(t.angle[0], t.rate[0], target - t.angle[0], w, t.damping, dt)
    t.moment[0], t.angle[0], t.rate[0] = m, a, r
    ref[0, 3] += a
    ref[1, 3] += r
    ref[2, 3] += acc


def pendulum_stiffness(weight_n: float, cg_below_cv_m: float) -> float:
    """``W z_G`` (N·m/rad), the pendulum's roll stiffness; a CG not below the CV has none."""
    if cg_below_cv_m <= 0.0:
        raise ScenarioError(f"a trim needs the centre of gravity below the centre of volume (a pendulum); the "
                            f"model's is {cg_below_cv_m:g} m below it", key="controller.trim")
    return weight_n * cg_below_cv_m


@dataclass(frozen=True)
class Trim:
    """``[controller.trim]`` of a scenario: the filter's ``bandwidth_rad_s`` ω and ``damping`` ζ,
    the largest trim ``max_rad``."""

    bandwidth_rad_s: float = check(0.05, Number(gt=0, le=0.5, why="well below the observer's bandwidth: the "
                                                                  "trim must not chase what the law corrects"))
    damping: float = check(1.0, Number(gt=0, le=10))
    max_rad: float = check(0.035, Number(gt=0, le=0.3, why="a pendulum's small-angle range"))

    def __post_init__(self) -> None:
        check_fields(self, "controller.trim.")

    def record(self, weight_n: float, cg_below_cv_m: float) -> TrimRecord:
        return trim_record(True, self.bandwidth_rad_s, self.damping, self.max_rad,
                           pendulum_stiffness(weight_n, cg_below_cv_m))
