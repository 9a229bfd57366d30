"""Gains from the airship, not from the paper: the rule that gives a scenario with actuators the
rates its authority, mass and inertia allow (issue 28 item 4; docs/decisions.md §28).

Per axis i of the law's coordinates [north, east, down, roll, pitch, yaw]:

1. **The acceleration budget** ``a_i = (A_i − h_i) / M_ii``: what the actuators can add on that
   axis (``A`` the allocation's authority per body axis at the reference's slowest airspeed —
   the fins' authority grows with it — ``h`` the largest wrench holding the reference takes in
   the expected air, ``M`` the nominal mass matrix with its added mass). North and east are
   flown at every heading, so each takes the weaker of surge and sway; down takes heave; roll,
   pitch and yaw their own torques.
2. **The rate from the budget.** A static error of half the final bound (|e| = ϖ/2: the ETF's
   ξ = 1) must ask at most a share ``η`` of that budget. Linearised about a static error
   (step 1's rate λ1, step 2's λ2 = 2 λ1, Table 1's ratio α2/α1), the FTSS asks
   ``λ1 λ2 ϖ sin(π r)/π`` at r = |e|/ϖ — so at r = ½, ``2 λ1² ϖ / π = η a`` and
   ``λ1 = √(π η a / (2 ϖ_final))``. The cascaded PID asks ``ω² e``, so ``ω = √(2 η a / ϖ_final)``.
   ``η`` = :data:`SHARE` = ½: the other half is left for the turbulence the observer has not
   yet seen and the law's own transients.
3. **The gains.** FTSS: α1 = β1 = λ_max / 2 and α2 = β2 = λ_max (at ‖ξ‖ = 1 the step gains are
   λ_max and 2 λ_max), ``axis_rate_i = λ1_i / λ_max`` (so axis i runs at λ1_i), the exponents of
   Table 1, NNS ε = 0.05 (§18: the noisy estimate), step 2's norm weighed per axis by the
   design point's ξ2 = λ1_i ϖ_i / π (``velocity_scale``: at the design point ‖z‖ = 1, where the
   gain functions are exactly α + β, whatever the axis's units). λ_max is capped at Table 1's step-1 gain
   (α1 + β1 = 0.6 /s): the rule never asks more than the paper. PID: §18's damped loop
   (ζ = 0.9, ``vel_p = 2ζω``, ``pos_p = ω/(2ζ)``, ``vel_i = vel_p ω/8``) at each axis's ω, at
   most §18's tuned 0.7 rad/s.

An axis whose reference takes more than 90 % of its authority is ruled on a tenth of it and
named (``GainRule.starved``): the scenario still loads, so that ``check-bounds`` can say the
reference itself does not fit. An axis with no authority at all raises, naming it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.core.feasibility import reference_wrenches
from airship_fc.core.kinematics import FrameTerms
from airship_fc.core.model import AirshipModel
from airship_fc.core.reference import into_wind_heading

#: η: the share of an axis's acceleration budget a static error of half the final bound may ask
SHARE = 0.5
#: Table 1's step-1 gain at ‖ξ‖ = 1 (α1 + β1): the fastest rate the rule gives
PAPER_STEP1_RATE = 0.6
#: §18's damping of the PID loop and its integral's share (vel_i = vel_p ω / 8)
PID_ZETA = 0.9
PID_INTEGRAL_SHARE = 1.0 / 8.0
#: §18's tuned attitude bandwidth (rad/s), the fastest the rule gives a PID axis
PID_MAX_BANDWIDTH = 0.7
#: the NNS regularisation the rule's FTSS gains carry (docs/decisions.md §18)
RULE_NNS_EPSILON = 0.05
#: the least share of an axis's authority the rule counts as left over holding the reference
MIN_LEFT = 0.1
#: how many times faster than the hull diverges from its heading (or attitude) an axis is held
OUTRUN = 2.0
#: the laws the rule derives gains for (the others keep their own defaults: FT and SM are the
#: paper's baselines, the MPC takes the authority as its constraints)
RULED_LAWS = ("ftss", "pid")
LAW_AXES = ("north", "east", "down", "roll", "pitch", "yaw")
#: the body axis (or the two) each law axis's budget is taken from
_BODY = ((0, 1), (0, 1), (2,), (3,), (4,), (5,))


@dataclass(frozen=True)
class GainRule:
    """What the rule derived: per axis the budget ``accel`` (m/s², rad/s²), the body axis it came
    from (``limited_by``), FTSS's ``ftss_rate`` λ1 and PID's ``pid_bandwidth`` ω (1/s), the
    hull's divergence rate ``diverging`` σ (1/s) they outrun, the design airspeed (m/s), the gains
    tables (``gains[law]``, as a scenario's ``[gains.law]``) and the axes whose reference takes
    (nearly) all their authority (``starved``)."""

    accel: tuple
    limited_by: tuple
    ftss_rate: tuple
    pid_bandwidth: tuple
    diverging: tuple
    airspeed_m_s: float
    gains: dict
    starved: tuple = ()

    def describe(self) -> str:
        rows = [f"  {a:5s} budget {x:.4g} ({b}), diverging {d:.3g} /s: FTSS rate {r:.3g} /s, PID bandwidth "
                f"{w:.3g} rad/s" for a, x, b, d, r, w in zip(LAW_AXES, self.accel, self.limited_by, self.diverging,
                                                            self.ftss_rate, self.pid_bandwidth)]
        if self.starved:
            rows.append(f"  the reference takes more than {1 - MIN_LEFT:.0%} of the authority on {', '.join(self.starved)}:"
                        f" its budget counted as {MIN_LEFT:.0%} of the authority")
        return (f"gain rule (docs/decisions.md §28; authority at {self.airspeed_m_s:.1f} m/s airspeed, "
                f"share {SHARE:g} at half the final bound):\n" + "\n".join(rows))


class IntoWind:
    """``trajectory`` with its heading row turned into the expected relative wind ``air_at(t,
    altitude_m)`` gives (what a weathervaning controller flies, core/weathervane.py, once its
    filter has settled; the jerk taken as zero). A scenario with ``[controller.weathervane]`` is
    ruled on it: holding the forecast's heading in a wind 15° off it takes the Munk moment's
    worth of yaw authority, which the weathervane does not spend."""

    def __init__(self, trajectory, air_at):
        self.trajectory, self.air_at = trajectory, air_at

    def evaluate(self, t: float) -> np.ndarray:
        ref = np.array(self.trajectory.evaluate(t), dtype=float)
        air = self.air_at(t, -ref[0][2])
        if air is not None:
            rel_acc = [ref[2][k] - air[1][k] for k in range(3)]  # the heading follows ẏ_c − W: its rate, ÿ_c − Ẇ
            psi, psi_dot, psi_ddot, hh = into_wind_heading(ref[1], rel_acc, (0.0, 0.0, 0.0), air[0][0], air[0][1])
            if hh >= 0.01:
                ref[0, 5], ref[1, 5], ref[2, 5] = psi, psi_dot, psi_ddot
        return ref


def holding_wrench(model, trajectory, times, air_at) -> tuple[np.ndarray, float, np.ndarray]:
    """Over ``times``, in the air ``air_at(t, altitude_m)`` gives ((velocity, acceleration) NED, or
    None): the largest |τ_i| the reference needs (6,), its slowest airspeed (m/s) and the hull's
    fastest divergence rate per axis (6,; :func:`divergence_rates`)."""
    worst, slowest, diverging = np.zeros(6), math.inf, np.zeros(6)
    for t, tau, airspeed, air in reference_wrenches(model, trajectory, times, air_at):
        worst = np.maximum(worst, np.abs(tau))
        slowest = min(slowest, airspeed)
        diverging = np.maximum(diverging, divergence_rates(model, trajectory, t, tau, air))
    return worst, slowest, diverging


def divergence_rates(model, trajectory, t: float, tau, air, step_rad: float = 1e-3) -> np.ndarray:
    """σ_i (1/s) per axis: how fast the hull, held on the reference at ``t`` by ``tau``, leaves it
    when turned by a small angle about axis i — ``√(∂ẋ_i/∂y_i)`` where that stiffness is
    positive (central differences of the model's own derivative), 0 where it restores (roll and
    pitch: the pendulum) or does not depend on the position (translation). Yaw's is the Munk
    moment's, ``√((m₂₂ − m₁₁) V² / I_zz)`` for the hull's added masses at airspeed V. The hull is
    turned under its motion: its velocity over the ground (NED) stays, so the body velocity is
    the turned frame's (the sideslip is the turn, whether the air moves or the hull does)."""
    ref = trajectory.evaluate(t)
    y = np.asarray(ref[0], float)
    fr = FrameTerms()

    def body_acceleration(q, i):
        fr.update(q[3], q[4], q[5], [0.0] * 6)
        x = (fr.R_inv @ ref[1]).tolist()
        return model.derivative_list(q.tolist() + x, list(tau), air)[6 + i]

    out = np.zeros(6)
    for i in (3, 4, 5):
        yp, ym = y.copy(), y.copy()
        yp[i] += step_rad
        ym[i] -= step_rad
        out[i] = math.sqrt(max(0.0, (body_acceleration(yp, i) - body_acceleration(ym, i)) / (2 * step_rad)))
    return out


def acceleration_budget(mass_diag, authority, hold) -> tuple[np.ndarray, tuple, tuple]:
    """Per law axis, ``(A − h)/M`` of the weakest body axis it is flown by, which that is, and the
    axes whose holding wrench leaves less than :data:`MIN_LEFT` of their authority (their budget
    is that floor: the rule still gives gains; ``check-bounds`` says the reference does not fit)."""
    A, h = np.asarray(authority, float), np.asarray(hold, float)
    per_body = np.maximum(A - h, MIN_LEFT * A) / np.asarray(mass_diag, float)
    names = ("surge", "sway", "heave", "roll", "pitch", "yaw")
    accel, by, starved = [], [], []
    for axis, body in zip(LAW_AXES, _BODY):
        j = min(body, key=lambda k: per_body[k])
        if not per_body[j] > 0:
            raise ValueError(f"the {axis} axis has no authority: the actuators give nothing in {names[j]}")
        if any(A[k] - h[k] < MIN_LEFT * A[k] for k in body):
            starved.append(axis)
        accel.append(float(per_body[j]))
        by.append(names[j])
    return np.array(accel), tuple(by), tuple(starved)


def ftss_rates(accel, final_bound, share: float = SHARE, diverging=None) -> np.ndarray:
    """λ1 per axis: ``√(π η a / (2 ϖ_final))``, at least :data:`OUTRUN` × the hull's divergence
    rate ``diverging`` (6,; None: none), the largest capped at :data:`PAPER_STEP1_RATE` (and every
    axis scaled with it)."""
    lam = np.sqrt(math.pi * share * np.asarray(accel, float) / (2.0 * np.asarray(final_bound, float)))
    if diverging is not None:
        lam = np.maximum(lam, OUTRUN * np.asarray(diverging, float))
    top = lam.max()
    return lam * (min(top, PAPER_STEP1_RATE) / top)


def ftss_gains(rates, final_bound) -> dict:
    """The ``[gains.ftss]`` table that runs axis i at λ1 = ``rates[i]`` and step 2 at twice it,
    step 2's norm weighed per axis by the design point's ξ2 (``velocity_scale_i = λ1_i ϖ_i / π``:
    at half the final bound ‖z‖ = 1, where the gain functions are α + β)."""
    top = float(max(rates))
    return {"alpha1": top / 2, "beta1": top / 2, "alpha2": top, "beta2": top,
            "nns_epsilon": RULE_NNS_EPSILON, "axis_rate": [float(r) / top for r in rates],
            "velocity_scale": [float(r) * float(w) / math.pi for r, w in zip(rates, final_bound)]}


def pid_bandwidths(accel, final_bound, share: float = SHARE, diverging=None) -> np.ndarray:
    """ω per axis: ``√(2 η a / ϖ_final)``, at least :data:`OUTRUN` × ``diverging``, each at most
    :data:`PID_MAX_BANDWIDTH`."""
    w = np.sqrt(2.0 * share * np.asarray(accel, float) / np.asarray(final_bound, float))
    if diverging is not None:
        w = np.maximum(w, OUTRUN * np.asarray(diverging, float))
    return np.minimum(w, PID_MAX_BANDWIDTH)


def pid_gains(bandwidths) -> dict:
    """§18's damped loop at bandwidth ω per axis (its limits, ``vel_imax``, ``vel_max`` and ``ff``,
    the law's defaults)."""
    w = [float(x) for x in bandwidths]
    return {"pos_p": [x / (2 * PID_ZETA) for x in w], "vel_p": [2 * PID_ZETA * x for x in w],
            "vel_i": [2 * PID_ZETA * x * x * PID_INTEGRAL_SHARE for x in w]}


#: how often the rule samples the reference for the wrench holding it takes (s)
RULE_SAMPLE_S = 10.0


def derive_for(params, actuators, trajectory, final_bound, duration_s: float, air_at, into_wind: bool) -> GainRule:
    """The rule for a scenario's parts: the nominal model's ``params``, its ``actuators``
    (ActuatorSet), the reference over ``duration_s`` sampled every :data:`RULE_SAMPLE_S`, the
    expected air ``air_at(t, altitude_m)``; ``into_wind`` (a weathervaning controller): the hold
    reckoned on the heading into that air (:class:`IntoWind`). Raises ValueError for an axis
    without any actuator."""
    model = AirshipModel(params)
    times = np.arange(0.0, duration_s + 1e-9, RULE_SAMPLE_S)
    flown = IntoWind(trajectory, air_at) if into_wind else trajectory
    hold, airspeed, diverging = holding_wrench(model, flown, times, air_at)
    return derive(np.diag(model.M), actuators.authority, hold, airspeed, final_bound, diverging)


def derive(mass_diag, authority_at, hold, airspeed_m_s: float, final_bound, diverging=None,
           share: float = SHARE) -> GainRule:
    """The rule for an airship of mass-matrix diagonal ``mass_diag`` whose actuators give
    ``authority_at(airspeed)`` per body axis, holding its reference with ``hold`` (6,) at
    ``airspeed_m_s`` at least, diverging from it at ``diverging`` (6,) at most, under the final
    bound ``final_bound`` (6,)."""
    accel, by, starved = acceleration_budget(mass_diag, authority_at(airspeed_m_s), hold)
    sigma = np.zeros(6) if diverging is None else np.asarray(diverging, float)
    lam = ftss_rates(accel, final_bound, share, sigma)
    omega = pid_bandwidths(accel, final_bound, share, sigma)
    return GainRule(tuple(accel.tolist()), by, tuple(lam.tolist()), tuple(omega.tolist()), tuple(sigma.tolist()),
                    float(airspeed_m_s), {"ftss": ftss_gains(lam, final_bound), "pid": pid_gains(omega)}, starved)
