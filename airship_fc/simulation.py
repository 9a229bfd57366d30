"""Lockstep simulation in one process: the SITL truth plant and the controller, step by step.

Control at a fixed period (``1/control_rate_hz``) from an integer step counter, zero-order
hold of τ over each period, RK4 physics at an integer multiple of the control rate. Returns
a :class:`SimulationResult` of named arrays (also saved as a documented ``.npz``).
"""

from __future__ import annotations

import json
import time
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from airship_fc.core.estimator import WindEstimator
from airship_fc.core.kinematics import wrap_angle
from airship_fc.scenario import Scenario, build_actuated_plant, build_controller, build_estimator, build_plant


@dataclass
class SimulationResult:
    """Time series of one run, one row per control step k (time ``t = k·dt``).

    ``t`` (n,) s; ``y`` (n, 6) NED position m + roll/pitch/yaw rad; ``x`` (n, 6) body FRD
    velocity m/s + body rates rad/s; ``y_ref``, ``y_ref_dot`` (n, 6) the reference and its
    rate; ``e1`` (n, 6) tracking error (m, rad), ``e2`` (n, 6) its rate (m/s, rad/s);
    ``varpi`` (n, 6) the bound ϖ(t); ``wrench`` (n, 6) body FRD τ in N, N·m held over
    [t, t+dt); ``disturbance`` (n, 6) true δ(t) (N, N·m); ``delta_hat`` (n, 6) its estimate;
    ``violation`` (n,) bool, law reported |e1| ≥ ϖ. ``meta``: law, observer, scenario, rates,
    ``wall_time_s``.

    ``y``, ``x`` are the truth. With sensors, the controller sees an estimate: ``y_est``,
    ``x_est`` (n, 6) are what it used and ``e1``, ``e2``, ``violation`` its view of the
    tracking; without sensors they are None (the controller saw the truth). Before the
    estimator has its first state (the sensors' first outputs are still in flight) the
    controller does not run: the wrench is zero, ``e1`` the truth's error and ``y_est`` NaN;
    with its first state it starts tracking there (the bound restarts around its error, as in
    the service).

    With actuators (docs/model.md "Actuators"): ``wrench`` is what the true actuators applied
    (the mean over each period), ``demand`` (n, 6) what the law asked for, ``commands`` and
    ``positions`` (n, n_commands) the allocation's commands and the true actuator positions at
    the start of each period (N, rad; ``meta["actuators"]["commands"]`` names the columns),
    ``unmet`` (n,) the allocation left an axis unmet, ``airspeed`` (n,) the true airspeed m/s,
    ``power_w`` (n,) the propellers' electric power (momentum theory); otherwise None.
    """

    t: np.ndarray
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
    meta: dict = field(default_factory=dict)
    y_est: np.ndarray | None = None
    x_est: np.ndarray | None = None
    demand: np.ndarray | None = None
    commands: np.ndarray | None = None
    positions: np.ndarray | None = None
    unmet: np.ndarray | None = None
    airspeed: np.ndarray | None = None
    power_w: np.ndarray | None = None

    ARRAYS = ("t", "y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "disturbance", "delta_hat",
              "violation")
    OPTIONAL = ("y_est", "x_est", "demand", "commands", "positions", "unmet", "airspeed", "power_w")

    @property
    def e1_true(self) -> np.ndarray:
        """The truth's tracking error y − y_c (angles wrapped): ``e1`` when there is no estimate."""
        if self.y_est is None:
            return self.e1
        e = self.y - self.y_ref
        e[:, 3:] = wrap_angle(e[:, 3:])
        return e

    def save_npz(self, path: str | Path) -> None:
        """An ``.npz`` (``numpy.load`` reads it), each array deflated at zlib level 1 only if
        its first 256 KiB shrink below 80 %: the slowly varying columns (``t``, ``varpi``, the
        flags) shrink to a fifth, the states and wrenches (full float64 mantissas) would shrink
        by 5-15 % at ~110 MB/s and are stored. 2513 s paper flight: 99 MB in 0.45 s, against
        85 MB in 2.6 s deflating everything (docs/performance.md)."""
        arrays = {k: getattr(self, k) for k in self.ARRAYS + self.OPTIONAL if getattr(self, k) is not None}
        arrays["meta"] = np.array(json.dumps(self.meta))
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")  # as numpy.savez names it
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as z:
            for key, a in arrays.items():
                a = np.asanyarray(a)
                z.compression = zipfile.ZIP_DEFLATED if _deflates(a) else zipfile.ZIP_STORED
                with z.open(key + ".npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, a, allow_pickle=False)

    @classmethod
    def load_npz(cls, path: str | Path) -> "SimulationResult":
        with np.load(path) as z:
            return cls(**{k: z[k] for k in cls.ARRAYS}, **{k: z[k] for k in cls.OPTIONAL if k in z.files},
                       meta=json.loads(str(z["meta"])))


def _deflates(a: np.ndarray, samples: int = 4, sample_bytes: int = 1 << 16, ratio: float = 0.8) -> bool:
    """Whether deflating ``a`` is worth its time: ``samples`` slices of ``sample_bytes``
    spread over it shrink below ``ratio`` at zlib level 1 (a flight's columns change character
    along it: the bound decays, then holds)."""
    flat = a.reshape(-1)
    if a.dtype.kind not in "biufc" or a.nbytes <= samples * sample_bytes:
        return True
    width = sample_bytes // a.itemsize
    starts = np.linspace(0, flat.size - width, samples).astype(int)
    head = b"".join(np.ascontiguousarray(flat[i:i + width]).tobytes() for i in starts)
    return len(zlib.compress(head, 1)) < ratio * len(head)


ENGINES = ("auto", "compiled", "python")


def simulate(scenario: Scenario, law: str | None = None, observer: str | None = None,
             duration_s: float | None = None,
             progress: Callable[[int, int], None] | None = None, engine: str = "auto") -> SimulationResult:
    """Fly ``scenario`` in lockstep; ``progress(k, n)`` is called about 200 times.

    ``engine``: ``"python"`` the readable loop; ``"compiled"`` the compiled one
    (:mod:`airship_fc.compiled`: numba, exact-state flights, in still air or wind; anything else is an
    error); ``"auto"`` (default) the compiled loop where it applies and numba is installed, the
    readable one otherwise. Both give the same flight (tests/test_compiled.py);
    ``meta["engine"]`` says which flew."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    scenario, law, observer, ctrl, plant, vehicle = _flight(scenario, law, observer, duration_s)
    n = scenario.n_steps
    sub = scenario.substeps
    dt = scenario.control_dt
    out = {k: np.empty((n, 6)) for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench",
                                         "disturbance", "delta_hat")}
    violation = np.zeros(n, dtype=bool)
    dist = scenario.disturbance.wrench_list
    every = max(1, n // 200)
    wall0 = time.perf_counter()
    rec = None if vehicle is None else _ActuatorRecord(n, ctrl, vehicle)
    used = "compiled" if _compiled_applies(engine, scenario, ctrl, plant, vehicle) else "python"
    if scenario.sensors is None:
        schedule = _schedule(ctrl.bound, 0.0)
        if used == "compiled":
            from airship_fc import compiled

            try:
                if rec is None:
                    compiled.fly_exact(ctrl, plant, n, sub, dt, out, violation, progress, every)
                else:
                    compiled.fly_actuated(ctrl, vehicle, rec, n, sub, dt, out, violation, progress, every)
            except compiled.NeedsReadable:  # the flight again from its start, readably (same result)
                return simulate(scenario, law, observer, None, progress, "python")
        else:
            _fly_exact(ctrl, plant, n, sub, dt, dist, out, violation, progress, every, rec)
        estimated = {}
    else:
        if used == "compiled":
            from airship_fc import compiled

            try:
                estimated = compiled.fly_sensed(scenario, ctrl, vehicle, rec, build_estimator(scenario), n, sub, dt,
                                                out, violation, progress, every)
            except compiled.NeedsReadable:  # the flight again from its start, readably (same result)
                return simulate(scenario, law, observer, None, progress, "python")
        else:
            estimated = _fly_sensed(scenario, ctrl, plant, n, sub, dt, dist, out, violation, progress, every, rec)
        schedule = estimated.pop("schedule")
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(n, n)
    meta = {
        "law": law,
        "observer": observer,
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "control_rate_hz": scenario.control_rate_hz,
        "physics_rate_hz": scenario.physics_rate_hz,
        "duration_s": n * dt,
        "wall_time_s": wall,
        "schedule": schedule,
        "engine": used,
    }
    if estimated:
        meta["estimator"] = estimated.pop("estimator")
    extra = {}
    if rec is not None:
        extra, meta["actuators"] = rec.finish(out)
    return SimulationResult(t=np.arange(n) * dt, violation=violation, meta=meta, **out, **estimated, **extra)


def fly_windows(scenario: Scenario, on_window: Callable[[int, dict], None], law: str | None = None,
                observer: str | None = None, duration_s: float | None = None, window_s: float = 600.0,
                progress: Callable[[int, int], None] | None = None) -> dict:
    """Fly ``scenario`` as :func:`simulate` does, in memory bounded by ``window_s``: the record
    is ``window_s`` long, and ``on_window(k0, rows)`` is handed each window's rows (periods
    ``k0 ..``, the arrays :class:`SimulationResult` names; views, valid until it returns) before
    the next window overwrites them. The same flight as :func:`simulate` (the compiled loop, bit
    for bit; tests/test_simlog.py). For flights with actuators, which the compiled loop flies;
    returns the flight's ``meta``."""
    scenario, law, observer, ctrl, plant, vehicle = _flight(scenario, law, observer, duration_s)
    if vehicle is None:
        raise ValueError("flying in windows needs a scenario with [actuators] (the paper's flight fits in memory: "
                         "use simulate)")
    _compiled_applies("compiled", scenario, ctrl, plant, vehicle)
    from airship_fc import compiled

    n, sub, dt = scenario.n_steps, scenario.substeps, scenario.control_dt
    m = min(n, max(1, round(window_s / dt)))
    out = {k: np.empty((m, 6)) for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench",
                                         "disturbance", "delta_hat")}
    violation = np.zeros(m, dtype=bool)
    rec = _ActuatorRecord(m, ctrl, vehicle)

    def window(k, stop, y_est=None, x_est=None):
        j = stop - k
        rows = {name: a[:j] for name, a in out.items()} | {
            "violation": violation[:j], "demand": rec.demand[:j], "commands": rec.commands[:j],
            "positions": rec.positions[:j], "unmet": rec.unmet[:j], "airspeed": rec.airspeed[:j],
            "power_w": rec.power[:j], "wrench": rec.wrench[:j]}
        if y_est is not None:
            rows["y_est"], rows["x_est"] = y_est[:j], x_est[:j]
        on_window(k, rows)

    every = max(1, n // 200)
    wall0 = time.perf_counter()
    if scenario.sensors is None:
        compiled.fly_actuated(ctrl, vehicle, rec, n, sub, dt, out, violation, progress, every, m, window)
        schedule = _schedule(ctrl.bound, 0.0)
        estimator = None
    else:
        info = compiled.fly_sensed(scenario, ctrl, vehicle, rec, build_estimator(scenario), n, sub, dt, out,
                                   violation, progress, every, m, window)
        schedule, estimator = info["schedule"], info["estimator"]
    meta = {"law": law, "observer": observer, "scenario": scenario.name, "scenario_source": scenario.source,
            "control_rate_hz": scenario.control_rate_hz, "physics_rate_hz": scenario.physics_rate_hz,
            "duration_s": n * dt, "wall_time_s": time.perf_counter() - wall0, "schedule": schedule,
            "engine": "compiled", "window_s": m * dt, "actuators": {"commands": list(vehicle.actuators.command_names)}}
    if estimator is not None:
        meta["estimator"] = estimator
    return meta


def _flight(scenario: Scenario, law: str | None, observer: str | None, duration_s: float | None) -> tuple:
    """What a flight is made of: the scenario (with ``duration_s``), its law and observer (the
    scenario's unless given), the controller, the truth plant and its actuated vehicle (None)."""
    if duration_s is not None:
        scenario = scenario.with_overrides(duration_s=duration_s)
    law = law or scenario.law
    observer = observer or scenario.observer
    plant = build_plant(scenario)
    return (scenario, law, observer, build_controller(scenario, law, observer), plant,
            build_actuated_plant(scenario, plant))


def _compiled_applies(engine: str, scenario, ctrl, plant, vehicle) -> bool:
    if engine == "python":
        return False
    from airship_fc import compiled

    why = compiled.unsupported(scenario, ctrl, plant, vehicle)
    if why is None and compiled.available():
        return True
    if engine == "compiled":
        raise ValueError(f"the compiled loop cannot fly this flight: {why or 'numba is not installed'}")
    return False


def _schedule(bound, start_s: float) -> dict:
    """The bound schedule a flight is judged against (docs/metrics.md): the bound the
    controller starts tracking with, from ``start_s`` on, as if it were never restarted or held."""
    return {"start_s": start_s, "initial": list(bound.initial), "final": list(bound.final),
            "decay_rate_per_s": list(bound.decay_rate_per_s)}


class _ActuatorRecord:
    """Drives the truth actuators with the controller's commands and records them (actuated
    flights only): :meth:`period` replaces ``plant.advance(tau, sub)``."""

    def __init__(self, n: int, ctrl, vehicle):
        nc = vehicle.actuators.n_commands
        self.ctrl, self.vehicle = ctrl, vehicle
        self.demand = np.zeros((n, 6))
        self.commands = np.zeros((n, nc))
        self.positions = np.zeros((n, nc))
        self.unmet = np.zeros(n, dtype=bool)
        self.airspeed = np.zeros(n)
        self.power = np.zeros(n)
        self.wrench = np.zeros((n, 6))
        self.events: list = []
        #: the controller's wind (NED m/s) for the re-check after a failure: the estimate with
        #: sensors, the truth without
        self.wind_ned = lambda: None if vehicle.plant.air is None else vehicle.plant.air[0]

    def air_frd(self) -> tuple:
        return self.vehicle.air_frd()

    def period(self, k: int, tracking: bool, sub: int, dt: float) -> None:
        ctrl, veh = self.ctrl, self.vehicle
        act = ctrl.actuation
        self.positions[k] = veh.positions
        self.airspeed[k] = veh.airspeed_m_s
        self.power[k] = veh.actuators.electric_power_w(veh.positions)
        if tracking:
            self.demand[k] = ctrl.ctx.demand
            self.commands[k] = act.commands
            self.unmet[k] = bool(act.unmet)
        # before tracking the commands stay zero (the vehicle holds zero thrust, centred surfaces)
        veh.advance(self.commands[k], sub)
        self.wrench[k] = veh.wrench
        if tracking:
            for name in act.report(k, veh.positions):
                t = round((k + 1) * dt, 6)
                self.events.append((t, f"detected: {act.events[-1][1]}"))
                check = ctrl.recheck(k + 1, self.wind_ned())
                self.events.append((t, ("bounds still achievable: " if check.feasible else
                                        "CANNOT hold the bound schedule, flying on best effort: ") + check.describe()))

    def finish(self, out: dict) -> tuple[dict, dict]:
        out["wrench"] = self.wrench
        act, veh = self.ctrl.actuation, self.vehicle
        gov = self.ctrl.governor
        meta = {"commands": list(veh.actuators.command_names),
                "faults": [[round(t, 6), text] for t, text in veh.fault_log],
                "events": [[t, text] for t, text in self.events],
                "failed": dict(act.failed),
                "allocation_calls": act.periods,
                "bound_time_held_s": 0.0 if gov is None else gov.held_s,
                "rearms": 0 if gov is None else gov.rearms}
        return {"demand": self.demand, "commands": self.commands, "positions": self.positions,
                "unmet": self.unmet, "airspeed": self.airspeed, "power_w": self.power}, meta


def _fly_exact(ctrl, plant, n, sub, dt, dist, out, violation, progress, every, rec=None) -> None:
    """The paper's loop: the controller sees the true state at every step (and, with
    actuators, the true airspeed)."""
    ctx = ctrl.ctx
    Y, X, YR, YRD, E1, E2, W, TAU, D, DH = (out[k] for k in ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi",
                                                            "wrench", "disturbance", "delta_hat"))
    step, advance = ctrl.step, plant.advance
    for k in range(n):
        q = plant.q
        y, x = q[:6], q[6:]
        tau = step(k, y, x) if rec is None else step(k, y, x, rec.air_frd())
        Y[k] = y
        X[k] = x
        ref = ctx.ref
        YR[k] = ref[0]
        YRD[k] = ref[1]
        E1[k] = ctx.e1
        E2[k] = ctx.e2
        W[k] = ctx.varpi
        TAU[k] = tau
        D[k] = dist(k * dt)
        DH[k] = ctrl.delta_hat
        violation[k] = ctx.violation
        if rec is None:
            advance(tau, sub)
        else:
            rec.period(k, True, sub, dt)
        if progress is not None and k % every == 0:
            progress(k, n)


