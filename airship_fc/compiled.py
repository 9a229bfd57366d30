"""The compiled lockstep loop (numba): the exact-state flight of :func:`airship_fc.simulation.simulate`
— reference, bound, observer, law, and the truth plant's RK4 — as one machine-code loop.

**One home for each equation.** The loop calls the very functions the readable classes call
(``forces_trig``, ``derivative_trig``, ``ftss_virtual_control``, ``paper_ftsdo_update``,
``bound_lists``, ``rose_derivatives``, ...): :func:`jit` compiles a copy of each whose globals
name the compiled copies of the functions it calls, so nothing is written twice. What is
written here is only the composition a :class:`~airship_fc.core.controller.Controller` step
and :meth:`~airship_fc.sim.plant.Plant.advance` make of them (their order of operations, kept),
on arrays instead of objects; ``tests/test_compiled.py`` flies both and compares every array.

**Where it is used.** Only by ``simulate()`` (``engine="auto"`` when numba is installed, or
``"compiled"``) for flights it covers (:func:`unsupported` names what it does not): exact state
(no sensors), no wrench limits, any law and observer, the ``none`` / ``paper`` / ``sinusoid``
/ ``gust`` disturbances, still air or a wind (mean, gusts, Dryden turbulence); the rose
(:func:`fly_exact`), or with the airship's actuators the rose or the spline
(:func:`fly_actuated`). Everything else — and the real-time service, which never imports numba
(its memory and start-up budgets, docs/performance.md) — runs the readable code. The shared
functions round alike in both executions (core/linalg.py, docs/decisions.md §21).

**Compile once.** ``cache=True``: the machine code is kept in numba's cache, in a folder named
by a hash of the sources (:func:`cache_dir`), and a new process loads it instead of compiling.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import types
from pathlib import Path

import numpy as np

from airship_fc.core import linalg
from airship_fc.core.actuators import (
    actuator_step,
    actuator_wrench,
    effectiveness_matrix,
    propeller_power_w,
    virtual_inputs,
)
from airship_fc.core.allocation import allocate_wrench
from airship_fc.core.bounds import MAX_NORMALIZED_ERROR, bound_lists, bound_rows, containing_initial
from airship_fc.core.controller import governed_bound
from airship_fc.core.estimator import (
    ekf_covariance,
    ekf_fuse_ahrs,
    ekf_fuse_gnss,
    ekf_predict,
    ekf_transition,
    initial_state,
)
from airship_fc.core.kinematics import (
    MAX_PITCH_RAD,
    euler_rate_derivative_times_omega,
    euler_rates,
    frd_to_ned,
    ned_to_frd,
    rot_gamma_entries,
    rot_gamma_inv_entries,
    rot_zeta_entries,
    wrap_angle,
)
from airship_fc.core.laws import (
    FTLaw,
    FTSSLaw,
    PIDLaw,
    SMLaw,
    ft_acceleration,
    ftss_acceleration,
    ftss_virtual_control,
    pid_acceleration,
    sm_acceleration,
)
from airship_fc.core.model import air_derivative, forces_trig, still_air_derivative
from airship_fc.core.observers import AccelFreeFTSDO, PaperFTSDO, accel_free_rates, paper_ftsdo_update
from airship_fc.core.reference import (
    RoseTrajectory,
    SplineTrajectory,
    attitude_reference,
    into_wind_heading,
    rose_derivatives,
    spline_derivatives,
)
from airship_fc.sim.disturbance import GustDisturbance, NoDisturbance, SinusoidalDisturbance, gust_gain, sinusoid_list
from airship_fc.sim.sensors import ahrs_output, air_data_output, gauss_markov_step, gnss_output
from airship_fc.sim.wind import add_turbulence, dryden_step, uniform_wind_at

log = logging.getLogger(__name__)
LAW_CODES = {FTSSLaw: 0, FTLaw: 1, SMLaw: 2, PIDLaw: 3}
OBSERVER_CODES = {PaperFTSDO: 0, AccelFreeFTSDO: 1}
#: what the loop returns besides "done" (0): the readable code's errors, raised by :func:`fly_exact`
STATUS = {1: "non-finite", 2: "pitch", 3: "reference", 4: "an actuator declared failed", 5: "an EKF buffer full"}


class NeedsReadable(Exception):
    """The compiled loop met what only the readable one handles (an actuator declared failed:
    the re-check of the schedule runs the readable feasibility code); simulate() flies the
    flight again readably."""


def available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def unsupported(scenario, ctrl, plant, vehicle=None) -> str | None:
    """Why the compiled loop cannot fly this flight (None: it can)."""
    if scenario.sensors is not None and ctrl.actuation is None:
        return "sensors without actuators"
    if scenario.sensors is not None and scenario.estimator.kind != "ekf":
        return f"estimator {scenario.estimator.kind}"
    if ctrl.limiter is not None:
        return "wrench limits"
    if ctrl.governor is not None and ctrl.actuation is None:
        return "a bound governor without actuators"
    if vehicle is not None and vehicle._faults:
        return "actuator faults"
    if type(ctrl.reference) not in ((RoseTrajectory,) if ctrl.actuation is None else (RoseTrajectory, SplineTrajectory)):
        return f"trajectory {type(ctrl.reference).__name__}" + (" without actuators" if ctrl.actuation is None else "")
    if type(ctrl.law) not in LAW_CODES:
        return f"law {ctrl.law.name}"
    if type(ctrl.law) is FTSSLaw and ctrl.law.gains.anti_windup_rate > 0.0:
        return "anti-windup"
    if type(ctrl.observer) not in OBSERVER_CODES:
        return f"observer {ctrl.observer.name}"
    if type(plant.disturbance) not in (NoDisturbance, SinusoidalDisturbance, GustDisturbance):
        return f"disturbance {type(plant.disturbance).__name__}"
    return None


# -- the composition: one Controller.step + Plant.advance per period ---------------------------
def _matmul6(a, b, out):
    np.dot(a, b, out)


def _matvec6(a, v, out):
    np.dot(a, v, out)


def _disturbance(kind, rows, freq, gust, t, out):
    d = sinusoid_list(rows, freq, t)
    g = gust_gain(gust[6], gust[7], gust[8], t) if kind == 1 else 0.0
    for i in range(6):
        out[i] = d[i] if g == 0.0 else d[i] + g * gust[i]


def _set_rows(p, v, a, th, thd, thdd, psi, psi_dot, psi_ddot, r0, r1, r2) -> None:
    """The rows y_c, ẏ_c, ÿ_c from the path's NED p, v, a and the pitch and heading references."""
    r0[0], r0[1], r0[2], r0[3], r0[4], r0[5] = p[0], p[1], p[2], 0.0, th, psi
    r1[0], r1[1], r1[2], r1[3], r1[4], r1[5] = v[0], v[1], v[2], 0.0, thd, psi_dot
    r2[0], r2[1], r2[2], r2[3], r2[4], r2[5] = a[0], a[1], a[2], 0.0, thdd, psi_ddot


def _eq62_rows(p, v, a, j, r0, r1, r2) -> bool:
    """PathTrajectory.evaluate: the rows with eq. (62)'s attitude; False where it is undefined."""
    if v[0] * v[0] + v[1] * v[1] < 1e-12:
        return False
    th, thd, thdd, ps, psd, psdd = attitude_reference(v, a, j)
    _set_rows(p, v, a, th, thd, thdd, ps, psd, psdd, r0, r1, r2)
    return True


def _reference(rose, t, r0, r1, r2) -> bool:
    """RoseTrajectory.evaluate(t) into the rows y_c, ẏ_c, ÿ_c; False where eq. (62) is undefined."""
    p, v, a, j = rose_derivatives(rose[0], rose[1], rose[2], rose[3], rose[4], t)
    return _eq62_rows(p, v, a, j, r0, r1, r2)


def _frame(q, R, Ri, y_dot, rdot_x):
    """FrameTerms.update: R, R⁻¹, ẏ = R x, Ṙ x for the state q; returns (sφ, cφ, sθ, cθ)."""
    sf, cf = math.sin(q[3]), math.cos(q[3])
    st, ct = math.sin(q[4]), math.cos(q[4])
    sp, cp = math.sin(q[5]), math.cos(q[5])
    u, vv, w, pp, qq, rr = q[6], q[7], q[8], q[9], q[10], q[11]
    z00, z01, z02, z10, z11, z12, z20, z21, z22 = rot_zeta_entries(sf, cf, st, ct, sp, cp)
    R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2] = (z00, z01, z02, z10, z11,
                                                                                   z12, z20, z21, z22)
    R[3, 4], R[3, 5], R[4, 4], R[4, 5], R[5, 4], R[5, 5] = rot_gamma_entries(sf, cf, st, ct)
    Ri[0, 0], Ri[0, 1], Ri[0, 2], Ri[1, 0], Ri[1, 1], Ri[1, 2], Ri[2, 0], Ri[2, 1], Ri[2, 2] = (
        z00, z10, z20, z01, z11, z21, z02, z12, z22)
    Ri[3, 5], Ri[4, 4], Ri[4, 5], Ri[5, 4], Ri[5, 5] = rot_gamma_inv_entries(sf, cf, st, ct)
    y_dot[0] = z00 * u + z01 * vv + z02 * w
    y_dot[1] = z10 * u + z11 * vv + z12 * w
    y_dot[2] = z20 * u + z21 * vv + z22 * w
    phi_dot, theta_dot, psi_dot = euler_rates(sf, cf, st, ct, pp, qq, rr)
    y_dot[3], y_dot[4], y_dot[5] = phi_dot, theta_dot, psi_dot
    cx, cy, cz = qq * w - rr * vv, rr * u - pp * w, pp * vv - qq * u  # Ṙ_ζ v = R_ζ (ω × v), eq. (17)
    rdot_x[0] = z00 * cx + z01 * cy + z02 * cz
    rdot_x[1] = z10 * cx + z11 * cy + z12 * cz
    rdot_x[2] = z20 * cx + z21 * cy + z22 * cz
    rdot_x[3], rdot_x[4], rdot_x[5] = euler_rate_derivative_times_omega(sf, cf, st, ct, phi_dot, theta_dot, qq, rr)
    return sf, cf, st, ct


