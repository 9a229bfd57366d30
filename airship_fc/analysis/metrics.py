"""Metrics of a flight (docs/metrics.md defines each one) and the body-velocity errors.

Inputs are the named arrays of a :class:`~airship_fc.simulation.SimulationResult`; no
metric depends on how the flight was produced (in-process, SITL, replayed log).
"""

from __future__ import annotations

import math

import numpy as np

from airship_fc.analysis.actuator_health import actuator_health
from airship_fc.core.bounds import PrescribedBound
from airship_fc.core.kinematics import rot_gamma_inv, rot_zeta

#: A component has converged once |e_i| stays at or below this fraction of |e_i(0)|.
CONVERGENCE_FRACTION = 0.05
#: A component has settled once |e_i| / ϖ_i stays at or below this to the end (robust to noise).
SETTLE_FRACTION = 0.5
COMPONENTS = ("north", "east", "down", "roll", "pitch", "yaw")


def convergence_times(t: np.ndarray, err: np.ndarray, fraction: float = CONVERGENCE_FRACTION) -> list[float | None]:
    """Per component, the first time after which ``|err_i| ≤ fraction·|err_i(0)|`` holds to the end.

    ``None`` where the error is outside that band at the last sample. A component whose
    initial error is 0 counts as converged at t[0] if it stays exactly 0, else like any other.
    """
    out: list[float | None] = []
    for i in range(err.shape[1]):
        a = np.abs(err[:, i])
        thr = fraction * a[0]
        outside = np.nonzero(a > thr)[0]
        if outside.size == 0:
            out.append(float(t[0]))
        elif outside[-1] == a.size - 1:
            out.append(None)
        else:
            out.append(float(t[outside[-1] + 1]))
    return out


def body_velocity_error(y: np.ndarray, x: np.ndarray, y_ref: np.ndarray, y_ref_dot: np.ndarray) -> np.ndarray:
    """``x - x_c`` (n, 6) with ``x_c = [R_ζ(γ_c)ᵀ ζ̇_c; R_γ(γ_c)⁻¹ γ̇_c]`` (eq. 19): body FRD m/s, rad/s."""
    out = np.empty_like(x)
    for k in range(x.shape[0]):
        phi, theta, psi = y_ref[k, 3:]
        out[k, :3] = x[k, :3] - rot_zeta(phi, theta, psi).T @ y_ref_dot[k, :3]
        out[k, 3:] = x[k, 3:] - rot_gamma_inv(phi, theta) @ y_ref_dot[k, 3:]
    return out


def _rms(a: np.ndarray) -> list[float]:
    if a.shape[0] == 0:
        return [float("nan")] * a.shape[1]
    return [float(v) for v in np.sqrt(np.mean(a * a, axis=0))]


def _tracking(t: np.ndarray, e1: np.ndarray, varpi: np.ndarray) -> dict:
    """The error metrics of one error history ``e1`` (n, 6) against its bound ``varpi``."""
    norm = np.abs(e1) / varpi
    conv = convergence_times(t, e1)
    known = [c for c in conv if c is not None]
    if len(known) == len(conv) and known and np.mean(known) > 0:
        spread = (max(known) - min(known)) / float(np.mean(known))
    else:
        spread = None
    settle = _settled(t, norm)
    sk = [c for c in settle if c is not None]
    settle_spread = ((max(sk) - min(sk)) / float(np.mean(sk)) if len(sk) == len(settle) and sk and np.mean(sk) > 0
                     else None)
    t_conv = max(known) if len(known) == len(conv) and known else None
    after = t >= t_conv if t_conv is not None else np.zeros(t.shape, bool)
    return {"max_normalized_error": float(norm.max()),
            "bound_violations": int(np.count_nonzero((norm >= 1.0).any(axis=1))),
            "convergence_time_s": conv, "convergence_spread": spread, "steady_rms": _rms(e1[after]),
            "settle_time_s": settle, "settle_spread": settle_spread, "error_rms": _rms(e1),
            "after": after}


def _settled(t: np.ndarray, norm: np.ndarray) -> list[float | None]:
    """Per component, the first time after which |e_i|/ϖ_i ≤ SETTLE_FRACTION holds to the end."""
    out = []
    for i in range(norm.shape[1]):
        outside = np.nonzero(norm[:, i] > SETTLE_FRACTION)[0]
        if outside.size == 0:
            out.append(float(t[0]))
        elif outside[-1] == norm.shape[0] - 1:
            out.append(None)
        else:
            out.append(float(t[outside[-1] + 1]))
    return out


def schedule_varpi(t: np.ndarray, schedule: dict) -> np.ndarray:
    """The schedule's ``ϖ(t)`` (n, 6), eq. (32) from ``schedule["start_s"]`` on (NaN before):
    the bound as the scenario prescribes it, never restarted or held (the bound the controller
    flew with, ``varpi``, may be either: docs/metrics.md)."""
    bound = PrescribedBound(schedule["initial"], schedule["final"], schedule["decay_rate_per_s"])
    age = t - float(schedule["start_s"])
    w = bound.evaluate_array(np.maximum(age, 0.0))
    w[age < -1e-9] = np.nan
    return w


#: the window before a schedule violation its context is judged over (s)
CONTEXT_S = 10.0