def _fly_sensed(scenario, ctrl, plant, n, sub, dt, dist, out, violation, progress, every, rec=None) -> dict:
    """Truth -> sensors -> estimator -> controller, each step; returns the estimates."""
    suite = scenario.sensors.suite(dt)
    estimator = build_estimator(scenario)
    wind = WindEstimator()
    pending_air = None
    if rec is not None:
        rec.wind_ned = lambda: wind.wind_ned
    ctx = ctrl.ctx
    y_est, x_est = np.full((n, 6), np.nan), np.full((n, 6), np.nan)
    zero = np.zeros(6)
    tracking = False
    schedule = None
    for k in range(n):
        q = plant.q
        for m in suite.sample(k, q):
            estimator.add(m)
        est = estimator.estimate(k)
        air = None if rec is None else suite.air_data(k, rec.air_frd())
        if air is not None and suite.air_delivered_step == k:
            pending_air = (suite.air_delivered_time_ms, air)
        out["y"][k], out["x"][k] = q[:6], q[6:]
        out["disturbance"][k] = dist(k * dt)
        if est is None:  # no state yet: the controller waits (as the service does)
            tau = zero
            ref = ctrl.reference.evaluate(k * dt)
            e1 = q[:6] - ref[0]
            e1[3:] = wrap_angle(e1[3:])
            out["y_ref"][k], out["y_ref_dot"][k], out["e1"][k] = ref[0], ref[1], e1
            out["e2"][k] = np.nan
            out["varpi"][k] = ctrl.bound.evaluate(k * dt)[0]
            out["delta_hat"][k] = zero
        else:
            if not tracking:  # the controller takes over with its first state (as the service does)
                ctrl.start_tracking(k, est[0])
                tracking = True
                schedule = _schedule(ctrl.bound, k * dt)
            if pending_air is not None:  # an air-data output arrived: used now (as the service does)
                wind.add(pending_air[0], est[0], est[1], pending_air[1])
                pending_air = None
            tau = ctrl.step(k, est[0], est[1], None if air is None else wind.air_frd(est[0], est[1]))
            y_est[k], x_est[k] = est
            out["y_ref"][k], out["y_ref_dot"][k] = ctx.ref[0], ctx.ref[1]
            out["e1"][k], out["e2"][k], out["varpi"][k] = ctx.e1, ctx.e2, ctx.varpi
            out["delta_hat"][k] = ctrl.delta_hat
            violation[k] = ctx.violation
        out["wrench"][k] = tau
        estimator.applied(k, tau, None if est is None else ctrl.delta_hat, wind.wind_ned)
        if rec is None:
            plant.advance(tau, sub)
        else:
            rec.period(k, tracking, sub, dt)
        if progress is not None and k % every == 0:
            progress(k, n)
    info = {"kind": scenario.estimator.kind, "late_measurements": estimator.late,
            "produced": dict(suite.produced)}
    return {"y_est": y_est, "x_est": x_est, "estimator": info, "schedule": schedule}
