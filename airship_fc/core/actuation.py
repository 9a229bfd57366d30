"""The controller's side of the actuators: allocate, predict what is delivered, watch for faults.

Each control period :func:`actuation_apply` shares the law's demanded wrench among the
actuators (:func:`~airship_fc.core.allocation.allocate`), steps the controller's model of the
actuators (:class:`~airship_fc.core.actuator_dynamics.ActuatorState`, the same dynamics the SITL
integrates) toward the commands, and returns the wrench those actuators deliver over the
period: the *achieved* wrench, which the observer is fed (docs/decisions.md §17). It is the one
composition of that period: :meth:`Actuation.apply` and the control step (``core.step``,
readable and compiled) call it on an :class:`ActuationRecord`.

:meth:`Actuation.report` takes the positions the vehicle reports (ESC and servo telemetry;
the SITL's ACTUATOR_OUTPUT_STATUS) and compares them with the prediction
(:func:`actuators_off_prediction`): an actuator that is off by more than ``fault_fraction`` of
its range for ``fault_periods`` periods in a row is declared failed — held where it is reported
in both the prediction and the allocation, so the others take its share — and an event says so
(``events``: (step, text) pairs a service turns into STATUSTEXT and telemetry events).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airship_fc.core.actuator_dynamics import ActuatorRecord, ActuatorState, actuators_step
from airship_fc.core.actuator_set import AXES, ActuatorSet, actuator_wrench, virtual_inputs
from airship_fc.core.allocation import Allocator, AllocatorRecord, allocate


class ActuationRecord(NamedTuple):
    """The actuation as the control step takes it: ``on`` (False: no actuators, the rest
    unused), the allocator and the predicted actuators, the period ``dt``; its last period's
    ``commands``, the ``miss`` ed axes and the counters; the fault monitor's tolerance per
    command, each command's actuator ``group``, the periods in a row ``suspects`` (per actuator)
    and the ``failed`` actuators."""

    on: bool
    allocator: AllocatorRecord
    predicted: ActuatorRecord
    dt: float
    commands: np.ndarray
    miss: np.ndarray  # (6,) bool
    periods: np.ndarray  # (1,) int
    unmet_periods: np.ndarray  # (1,) int
    tol: np.ndarray
    group: np.ndarray  # (n_commands,) int
    fault_periods: int
    suspects: np.ndarray  # (n_actuators,) int
    failed: np.ndarray  # (n_actuators,) bool


def actuation_off() -> ActuationRecord:
    """The record of no actuation (a controller that commands a wrench): ``on`` False, empty."""
    e, b, i = np.zeros(0), np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64)
    ei, eb = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.bool_)
    alloc = AllocatorRecord(np.zeros((6, 0)), np.zeros((6, 0)), 0.0, e, e, e, np.ones(6), 0.0, e, 0.0, 1, False,
                            (ei, e, e, e, e), ei, ei, e, e, 0, 0, e, b, e, b, e, b, i, 0.0, e, b)
    return ActuationRecord(False, alloc, ActuatorRecord(e, e, e, e, e, eb, e), 0.0, e, np.zeros(6, dtype=np.bool_), i,
                           i, e, ei, 1, ei, eb)


def actuation_apply(a: ActuationRecord, tau, airspeed_m_s: float, achieved) -> bool:
    """Allocate ``tau`` (6,) at airspeed V_a, step the predicted actuators toward the commands,
    and write into ``achieved`` the mean of what they deliver at the start and at the end of the
    period (their thrust lags and tilts slew within it); returns whether an axis was missed."""
    # the parts taken out once, before any branch (docs/performance.md)
    al, pred, a_miss, a_commands, periods, unmet_periods, dt = a.allocator, a.predicted, a.miss, a.commands, \
        a.periods, a.unmet_periods, a.dt
    props, fins, q_half, vectored, positions = al.props, al.fins, al.q_half, al.layout[0], pred.positions
    commands, _, _, miss, _ = allocate(al, tau, airspeed_m_s, positions, al.vectored)
    qd = q_half * airspeed_m_s * airspeed_m_s
    before = actuator_wrench(props, fins, virtual_inputs(positions, vectored), qd)
    actuators_step(pred, commands, dt)
    after = actuator_wrench(props, fins, virtual_inputs(positions, vectored), qd)
    unmet = False
    for i in range(6):
        achieved[i] = 0.5 * (before[i] + after[i])
        a_miss[i] = miss[i]
        unmet = unmet or miss[i]
    a_commands[:] = commands
    periods[0] += 1
    if unmet:
        unmet_periods[0] += 1
    return unmet


def actuators_off_prediction(a: ActuationRecord, reported, newly_failed) -> bool:
    """One period of the fault monitor against the prediction now (:func:`actuators_off`)."""
    return actuators_off(a, a.predicted.positions, reported, newly_failed)


def actuators_off(a: ActuationRecord, pred, reported, newly_failed) -> bool:
    """One report of the fault monitor: each actuator not failed yet whose ``reported``
    positions are off the prediction ``pred`` (of the instant they were sampled) by more than
    the tolerance counts a report more (else its count restarts); those that reach
    ``fault_periods`` are set in ``newly_failed`` (bool per actuator). Returns whether any was."""
    suspects, failed, group, tol, fault_periods = a.suspects, a.failed, a.group, a.tol, a.fault_periods  # (once)
    found = False
    for g in range(suspects.shape[0]):
        newly_failed[g] = False
        if failed[g]:
            continue
        off = False
        for i in range(pred.shape[0]):
            if group[i] == g and abs(reported[i] - pred[i]) > tol[i]:
                off = True
        suspects[g] = suspects[g] + 1 if off else 0
        if suspects[g] >= fault_periods:
            newly_failed[g] = True
            found = True
    return found


#: how many steps of predicted positions :class:`Actuation` keeps (a report later than that is not judged)
HISTORY = 64


class Actuation:
    """Allocation + actuator prediction + fault monitor at control period ``dt`` s; its state is
    its :class:`ActuationRecord` (``record``)."""

    def __init__(self, actuators: ActuatorSet, dt: float, fault_fraction: float = 0.1,
                 fault_periods: int = 50, smoothing=(0.0, 0.0), tilt_time_constant_s: float = 0.0):
        self.actuators = actuators
        tilt_gain = dt / (tilt_time_constant_s + dt) if tilt_time_constant_s > 0 else 0.0
        self.allocator = Allocator(actuators, smoothing=smoothing, tilt_gain=tilt_gain)
        self.predicted = ActuatorState(actuators)
        self.dt = float(dt)
        self.fault_fraction = float(fault_fraction)
        self.fault_periods = int(fault_periods)
        lo, hi = actuators.command_limits()
        group = np.zeros(actuators.n_commands, dtype=np.int64)
        for g, name in enumerate(actuators.names):
            group[actuators.command_index(name)] = g
        n = len(actuators.names)
        self.record = ActuationRecord(True, self.allocator.record, self.predicted.record, self.dt,
                                      np.zeros(actuators.n_commands), np.zeros(6, dtype=np.bool_),
                                      np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64),
                                      self.fault_fraction * (hi - lo), group, self.fault_periods,
                                      np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.bool_))
        self.failed: dict[str, str] = {}  # name -> "lost" | "stuck"
        self.events: list[tuple[int, str]] = []
        #: the predicted positions at the start of each recent step (after the previous step's
        #: allocation): a report sampled at a vehicle step is judged against that step's
        self._history: dict[int, np.ndarray] = {}
        self.unjudged = 0  # reports of a step this prediction has no record of (not judged)
        self.resyncs = 0  # predictions restarted from the reported positions after a gap (before_step)
        self._last_k: int | None = None
        self._judge_from = 0  # reports sampled before this step are not judged (before_step)
        self._reported: tuple | None = None  # (the step it was sampled at, positions)
        self._commands: dict[int, np.ndarray] = {}  # the commands of each recent step allocated

    @property
    def commands(self) -> np.ndarray:
        return self.record.commands

    @property
    def periods(self) -> int:
        return int(self.record.periods[0])

    @property
    def unmet_periods(self) -> int:
        return int(self.record.unmet_periods[0])

    @property
    def unmet(self) -> tuple:
        """The axes the last allocation missed (empty before the first)."""
        return tuple(a for a, m in zip(AXES, self.record.miss.tolist()) if m)

    def apply(self, tau_demand, airspeed_m_s: float) -> np.ndarray:
        """Allocate ``tau_demand`` (6,) at airspeed V_a (m/s); returns the achieved wrench (6,)."""
        achieved = np.empty(6)
        actuation_apply(self.record, np.asarray(tau_demand, dtype=float), airspeed_m_s, achieved)
        return achieved

    def before_step(self, k: int) -> None:
        """Step ``k`` is about to be allocated. After steps that were not (a period the service
        served late or not at all, a failsafe, standby) the prediction no longer follows what the
        vehicle's actuators did meanwhile: it starts again from their last reported positions
        (failed ones keep what they hold), and no actuator stays a suspect on the strength of a
        prediction the gap made wrong — the service's lateness is not a vehicle fault."""
        if self._last_k is not None and k > self._last_k + 1 and self._reported is not None:
            self.resyncs += 1
            sampled, reported = self._reported
            # from the last report, the commands the vehicle held since (each allocated step's,
            # through the gap the last one), replayed to now on the same dynamics
            replay = ActuatorState(self.actuators, reported)
            for i, v in self.predicted.faults.items():
                replay.hold(i, v)
            held = self._commands.get(sampled - 1)
            for j in range(sampled, k):
                held = self._commands.get(j, held)
                if held is not None:
                    replay.step(held, self.dt)
            failed, suspects = self.record.failed, self.record.suspects
            for g, name in enumerate(self.actuators.names):
                if not failed[g] and suspects[g] == 0:  # (a suspect keeps the prediction it is judged by)
                    for i in self.actuators.command_index(name):
                        self.predicted.positions[i] = replay.positions[i]
            # the reports sampled before the prediction restarted are of the old one: not judged
            # (a stuck actuator keeps its count: the gap neither convicts nor acquits it)
            self._judge_from = k + 1
        self._last_k = k

    def observed(self, positions, sampled_step: int) -> None:
        """The vehicle's latest reported positions, sampled at its step ``sampled_step`` (what
        :meth:`before_step` restarts from)."""
        rep = np.asarray(positions, dtype=float)
        if rep.shape == (self.actuators.n_commands,) and math.isfinite(float(rep.sum())):
            self._reported = (sampled_step, rep.copy())

    def remember(self, k: int) -> None:
        """Step ``k`` was allocated: keep the positions predicted for the start of step k + 1
        (the last HISTORY steps)."""
        self._history[k + 1] = self.predicted.positions.copy()
        self._history.pop(k + 1 - HISTORY, None)
        self._commands[k] = self.record.commands.copy()
        self._commands.pop(k - HISTORY, None)

    def report(self, k: int, positions, sampled_step: int | None = None) -> list[str]:
        """Compare the vehicle's reported positions with the prediction; returns the names of
        actuators newly declared failed at step ``k``. With ``sampled_step`` (the vehicle's step
        the positions were sampled at) they are judged against the prediction of that step, so a
        report that arrives late, or periods the service served late, are not taken for a fault
        (issue 27); a step without a prediction (not allocated, or too old) is not judged."""
        rep = np.asarray(positions, dtype=float)
        if rep.shape != (self.actuators.n_commands,) or not math.isfinite(float(rep.sum())):
            return []
        new = np.zeros(len(self.actuators.names), dtype=np.bool_)
        if sampled_step is None:
            off = actuators_off_prediction(self.record, rep, new)
        else:
            pred = self._history.get(sampled_step) if sampled_step >= self._judge_from else None
            if pred is None:
                self.unjudged += 1
                return []
            off = actuators_off(self.record, pred, rep, new)
        if not off:
            return []
        names = [name for name, n in zip(self.actuators.names, new.tolist()) if n]
        for name in names:
            self.declare_failed(k, name, rep)
        return names

    def declare_failed(self, k: int, name: str, reported) -> None:
        """Actuator ``name`` failed at step ``k`` where ``reported`` (its positions) says: held
        there in the prediction and the allocation (a lost propeller: no thrust), an event."""
        idx = self.actuators.command_index(name)
        held = {i: float(reported[i]) for i in idx}
        first = min(held)
        tol = self.record.tol
        is_prop = any(p.name == name for p in self.actuators.propellers)
        kind = "lost" if is_prop and abs(held[first]) < tol[first] else "stuck"
        if kind == "lost":
            held = {i: (0.0 if i == first else v) for i, v in held.items()}
        self.failed[name] = kind
        self.record.failed[self.actuators.names.index(name)] = True
        self.allocator.set_failed(name, held)
        for i, v in held.items():
            self.predicted.hold(i, v)
        what = "no thrust" if kind == "lost" else ", ".join(f"{self.actuators.command_names[i]} = {v:.4g}"
                                                            for i, v in held.items())
        self.events.append((k, f"actuator {name} {kind} ({what}): allocation redistributes over "
                               f"{len(self.actuators.names) - len(self.failed)} actuators"))
