"""Weathervaning: the heading reference turned into the *estimated* relative wind.

An airship holding a point or flying slowly is driven by the air it sits in: with the nose
off the relative wind by β, the hull's Munk moment ((m₂₂ − m₁₁) u v, docs/model.md) and its
side force grow with β, and at 8 m/s a 10° error is a yaw moment of the order of the fins'
and thrusters' whole authority. A fixed heading from a forecast (``heading_into_wind_ned_m_s``
of a spline) is therefore right only as long as the forecast is: a draw of the campaign whose
mean wind is 14° off the forecast is flown broadside at a tenth of its authority left.

The reference's heading is replaced by the heading of the air-relative velocity the path
asks for, ``h = ẏ_c,NE − Ŵ_NE`` (the reference's ground velocity less the wind estimate),
``ψ_t = atan2(h_E, h_N)``, smoothed by a critically damped second-order command filter

    ψ̈ = ω² wrap(ψ_t − ψ) − 2 ζ ω ψ̇

whose outputs (ψ, ψ̇, ψ̈) are the heading row of the reference (y_c, ẏ_c, ÿ_c): consistent
derivatives, as command-filtered backstepping needs them (Farrell, Polycarpou, Sharma, Dong,
"Command filtered backstepping", IEEE TAC 54(6), 2009), and no derivative of the noisy wind
estimate. Below ``min_airspeed_m_s`` of ‖h‖ the heading is undefined and the filter holds
its target. The wind estimate is what the control step is given: ``Ŵ = R_ζ (v − v_r)`` from
its state and air-relative velocity (the estimator's, or the truth's in an exact-state flight).

Off (``on`` False, every scenario without ``[controller.weathervane]``): the reference as it
is — the paper's reproduction is untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from airship_fc.core.kinematics import wrap_angle
from airship_fc.validate import Number, check, check_fields


class VaneRecord(NamedTuple):
    """The weathervane as the control step takes it: ``on``; the filter's bandwidth ω
    (rad/s), damping ζ, the airspeed below which the target is held (m/s); its state: the
    heading ψ and rate ψ̇ (rad, rad/s), the target ψ_t, ``has`` (started)."""

    on: bool
    bandwidth_rad_s: float
    damping: float
    min_airspeed_m_s: float
    psi: np.ndarray  # (1,)
    rate: np.ndarray  # (1,)
    target: np.ndarray  # (1,)
    has: np.ndarray  # (1,) bool


def vane_record(on: bool = False, bandwidth_rad_s: float = 0.05, damping: float = 1.0,
                min_airspeed_m_s: float = 1.0) -> VaneRecord:
    return VaneRecord(bool(on), float(bandwidth_rad_s), float(damping), float(min_airspeed_m_s), np.zeros(1),
                      np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.bool_))


def vane_reset(v: VaneRecord) -> None:
    """Start again from the reference's heading at the next step (a (re)started tracking)."""
    v.has[0] = False


def command_filter(value: float, rate: float, error: float, w: float, z: float, dt: float):
    """One period of the critically damped second-order command filter ``ẍ = ω² e − 2 ζ ω ẋ``
    (``error`` e = target − value): returns (x, ẋ, ẍ). Semi-implicit Euler: stable for ω dt < 2
    (ω ≤ 1 rad/s at 100 Hz: ω dt ≤ 0.01). The weathervane's and the roll trim's (core/trim.py)."""
    acc = w * w * error - 2.0 * z * w * rate
    rate = rate + dt * acc
    return value + dt * rate, rate, acc


def weathervane(v: VaneRecord, ref, R, x, ur: float, vr: float, wr: float, dt: float) -> None:
    """One period: the heading row of ``ref`` (3, 6: y_c, ẏ_c, ÿ_c) replaced by the filter's
    (ψ, ψ̇, ψ̈) (module docstring). ``R`` the step's R (its top-left 3×3 is R_ζ, body → NED),
    ``x`` the body velocity, (ur, vr, wr) the air-relative velocity (body FRD m/s)."""
    du, dv, dw = x[0] - ur, x[1] - vr, x[2] - wr  # the air mass's velocity in body axes
    wn = R[0, 0] * du + R[0, 1] * dv + R[0, 2] * dw
    we = R[1, 0] * du + R[1, 1] * dv + R[1, 2] * dw
    hn, he = ref[1, 0] - wn, ref[1, 1] - we
    if not v.has[0]:  # from the reference's own heading, at rest: nothing jumps
        v.psi[0], v.rate[0], v.target[0] = ref[0, 5], 0.0, ref[0, 5]
        v.has[0] = True
    if hn * hn + he * he >= v.min_airspeed_m_s * v.min_airspeed_m_s:
        v.target[0] = math.atan2(he, hn)
    psi, rate, acc = command_filter(v.psi[0], v.rate[0], wrap_angle(v.target[0] - v.psi[0]), v.bandwidth_rad_s,
                                    v.damping, dt)
    v.psi[0], v.rate[0] = psi, rate
    ref[0, 5], ref[1, 5], ref[2, 5] = psi, rate, acc


@dataclass(frozen=True)
class Weathervane:
    """``[controller.weathervane]`` of a scenario: the heading filter's ``bandwidth_rad_s`` ω,
    ``damping`` ζ and the airspeed ``min_airspeed_m_s`` below which the target is held."""

    bandwidth_rad_s: float = check(0.05, Number(gt=0, le=1.0, why="ω dt ≪ 1 at the control rate; a heading "
                                                                  "follows the wind in tens of seconds"))
    damping: float = check(1.0, Number(gt=0, le=10))
    min_airspeed_m_s: float = check(1.0, Number(gt=0, le=50))

    def __post_init__(self) -> None:
        check_fields(self, "controller.weathervane.")

    def record(self) -> VaneRecord:
        return vane_record(True, self.bandwidth_rad_s, self.damping, self.min_airspeed_m_s)
