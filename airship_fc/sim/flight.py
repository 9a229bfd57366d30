"""A simulated flight's periods, composed once: the truth (the plant, or the plant behind its
actuators), the sensors and the estimator, the controller's step, the record of each period.

:func:`fly_periods` is what :func:`airship_fc.simulation.simulate` runs, as it is (the readable
engine) or compiled by numba (``airship_fc.compiled``): one function, two executions, the same
flight. It works on the parts' records (:class:`FlightRecord`), so the objects the flight was
built from (controller, plant, estimator, sensors) are where it leaves them.

What the loop cannot do itself it stops for and reports: an actuator declared failed
(:data:`FAILED`: the caller tells, re-checks and goes on from the next period), a reference
undefined at a period (:data:`REFERENCE`), the truth leaving the model's domain.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from airship_fc.core.actuation import actuators_off_prediction
from airship_fc.core.bounds import bound_lists
from airship_fc.core.ekf import OVERFLOW as EKF_OVERFLOW
from airship_fc.core.ekf import ekf_add, ekf_applied, ekf_estimate
from airship_fc.core.ekf_rings import EkfRecord
from airship_fc.core.kinematics import wrap_angle
from airship_fc.core.laws import MPC
from airship_fc.core.mpc import plan_due
from airship_fc.core.reference import ReferenceRecord, reference_rows
from airship_fc.core.step import ControllerRecord, StepWork, restart_bound, step_parts
from airship_fc.core.wind_estimate import WindEstimateRecord, air_relative, wind_estimate_add
from airship_fc.sim.actuated_plant import ActuatedRecord, actuated_period, air_relative_truth, electric_power
from airship_fc.sim.disturbance import disturbance_at
from airship_fc.sim.plant import PlantRecord, plant_period
from airship_fc.sim.sensors import SensorRecord, sense, sense_air

#: what :func:`fly_periods` returns besides 0 (done), with the period it stopped at:
#: the plant's NON_FINITE (1) and PITCH (2), and (PLAN: the law's plan is due, after the period)
REFERENCE, FAILED, OVERFLOW, PLAN = 3, 4, 5, 6


class FlightRecord(NamedTuple):
    """One flight's parts as records: the control period ``dt`` and physics steps per period
    ``substeps``; the controller and its reference; the truth's plant and, when
    ``actuated``, its actuators; when ``sensed``, the sensors, the estimator and the wind
    estimate; the bound schedule's ``base_rows`` (what the record shows before tracking
    starts); and the flight's own state: tracking started (at ``start_step``, with the bound's
    Ω_0 ``start_initial``), an air-data output waiting for the controller, the actuators the
    monitor declared failed in the last period."""

    dt: float
    substeps: int
    controller: ControllerRecord
    reference: ReferenceRecord
    plant: PlantRecord
    actuated: bool
    truth: ActuatedRecord
    sensed: bool
    sensors: SensorRecord
    estimator: EkfRecord
    wind: WindEstimateRecord
    base_rows: np.ndarray
    tracking: np.ndarray  # (1,) bool
    start_step: np.ndarray  # (1,)
    start_initial: np.ndarray  # (6,)
    pending_air: np.ndarray  # (1,) bool
    newly_failed: np.ndarray  # (n_actuators,) bool


class FlightRows(NamedTuple):
    """The record of the periods flown (one row per period; a window of the flight: row
    ``k - row0``). As :class:`~airship_fc.simulation.SimulationResult` names them; the
    actuated and sensed ones empty when the flight has none."""

    y: np.ndarray
    x: np.ndarray
    y_ref: np.ndarray
    y_ref_dot: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    varpi: np.ndarray
    wrench: np.ndarray
    disturbance: np.ndarray
    delta_hat: np.ndarray
    violation: np.ndarray
    demand: np.ndarray
    commands: np.ndarray
    positions: np.ndarray
    unmet: np.ndarray
    airspeed: np.ndarray
    power_w: np.ndarray
    y_est: np.ndarray
    x_est: np.ndarray


def _take_over(B, G, ref, y, k: int, tracking, start_step, start_initial) -> None:
    """The controller takes over with its first state estimate ``y`` at period ``k`` (as the
    service does): the bound restarted around the error, the flight's tracking started."""
    e1 = np.empty(6)
    for i in range(6):
        e1[i] = y[i] - ref[0, i]
    e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
    restart_bound(B, G, k, e1)
    tracking[0], start_step[0] = True, k
    start_initial[:] = B.start_initial


def _record_waiting(rows: FlightRows, r: int, q, ref, w) -> None:
    """Row ``r`` of a period before the estimator has a state: the controller waits (as the
    service does), the record shows the truth's error against the scenario's reference and the
    bound schedule ``w``."""
    e1, varpi = rows.e1[r], rows.varpi[r]
    for i in range(6):
        e1[i] = q[i] - ref[0, i]
        varpi[i] = w[i]
    e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
    rows.y_ref[r, :] = ref[0]
    rows.y_ref_dot[r, :] = ref[1]
    rows.e2[r, :] = np.nan
    rows.delta_hat[r, :] = 0.0
    rows.wrench[r, :] = 0.0


def _record_control(rows: FlightRows, r: int, W: StepWork, violation: bool) -> None:
    """Row ``r`` of a period the controller flew: what its step computed."""
    y_ref, y_ref_dot, e1, e2, varpi, dh, wrench = rows.y_ref[r], rows.y_ref_dot[r], rows.e1[r], rows.e2[r], \
        rows.varpi[r], rows.delta_hat[r], rows.wrench[r]
    ref, w_e1, w_e2, w_varpi, w_dh, w_tau = W.ref, W.e1, W.e2, W.varpi, W.delta_hat, W.tau
    for i in range(6):
        y_ref[i], y_ref_dot[i], e1[i], e2[i] = ref[0, i], ref[1, i], w_e1[i], w_e2[i]
        varpi[i], dh[i], wrench[i] = w_varpi[i], w_dh[i], w_tau[i]
    rows.violation[r] = violation