def _estimate(obs_kind, op, obs_state, e2, F, dt, RMinv, MRinv, tmp, lumped_a, dh) -> None:
    """observer.estimate(ctx) into δ̂ (``dh``). ``obs_state``: paper [ê2, ŝ1, s1_prev, e2_prev,
    F_prev, drive_prev, τ_prev (6 each), has_prev]; accel-free [z1, z2, err (6 each), has_z1]."""
    if obs_kind == 0:
        if obs_state[42] == 0.0:  # the first step: no difference yet, δ̂ = 0
            for i in range(6):
                obs_state[12 + i] = e2[i] - obs_state[i]  # s1_prev = e2 - ê2
                dh[i] = 0.0
            return
        _matvec6(RMinv, obs_state[36:42], tmp)
        e2_hat, s1_hat, s1, lumped = paper_ftsdo_update(
            e2, F, tmp, obs_state[18:24], obs_state[24:30], obs_state[30:36], obs_state[0:6], obs_state[6:12],
            obs_state[12:18], op[0], op[1], dt, op[2], op[3], op[4], op[5], op[6], op[7])
        for i in range(6):
            obs_state[i], obs_state[6 + i], obs_state[12 + i] = e2_hat[i], s1_hat[i], s1[i]
            lumped_a[i] = lumped[i]
        _matvec6(MRinv, lumped_a, dh)
        return
    if obs_state[18] == 0.0:
        for i in range(6):
            obs_state[i] = e2[i]
        obs_state[18] = 1.0
    for i in range(6):
        obs_state[12 + i] = e2[i] - obs_state[i]
    _matvec6(MRinv, obs_state[6:12], dh)


def _advance_observer(obs_kind, op, obs_state, e2, F, tau, dt, RMinv, tmp) -> None:
    """observer.advance(ctx, τ_applied)."""
    _matvec6(RMinv, tau, tmp)
    if obs_kind == 0:
        for i in range(6):
            obs_state[18 + i], obs_state[24 + i], obs_state[30 + i], obs_state[36 + i] = e2[i], F[i], tmp[i], tau[i]
        obs_state[42] = 1.0
        return
    z1_dot, z2_dot = accel_free_rates(obs_state[12:18], F, tmp, obs_state[6:12].copy(), op[0], op[1], op[2], op[3],
                                      op[4], op[5], op[6])
    for i in range(6):
        obs_state[i] = obs_state[i] + dt * z1_dot[i]
        obs_state[6 + i] = obs_state[6 + i] + dt * z2_dot[i]


def _acceleration(law_kind, lp, law_tuples, law_state, t, e1, e2, F, r2, wl, wdl, wddl, acc_a, saturated) -> None:
    """law.command(ctx, δ̂) before ``M R⁻¹ acc - δ̂``: the acceleration ``acc_a``. ``law_state``:
    PID [integral 6, t_prev, has_t_prev]; ``saturated``: the last allocation left an axis unmet."""
    if law_kind == 0:
        e2s, e2s_dot, xi1, xi2, om, omd, psi1, psi1d, viol = ftss_virtual_control(
            e1.copy(), e2, wl, wdl, wddl, lp[0], lp[1], lp[2], lp[3], lp[8])
        acc = ftss_acceleration(e2s_dot, xi2, F, lp[4], lp[5], lp[6], lp[7], lp[8])
        for i in range(6):
            acc_a[i] = acc[i]
    elif law_kind == 1:
        acc_a[:] = ft_acceleration(e1, e2, F, lp[0], lp[1], lp[2], lp[3], lp[4], lp[5])
    elif law_kind == 2:
        acc_a[:] = sm_acceleration(e1, e2, F, lp[0], lp[1], lp[2], lp[3])
    else:
        dt_pid = 0.0 if law_state[7] == 0.0 else t - law_state[6]
        law_state[6], law_state[7] = t, 1.0
        pos_p, vel_p, vel_i, vel_imax, vel_max = law_tuples
        acc = pid_acceleration(e1, e2, r2, law_state[0:6], dt_pid, saturated, pos_p, vel_p, vel_i, vel_imax, vel_max,
                               lp[0])
        for i in range(6):
            acc_a[i] = acc[i]


