"""Lockstep simulation in one process: the SITL truth plant and the controller, step by step.

Control at a fixed period (``1/control_rate_hz``) from an integer step counter, zero-order
hold of τ over each period, RK4 physics at an integer multiple of the control rate. Returns
a :class:`SimulationResult` of named arrays (also saved as a documented ``.npz``).

The periods are :func:`airship_fc.sim.flight.fly_periods`, run as it is (``engine="python"``)
or compiled (``airship_fc.compiled``); this module builds the flight (:func:`airship_fc.build.
build_flight`), runs the loop in chunks (progress between them, the noise drawn per chunk),
tells what the loop stops for (an actuator declared failed: re-checked, then on), and makes
the result.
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

from airship_fc.build import Flight, build_flight
from airship_fc.core.kinematics import wrap_angle
from airship_fc.scenario import Scenario
from airship_fc.sim import flight as loop_codes
from airship_fc.sim.flight import fly_periods
from airship_fc.sim.plant import raise_for_plant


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
CHUNK = 20_000  # periods per call of the loop at most (the noise of a chunk is drawn before it)
_SIX = ("y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "disturbance", "delta_hat")


def _loop(engine: str):
    """The loop function: readable, or compiled when ``engine`` asks (or "auto" finds numba)."""
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine == "python":
        return fly_periods, "python"
    from airship_fc import compiled

    if not compiled.available():
        if engine == "compiled":
            raise ValueError("the compiled loop needs numba (pip install numba, the 'fast' extra)")
        return fly_periods, "python"
    return compiled.flight_loop(), "compiled"


def fly(flight: Flight, rows, n: int, loop, progress=None, every: int = 1, window: int | None = None,
        on_window=None) -> list:
    """Fly ``n`` periods of ``flight`` with ``loop`` into ``rows`` (with ``window``, rows of that
    many periods, handed to ``on_window(k, stop)`` as each is full); returns the actuator events
    as (t s, text)."""
    events = []
    k = 0
    chunk = min(n if progress is None else max(1, every), CHUNK)
    if window is not None:
        chunk = min(chunk, window)
    while k < n:
        stop = min(n, k + chunk)
        F = flight.record(k, stop)
        start = k
        while start < stop:
            status, at = loop(start, stop, 0 if window is None else k, F, rows)
            if status == loop_codes.FAILED:
                events += _failed(flight, at)
                start = at + 1
                continue
            if status == loop_codes.PLAN:
                flight.controller.plan_if_due()
                start = at + 1
                continue
            if status:
                _raise_for(status, at, flight)
            start = stop
        if on_window is not None:
            on_window(k, stop)
        k = stop
        if progress is not None:
            progress(k, n)
    return events


def _failed(flight: Flight, k: int) -> list:
    """The actuators the monitor declared failed in period ``k``: held in the prediction and
    the allocation, and whether the schedule is still achievable with the others."""
    ctrl, act, veh = flight.controller, flight.controller.actuation, flight.vehicle
    out = []
    for name in flight.newly_failed:
        act.declare_failed(k, name, veh.positions)
        t = round((k + 1) * flight.scenario.control_dt, 6)
        out.append((t, f"detected: {act.events[-1][1]}"))
        wind = flight.wind.wind_ned if flight.wind is not None else (None if veh.plant.air is None else veh.plant.air[0])
        check = ctrl.recheck(k + 1, wind)
        out.append((t, ("bounds still achievable: " if check.feasible else
                        "CANNOT hold the bound schedule, flying on best effort: ") + check.describe()))
    return out


def _raise_for(status: int, k: int, flight: Flight) -> None:
    """The readable error of the loop's status at period ``k``."""
    if status == loop_codes.REFERENCE:
        flight.controller.reference.evaluate(k * flight.scenario.control_dt)  # raises the ScenarioError
    if status == loop_codes.OVERFLOW:
        raise RuntimeError(f"the estimator's rings overflowed at t = {k * flight.scenario.control_dt:.2f} s")
    raise_for_plant(status, flight.plant)