def fly_periods(k0: int, k1: int, row0: int, F: FlightRecord, rows: FlightRows) -> tuple[int, int]:
    """Periods ``k0 .. k1-1`` of the flight: (0, k1) when done, else (the status, the period it
    stopped at): :data:`FAILED` and :data:`PLAN` after period k is complete (go on from k + 1),
    the others before it is (the plant's NON_FINITE and PITCH, :data:`REFERENCE`, :data:`OVERFLOW`).

    A period: the sensors sample the truth and the estimator fuses what came (a sensed flight);
    the controller steps on the truth or, once the estimator has a state, on the estimate, with
    the air data that came (through the wind estimate) or the truth's air; its wrench goes to
    the plant, or its commands to the actuators and the plant behind them, whose positions the
    actuation's monitor compares with its prediction."""
    # Every part taken out of the flight's record here, once, and each function handed only
    # the part it works on: compiled, a record that stays alive across a branch costs two
    # atomic reference counts per array it holds, on every call (docs/performance.md).
    dt, substeps, sensed, actuated, reference, base_rows = F.dt, F.substeps, F.sensed, F.actuated, F.reference, \
        F.base_rows
    tracking, start_step, start_initial, pending_air, newly_failed = F.tracking, F.start_step, F.start_initial, \
        F.pending_air, F.newly_failed
    C, plant, A, S, E, wind = F.controller, F.plant, F.truth, F.sensors, F.estimator, F.wind
    M, B, G, law, observer, lim, act, W, fl, V, T = C.model, C.bound, C.governor, C.law, C.observer, C.limiter, \
        C.actuation, C.work, C.flags, C.vane, C.trim
    q, disturbance, eq, ref, tau, dh = plant.q, plant.disturbance, E.q, W.ref, W.tau, W.delta_hat
    out_kind, out_time_ms, out_values, air_time_ms, air, has_air = S.out_kind, S.out_time_ms, S.out_values, \
        S.air_time_ms, S.air, S.has_air
    positions, wind_has, wind_ned = A.actuators.positions, wind.has, wind.wind
    plans, plan_period, law_t, t_plan, planned = law.kind == MPC, law.mpc.period_s, law.state.t_prev, \
        law.state.t_plan, law.state.planned
    for k in range(k0, k1):
        r = k - row0
        have = True
        if sensed:
            n = sense(S, k, q)
            for i in range(n):
                if not ekf_add(E, out_kind[i], out_time_ms[i], out_values[i]):
                    return OVERFLOW, k
            status = ekf_estimate(E, k)
            if status == EKF_OVERFLOW:
                return OVERFLOW, k
            have = status == 1
        ur, vr, wr = air_relative_truth(plant) if actuated else (0.0, 0.0, 0.0)  # the truth's, last physics step
        if sensed and actuated and sense_air(S, k, (ur, vr, wr)):
            pending_air[0] = True
        disturbance_at(disturbance, k * dt, rows.disturbance[r])
        rows.y[r, :] = q[:6]
        rows.x[r, :] = q[6:]
        if reference_rows(reference, k * dt, ref):
            return REFERENCE, k
        if have:  # the controller's period, on the truth (exact state) or on the estimate
            y, x = (eq[:6], eq[6:12]) if sensed else (q[:6], q[6:])
            if sensed and not tracking[0]:
                _take_over(B, G, ref, y, k, tracking, start_step, start_initial)
            air_known = actuated
            if sensed:
                if pending_air[0]:  # an air-data output arrived: used now (as the service does)
                    wind_estimate_add(wind, air_time_ms[0], y, x, air)
                    pending_air[0] = False
                air_known = has_air[0]
                if air_known:
                    ur, vr, wr = air_relative(wind, y, x)
            step_parts(C.dt, M, B, G, law, observer, lim, act, W, fl, V, T, k, y, x, air_known, ur, vr, wr)
            _record_control(rows, r, W, fl.violation[0])
            if sensed:
                rows.y_est[r, :] = y
                rows.x_est[r, :] = x
                ekf_applied(E, k, tau, dh, True, wind_has[0], wind_ned)
            if actuated:
                rows.demand[r, :] = W.demand
                rows.unmet[r] = fl.saturated[0]
        else:  # no state estimate yet
            w, _, _ = bound_lists(base_rows, k * dt)
            _record_waiting(rows, r, q, ref, w)
            tau[:] = 0.0
            ekf_applied(E, k, tau, dh, False, wind_has[0], wind_ned)
        tracking_now = have and (tracking[0] or not sensed)
        if actuated:
            rows.positions[r, :] = positions
            rows.airspeed[r], rows.power_w[r] = A.airspeed[0], electric_power(A)
            if tracking_now:
                rows.commands[r, :] = act.commands
            # before tracking the commands stay zero (the vehicle holds zero thrust, centred surfaces)
            status = actuated_period(A, rows.commands[r], substeps)
            if status:
                return status, k
            rows.wrench[r, :] = A.wrench
            if tracking_now and actuators_off_prediction(act, positions, newly_failed):
                return FAILED, k
        else:
            status = plant_period(plant, tau, substeps)
            if status:
                return status, k
        if plans and have and plan_due(plan_period, law_t[0], t_plan[0], planned[0]):
            return PLAN, k
    return 0, k1
