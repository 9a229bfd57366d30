"""The controller's side of the actuators: allocate, predict what is delivered, watch for faults.

Each control period :meth:`Actuation.apply` shares the law's demanded wrench among the
actuators (:class:`~airship_fc.core.allocation.Allocator`), steps the controller's model of the
actuators (:class:`~airship_fc.core.actuators.ActuatorState`, the same dynamics the SITL
integrates) toward the commands, and returns the wrench those actuators deliver over the
period: the *achieved* wrench, which the observer is fed (docs/decisions.md §17).

:meth:`Actuation.report` takes the positions the vehicle reports (ESC and servo telemetry;
the SITL's ACTUATOR_OUTPUT_STATUS) and compares them with the prediction: an actuator that is
off by more than ``fault_fraction`` of its range for ``fault_periods`` periods in a row is
declared failed — held where it is reported in both the prediction and the allocation, so the
others take its share — and an event says so (``events``: (step, text) pairs a service turns
into STATUSTEXT and telemetry events).
"""

from __future__ import annotations

import math

import numpy as np

from airship_fc.core.actuators import ActuatorSet, ActuatorState
from airship_fc.core.allocation import Allocation, Allocator


class Actuation:
    """Allocation + actuator prediction + fault monitor at control period ``dt`` s."""

    def __init__(self, actuators: ActuatorSet, dt: float, fault_fraction: float = 0.1,
                 fault_periods: int = 50):
        self.actuators = actuators
        self.allocator = Allocator(actuators)
        self.predicted = ActuatorState(actuators)
        self.dt = float(dt)
        self.fault_fraction = float(fault_fraction)
        self.fault_periods = int(fault_periods)
        lo, hi = actuators.command_limits()
        self._tol = (self.fault_fraction * (hi - lo)).tolist()
        self._groups = {name: actuators.command_index(name) for name in actuators.names}
        self._suspect = {name: 0 for name in actuators.names}
        self.failed: dict[str, str] = {}  # name -> "lost" | "stuck"
        self.events: list[tuple[int, str]] = []
        self.last: Allocation | None = None
        self.commands = np.zeros(actuators.n_commands)
        self.achieved = np.zeros(6)
        self.periods = 0
        self.unmet_periods = 0

    def apply(self, tau_demand, airspeed_m_s: float) -> np.ndarray:
        """Allocate ``tau_demand`` (6,) at airspeed V_a (m/s); returns the achieved wrench (6,):
        the mean of what the predicted actuators deliver at the start and at the end of the
        period (their thrust lags and tilts slew within it)."""
        acts = self.actuators
        alloc = self.allocator.allocate(tau_demand, airspeed_m_s, self.predicted.positions)
        before = acts.wrench(self.predicted.positions, airspeed_m_s)
        after = acts.wrench(self.predicted.step(alloc.commands, self.dt), airspeed_m_s)
        self.last = alloc
        self.commands = alloc.commands
        self.achieved = 0.5 * (before + after)
        self.periods += 1
        if alloc.unmet:
            self.unmet_periods += 1
        return self.achieved

    @property
    def unmet(self) -> tuple:
        return () if self.last is None else self.last.unmet

    def report(self, k: int, positions) -> list[str]:
        """Compare the vehicle's reported positions with the prediction; returns the names of
        actuators newly declared failed at step ``k``."""
        rep = np.asarray(positions, dtype=float).tolist()
        if len(rep) != self.actuators.n_commands or not math.isfinite(sum(rep)):
            return []
        pred = self.predicted.positions.tolist()
        new = []
        for name, idx in self._groups.items():
            if name in self.failed:
                continue
            off = any(abs(rep[i] - pred[i]) > self._tol[i] for i in idx)
            self._suspect[name] = self._suspect[name] + 1 if off else 0
            if self._suspect[name] >= self.fault_periods:
                new.append(name)
                self._fail(k, name, {i: rep[i] for i in idx})
        return new

    def _fail(self, k: int, name: str, held: dict[int, float]) -> None:
        first = min(held)
        is_prop = any(p.name == name for p in self.actuators.propellers)
        kind = "lost" if is_prop and abs(held[first]) < self._tol[first] else "stuck"
        if kind == "lost":
            held = {i: (0.0 if i == first else v) for i, v in held.items()}
        self.failed[name] = kind
        self.allocator.set_failed(name, held)
        for i, v in held.items():
            self.predicted.faults[i] = v
            self.predicted.positions[i] = v
        what = "no thrust" if kind == "lost" else ", ".join(f"{self.actuators.command_names[i]} = {v:.4g}"
                                                            for i, v in held.items())
        self.events.append((k, f"actuator {name} {kind} ({what}): allocation redistributes over "
                               f"{len(self.actuators.names) - len(self.failed)} actuators"))