def schedule_metrics(t: np.ndarray, e1: np.ndarray, schedule: dict, unmet=None, est_err=None) -> dict:
    """The error ``e1`` (n, 6) against the schedule (:func:`schedule_varpi`), from its start:
    the largest |e_i|/ϖ_i, the samples at or past 1, the first time one is; per component the
    largest |e_i|/ϖ_i and its first violation; and, at the first violation, its context
    (``schedule_violation``: the component, the share of the :data:`CONTEXT_S` before it in which
    the allocation was short, given ``unmet`` (n,), and the estimate's error on that component
    then, given ``est_err`` (n, 6) estimate − truth)."""
    w = schedule_varpi(t, schedule)
    on = np.isfinite(w).all(axis=1)
    norm = np.abs(e1[on]) / w[on]
    if norm.shape[0] == 0:
        return {"schedule_max_normalized_error": None, "schedule_violations": None, "schedule_first_violation_s": None,
                "schedule_axis_max_normalized_error": None, "schedule_axis_first_violation_s": None,
                "schedule_worst_axis": None, "schedule_violation": None}
    tt = t[on]
    bad_axis = norm >= 1.0
    bad = bad_axis.any(axis=1)
    first = [float(tt[np.argmax(bad_axis[:, i])]) if bad_axis[:, i].any() else None for i in range(6)]
    out = {"schedule_max_normalized_error": float(norm.max()), "schedule_violations": int(np.count_nonzero(bad)),
           "schedule_first_violation_s": float(tt[bad][0]) if bad.any() else None,
           "schedule_axis_max_normalized_error": [float(v) for v in norm.max(axis=0)],
           "schedule_axis_first_violation_s": first,
           "schedule_worst_axis": COMPONENTS[int(np.argmax(norm.max(axis=0)))], "schedule_violation": None}
    if bad.any():
        k = int(np.argmax(bad))
        axis = int(np.argmax(norm[k]))
        ctx = {"time_s": float(tt[k]), "axis": COMPONENTS[axis], "normalized_error": float(norm[k, axis])}
        before = (tt > tt[k] - CONTEXT_S) & (tt <= tt[k])
        if unmet is not None:
            ctx["allocation_short_fraction"] = float(np.mean(np.asarray(unmet)[on][before]))
        if est_err is not None:
            err = np.asarray(est_err)[on]
            ctx["estimate_error"] = float(err[k, axis]) if np.isfinite(err[k, axis]) else None
            ctx["estimate_error_bound_fraction"] = (float(abs(err[k, axis]) / w[on][k, axis])
                                                    if np.isfinite(err[k, axis]) else None)
        out["schedule_violation"] = ctx
    return out


def estimator_errors(r) -> np.ndarray:
    """``[y_est − y, x_est − x]`` (n, 12), angles wrapped; rows before the first estimate NaN."""
    e = np.concatenate([r.y_est - r.y, r.x_est - r.x], axis=1)
    e[:, 3:6] = (e[:, 3:6] + math.pi) % (2 * math.pi) - math.pi
    return e


def compute_metrics(r) -> dict:
    """The metrics.json entry of one flight ``r`` (a SimulationResult or anything with its
    arrays). Tracking is judged against the truth (``e1_true``); with an estimate in the loop
    the controller's own view is under ``estimate``."""
    truth = _tracking(r.t, r.e1_true, r.varpi)
    after = truth.pop("after")
    est_err = r.disturbance - r.delta_hat
    peak = np.abs(r.disturbance).max(axis=0)
    est_rms = _rms(est_err[after])
    wall = float(r.meta.get("wall_time_s", float("nan")))
    duration = float(r.t[-1] - r.t[0]) + (float(r.t[1] - r.t[0]) if r.t.size > 1 else 0.0)
    increments = np.diff(r.wrench, axis=0)
    out = {
        "law": r.meta.get("law"),
        "observer": r.meta.get("observer"),
        "duration_s": duration,
        "judged_against": "truth",
        **truth,
        **({} if r.meta.get("schedule") is None else
           schedule_metrics(r.t, r.e1_true, r.meta["schedule"], getattr(r, "unmet", None),
                            None if getattr(r, "y_est", None) is None else estimator_errors(r)[:, :6])),
        "law_reported_violations": int(np.count_nonzero(r.violation)),
        "estimation_error_rms": est_rms,
        "estimation_error_relative": [
            (v / p if p > 0 else float("nan")) for v, p in zip(est_rms, peak.tolist())
        ],
        "control_rms": _rms(r.wrench),
        "control_peak": [float(v) for v in np.abs(r.wrench).max(axis=0)],
        "control_increment_rms": _rms(increments),
        "wall_time_s": wall,
        "realtime_factor": duration / wall if wall > 0 else None,
    }
    if getattr(r, "unmet", None) is not None:
        dt = float(r.t[1] - r.t[0]) if r.t.size > 1 else 0.0
        out["saturation_fraction"] = float(np.mean(r.unmet))
        out["electric_energy_j"] = float(np.sum(r.power_w) * dt)
        out["control_abs_integral"] = [float(v) for v in np.sum(np.abs(r.wrench), axis=0) * dt]
        out["actuators"] = r.meta.get("actuators")
        act = r.meta.get("actuators") or {}
        out["actuator_health"] = actuator_health(r.t, r.commands, r.positions, r.power_w, act.get("commands", []),
                                                 act.get("limits"))
    if getattr(r, "y_est", None) is not None:
        view = _tracking(r.t, r.e1, r.varpi)
        view.pop("after")
        out["estimate"] = view
        e = estimator_errors(r)
        ok = np.isfinite(e).all(axis=1)
        out["estimator_error_rms"] = _rms(e[ok])
        out["estimator_error_max"] = [float(v) for v in np.abs(e[ok]).max(axis=0)] if ok.any() else None
        out["estimator"] = r.meta.get("estimator")
    return out


def json_safe(obj):
    """Replace NaN/inf by None so that metrics.json is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj
