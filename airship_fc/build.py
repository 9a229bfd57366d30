"""What a scenario describes, built: the controller (on the nominal model), the truth airship
(the truth parameters, the disturbance, the wind; its actuators), the sensors and the state
estimator — for the in-process simulation, the service, the SITL and the offline rerun alike.

:func:`build_flight` builds all of a flight's parts once and hands them back together
(:class:`Flight`), with the records its loop (:func:`airship_fc.sim.flight.fly_periods`) flies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airship_fc.core.actuation import Actuation
from airship_fc.core.controller import BoundGovernor, Controller
from airship_fc.core.ekf import ModelEkf, make_estimator
from airship_fc.core.ekf_rings import ekf_params, ekf_record
from airship_fc.core.estimator import EstimatorSpec
from airship_fc.core.laws import make_law
from airship_fc.core.limits import WrenchLimiter
from airship_fc.core.model import AirshipModel
from airship_fc.core.observers import make_observer
from airship_fc.core.wind_estimate import WindEstimator
from airship_fc.scenario import Scenario
from airship_fc.sim.actuated_plant import ActuatedPlant, actuated_off
from airship_fc.sim.flight import FlightRecord, FlightRows
from airship_fc.sim.plant import Plant
from airship_fc.sim.sensors import SensorSuite, sensors_off


def build_controller(scenario: Scenario, law: str | None = None, observer: str | None = None) -> Controller:
    """The controller the scenario describes, on the *nominal* model (law and observer by
    name, default the scenario's)."""
    law = law or scenario.law
    observer = observer or scenario.observer
    dt = scenario.control_dt
    return Controller(
        model=AirshipModel(scenario.nominal_params),
        reference=scenario.trajectory,
        bound=scenario.bound,
        law=make_law(law, scenario.gains.get(law)),
        observer=make_observer(observer, dt, scenario.gains.get("observer")),
        dt=dt,
        limiter=None if scenario.limits.unlimited else WrenchLimiter(scenario.limits, dt),
        actuation=None if scenario.actuators is None else Actuation(scenario.actuators, dt,
                                                                     smoothing=scenario.allocation_smoothing,
                                                                     tilt_time_constant_s=scenario.tilt_time_constant_s),
        governor=None if scenario.governor is None else BoundGovernor(scenario.governor.time_constant_s,
                                                                         scenario.governor.threshold),
        weathervane=scenario.weathervane,
        trim=scenario.trim,
    )


def build_plant(scenario: Scenario) -> Plant:
    """The truth airship of the scenario at its initial state: the *truth* parameters, the
    disturbance δ(t), the wind (a fresh, seeded field: each plant its own)."""
    dt = 1.0 / scenario.physics_rate_hz
    return Plant(AirshipModel(scenario.truth_params), scenario.disturbance, dt,
                 np.concatenate([scenario.y0, scenario.x0]),
                 wind=None if scenario.wind is None else scenario.wind.field(dt))


def build_actuated_plant(scenario: Scenario, plant: Plant | None = None) -> ActuatedPlant | None:
    """The scenario's truth actuators (with its faults) in front of ``plant`` (default a new
    :func:`build_plant`), or None when the scenario flies a wrench (no actuators)."""
    if scenario.truth_actuators is None:
        return None
    return ActuatedPlant(plant or build_plant(scenario), scenario.truth_actuators, scenario.faults)


def build_estimator(scenario: Scenario):
    """The state estimator between the scenario's sensors and its controller (on the nominal
    model), or None when the scenario has no sensors (the controller sees the truth)."""
    if scenario.sensors is None:
        return None
    spec = scenario.estimator.with_sensor_noise(scenario.sensors)
    return make_estimator(spec, AirshipModel(scenario.nominal_params), scenario.control_dt)


@dataclass
class Flight:
    """A flight's parts, built once from ``scenario`` (with its duration, law and observer):
    the controller, the truth ``plant`` (and ``vehicle``, its actuators, or None), with
    ``[sensors]`` the ``suite``, the ``estimator`` and the ``wind`` estimate (else None)."""

    scenario: Scenario
    law: str
    observer: str
    controller: Controller
    plant: Plant
    vehicle: ActuatedPlant | None
    suite: SensorSuite | None
    estimator: ModelEkf | None
    wind: WindEstimator | None

    def __post_init__(self) -> None:
        n_act = 0 if self.vehicle is None else len(self.vehicle.actuators.names)
        self._state = (np.zeros(1, dtype=np.bool_), np.zeros(1, dtype=np.int64), np.zeros(6),
                       np.zeros(1, dtype=np.bool_), np.zeros(n_act, dtype=np.bool_))
        self._spare = None  # the records that stand in for parts the flight has not

    @property
    def tracking_start(self) -> tuple[int, list] | None:
        """(the step the controller took over at, the bound's Ω_0 then), or None before (a
        sensed flight's controller waits for the estimator's first state)."""
        tracking, step, initial = self._state[:3]
        return (int(step[0]), initial.tolist()) if tracking[0] else None

    @property
    def newly_failed(self) -> list[str]:
        """The actuators the monitor declared failed in the period the loop stopped at."""
        return [n for n, f in zip(self.vehicle.actuators.names, self._state[4].tolist()) if f]

    def rows(self, n: int) -> FlightRows:
        """An empty record of ``n`` periods (the parts' own arrays empty where it has none)."""
        nc = 0 if self.vehicle is None else self.vehicle.actuators.n_commands
        na, ns = (n if self.vehicle is not None else 0), (n if self.suite is not None else 0)
        six = [np.zeros((n, 6)) for _ in range(10)]
        return FlightRows(*six, np.zeros(n, dtype=bool), np.zeros((na, 6)), np.zeros((na, nc)), np.zeros((na, nc)),
                          np.zeros(na, dtype=bool), np.zeros(na), np.zeros(na), np.full((ns, 6), np.nan),
                          np.full((ns, 6), np.nan))

    def record(self, k0: int, k1: int) -> FlightRecord:
        """The flight as :func:`~airship_fc.sim.flight.fly_periods` takes it for periods
        ``k0 .. k1-1`` (the noise those periods consume drawn)."""
        sc, steps = self.scenario, (k1 - k0) * self.scenario.substeps
        if self._spare is None:
            spare_ekf = ekf_record(ekf_params(EstimatorSpec(kind="raw"), self.controller.model, sc.control_dt, True))
            self._spare = (sensors_off(sc.control_dt), spare_ekf, WindEstimator().record)
        if self.vehicle is not None:
            truth = self.vehicle.provide(steps)
            plant = truth.plant
        else:
            plant = self.plant.provide(steps)
            truth = actuated_off(plant)
        sensors = self._spare[0] if self.suite is None else self.suite.provide(k0, k1)
        estimator = self._spare[1] if self.estimator is None else self.estimator.record
        wind = self._spare[2] if self.wind is None else self.wind.record
        return FlightRecord(sc.control_dt, sc.substeps, self.controller.record, self.controller.reference.record,
                            plant, self.vehicle is not None, truth, self.suite is not None, sensors, estimator, wind,
                            np.array(sc.bound.rows), *self._state)


def build_flight(scenario: Scenario, law: str | None = None, observer: str | None = None,
                 duration_s: float | None = None) -> Flight:
    """All the parts of a flight of ``scenario`` (for ``duration_s``, default the scenario's),
    with ``law`` and ``observer`` (default the scenario's)."""
    if duration_s is not None:
        scenario = scenario.with_overrides(duration_s=duration_s)
    law, observer = law or scenario.law, observer or scenario.observer
    plant = build_plant(scenario)
    sensed = scenario.sensors is not None
    return Flight(scenario, law, observer, build_controller(scenario, law, observer), plant,
                  build_actuated_plant(scenario, plant), scenario.sensors.suite(scenario.control_dt) if sensed else None,
                  build_estimator(scenario), WindEstimator() if sensed else None)
