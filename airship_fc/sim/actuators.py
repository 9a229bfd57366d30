"""The truth actuators: the airship's propellers and fins as the SITL flies them, with faults.

:class:`ActuatedPlant` puts an :class:`~airship_fc.core.actuators.ActuatorState` (the core's
one model of the actuators' lag, rate and magnitude limits) in front of a
:class:`~airship_fc.sim.plant.Plant`: it takes actuator *commands*, moves the actuators at
every physics step, and applies the wrench they produce at the true airspeed (fins) for that
step. Faults (``[[actuators.fault]]`` of a scenario, :class:`FaultSpec`) happen at their time:
a lost propeller delivers no thrust from then on; a stuck actuator stays where it is (or at
the position given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.core.actuators import ActuatorSet, ActuatorState
from airship_fc.core.kinematics import ned_to_frd
from airship_fc.errors import ScenarioError
from airship_fc.sim.plant import Plant
from airship_fc.validate import known_keys, number, one_of

FAULT_KINDS = ("lost", "stuck")


@dataclass(frozen=True)
class FaultSpec:
    """One actuator fault: ``actuator`` (its name), ``kind`` lost | stuck, ``at_s`` when,
    ``position`` (stuck only, optional: rad or N held; default where it is at that time)."""

    actuator: str
    kind: str
    at_s: float
    position: float | None = None


def make_faults(table_list, actuators: ActuatorSet | None, key: str = "actuators.fault") -> tuple:
    if table_list is None:
        return ()
    if not isinstance(table_list, list) or not all(isinstance(t, dict) for t in table_list):
        raise ScenarioError("expected an array of tables [[actuators.fault]]", key=key)
    out = []
    for i, t in enumerate(table_list):
        k = f"{key}[{i}]"
        known_keys(t, ("actuator", "kind", "at_s", "position"), k, error=ScenarioError)
        name = t.get("actuator")
        names = actuators.names if actuators is not None else ()
        one_of(name, f"{k}.actuator", names, error=ScenarioError, what="actuator")
        kind = one_of(t.get("kind"), f"{k}.kind", FAULT_KINDS, error=ScenarioError, what="fault kind")
        at = number(t.get("at_s"), f"{k}.at_s", ge=0, error=ScenarioError)
        pos = t.get("position")
        if pos is not None:
            if kind != "stuck":
                raise ScenarioError("only a stuck actuator has a position", key=f"{k}.position")
            pos = number(pos, f"{k}.position", error=ScenarioError)
        out.append(FaultSpec(name, kind, at, pos))
    return tuple(out)


def air_velocity_body(q, air) -> tuple[float, float, float]:
    """The air-relative velocity v − R_ζᵀ W in body FRD (m/s) for the plant state ``q`` and the
    wind ``air`` = (velocity, acceleration) NED (None: still air)."""
    u, v, w = q[6], q[7], q[8]
    if air is None:
        return u, v, w
    cu, cv, cw = ned_to_frd(q[3], q[4], q[5], air[0])
    return u - cu, v - cv, w - cw


class ActuatedPlant:
    """A plant driven by actuator commands. ``positions`` are the actuators' true positions
    (what ESC and servo telemetry report); ``wrench`` the mean wrench they applied over the
    last :meth:`advance`; ``airspeed_m_s`` the true airspeed at the last physics step."""

    def __init__(self, plant: Plant, actuators: ActuatorSet, faults: tuple = ()):
        self.plant = plant
        self.actuators = actuators
        self.state = ActuatorState(actuators)
        self._faults = sorted(faults, key=lambda f: f.at_s)
        self._fault_steps = [int(math.ceil(f.at_s / plant.physics_dt - 1e-9)) for f in self._faults]
        self.wrench = np.zeros(6)
        self.airspeed_m_s = self.true_airspeed()
        self.fault_log: list[tuple[float, str]] = []

    @property
    def q(self) -> np.ndarray:
        return self.plant.q

    @property
    def positions(self) -> np.ndarray:
        return self.state.positions

    def true_airspeed(self) -> float:
        ur, vr, wr = self.air_frd()
        return math.sqrt(ur * ur + vr * vr + wr * wr)

    def air_frd(self) -> tuple:
        """The true air-relative velocity in body FRD (m/s) at the last physics step."""
        return air_velocity_body(self.plant.q.tolist(), self.plant.air)

    def _inject(self) -> bool:
        """Apply the faults due by now; True when one was."""
        done = False
        while self._faults and self.plant.step_index >= self._fault_steps[0]:
            done = True
            f = self._faults.pop(0)
            self._fault_steps.pop(0)
            idx = self.actuators.command_index(f.actuator)
            if f.kind == "lost":
                self.state.faults[idx[0]] = 0.0  # thrust; a tilt stays where it is
                for i in idx[1:]:
                    self.state.faults[i] = float(self.state.positions[i])
            else:
                for n, i in enumerate(idx):
                    v = f.position if (f.position is not None and n == len(idx) - 1) else self.state.positions[i]
                    self.state.faults[i] = float(v)
            for i, v in self.state.faults.items():
                self.state.positions[i] = v
            self.fault_log.append((self.plant.t, f"{f.actuator} {f.kind}"))
        return done

    def advance(self, commands, n_steps: int) -> None:
        """``n_steps`` physics steps: the actuators move toward ``commands`` at each, and the
        wrench they produce (mean of the step's start and end; the fins at the airspeed of the
        period's start) drives the plant over it."""
        acts, plant, h = self.actuators, self.plant, self.plant.physics_dt
        total = np.zeros(6)
        va = self.airspeed_m_s  # the fins' airspeed, held over the control period
        before = None
        for _ in range(n_steps):
            if self._faults and self._inject():
                before = None
            if before is None:
                before = acts.wrench(self.state.positions, va)
            after = acts.wrench(self.state.step(commands, h), va)
            tau = 0.5 * (before + after)
            plant.advance(tau, 1)
            total += tau
            before = after
        self.airspeed_m_s = self.true_airspeed()
        self.wrench = total / n_steps
