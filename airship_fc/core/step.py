"""One control period, composed once: state in, body wrench out.

:func:`control_step` is the period of :class:`~airship_fc.core.controller.Controller` —
frame terms, errors, bound (governed or not), the known dynamics ``F(e1, e2)``, observer, law,
limiter or actuation, the observer advanced with what was applied — on a
:class:`ControllerRecord` (named records of arrays, no objects), so that the readable
controller and the compiled flight loop (``airship_fc.compiled``) run this very function; each
part's equations are its module's (``# eq. (n)`` there). Pure: no I/O, no allocation of state.

The reference is the caller's: ``work.ref`` holds y_c, ẏ_c, ÿ_c (3, 6) of the step when it is
called (a Python trajectory object for the service, the compiled rose or spline in a flight).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airship_fc.core.actuation import ActuationRecord, actuation_apply
from airship_fc.core.bounds import MAX_NORMALIZED_ERROR, bound_lists, bound_rows, containing_initial
from airship_fc.core.kinematics import frame_matrices, frame_terms, wrap_angle
from airship_fc.core.laws import LawRecord, law_acceleration
from airship_fc.core.limits import LimiterRecord, limit_wrench
from airship_fc.core.model import ModelRecord, forces_trig
from airship_fc.core.observers import ObserverRecord, observer_advance, observer_estimate
from airship_fc.core.trim import TrimRecord, pendulum_trim
from airship_fc.core.weathervane import VaneRecord, weathervane

#: a bound restarted around an error puts it at 1/MARGIN of the new bound (eq. 33 needs |e1| < ϖ)
MARGIN = 1.25


class BoundRecord(NamedTuple):
    """The prescribed bound: the schedule's base (``initial`` Ω_0, ``final`` Ω_t, ``rates`` λ;
    (6,) each), the bound in force: its Ω_0 ``start_initial`` (6,) and ``rows`` (6, 3)
    (:func:`~airship_fc.core.bounds.bound_rows`), and the step it started at, ``origin`` (1,)."""

    initial: np.ndarray
    final: np.ndarray
    rates: np.ndarray
    start_initial: np.ndarray
    rows: np.ndarray
    origin: np.ndarray


def bound_record() -> BoundRecord:
    return BoundRecord(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros((6, 3)),
                       np.zeros(1, dtype=np.int64))


class GovernorRecord(NamedTuple):
    """The bound governor (:class:`~airship_fc.core.controller.BoundGovernor`): ``on``, its
    settings, and its state: the bound's own time ``s``, its rate ``sigma``, the time held back
    ``held_s``, the restarts ``rearms`` ((1,) each)."""

    on: bool
    time_constant_s: float
    threshold: float
    rearm_at: float
    s: np.ndarray
    sigma: np.ndarray
    held_s: np.ndarray
    rearms: np.ndarray


def governor_record(on: bool = False, time_constant_s: float = 2.0, threshold: float = 0.5,
                    rearm_at: float = 0.95) -> GovernorRecord:
    """A governor's record (``on`` False: none, the bound runs on the reference's time)."""
    return GovernorRecord(on, float(time_constant_s), float(threshold), float(rearm_at), np.zeros(1), np.ones(1),
                          np.zeros(1), np.zeros(1, dtype=np.int64))


class StepWork(NamedTuple):
    """What one step computed ((6,) unless noted; reused, overwritten each step): the reference
    ``ref`` (3, 6) (the caller's), ``R``, ``R_inv``, ``RMinv`` = R M⁻¹, ``MRinv`` = M R⁻¹ (6, 6),
    ẏ, Ṙx, the errors, the bound and its derivatives, F (eq. 24), the law's acceleration, the
    wrench applied ``tau`` and demanded ``demand``, δ̂, the anti-windup's ``deficit``
    R M⁻¹ (τ_applied − τ_demand), scratch, and the air's velocity in body axes the model's
    forces took ``air`` (3,) (zero in still air)."""

    ref: np.ndarray
    R: np.ndarray
    R_inv: np.ndarray
    RMinv: np.ndarray
    MRinv: np.ndarray
    y_dot: np.ndarray
    rdot_x: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    F: np.ndarray
    varpi: np.ndarray
    varpi_dot: np.ndarray
    varpi_ddot: np.ndarray
    acc: np.ndarray
    tau: np.ndarray
    demand: np.ndarray
    delta_hat: np.ndarray
    deficit: np.ndarray
    net: np.ndarray
    tmp: np.ndarray
    air: np.ndarray  # (3,)


class StepFlags(NamedTuple):
    """What the last step reported ((1,) each unless noted): the largest |e1_i|/ϖ_i, the
    violation (at or past :data:`~airship_fc.core.bounds.MAX_NORMALIZED_ERROR`), a command fault
    (the law's wrench was not finite: zero was used), the limiter or the allocation missed an
    axis (``saturated``; which: ``axes`` (6,)), the airspeed the allocation used (m/s)."""

    normalized_error: np.ndarray
    violation: np.ndarray
    command_fault: np.ndarray
    saturated: np.ndarray
    axes: np.ndarray
    airspeed: np.ndarray


class ControllerRecord(NamedTuple):
    dt: float
    model: ModelRecord
    bound: BoundRecord
    governor: GovernorRecord
    law: LawRecord
    observer: ObserverRecord
    limiter: LimiterRecord
    actuation: ActuationRecord
    work: StepWork
    flags: StepFlags
    vane: VaneRecord
    trim: TrimRecord


def step_work() -> StepWork:
    R, Ri = frame_matrices()
    return StepWork(np.zeros((3, 6)), R, Ri, np.zeros((6, 6)), np.zeros((6, 6)), *(np.zeros(6) for _ in range(15)),
                    np.zeros(3))


def step_flags() -> StepFlags:
    return StepFlags(np.zeros(1), np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.bool_),
                     np.zeros(1, dtype=np.bool_), np.zeros(6, dtype=np.bool_), np.zeros(1))


def restart_bound(bound: BoundRecord, governor: GovernorRecord, k: int, e1) -> None:
    """The bound restarted at step ``k`` around the error ``e1``: Ω_0 raised to contain it
    (:func:`~airship_fc.core.bounds.containing_initial`), the governor's clock from zero."""
    bound.start_initial[:] = containing_initial(bound.initial, e1, MARGIN)
    bound.rows[:, :] = bound_rows(bound.start_initial, bound.final, bound.rates)
    bound.origin[0] = k
    governor.s[0], governor.sigma[0], governor.held_s[0] = 0.0, 1.0, 0.0


def governed_bound(rows, s, sigma, time_constant_s, starving, dt):
    """One period of the bound governor: the bound at its own time ``s`` with the chain rule's
    derivatives, and the clock advanced; returns (ϖ, ϖ̇, ϖ̈, s', held time, σ')."""
    w, wp, wpp = bound_lists(rows, s)
    sigma_dot = ((0.0 if starving else 1.0) - sigma) / time_constant_s
    wd = [sigma * v for v in wp]
    wdd = [sigma * sigma * wpp[i] + sigma_dot * wp[i] for i in range(6)]
    return w, wd, wdd, s + sigma * dt, (1.0 - sigma) * dt, min(1.0, max(0.0, sigma + sigma_dot * dt))


def control_step(C: ControllerRecord, k: int, y, x, air_known: bool, ur: float, vr: float, wr: float) -> None:
    """The period of step ``k`` (time k·dt) from the state ``y`` (NED m, rad) and ``x`` (body FRD
    m/s, rad/s) (6,) each; with ``air_known`` the air-relative velocity (ur, vr, wr) body FRD
    m/s (air data through a wind estimate, or the truth), which the nominal model's added-mass
    and aerodynamic terms and the fins use (else still air, v_r = v, as in the paper). The
    applied wrench is left in ``C.work.tau``, what the step found in ``C.flags``."""
    step_parts(C.dt, C.model, C.bound, C.governor, C.law, C.observer, C.limiter, C.actuation, C.work, C.flags, C.vane,
               C.trim, k, y, x, air_known, ur, vr, wr)


def step_parts(dt, M, B, G, law, observer, lim, act, W, fl, V, T, k, y, x, air_known, ur, vr, wr) -> None:
    """:func:`control_step` on the record's parts (what a loop that takes them apart once calls:
    compiled, taking a record apart costs a reference count per array in it)."""
    # every array bound once: compiled, each field taken from a record in a loop costs a
    # reference count (measured: 40 % of the compiled loop's time)
    ref, e1, e2, y_dot, rdot_x, F, tmp, net = W.ref, W.e1, W.e2, W.y_dot, W.rdot_x, W.F, W.tmp, W.net
    varpi, varpi_dot, varpi_ddot, tau, demand, dh = W.varpi, W.varpi_dot, W.varpi_ddot, W.tau, W.demand, W.delta_hat
    RMinv, MRinv, deficit = W.RMinv, W.MRinv, W.deficit
    last_ne, last_sat = fl.normalized_error[0], fl.saturated[0]
    t = k * dt
    sf, cf, st, ct = frame_terms(y[3], y[4], y[5], x[0], x[1], x[2], x[3], x[4], x[5], W.R, W.R_inv, y_dot, rdot_x)
    if V.on and air_known:  # the heading reference into the estimated relative wind
        weathervane(V, ref, W.R, x, ur, vr, wr, dt)
    if T.on:  # roll where the pendulum holds the moment δ̂ (the last period's) finds
        pendulum_trim(T, ref, dh, dt)
    for i in range(6):
        e1[i] = y[i] - ref[0, i]
    e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
    if G.on:
        if last_ne >= G.rearm_at:  # the previous step's: restart the funnel here
            restart_bound(B, G, k, e1)
            G.rearms[0] += 1
        starving = last_sat and last_ne > G.threshold
        w, wd, wdd, s_new, held, sigma = governed_bound(B.rows, G.s[0], G.sigma[0], G.time_constant_s, starving, dt)
        G.s[0], G.sigma[0] = s_new, sigma
        G.held_s[0] += held
    else:
        w, wd, wdd = bound_lists(B.rows, (k - B.origin[0]) * dt)  # eq. (32)
    ne = 0.0
    for i in range(6):
        a = abs(e1[i]) / w[i]
        if a > ne:
            ne = a
        e2[i] = y_dot[i] - ref[1, i]
        varpi[i], varpi_dot[i], varpi_ddot[i] = w[i], wd[i], wdd[i]
    np.dot(W.R, M.Minv, RMinv)
    np.dot(M.M, W.R_inv, MRinv)
    air = W.air
    if air_known:
        air[0], air[1], air[2] = x[0] - ur, x[1] - vr, x[2] - wr
        f, n = forces_trig(M.consts, sf, cf, st, ct, x[0], x[1], x[2], x[3], x[4], x[5], air[0], air[1], air[2])
    else:
        air[0], air[1], air[2] = 0.0, 0.0, 0.0
        f, n = forces_trig(M.consts, sf, cf, st, ct, x[0], x[1], x[2], x[3], x[4], x[5], 0.0, 0.0, 0.0)
    for i in range(6):
        net[i] = f[i] - n[i]
    np.dot(RMinv, net, tmp)
    for i in range(6):
        F[i] = tmp[i] + rdot_x[i] - ref[2, i]  # eq. (24)
    observer_estimate(observer, e2, F, RMinv, MRinv, tmp, dh)
    with_dh = law_acceleration(law, t, e1, e2, F, ref[2], w, wd, wdd, last_sat, deficit, W.acc, RMinv)
    np.dot(MRinv, W.acc, tau)
    total = 0.0
    for i in range(6):
        if with_dh:
            tau[i] = tau[i] - dh[i]
        total += tau[i]
    fault = not math.isfinite(total)
    if fault:  # cannot happen for finite input (docs/decisions.md); never hand on a NaN
        tau[:] = 0.0
    demand[:] = tau
    saturated = False
    if lim.on:
        saturated = limit_wrench(lim, demand, tau)
        fl.axes[:] = lim.cut
    if act.on:
        va = math.sqrt(ur * ur + vr * vr + wr * wr) if air_known else math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        fl.airspeed[0] = va
        saturated = actuation_apply(act, tau.copy(), va, tau)
        fl.axes[:] = act.miss
    if lim.on or act.on:
        for i in range(6):
            tmp[i] = tau[i] - demand[i]
        np.dot(RMinv, tmp, deficit)
    observer_advance(observer, e2, F, RMinv, tau, tmp)  # the applied wrench: saturation does not bias δ̂
    fl.normalized_error[0] = ne
    fl.violation[0] = ne >= MAX_NORMALIZED_ERROR
    fl.command_fault[0] = fault
    fl.saturated[0] = saturated