def _meta(flight: Flight, n: int, wall: float, engine: str, events) -> dict:
    sc = flight.scenario
    meta = {"law": flight.law, "observer": flight.observer, "scenario": sc.name, "scenario_source": sc.source,
            "control_rate_hz": sc.control_rate_hz, "physics_rate_hz": sc.physics_rate_hz,
            "duration_s": n * sc.control_dt, "wall_time_s": wall, "schedule": _schedule(flight), "engine": engine}
    if flight.estimator is not None:
        meta["estimator"] = {"kind": sc.estimator.kind, "late_measurements": flight.estimator.late,
                             "produced": dict(flight.suite.produced)}
    planner = getattr(flight.controller.law, "planner", None)
    if planner is not None:
        meta["mpc"] = planner.summary()
    if flight.vehicle is not None:
        act, gov, veh = flight.controller.actuation, flight.controller.governor, flight.vehicle
        lo, hi = veh.actuators.command_limits()
        meta["actuators"] = {"commands": list(veh.actuators.command_names), "limits": [lo.tolist(), hi.tolist()],
                             "faults": [[round(t, 6), text] for t, text in veh.fault_log],
                             "events": [[t, text] for t, text in events], "failed": dict(act.failed),
                             "allocation_calls": act.periods, "bound_time_held_s": 0.0 if gov is None else gov.held_s,
                             "rearms": 0 if gov is None else gov.rearms}
    return meta


def _schedule(flight: Flight) -> dict | None:
    """The bound schedule a flight is judged against (docs/metrics.md): the bound the
    controller starts tracking with, from when it does, as if it were never restarted or held
    (a sensed flight's controller takes over with the estimator's first state; None if never)."""
    base = flight.scenario.bound
    if flight.suite is None:
        start_s, initial = 0.0, list(base.initial)
    else:
        start = flight.tracking_start
        if start is None:
            return None
        start_s, initial = start[0] * flight.scenario.control_dt, start[1]
    return {"start_s": start_s, "initial": initial, "final": list(base.final),
            "decay_rate_per_s": list(base.decay_rate_per_s)}


def _result(flight: Flight, rows, n: int, meta: dict) -> SimulationResult:
    extra = {}
    if flight.vehicle is not None:
        extra = {k: getattr(rows, k) for k in ("demand", "commands", "positions", "unmet", "airspeed", "power_w")}
    if flight.suite is not None:
        extra.update(y_est=rows.y_est, x_est=rows.x_est)
    return SimulationResult(t=np.arange(n) * flight.scenario.control_dt, violation=rows.violation, meta=meta,
                            **{k: getattr(rows, k) for k in _SIX}, **extra)


def simulate(scenario: Scenario, law: str | None = None, observer: str | None = None,
             duration_s: float | None = None,
             progress: Callable[[int, int], None] | None = None, engine: str = "auto") -> SimulationResult:
    """Fly ``scenario`` in lockstep; ``progress(k, n)`` is called about 200 times.

    ``engine``: ``"python"`` the loop as written; ``"compiled"`` the same loop compiled
    (:mod:`airship_fc.compiled`: numba; an error without it); ``"auto"`` (default) compiled
    when numba is installed. Both give the same flight (tests/test_compiled.py);
    ``meta["engine"]`` says which flew."""
    loop, used = _loop(engine)
    flight = build_flight(scenario, law, observer, duration_s)
    n = flight.scenario.n_steps
    rows = flight.rows(n)
    wall0 = time.perf_counter()
    events = fly(flight, rows, n, loop, progress, max(1, n // 200))
    wall = time.perf_counter() - wall0
    if progress is not None:
        progress(n, n)
    return _result(flight, rows, n, _meta(flight, n, wall, used, events))


def fly_windows(scenario: Scenario, on_window: Callable[[int, dict], None], law: str | None = None,
                observer: str | None = None, duration_s: float | None = None, window_s: float = 600.0,
                progress: Callable[[int, int], None] | None = None) -> dict:
    """Fly ``scenario`` as :func:`simulate` does, in memory bounded by ``window_s``: the record
    is ``window_s`` long, and ``on_window(k0, rows)`` is handed each window's rows (periods
    ``k0 ..``, the arrays :class:`SimulationResult` names; views, valid until it returns) before
    the next window overwrites them. The same flight as :func:`simulate` (bit for bit;
    tests/test_simlog.py); returns the flight's ``meta``."""
    loop, used = _loop("auto")
    flight = build_flight(scenario, law, observer, duration_s)
    sc = flight.scenario
    n, dt = sc.n_steps, sc.control_dt
    m = min(n, max(1, round(window_s / dt)))
    rows = flight.rows(m)
    names = _SIX + ("violation",) + (("demand", "commands", "positions", "unmet", "airspeed", "power_w")
                                     if flight.vehicle is not None else ()) + \
        (("y_est", "x_est") if flight.suite is not None else ())

    def window(k, stop):
        j = stop - k
        on_window(k, {name: getattr(rows, name)[:j] for name in names})

    wall0 = time.perf_counter()
    events = fly(flight, rows, n, loop, progress, max(1, n // 200), m, window)
    meta = _meta(flight, n, time.perf_counter() - wall0, used, events)
    meta["window_s"] = m * dt
    return meta