def _plant_period(q, step_index, sub, h, tau, dist_kind, dist_rows, dist_freq, gust, consts, minv, g0, gm, g1, dd,
                  qs, qn, wind) -> int:
    """Plant.advance(τ, sub): RK4, τ held, δ at every stage, the wind (:func:`_wind_args`)
    sampled once per step and held over it; 0, or 1 (non-finite) / 2 (pitch)."""
    wind_kind, mean, gusts, coef, along, turb, wstep, normals, ni, air_consts, last_air = wind
    hh, h6 = 0.5 * h, h / 6.0
    air_v, air_a = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    for n in range(sub):
        ts = step_index[0] * h
        if n == 0:
            _disturbance(dist_kind, dist_rows, dist_freq, gust, ts, dd)
            for i in range(6):
                g0[i] = tau[i] + dd[i]
        else:  # τ + δ at the end of one step is τ + δ at the start of the next
            g0[:] = g1
        _disturbance(dist_kind, dist_rows, dist_freq, gust, ts + hh, dd)
        for i in range(6):
            gm[i] = tau[i] + dd[i]
        _disturbance(dist_kind, dist_rows, dist_freq, gust, (step_index[0] + 1) * h, dd)
        for i in range(6):
            g1[i] = tau[i] + dd[i]
        if wind_kind == 0:
            k1 = still_air_derivative(consts, minv, q, g0)
            for i in range(12):
                qs[i] = q[i] + hh * k1[i]
            k2 = still_air_derivative(consts, minv, qs, gm)
            for i in range(12):
                qs[i] = q[i] + hh * k2[i]
            k3 = still_air_derivative(consts, minv, qs, gm)
            for i in range(12):
                qs[i] = q[i] + h * k3[i]
            k4 = still_air_derivative(consts, minv, qs, g1)
        else:  # WindField.at_step, then the four stages in that air
            air_v, air_a = uniform_wind_at(mean, gusts, ts, -q[2])
            if wind_kind == 2:
                if wstep[0] > 0:
                    x = dryden_step(turb, coef, normals[ni[0]])
                    ni[0] += 1
                    turb[0], turb[1], turb[2], turb[3], turb[4] = x
                air_v = add_turbulence(air_v, turb, coef, along[0], along[1])
            wstep[0] += 1
            last_air[0], last_air[1], last_air[2] = air_v
            last_air[3], last_air[4], last_air[5] = air_a
            k1 = air_derivative(consts, minv, air_consts, q, g0, air_v, air_a)
            for i in range(12):
                qs[i] = q[i] + hh * k1[i]
            k2 = air_derivative(consts, minv, air_consts, qs, gm, air_v, air_a)
            for i in range(12):
                qs[i] = q[i] + hh * k2[i]
            k3 = air_derivative(consts, minv, air_consts, qs, gm, air_v, air_a)
            for i in range(12):
                qs[i] = q[i] + h * k3[i]
            k4 = air_derivative(consts, minv, air_consts, qs, g1, air_v, air_a)
        for i in range(12):
            qn[i] = q[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        q[:] = qn
        step_index[0] += 1
    q[5] = wrap_angle(q[5])
    total = 0.0
    for i in range(12):
        total += q[i]
    if not math.isfinite(total):
        return 1
    if abs(q[4]) >= MAX_PITCH_RAD:
        return 2
    return 0


def _loop(k0, k1, dt, sub, h, q, step_index, rose, bound_rows, origin_k,
          law_kind, lp, law_tuples, law_state, obs_kind, op, obs_state,
          dist_kind, dist_rows, dist_freq, gust, consts_nom, minv_nom, M, Minv, consts_truth, minv_truth, wind,
          Y, X, YR, YRD, E1, E2, W, TAU, D, DH, VIOL):
    """Periods ``k0 .. k1-1`` of simulation._fly_exact: one Controller.step on the truth, the
    record, one Plant.advance. Returns (status, k): 0 when done, else :data:`STATUS`'s code at k."""
    R, Ri = np.zeros((6, 6)), np.zeros((6, 6))
    R[3, 3] = Ri[3, 3] = 1.0
    RMinv, MRinv = np.empty((6, 6)), np.empty((6, 6))
    work = np.empty((17, 6))  # the period's 6-vectors, one row each
    y_dot, rdot_x, e1, e2, F, net, tau, dh, tmp, acc_a = (work[0], work[1], work[2], work[3], work[4], work[5],
                                                           work[6], work[7], work[8], work[9])
    r0, r1, r2, g0, gm, g1, dd = work[10], work[11], work[12], work[13], work[14], work[15], work[16]
    qs, qn = np.empty(12), np.empty(12)
    for k in range(k0, k1):
        t = k * dt
        if not _reference(rose, t, r0, r1, r2):
            return 3, k
        sf, cf, st, ct = _frame(q, R, Ri, y_dot, rdot_x)
        # errors and bound (Controller.step)
        for i in range(6):
            e1[i] = q[i] - r0[i]
        e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
        wl, wdl, wddl = bound_lists(bound_rows, (k - origin_k) * dt)
        ne = 0.0
        for i in range(6):
            ai = abs(e1[i]) / wl[i]
            if ai > ne:
                ne = ai
            e2[i] = y_dot[i] - r1[i]
        _matmul6(R, Minv, RMinv)
        _matmul6(M, Ri, MRinv)
        f, n = forces_trig(consts_nom, sf, cf, st, ct, q[6], q[7], q[8], q[9], q[10], q[11], 0.0, 0.0, 0.0)
        for i in range(6):
            net[i] = f[i] - n[i]
        _matvec6(RMinv, net, tmp)
        for i in range(6):
            F[i] = tmp[i] + rdot_x[i] - r2[i]  # eq. (24)
        _estimate(obs_kind, op, obs_state, e2, F, dt, RMinv, MRinv, tmp, acc_a, dh)
        _acceleration(law_kind, lp, law_tuples, law_state, t, e1, e2, F, r2, wl, wdl, wddl, acc_a, False)
        _matvec6(MRinv, acc_a, tau)
        fin = 0.0
        for i in range(6):
            if law_kind != 3:  # PID uses no δ̂
                tau[i] = tau[i] - dh[i]
            fin += tau[i]
        if not math.isfinite(fin):
            tau[:] = 0.0  # never a NaN wrench (ctx.command_fault)
        _advance_observer(obs_kind, op, obs_state, e2, F, tau, dt, RMinv, tmp)
        # the record (simulation._fly_exact)
        _disturbance(dist_kind, dist_rows, dist_freq, gust, t, dd)
        for i in range(6):
            Y[k, i], X[k, i], YR[k, i], YRD[k, i] = q[i], q[6 + i], r0[i], r1[i]
            E1[k, i], E2[k, i], W[k, i], TAU[k, i], D[k, i], DH[k, i] = e1[i], e2[i], wl[i], tau[i], dd[i], dh[i]
        VIOL[k] = ne >= MAX_NORMALIZED_ERROR
        status = _plant_period(q, step_index, sub, h, tau, dist_kind, dist_rows, dist_freq, gust, consts_truth,
                               minv_truth, g0, gm, g1, dd, qs, qn, wind)
        if status:
            return status, k
    return 0, k1


# -- the actuated composition: Controller.step with actuation + _ActuatorRecord.period ----------
def _spline_reference(ref, t, r0, r1, r2) -> bool:
    """SplineTrajectory.evaluate(t) into the rows; False outside the spline or where its heading
    is undefined (the readable code then raises). ``ref`` = (kind 1 eq. 62 / 2 fixed heading /
    3 into the wind, breaks, pieces, t0, t1, heading, wind north, wind east)."""
    kind, breaks, coef, t0, t1, heading, wn, we = ref
    if not (t0 <= t <= t1):
        return False
    p, v, a, j = spline_derivatives(breaks, coef, t)
    if kind == 1:
        return _eq62_rows(p, v, a, j, r0, r1, r2)
    if kind == 3:
        psi, psi_dot, psi_ddot, hh = into_wind_heading(v, a, j, wn, we)
        if hh < 0.01:
            return False
        _set_rows(p, v, a, 0.0, 0.0, 0.0, psi, psi_dot, psi_ddot, r0, r1, r2)
    else:
        _set_rows(p, v, a, 0.0, 0.0, 0.0, heading, 0.0, 0.0, r0, r1, r2)
    return True


def _any_reference(ref, rose, t, r0, r1, r2) -> bool:
    """The controller's reference at ``t`` into the rows: the rose (``ref[0]`` 0) or the spline."""
    return _reference(rose, t, r0, r1, r2) if ref[0] == 0 else _spline_reference(ref, t, r0, r1, r2)


def _work():
    """The period's scratch: R, R⁻¹, R M⁻¹, M R⁻¹ (6, 6) and seventeen 6-vectors."""
    R, Ri = np.zeros((6, 6)), np.zeros((6, 6))
    R[3, 3] = Ri[3, 3] = 1.0
    return R, Ri, np.empty((6, 6)), np.empty((6, 6)), np.empty((17, 6))


def _control_actuated(k, r, dt, qe, air_known, ur, vr, wr, ref, rose, bound, gov, law_kind, lp, law_tuples, law_state,
                      obs_kind, op, obs_state, consts_nom, M, Minv, act, act_state, scratch, DEM, CMD):
    """Controller.step(k, y, x, air) with actuation on the state ``qe`` (12,) and, when
    ``air_known``, the air-relative velocity (ur, vr, wr) body FRD: the bound (governed), the
    law, Actuation.apply, the observer advanced with the achieved wrench (left in ``tau``).
    Returns (status 0 / 3 reference, ne, unmet)."""
    base_initial, final, rates, rows, origin = bound
    gov_on, gov_tc, gov_threshold, gov_rearm, gs = gov
    (props, fins, q_half, scale, alo, ahi, axis_w, damping, tolerance, staged, tilt_every, layout, prop_vi, prop_ci,
     thrust_lo, thrust_hi, fin_v, fin_c, cmd_lo, cmd_hi, dyn_tau, dyn_rate, thrust_index, power_p, rho, tol,
     group, n_groups, fault_periods) = act
    pred, true_pos, zbuf, z2buf, tiltbuf, st, suspects = act_state
    R, Ri, RMinv, MRinv, work = scratch
    y_dot, rdot_x, e1, e2, F, net, tau, dh, tmp, acc_a = (work[0], work[1], work[2], work[3], work[4], work[5],
                                                           work[6], work[7], work[8], work[9])
    r0, r1, r2 = work[10], work[11], work[12]
    t = k * dt
    ok = _any_reference(ref, rose, t, r0, r1, r2)
    if not ok:
        return 3, 0.0, False
    sf, cf, st_, ct = _frame(qe, R, Ri, y_dot, rdot_x)
    for i in range(6):
        e1[i] = qe[i] - r0[i]
    e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
    if gov_on:
        if gs[4] >= gov_rearm:  # the previous step's error: restart the funnel here (Controller.rearm_bound)
            rows[:, :] = bound_rows(containing_initial(base_initial, e1, 1.25), final, rates)
            origin[0] = k
            gs[0], gs[1], gs[2] = 0.0, 1.0, 0.0
            gs[3] += 1.0
        starving = gs[5] != 0.0 and gs[4] > gov_threshold
        wl, wdl, wddl, gs[0], held, gs[1] = governed_bound(rows, gs[0], gs[1], gov_tc, starving, dt)
        gs[2] += held
    else:
        wl, wdl, wddl = bound_lists(rows, (k - origin[0]) * dt)
    ne = 0.0
    for i in range(6):
        ai = abs(e1[i]) / wl[i]
        if ai > ne:
            ne = ai
        e2[i] = y_dot[i] - r1[i]
        work[13, i], work[14, i] = wl[i], 0.0  # ϖ for the record
    _matmul6(R, Minv, RMinv)
    _matmul6(M, Ri, MRinv)
    if air_known:
        f, n = forces_trig(consts_nom, sf, cf, st_, ct, qe[6], qe[7], qe[8], qe[9], qe[10], qe[11],
                           qe[6] - ur, qe[7] - vr, qe[8] - wr)
        va = math.sqrt(ur * ur + vr * vr + wr * wr)
    else:
        f, n = forces_trig(consts_nom, sf, cf, st_, ct, qe[6], qe[7], qe[8], qe[9], qe[10], qe[11], 0.0, 0.0, 0.0)
        va = math.sqrt(qe[6] * qe[6] + qe[7] * qe[7] + qe[8] * qe[8])
    for i in range(6):
        net[i] = f[i] - n[i]
    _matvec6(RMinv, net, tmp)
    for i in range(6):
        F[i] = tmp[i] + rdot_x[i] - r2[i]
    _estimate(obs_kind, op, obs_state, e2, F, dt, RMinv, MRinv, tmp, acc_a, dh)
    _acceleration(law_kind, lp, law_tuples, law_state, t, e1, e2, F, r2, wl, wdl, wddl, acc_a, gs[5] != 0.0)
    _matvec6(MRinv, acc_a, tau)
    fin = 0.0
    for i in range(6):
        if law_kind != 3:
            tau[i] = tau[i] - dh[i]
        fin += tau[i]
    if not math.isfinite(fin):
        tau[:] = 0.0
    for i in range(6):
        DEM[r, i] = tau[i]
    # Actuation.apply: allocate at the airspeed, step the predicted actuators, the mean wrench
    qd = q_half * va * va
    B = effectiveness_matrix(props, fins, qd)
    commands, u, achieved, miss, it, z, z2, tilt, since = allocate_wrench(
        tau.copy(), B, scale, alo, ahi, axis_w, damping, tolerance, staged, tilt_every, layout, prop_vi, prop_ci,
        thrust_lo, thrust_hi, fin_v, fin_c, pred.copy() if staged else pred[:0], zbuf if st[0] else zbuf[:0],
        z2buf if st[1] else z2buf[:0], tiltbuf if st[2] else tiltbuf[:0], int(st[3]))
    zbuf[:] = z
    z2buf[:] = z2
    tiltbuf[:] = tilt
    st[0], st[1], st[2], st[3] = 1.0, 1.0, 1.0, since
    before = actuator_wrench(props, fins, virtual_inputs(pred, layout[0]), qd)
    pred[:] = actuator_step(pred, commands, cmd_lo, cmd_hi, dyn_tau, dyn_rate, dt)
    after = actuator_wrench(props, fins, virtual_inputs(pred, layout[0]), qd)
    unmet = False
    for i in range(6):
        tau[i] = 0.5 * (before[i] + after[i])
        unmet = unmet or miss[i]
    for i in range(commands.shape[0]):
        CMD[r, i] = commands[i]
    st[4] += 1.0
    if unmet:
        st[5] += 1.0
    gs[4], gs[5] = ne, 1.0 if unmet else 0.0
    _advance_observer(obs_kind, op, obs_state, e2, F, tau, dt, RMinv, tmp)
    return 0, ne, unmet


def _truth_actuated(k, r, sub, h, q, step_index, commands, tracking, dist_kind, dist_rows, dist_freq, gust,
                    consts_truth, minv_truth, wind, act, act_state, scratch, qs, qn, total, POS, AIRSPD, POWER, WTRUE):
    """_ActuatorRecord.period: the record of the truth's actuators, ActuatedPlant.advance (the
    actuators and the plant one physics step at a time), the fault monitor when ``tracking``.
    Returns 0, 1 / 2 (PlantError) or 4 (an actuator declared failed)."""
    (props, fins, q_half, scale, alo, ahi, axis_w, damping, tolerance, staged, tilt_every, layout, prop_vi, prop_ci,
     thrust_lo, thrust_hi, fin_v, fin_c, cmd_lo, cmd_hi, dyn_tau, dyn_rate, thrust_index, power_p, rho, tol,
     group, n_groups, fault_periods) = act
    pred, true_pos, zbuf, z2buf, tiltbuf, st, suspects = act_state
    work = scratch[4]
    g0, gm, g1, dd, acc_a = work[13], work[14], work[15], work[16], work[9]
    last_air = wind[10]
    power = 0.0
    for n_ in range(thrust_index.shape[0]):
        power += propeller_power_w(true_pos[thrust_index[n_]], power_p[n_, 0], power_p[n_, 1], power_p[n_, 2], rho)
    for i in range(true_pos.shape[0]):
        POS[r, i] = true_pos[i]
    AIRSPD[r], POWER[r] = st[6], power
    va_truth = st[6]
    qt = q_half * va_truth * va_truth
    wb = actuator_wrench(props, fins, virtual_inputs(true_pos, layout[0]), qt)
    total[:] = 0.0
    for _ in range(sub):
        true_pos[:] = actuator_step(true_pos, commands, cmd_lo, cmd_hi, dyn_tau, dyn_rate, h)
        wa = actuator_wrench(props, fins, virtual_inputs(true_pos, layout[0]), qt)
        for i in range(6):
            acc_a[i] = 0.5 * (wb[i] + wa[i])
            total[i] += acc_a[i]
        status = _plant_period(q, step_index, 1, h, acc_a, dist_kind, dist_rows, dist_freq, gust, consts_truth,
                               minv_truth, g0, gm, g1, dd, qs, qn, wind)
        if status:
            return status
        wb = wa
    cu, cv, cw = ned_to_frd(q[3], q[4], q[5], (last_air[0], last_air[1], last_air[2]))
    ur, vr, wr = q[6] - cu, q[7] - cv, q[8] - cw
    st[6] = math.sqrt(ur * ur + vr * vr + wr * wr)
    for i in range(6):
        WTRUE[r, i] = total[i] / sub
    if tracking:  # Actuation.report: an actuator off its prediction for fault_periods periods in a row
        for g in range(n_groups):
            off = False
            for i in range(true_pos.shape[0]):
                if group[i] == g and abs(true_pos[i] - pred[i]) > tol[i]:
                    off = True
            suspects[g] = suspects[g] + 1 if off else 0
            if suspects[g] >= fault_periods:
                return 4
    return 0


def _loop_actuated(k0, k1, row0, dt, sub, h, q, step_index, ref, rose, bound, gov, law_kind, lp, law_tuples, law_state,
                   obs_kind, op, obs_state, dist_kind, dist_rows, dist_freq, gust, consts_nom, minv_nom, M, Minv,
                   consts_truth, minv_truth, wind, act, act_state, Y, X, YR, YRD, E1, E2, W, TAU, D, DH, VIOL,
                   DEM, CMD, POS, UNMET, AIRSPD, POWER, WTRUE):
    """Periods ``k0 .. k1-1`` of simulation._fly_exact with actuators: Controller.step on the
    truth and its air-relative velocity (:func:`_control_actuated`), the record,
    _ActuatorRecord.period (:func:`_truth_actuated`). Returns (status, k): :data:`STATUS`'s
    code, 4 when the monitor declares an actuator failed (the readable loop flies such flights)."""
    scratch = _work()
    work = scratch[4]
    e1, e2, tau, dh, r0, r1, dd = work[2], work[3], work[6], work[7], work[10], work[11], work[16]
    last_air = wind[10]
    qs, qn, total = np.empty(12), np.empty(12), np.empty(6)
    for k in range(k0, k1):
        r = k - row0  # the row of period k in the record arrays (a window of the flight)
        # the truth's air-relative velocity at the last physics step (_ActuatorRecord.air_frd)
        cu, cv, cw = ned_to_frd(q[3], q[4], q[5], (last_air[0], last_air[1], last_air[2]))
        status, ne, unmet = _control_actuated(k, r, dt, q, True, q[6] - cu, q[7] - cv, q[8] - cw, ref, rose, bound, gov,
                                              law_kind, lp, law_tuples, law_state, obs_kind, op, obs_state, consts_nom,
                                              M, Minv, act, act_state, scratch, DEM, CMD)
        if status:
            return status, k
        _disturbance(dist_kind, dist_rows, dist_freq, gust, k * dt, dd)
        for i in range(6):
            Y[r, i], X[r, i], YR[r, i], YRD[r, i] = q[i], q[6 + i], r0[i], r1[i]
            E1[r, i], E2[r, i], W[r, i], TAU[r, i], D[r, i], DH[r, i] = e1[i], e2[i], work[13, i], tau[i], dd[i], dh[i]
        VIOL[r] = ne >= MAX_NORMALIZED_ERROR
        UNMET[r] = unmet
        status = _truth_actuated(k, r, sub, h, q, step_index, CMD[r], True, dist_kind, dist_rows, dist_freq, gust,
                                 consts_truth, minv_truth, wind, act, act_state, scratch, qs, qn, total, POS, AIRSPD,
                                 POWER, WTRUE)
        if status:
            return status, k
    return 0, k1


# -- the sensed composition: SensorSuite, ModelEkf, WindEstimator, simulation._fly_sensed -------
_NONE = -(1 << 62)  # "no step"
# the EKF's integer state (_ekf_args): its step, has an estimate, F's age, F valid, replay from,
# history and inputs kept from, late, fused GNSS, fused AHRS, the first AHRS (step, valid) and
# GNSS (step, valid) outputs, measurements queued. Kinds: AHRS 0, GNSS 1 ('ahrs' < 'gnss').
(_K, _HAS, _F_AGE, _F_OK, _REPLAY, _HIST_MIN, _IN_MIN, _LATE, _FUSED_G, _FUSED_A, _FIRST, _NEW) = (
    0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 14)


def _ekf_add(e, kind, time_ms, values, dt) -> bool:
    """ModelEkf.add: the measurement is queued for the next estimate (False: the queue is full)."""
    ist, new_i, new_v = e[11], e[12], e[13]
    step = int(round(time_ms * 1e-3 / dt))
    if ist[_HAS] == 0:  # no estimate yet: the newest of each kind is the one the filter starts from
        ist[_FIRST + 2 * kind], ist[_FIRST + 2 * kind + 1] = step, 1
        e[14][kind, :] = values
    n = ist[_NEW]
    if n >= new_i.shape[0]:
        return False
    new_i[n, 0], new_i[n, 1], new_i[n, 2] = step, kind, time_ms
    new_v[n, :] = values
    ist[_NEW] = n + 1
    return True


def _ekf_entry(e, s) -> int:
    """hist.setdefault(s, [None, None, []]): the slot of step ``s``."""
    hist_step, hist_nm = e[3], e[6]
    slot = s % hist_step.shape[0]
    if hist_step[slot] != s:
        hist_step[slot] = s
        hist_nm[slot] = 0
    return slot


def _ekf_in_hist(e, s) -> bool:
    hist_step, ist = e[3], e[11]
    return hist_step[s % hist_step.shape[0]] == s and s >= ist[_HIST_MIN]


def _ekf_propagate(e, p, q, P, j):
    """ModelEkf._propagate: the posterior at j to the prior at j + 1 (the F cache as the class keeps it)."""
    W, Q, R_gnss, R_ahrs, relin, use_dist, dt, consts, minv, air_consts, P0 = p
    in_step, in_w, in_air, ist, F = e[7], e[8], e[9], e[11], e[15]
    slot = j % in_step.shape[0]
    if in_step[slot] == j and j >= ist[_IN_MIN]:
        w = in_w[slot]
        has_air = in_air[slot, 0] != 0.0
        wind = (in_air[slot, 1], in_air[slot, 2], in_air[slot, 3])
    else:  # _NO_INPUT: nothing applied, still air
        w = np.zeros(6)
        has_air = False
        wind = (0.0, 0.0, 0.0)
    if ist[_F_OK] == 0 or ist[_F_AGE] >= relin:
        F[:, :] = ekf_transition(consts, minv, air_consts, q, w, has_air, wind, dt)
        ist[_F_AGE], ist[_F_OK] = 0, 1
    ist[_F_AGE] += 1
    return ekf_predict(consts, minv, air_consts, q, w, has_air, wind, dt), ekf_covariance(F, P, Q)


def _ekf_estimate(e, p, k) -> int:
    """ModelEkf.estimate(k) into e's current state; 1 with an estimate, 0 before it has one,
    -1 when a fixed-size buffer overflowed (the readable loop flies such flights)."""
    W, Q, R_gnss, R_ahrs, relin, use_dist, dt, consts, minv, air_consts, P0 = p
    cur_q, cur_P, hist_step, hist_q, hist_P, hist_nm, hist_m, hist_mv, ist, new_i, new_v, first_v = (
        e[0], e[1], e[3], e[4], e[5], e[6], e[16], e[17], e[11], e[12], e[13], e[14])
    if ist[_HAS] == 0:  # _initialize
        if ist[_FIRST + 1] == 0 or ist[_FIRST + 3] == 0:
            return 0
        k0 = ist[_FIRST + 2]
        cur_q[:] = initial_state(first_v[1], first_v[0])
        cur_P[:, :] = P0
        ist[_K], ist[_HAS], ist[_REPLAY] = k0 - 1, 1, k0
        hist_step[:] = -1
        ist[_HIST_MIN] = _NONE
        kept = 0
        for n in range(ist[_NEW]):  # the initializing GNSS output is used; later outputs (and the AHRS at k0) fused
            s_, kind = new_i[n, 0], new_i[n, 1]
            if s_ > k0 or (kind == 0 and s_ == k0):
                new_i[kept, :] = new_i[n, :]
                new_v[kept, :] = new_v[n, :]
                kept += 1
        ist[_NEW] = kept
        slot = _ekf_entry(e, k0)
        hist_q[slot, :] = cur_q
        hist_P[slot, :, :] = cur_P
    oldest = k - W
    start = ist[_REPLAY]
    keep = 0
    for n in range(ist[_NEW]):
        s_ = new_i[n, 0]
        if s_ > k:
            new_i[keep, :] = new_i[n, :]
            new_v[keep, :] = new_v[n, :]
            keep += 1
        elif s_ < oldest or (not _ekf_in_hist(e, s_) and s_ <= ist[_K]):
            ist[_LATE] += 1
        else:
            slot = _ekf_entry(e, s_)
            m = hist_nm[slot]
            if m >= hist_m.shape[1]:
                return -1
            hist_m[slot, m, 0], hist_m[slot, m, 1] = new_i[n, 1], new_i[n, 2]
            hist_mv[slot, m, :] = new_v[n, :]
            hist_nm[slot] = m + 1
            start = s_ if start == _NONE else min(start, s_)
    ist[_NEW] = keep
    ist[_REPLAY] = _NONE
    if start != _NONE and start <= ist[_K]:
        j0 = start
        slot = start % hist_step.shape[0]
        q, P = hist_q[slot].copy(), hist_P[slot].copy()
    elif k == ist[_K]:
        return 1
    else:
        j0 = ist[_K] + 1
        q, P = _ekf_propagate(e, p, cur_q, cur_P, ist[_K])
    for j in range(j0, k + 1):
        if j > j0:
            q, P = _ekf_propagate(e, p, q, P, j - 1)
        slot = _ekf_entry(e, j)
        hist_q[slot, :] = q
        hist_P[slot, :, :] = P
        nm = hist_nm[slot]
        order = np.argsort(hist_m[slot, :nm, 1] * 2 + hist_m[slot, :nm, 0], kind="mergesort")  # by time, then kind
        for o in order:
            z = hist_mv[slot, o].copy()
            if hist_m[slot, o, 0] == 0:
                q, P = ekf_fuse_ahrs(q, P, z, R_ahrs)
                ist[_FUSED_A] += 1
            else:
                q, P = ekf_fuse_gnss(q, P, z, R_gnss)
                ist[_FUSED_G] += 1
    cur_q[:] = q
    cur_P[:, :] = P
    ist[_K] = k
    ist[_HIST_MIN] = oldest  # del hist[s < oldest]; del _input[s < oldest]
    ist[_IN_MIN] = oldest
    return 1


def _ekf_applied(e, k, tau, dh, with_dh, wind_has, wind):
    """ModelEkf.applied(k, τ, δ̂ or None, the wind estimate or None)."""
    in_step, in_w, in_air = e[7], e[8], e[9]
    slot = k % in_step.shape[0]
    in_step[slot] = k
    for i in range(6):
        in_w[slot, i] = tau[i] + dh[i] if with_dh else tau[i]
    in_air[slot, 0] = 1.0 if wind_has else 0.0
    in_air[slot, 1], in_air[slot, 2], in_air[slot, 3] = wind[0], wind[1], wind[2]


def _sense(k, q, sn, sst, e, dt) -> bool:
    """SensorSuite.sample(k, q) and ModelEkf.add of what is delivered at k (GNSS, then AHRS)."""
    (g_every, g_lag, a_every, a_lag, r_every, r_lag, g_white, a_white, r_std, g_a, g_gain, att_a, att_gain, rate_a,
     rate_gain) = sn
    g_ring, a_ring, r_ring, gn, an, rn, sc, bias = sst
    if k % a_every == 0:
        n = an[sc[1]]
        sc[1] += 1
        bias[1, :] = gauss_markov_step(bias[1], att_a, att_gain, n[6:9])
        bias[2, :] = gauss_markov_step(bias[2], rate_a, rate_gain, n[9:])
        a_ring[(k // a_every) % a_ring.shape[0], :] = ahrs_output(q, n, a_white, bias[1], bias[2])
        sc[4] += 1
    if k % g_every == 0:
        n = gn[sc[0]]
        sc[0] += 1
        bias[0, :] = gauss_markov_step(bias[0], g_a, g_gain, n[6:])
        g_ring[(k // g_every) % g_ring.shape[0], :] = gnss_output(q, n, g_white, bias[0])
        sc[3] += 1
    ok = True
    j = k - g_lag
    if j >= 0 and j % g_every == 0:
        ok = _ekf_add(e, 1, int(round(j * dt * 1e3)), g_ring[(j // g_every) % g_ring.shape[0]], dt) and ok
    j = k - a_lag
    if j >= 0 and j % a_every == 0:
        ok = _ekf_add(e, 0, int(round(j * dt * 1e3)), a_ring[(j // a_every) % a_ring.shape[0]], dt) and ok
    return ok


def _air_data(k, ur, vr, wr, sn, sst, dt) -> bool:
    """SensorSuite.air_data(k, air): sample where the unit does; True when an output is delivered at k."""
    r_every, r_lag, r_std = sn[4], sn[5], sn[8]
    r_ring, rn, sc = sst[2], sst[5], sst[6]
    if k % r_every == 0:
        n = rn[sc[2]]
        sc[2] += 1
        r_ring[(k // r_every) % r_ring.shape[0], :] = air_data_output((ur, vr, wr), r_std, n)
    j = k - r_lag
    if j >= 0 and j % r_every == 0:
        sc[5], sc[6], sc[7] = 1, k, int(round(j * dt * 1e3))
        sst[7][3, :] = r_ring[(j // r_every) % r_ring.shape[0]]
        return True
    return False


def _loop_sensed(k0, k1, row0, dt, sub, h, q, step_index, ref, rose, bound, gov, law_kind, lp, law_tuples, law_state,
                 obs_kind, op, obs_state, dist_kind, dist_rows, dist_freq, gust, consts_nom, minv_nom, M, Minv,
                 consts_truth, minv_truth, wind, act, act_state, sn, sst, e, ep, wst, track,
                 Y, X, YR, YRD, E1, E2, W, TAU, D, DH, VIOL, DEM, CMD, POS, UNMET, AIRSPD, POWER, WTRUE, YE, XE):
    """Periods ``k0 .. k1-1`` of simulation._fly_sensed with actuators: the sensors on the truth,
    the EKF, the air data and the wind estimate, Controller.step on the estimate once it exists
    (:func:`_control_actuated`), the record, _ActuatorRecord.period (:func:`_truth_actuated`).
    ``track`` = [tracking, pending air (0/1), its time ms, the start step] and the bound's Ω_0
    at the start. Returns (status, k) as :func:`_loop_actuated`, 5 when a fixed-size buffer of
    the EKF overflowed."""
    scratch = _work()
    work = scratch[4]
    e1, e2, tau, dh, r0, r1, r2, dd = work[2], work[3], work[6], work[7], work[10], work[11], work[12], work[16]
    last_air = wind[10]
    base_rows, use_dist, tc = ep[11], ep[5], ep[12]
    qs, qn, total = np.empty(12), np.empty(12), np.empty(6)
    tr, start_initial = track
    air_v = sst[7][3]
    for k in range(k0, k1):
        r = k - row0  # the row of period k in the record arrays (a window of the flight)
        if not _sense(k, q, sn, sst, e, dt):
            return 5, k
        est = _ekf_estimate(e, ep[:11], k)
        if est < 0:
            return 5, k
        cu, cv, cw = ned_to_frd(q[3], q[4], q[5], (last_air[0], last_air[1], last_air[2]))
        if _air_data(k, q[6] - cu, q[7] - cv, q[8] - cw, sn, sst, dt):
            tr[1], tr[2] = 1, sst[6][7]
        _disturbance(dist_kind, dist_rows, dist_freq, gust, k * dt, dd)
        for i in range(6):
            Y[r, i], X[r, i], D[r, i] = q[i], q[6 + i], dd[i]
        if est == 0:  # no state yet: the controller waits (as the service does)
            t = k * dt
            ok = _any_reference(ref, rose, t, r0, r1, r2)
            if not ok:
                return 3, k
            wl, wdl, wddl = bound_lists(base_rows, t)
            for i in range(6):
                e1[i] = q[i] - r0[i]
            e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
            for i in range(6):
                YR[r, i], YRD[r, i], E1[r, i], E2[r, i], W[r, i], DH[r, i] = r0[i], r1[i], e1[i], np.nan, wl[i], 0.0
                TAU[r, i] = 0.0
                tau[i] = 0.0
            _ekf_applied(e, k, tau, dh, False, wst[0] != 0.0, wst[1:4])
        else:
            qe = e[0]
            if tr[0] == 0:  # Controller.start_tracking(k, ŷ): the bound restarts around the error there
                t = k * dt
                ok = _any_reference(ref, rose, t, r0, r1, r2)
                if not ok:
                    return 3, k
                for i in range(6):
                    e1[i] = qe[i] - r0[i]
                e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
                start_initial[:] = containing_initial(bound[0], e1, 1.25)
                bound[3][:, :] = bound_rows(start_initial, bound[1], bound[2])
                bound[4][0] = k
                gov[4][0], gov[4][1], gov[4][2] = 0.0, 1.0, 0.0
                tr[0], tr[3] = 1, k
            if tr[1] != 0:  # an air-data output arrived: used now (WindEstimator.add)
                dt_w = 0.0 if wst[4] == 0.0 else max(0.0, tr[2] - wst[5]) * 1e-3
                wst[4], wst[5] = 1.0, tr[2]
                w = frd_to_ned(qe[3], qe[4], qe[5], (qe[6] - air_v[0], qe[7] - air_v[1], qe[8] - air_v[2]))
                if wst[0] == 0.0:
                    wst[0], wst[1], wst[2], wst[3] = 1.0, w[0], w[1], w[2]
                else:
                    wst[6] += dt_w
                    a = 1.0 - math.exp(-dt_w / tc)
                    wst[1], wst[2], wst[3] = wst[1] + a * (w[0] - wst[1]), wst[2] + a * (w[1] - wst[2]), \
                        wst[3] + a * (w[2] - wst[3])
                tr[1] = 0
            if sst[6][5] != 0:  # air data delivered once at least: the controller's air from the wind estimate
                cu, cv, cw = ned_to_frd(qe[3], qe[4], qe[5], (wst[1], wst[2], wst[3]))
                status, ne, unmet = _control_actuated(k, r, dt, qe, True, qe[6] - cu, qe[7] - cv, qe[8] - cw, ref,
                                                      rose, bound, gov, law_kind, lp, law_tuples, law_state, obs_kind,
                                                      op, obs_state, consts_nom, M, Minv, act, act_state, scratch,
                                                      DEM, CMD)
            else:
                status, ne, unmet = _control_actuated(k, r, dt, qe, False, 0.0, 0.0, 0.0, ref, rose, bound, gov,
                                                      law_kind, lp, law_tuples, law_state, obs_kind, op, obs_state,
                                                      consts_nom, M, Minv, act, act_state, scratch, DEM, CMD)
            if status:
                return status, k
            for i in range(6):
                YE[r, i], XE[r, i] = qe[i], qe[6 + i]
                YR[r, i], YRD[r, i] = r0[i], r1[i]
                E1[r, i], E2[r, i], W[r, i], DH[r, i], TAU[r, i] = e1[i], e2[i], work[13, i], dh[i], tau[i]
            VIOL[r] = ne >= MAX_NORMALIZED_ERROR
            UNMET[r] = unmet
            _ekf_applied(e, k, tau, dh, use_dist, wst[0] != 0.0, wst[1:4])
        status = _truth_actuated(k, r, sub, h, q, step_index, CMD[r], tr[0] != 0, dist_kind, dist_rows, dist_freq, gust,
                                 consts_truth, minv_truth, wind, act, act_state, scratch, qs, qn, total, POS, AIRSPD,
                                 POWER, WTRUE)
        if status:
            return status, k
    return 0, k1


# -- compiling the shared functions and the loop -------------------------------------------------
_COMPILED: dict = {}
#: readable helpers whose compiled form calls a numba builtin of the same library routine
#: (core/linalg.py says why they round alike)
_NATIVE = {linalg.solve: linalg.solve_compiled}


def _code_names(code) -> set:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _code_names(c)
    return names


def jit(fn):
    """``fn`` compiled by numba (nopython, cached), with every airship_fc function it calls
    replaced by its compiled copy (recursively): the same source, compiled."""
    if fn in _COMPILED:
        return _COMPILED[fn]
    import numba

    table = {}
    for name in _code_names(fn.__code__):
        obj = fn.__globals__.get(name)
        if not (isinstance(obj, types.FunctionType) and obj.__module__.startswith("airship_fc.")):
            continue
        target = _NATIVE.get(obj, obj)
        if target is not fn:  # (co_names holds attribute names too: np.linalg.solve names the helper `solve`)
            table[name] = jit(target)
    g = dict(fn.__globals__)
    g.update(table)
    clone = types.FunctionType(fn.__code__, g, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__qualname__, clone.__module__, clone.__doc__ = fn.__qualname__, fn.__module__, fn.__doc__
    if not _COMPILED:
        numba.config.CACHE_DIR = str(cache_dir())  # before the first cached function is made
    _COMPILED[fn] = numba.njit(cache=True, error_model="numpy")(clone)
    return _COMPILED[fn]


def cache_dir() -> Path:
    """Where the compiled code is kept: ``$NUMBA_CACHE_DIR`` (or ``~/.cache/airship_fc/numba``)
    under a hash of every source a compiled function may come from (core/, sim/, this file).
    numba keys its cache on the source file of each function only, so a function compiled with
    a callee from another file would be loaded stale after that file changed; under the hash,
    changed sources never meet code compiled from the old ones."""
    pkg = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in [Path(__file__).resolve(), *sorted((pkg / "core").glob("*.py")), *sorted((pkg / "sim").glob("*.py"))]:
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    root = os.environ.get("NUMBA_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / \
        "airship_fc" / "numba"
    return Path(root) / h.hexdigest()[:16]


def _law_args(law):
    G = law.gains
    if isinstance(law, FTSSLaw):
        return np.array([G.alpha1, G.p1, G.beta1, G.g1, G.alpha2, G.p2, G.beta2, G.g2, G.nns_epsilon]), None
    if isinstance(law, FTLaw):
        return np.array([G.k_a, G.a, G.k_b, G.b, G.k_c, G.c]), None
    if isinstance(law, SMLaw):
        return np.array([G.c, G.rho, G.k, G.eth]), None
    return np.array([G.ff]), tuple(tuple(float(v) for v in getattr(G, k)) for k in
                                   ("pos_p", "vel_p", "vel_i", "vel_imax", "vel_max"))


def _observer_args(obs):
    G = obs.gains
    if isinstance(obs, PaperFTSDO):
        return np.array([obs._decay, 0.5 * obs._gain, G.k1, G.alpha, G.p, G.beta, G.g, G.nns_epsilon]), np.zeros(43)
    return np.array([G.l1, G.l2, G.l3, G.l4, G.p, G.g, G.nns_epsilon]), np.zeros(19)


def _disturbance_args(dist):
    zero_rows = tuple((0.0, 0.0, 0.0) for _ in range(6))
    gust = np.zeros(9)
    if isinstance(dist, NoDisturbance):
        return 0, zero_rows, 0.0, gust
    if isinstance(dist, GustDisturbance):
        base = dist._base
        rows, freq = (zero_rows, 0.0) if isinstance(base, NoDisturbance) else (base._rows, base.frequency_rad_s)
        gust[:6] = dist.wrench_body
        gust[6:] = dist.start_s, dist.duration_s, dist.ramp_s
        return 1, rows, freq, gust
    return 0, dist._rows, dist.frequency_rad_s, gust


def _announce(loop) -> None:
    """Say so when ``loop`` is about to be compiled (its machine code is not in the cache yet):
    the first flight of its kind on a machine (and after an upgrade) waits for it."""
    if not any(cache_dir().rglob(f"*{loop.__name__}*.nbi")):
        log.info("compiling the %s loop for this version of airship_fc (once: up to 2 min; numba keeps it in %s)",
                 loop.__name__.strip("_").removeprefix("loop_") or "exact", cache_dir())


def _wind_args(field, model):
    """The plant's wind as the loop takes it: (kind 0 still / 1 mean and gusts / 2 with
    turbulence, mean, gust rows, turbulence constants, along, turbulence state, steps taken,
    normals (filled per chunk by :func:`_draw_normals`), their index, the model's air constants,
    the last physics step's air: velocity and acceleration NED, ``plant.air``)."""
    empty = np.zeros((0, 5))
    if field is None:
        return (0, (0.0,) * 11, empty, (0.0,) * 20, (1.0, 0.0), np.zeros(5), np.zeros(1, np.int64), empty,
                np.zeros(1, np.int64), model.air_consts, np.zeros(6))
    gusts = np.array(field.gusts, dtype=float).reshape(-1, 5)
    turbulent = field.coef is not None
    return (2 if turbulent else 1, field.mean, gusts, field.coef if turbulent else (0.0,) * 20, field.along,
            np.array(field.x if turbulent else (0.0,) * 5), np.array([field.step], np.int64), empty,
            np.zeros(1, np.int64), model.air_consts, np.zeros(6))


def _draw_normals(field, wind, periods: int, sub: int) -> tuple:
    """``wind`` with the normals the next ``periods`` control periods consume: one row per
    physics step but the flight's first (WindField.at_step advances from the second on)."""
    if wind[0] != 2:
        return wind
    rows = periods * sub - (1 if int(wind[6][0]) == 0 else 0)
    return wind[:7] + (field.take_normals(rows), np.zeros(1, np.int64)) + wind[9:]


def fly_exact(ctrl, plant, n, sub, dt, out, violation, progress=None, every=1) -> None:
    """:func:`airship_fc.simulation._fly_exact`, compiled: fills ``out`` and ``violation`` the
    same way (``plant.q`` and its step counter are advanced; the controller object is not)."""
    _announce(_loop)
    loop = jit(_loop)
    law_p, law_t = _law_args(ctrl.law)
    obs_p, obs_state = _observer_args(ctrl.observer)
    kind, rows, freq, gust = _disturbance_args(plant.disturbance)
    ref = ctrl.reference
    rose = np.array([ref.A, ref.w1, ref.w2, ref.h0, ref.climb])
    nominal, truth = ctrl.model, plant.model
    q = np.array(plant.q, dtype=float)
    step_index = np.array([plant.step_index], dtype=np.int64)
    law_state = np.zeros(8)
    if law_t is None:
        law_t = ((0.0,) * 6,) * 5
    arrays = tuple(out[k] for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "disturbance",
                                    "delta_hat"))
    wind = _wind_args(plant.wind, truth)
    k = 0
    chunk = n if progress is None else max(1, every)  # the loop reports progress between its calls
    if wind[0] == 2:
        chunk = min(chunk, 20_000)  # the turbulence's normals are drawn per chunk (5 floats per physics step)
    while k < n:
        stop = min(n, k + chunk)
        wind = _draw_normals(plant.wind, wind, stop - k, sub)
        status, at = loop(k, stop, dt, sub, plant.physics_dt, q, step_index, rose, ctrl.bound.rows,
                          ctrl.bound_origin_k, LAW_CODES[type(ctrl.law)], law_p, law_t, law_state,
                          OBSERVER_CODES[type(ctrl.observer)], obs_p, obs_state, kind, rows, freq, gust,
                          nominal.consts, nominal.minv_flat, nominal.M, nominal.M_inv, truth.consts, truth.minv_flat,
                          wind, *arrays, violation)
        plant.q, plant.step_index = q.copy(), int(step_index[0])
        if plant.wind is not None:  # the field where the compiled loop left it
            plant.wind.step = int(wind[6][0])
            if wind[0] == 2:
                plant.wind.x = tuple(wind[5].tolist())
        _raise_for(status, at, dt, ctrl, plant, q)
        k = stop
        if progress is not None:
            progress(k, n)


def _reference_args(reference):
    """(kind, breaks, pieces, t0, t1, heading, wind north, wind east) of a SplineTrajectory
    (kind 0, placeholders, for the rose)."""
    if not isinstance(reference, SplineTrajectory):
        return 0, np.zeros(2), np.zeros((1, 4, 3, 6)), 0.0, 0.0, 0.0, 0.0, 0.0
    kind = 3 if reference.wind is not None else (2 if reference.heading_rad is not None else 1)
    wind = reference.wind or (0.0, 0.0, 0.0)
    return (kind, np.array(reference.breaks), np.array(reference.coef), reference.t0, reference.t1,
            reference.heading_rad or 0.0, float(wind[0]), float(wind[1]))


def _actuation_args(act):
    acts, alloc = act.actuators, act.allocator
    props, fins = acts._unit_columns()
    thrust_index, i = [], 0
    for p in acts.propellers:
        thrust_index.append(i)
        i += 2 if p.vectored else 1
    group = np.zeros(acts.n_commands, dtype=np.int64)
    for g, name in enumerate(acts.names):
        for c in acts.command_index(name):
            group[c] = g
    return (props, fins, 0.5 * acts.air_density_kg_m3, alloc.scale, alloc.lo.copy(), alloc.hi.copy(),
            alloc.axis_weights, alloc.damping, alloc.tolerance, bool(alloc.vectored), alloc.tilt_every, acts.layout,
            alloc._prop_vi, alloc._prop_ci, alloc._thrust_lo.copy(), alloc._thrust_hi.copy(), alloc._fin_v,
            alloc._fin_c, act.predicted.lo, act.predicted.hi, act.predicted._tau, act.predicted._rate,
            np.array(thrust_index, dtype=np.int64),
            np.array([[p.diameter_m, p.figure_of_merit, p.motor_efficiency] for p in acts.propellers]).reshape(-1, 3),
            acts.air_density_kg_m3, np.array(act._tol), group, len(acts.names), act.fault_periods)


def _actuated_args(ctrl, vehicle) -> tuple:
    """What the actuated and the sensed loops take alike: the reference, the bound (base Ω_0,
    Ω_t, λ, rows in force, origin), the governor, the law and observer with their states, the
    disturbance, the models, the truth's state, the wind, the actuation and its state."""
    plant, act, gov = vehicle.plant, ctrl.actuation, ctrl.governor
    law_p, law_t = _law_args(ctrl.law)
    obs_p, obs_state = _observer_args(ctrl.observer)
    ref = ctrl.reference
    rose = np.array([ref.A, ref.w1, ref.w2, ref.h0, ref.climb]) if isinstance(ref, RoseTrajectory) else np.zeros(5)
    base = ctrl.base_bound
    bound = (np.array(base.initial), np.array(base.final), np.array(base.decay_rate_per_s), np.array(ctrl.bound.rows),
             np.array([ctrl.bound_origin_k], dtype=np.int64))
    gov_args = (gov is not None, 2.0 if gov is None else gov.time_constant_s, 0.5 if gov is None else gov.threshold,
                0.95 if gov is None else gov.rearm_at, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    nominal, truth = ctrl.model, plant.model
    nv, nc = act.actuators.n_virtual, act.actuators.n_commands
    n2 = len(act.actuators.propellers) + len(act.actuators.fins)
    act_state = (act.predicted.positions.copy(), vehicle.state.positions.copy(), np.zeros(nv), np.zeros(n2),
                 np.zeros(nc), np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, vehicle.airspeed_m_s]),
                 np.zeros(len(act.actuators.names), dtype=np.int64))
    return (_reference_args(ref), rose, bound, gov_args, LAW_CODES[type(ctrl.law)], law_p,
            ((0.0,) * 6,) * 5 if law_t is None else law_t, np.zeros(8), OBSERVER_CODES[type(ctrl.observer)], obs_p,
            obs_state, *_disturbance_args(plant.disturbance), nominal.consts, nominal.minv_flat, nominal.M,
            nominal.M_inv, truth.consts, truth.minv_flat), _wind_args(plant.wind, truth), _actuation_args(act), act_state


def _raise_for(status: int, at: int, dt: float, ctrl, plant, q) -> None:
    """The readable code's error for a loop's status (nothing for 0)."""
    from airship_fc.sim.plant import PlantError

    if status in (4, 5):
        raise NeedsReadable(f"{STATUS[status]} at t = {at * dt:.2f} s")
    if status == 1:
        raise PlantError(f"plant state became non-finite at t = {plant.t:.3f} s")
    if status == 2:
        raise PlantError(f"pitch {math.degrees(q[4]):.1f}° at t = {plant.t:.3f} s: beyond the model's "
                         f"Euler-angle domain (|pitch| < {math.degrees(MAX_PITCH_RAD):.0f}°)")
    if status == 3:
        ctrl.reference.evaluate(at * dt)  # raises the readable ScenarioError


def _write_back(ctrl, vehicle, bound, gov_args, act_state) -> None:
    """The actuation's counters, the actuators and the governor where the readable loop leaves them."""
    act, gov = ctrl.actuation, ctrl.governor
    st = act_state[5]
    act.periods, act.unmet_periods = act.periods + int(st[4]), act.unmet_periods + int(st[5])
    act.predicted.positions = act_state[0].copy()
    vehicle.state.positions = act_state[1].copy()
    vehicle.airspeed_m_s = float(st[6])
    if gov is not None:
        g = gov_args[4]
        gov.s, gov.sigma, gov.held_s, gov.rearms = float(g[0]), float(g[1]), float(g[2]), gov.rearms + int(g[3])


def _fly_chunks(loop, n, sub, dt, ctrl, plant, q, step_index, progress, every, chunk_args, window=None,
                on_window=None) -> None:
    """Run ``loop`` over the flight in chunks (progress between them, the wind's and the sensors'
    normals drawn per chunk by ``chunk_args(k, stop)``, which returns the loop's arguments after
    the truth's state ``q`` and ``step_index``); the plant follows after each. With ``window``,
    the record arrays hold ``window`` periods: each chunk of up to that many periods fills them
    from row 0, and ``on_window(k, stop)`` takes the periods ``k .. stop-1`` before the next."""
    k = 0
    chunk = min(n if progress is None else max(1, every), 20_000)
    if window is not None:
        chunk = min(chunk, window)
    while k < n:
        stop = min(n, k + chunk)
        status, at = loop(k, stop, 0 if window is None else k, dt, sub, plant.physics_dt, q, step_index,
                          *chunk_args(k, stop))
        plant.q, plant.step_index = q.copy(), int(step_index[0])
        _raise_for(status, at, dt, ctrl, plant, q)
        if on_window is not None:
            on_window(k, stop)
        k = stop
        if progress is not None:
            progress(k, n)


def fly_actuated(ctrl, vehicle, rec, n, sub, dt, out, violation, progress=None, every=1, window=None,
                 on_window=None) -> None:
    """simulation._fly_exact with actuators (``rec`` its _ActuatorRecord), compiled: fills
    ``out``, ``violation`` and the record's arrays the same way, and leaves the plant, the
    actuation's counters and the governor's where the readable loop would. Raises
    :class:`NeedsReadable` if the fault monitor declares an actuator failed."""
    plant = vehicle.plant
    _announce(_loop_actuated)
    loop = jit(_loop_actuated)
    common, wind, act_args, act_state = _actuated_args(ctrl, vehicle)
    q = np.array(plant.q, dtype=float)
    step_index = np.array([plant.step_index], dtype=np.int64)
    arrays = tuple(out[k] for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "disturbance",
                                    "delta_hat"))
    records = (rec.demand, rec.commands, rec.positions, rec.unmet, rec.airspeed, rec.power, rec.wrench)
    state = [wind]

    def chunk_args(k, stop):
        state[0] = _draw_normals(plant.wind, state[0], stop - k, sub)
        return (*common, state[0], act_args, act_state, *arrays, violation, *records)

    _fly_chunks(loop, n, sub, dt, ctrl, plant, q, step_index, progress, every, chunk_args, window, on_window)
    _write_back(ctrl, vehicle, common[2], common[3], act_state)


def _sensor_args(suite):
    """The suite's constants and state as :func:`_sense` takes them (the Gauss–Markov states as
    the Python suite left them at its construction)."""
    def ring(lag, every, width):
        return np.zeros((lag // every + 2, width))

    sp = suite.spec
    sn = (suite.gnss_every, suite.gnss_lag, suite.ahrs_every, suite.ahrs_lag, suite.air_every, suite.air_lag,
          np.array(suite._gnss_white), np.array(suite._ahrs_white), np.array(sp.air_data.velocity_std_m_s, dtype=float),
          suite._pos_bias.a, suite._pos_bias.gain, suite._att_bias.a, suite._att_bias.gain, suite._rate_bias.a,
          suite._rate_bias.gain)
    bias = np.zeros((4, 3))  # position, attitude, rate biases; the newest air-data output
    bias[0], bias[1], bias[2] = suite._pos_bias.value, suite._att_bias.value, suite._rate_bias.value
    sst = (ring(suite.gnss_lag, suite.gnss_every, 6), ring(suite.ahrs_lag, suite.ahrs_every, 6),
           ring(suite.air_lag, suite.air_every, 3), np.zeros((0, 9)), np.zeros((0, 12)), np.zeros((0, 3)),
           np.zeros(8, dtype=np.int64), bias)
    return sn, sst


def _draw_sensor_normals(suite, sst, k0, k1):
    """sst with the normals of the samples in periods k0 .. k1-1, from each unit's own generator."""
    def count(every):
        return (k1 - 1) // every - (k0 - 1) // every if k0 > 0 else (k1 - 1) // every + 1

    gn = suite._gnss_rng.standard_normal((count(suite.gnss_every), 9))
    an = suite._ahrs_rng.standard_normal((count(suite.ahrs_every), 12))
    rn = suite._air_rng.standard_normal((count(suite.air_every), 3))
    sc = sst[6]
    sc[0] = sc[1] = sc[2] = 0
    return sst[:3] + (gn, an, rn) + sst[6:]


def _ekf_args(ekf, base_rows):
    spec = ekf.spec
    W = ekf.window
    C = W + 64
    m = ekf.model
    P0 = np.diag(np.concatenate([np.diag(ekf.R_gnss)[:3], np.diag(ekf.R_ahrs)[:3], np.diag(ekf.R_gnss)[3:],
                                 np.diag(ekf.R_ahrs)[3:]]))
    ep = (W, ekf.Q, ekf.R_gnss, ekf.R_ahrs, spec.relinearize_steps, bool(spec.use_disturbance_estimate), ekf.dt,
          m.consts, m.minv_flat, m.air_consts, P0, base_rows, 10.0)
    ist = np.zeros(15, dtype=np.int64)
    ist[_REPLAY], ist[_HIST_MIN], ist[_IN_MIN], ist[_K] = _NONE, _NONE, _NONE, _NONE
    e = (np.zeros(12), np.zeros((12, 12)), np.zeros(1), np.full(C, -1, dtype=np.int64), np.zeros((C, 12)),
         np.zeros((C, 12, 12)), np.zeros(C, dtype=np.int64), np.full(C, _NONE, dtype=np.int64), np.zeros((C, 6)),
         np.zeros((C, 4)), np.zeros(1), ist, np.zeros((16, 3), dtype=np.int64), np.zeros((16, 6)), np.zeros((2, 6)),
         np.zeros((12, 12)), np.zeros((C, 4, 2), dtype=np.int64), np.zeros((C, 4, 6)))
    return e, ep


def fly_sensed(scenario, ctrl, vehicle, rec, estimator, n, sub, dt, out, violation, progress=None, every=1,
               window=None, on_window=None) -> dict:
    """simulation._fly_sensed with actuators and the EKF, compiled: fills ``out``, ``violation``
    and the record's arrays the same way and returns what it returns (with ``window``: arrays
    of that many periods, each window handed to ``on_window`` as :func:`_fly_chunks` says).
    Raises :class:`NeedsReadable` where only the readable loop goes on (an actuator declared
    failed, a buffer of the EKF full)."""
    plant, base = vehicle.plant, ctrl.base_bound
    suite = scenario.sensors.suite(dt)
    _announce(_loop_sensed)
    loop = jit(_loop_sensed)
    common, wind, act_args, act_state = _actuated_args(ctrl, vehicle)
    q = np.array(plant.q, dtype=float)
    step_index = np.array([plant.step_index], dtype=np.int64)
    rows = n if window is None else window
    y_est, x_est = np.full((rows, 6), np.nan), np.full((rows, 6), np.nan)
    arrays = tuple(out[k] for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "disturbance",
                                    "delta_hat"))
    records = (rec.demand, rec.commands, rec.positions, rec.unmet, rec.airspeed, rec.power, rec.wrench, y_est, x_est)
    sn, sst = _sensor_args(suite)
    e, ep = _ekf_args(estimator, np.array(base.rows))
    wst = np.zeros(7)
    track = (np.zeros(4, dtype=np.int64), np.zeros(6))
    state = [wind, sst]

    def chunk_args(k, stop):
        state[0] = _draw_normals(plant.wind, state[0], stop - k, sub)
        state[1] = _draw_sensor_normals(suite, state[1], k, stop)
        return (*common, state[0], act_args, act_state, sn, state[1], e, ep, wst, track, *arrays, violation,
                *records)

    _fly_chunks(loop, n, sub, dt, ctrl, plant, q, step_index, progress, every, chunk_args, window,
                lambda k, stop: on_window(k, stop, y_est, x_est) if on_window is not None else None)
    _write_back(ctrl, vehicle, common[2], common[3], act_state)
    tr, start_initial = track
    schedule = None
    if tr[0]:
        schedule = {"start_s": int(tr[3]) * dt, "initial": start_initial.tolist(), "final": list(base.final),
                    "decay_rate_per_s": list(base.decay_rate_per_s)}
    ist, sc = e[11], state[1][6]
    info = {"kind": scenario.estimator.kind, "late_measurements": int(ist[_LATE]),
            "produced": {"gnss": int(sc[3]), "ahrs": int(sc[4])}}
    return {"y_est": y_est, "x_est": x_est, "estimator": info, "schedule": schedule}
