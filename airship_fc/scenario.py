"""Scenarios: what is flown (trajectory, initial state, bounds, disturbance, models, law).

A scenario file is TOML (``schema = "airship_fc.scenario/1"``, format in docs/scenarios.md);
:func:`load_scenario` validates it into a frozen :class:`Scenario`. Unknown keys, wrong
types, a physics rate that is not an integer multiple of the control rate, or an initial
error outside its bound raise :class:`~airship_fc.errors.ScenarioError` naming the key.
What a scenario describes is built by :mod:`airship_fc.build`."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from airship_fc.airframe import load_actuators, load_params
from airship_fc.core.actuator_set import ActuatorSet
from airship_fc.core.bounds import PrescribedBound
from airship_fc.core.controller import BoundGovernor
from airship_fc.core.estimator import EstimatorSpec
from airship_fc.core.gain_rule import RULED_LAWS, GainRule, derive_for
from airship_fc.core.kinematics import MAX_PITCH_RAD, wrap_angle
from airship_fc.core.laws import LAWS
from airship_fc.core.limits import WrenchLimits
from airship_fc.core.model import AirshipParams
from airship_fc.core.observers import OBSERVERS
from airship_fc.core.reference import RoseTrajectory, SplineTrajectory, Trajectory
from airship_fc.core.trim import Trim, pendulum_stiffness
from airship_fc.core.weathervane import Weathervane
from airship_fc.errors import ConfigError, ParameterError, ScenarioError
from airship_fc.files import read_text, read_toml
from airship_fc.sim.actuated_plant import make_faults
from airship_fc.sim.disturbance import Disturbance, make_disturbance
from airship_fc.sim.sensors import SensorSpec, make_sensors
from airship_fc.sim.wind import WindSpec, make_wind, uniform_wind_at
from airship_fc.validate import from_table, known_keys, number, numbers, one_of

SCHEMA = "airship_fc.scenario/1"

_SECTIONS = {
    "scenario": {"name", "duration_s", "control_rate_hz", "physics_rate_hz"},
    "trajectory": None,  # checked per kind
    "initial": {"position_ned_m", "attitude_rad", "velocity_frd_m_s", "rates_frd_rad_s"},
    "bounds": {"initial", "final", "decay_rate_per_s"},
    "disturbance": None,  # checked by sitl.disturbance
    "controller": {"law", "observer", "weathervane", "trim"},
    "gains": {*LAWS, "observer"},
    "model": {"params", "truth_params", "truth_scale"},
    "limits": None,  # checked by WrenchLimits.from_table
    "wind": None,  # checked by sim.wind.make_wind
    "sensors": None,  # checked by sim.sensors.make_sensors
    "estimator": None,  # checked by core.estimator.EstimatorSpec
    "actuators": {"enabled", "fault", "bound_governor", "governor_time_constant_s", "governor_threshold", "smoothing",
                  "tilt_time_constant_s"},
}
_TRAJECTORY_KEYS = {
    "rose": {"amplitude_m", "omega1_rad_s", "omega2_rad_s", "altitude0_m", "climb_rate_m_s"},
    "spline": {"times_s", "positions_ned_m", "waypoints_file", "heading_rad", "heading_into_wind_ned_m_s"},
}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Arrays: ``y0`` = [NED position m; roll, pitch, yaw rad],
    ``x0`` = [body FRD velocity m/s; body rates rad/s]."""

    name: str
    duration_s: float
    control_rate_hz: float
    physics_rate_hz: float
    trajectory: Trajectory
    y0: np.ndarray
    x0: np.ndarray
    bound: PrescribedBound
    disturbance: Disturbance
    nominal_params: AirshipParams
    truth_params: AirshipParams
    law: str = "ftss"
    observer: str = "paper"
    gains: dict = field(default_factory=dict)
    limits: WrenchLimits = field(default_factory=WrenchLimits)
    wind: WindSpec | None = None
    sensors: SensorSpec | None = None
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    actuators: ActuatorSet | None = None
    truth_actuators: ActuatorSet | None = None
    faults: tuple = ()
    governor: BoundGovernor | None = None
    weathervane: Weathervane | None = None
    trim: Trim | None = None
    allocation_smoothing: tuple = (0.0, 0.0)
    tilt_time_constant_s: float = 0.0
    source: str | None = None
    #: what the gain rule derived (core/gain_rule.py), and for which laws: those of an actuated
    #: scenario without a ``[gains.<law>]`` table, or with ``rule = "authority"`` in it
    gain_rule: GainRule | None = None
    ruled_laws: tuple = ()

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def substeps(self) -> int:
        """Physics (RK4) steps per control period."""
        return round(self.physics_rate_hz / self.control_rate_hz)

    @property
    def n_steps(self) -> int:
        """Control steps in ``duration_s`` (rounded down)."""
        return int(math.floor(self.duration_s * self.control_rate_hz + 1e-9))

    def expected_air(self, t: float, altitude_m: float):
        """The deterministic part of the wind at ``t`` ((velocity, acceleration) NED, or None
        without wind): mean (+ shear, variation) + gusts, not the turbulence."""
        if self.wind is None:
            return None
        v, a = uniform_wind_at(self.wind.mean.packed, tuple(g.packed for g in self.wind.gusts), t, altitude_m)
        return list(v), list(a)

    def with_overrides(self, **changes) -> "Scenario":
        """A copy with fields replaced, re-validated (e.g. ``law="ft"``, ``duration_s=60``)."""
        new = dataclasses.replace(self, **changes)
        validate_scenario(new)
        return new


def default_scenario_path() -> Path:
    return Path(str(resources.files("airship_fc") / "data" / "paper_scenario.toml"))


def paper_scenario() -> Scenario:
    """Section 5 of the paper (eq. 61-64), from the scenario file shipped in the package."""
    return load_scenario(default_scenario_path())


def load_scenario(path: str | Path | None = None) -> Scenario:
    path = Path(path) if path is not None else default_scenario_path()
    doc = read_toml(path, ScenarioError, "scenario")
    try:
        return scenario_from_dict(doc, base_dir=path.parent, source=str(path))
    except ConfigError as exc:
        if exc.source is None:
            raise exc.with_source(path) from None  # the same message and key, naming the file
        raise


def _vec(table: dict, key: str, section: str, n: int) -> tuple[float, ...]:
    v = table.get(key)
    if v is None:
        raise ScenarioError(f"missing (expected a list of {n} numbers)", key=f"{section}.{key}")
    return numbers(v, f"{section}.{key}", n, error=ScenarioError)


#: the ranges of a scenario's time keys (docs/scenarios.md, "Limits"): they bound a flight's
#: memory and time (a flight records every control period; physics steps cost CPU): ten days,
#: 0.1 Hz to 1 kHz of control (the service's fastest), physics at most 10 kHz, and at most
#: 1e9 physics steps in one flight (10 days at 1 kHz)
MAX_DURATION_S = 864_000.0
MIN_RATE_HZ = 0.1
MAX_CONTROL_RATE_HZ = 1_000.0
MAX_PHYSICS_RATE_HZ = 10_000.0
MAX_PHYSICS_STEPS = 1e9


def _num(table: dict, key: str, section: str, default=None, positive=True, ge=None, le=None) -> float:
    v = table.get(key, default)
    if v is None:
        raise ScenarioError("missing (expected a number)", key=f"{section}.{key}")
    if positive:
        if ge is None:
            return number(v, f"{section}.{key}", gt=0, le=le, error=ScenarioError)
        return number(v, f"{section}.{key}", ge=ge, le=le, error=ScenarioError)
    return number(v, f"{section}.{key}", error=ScenarioError)


def _trajectory(table: dict, base_dir: Path | None) -> Trajectory:
    table = dict(table)
    kind = table.pop("kind", None)
    if kind not in _TRAJECTORY_KEYS:
        raise ScenarioError(f"unknown kind {kind!r} (expected one of: {', '.join(_TRAJECTORY_KEYS)})",
                            key="trajectory.kind")
    known_keys(table, _TRAJECTORY_KEYS[kind], "trajectory", error=ScenarioError, what=f"key for kind '{kind}'")
    if kind == "rose":
        args = {k: _num(table, k, "trajectory", positive=k != "climb_rate_m_s") for k in table}
        return RoseTrajectory(**args)
    heading = table.pop("heading_rad", None)
    if heading is not None:
        heading = number(heading, "trajectory.heading_rad", error=ScenarioError)
    into = table.pop("heading_into_wind_ned_m_s", None)
    if into is not None:
        into = numbers(into, "trajectory.heading_into_wind_ned_m_s", 3, error=ScenarioError)
    if "waypoints_file" in table:
        if set(table) != {"waypoints_file"}:
            raise ScenarioError("give either waypoints_file or times_s + positions_ned_m, not both",
                                key="trajectory.waypoints_file")
        times, points = read_waypoints_csv((base_dir or Path(".")) / table["waypoints_file"])
        return SplineTrajectory(times, points, heading, into)
    for key in ("times_s", "positions_ned_m"):
        if key not in table:
            raise ScenarioError("missing", key=f"trajectory.{key}")
    return SplineTrajectory(table["times_s"], table["positions_ned_m"], heading, into)


def read_waypoints_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """CSV with a header ``t_s,north_m,east_m,down_m`` and one waypoint per row."""
    key = "trajectory.waypoints_file"
    try:
        text = read_text(path, ScenarioError, "waypoints")
    except ScenarioError as exc:
        raise ScenarioError(f"{exc.message}: {path}", key=key) from None
    rows = list(csv.reader(io.StringIO(text, newline="")))
    header = [h.strip() for h in rows[0]] if rows else []
    if header != ["t_s", "north_m", "east_m", "down_m"]:  # (what it holds is not echoed: it may be any file)
        raise ScenarioError(f"{path}: expected the header 't_s,north_m,east_m,down_m' on line 1, got another "
                            f"({len(header)} columns)", key=key)
    data = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != 4:
            raise ScenarioError(f"{path}, line {i}: expected 4 columns, got {len(row)}", key=key)
        try:
            data.append([float(c) for c in row])
        except ValueError:
            raise ScenarioError(f"{path}, line {i}: not four numbers", key=key) from None
    arr = np.asarray(data, dtype=float).reshape(-1, 4)
    return arr[:, 0], arr[:, 1:]


def _params(model: dict, base_dir: Path | None, with_actuators: bool = False) -> tuple:
    """(nominal, truth) parameters, and with ``with_actuators`` their actuator sets after them."""
    def path_of(key):
        v = model.get(key)
        if v is None:
            return None
        if not isinstance(v, str):
            raise ScenarioError(f"expected a file path, got {v!r}", key=f"model.{key}")
        return (base_dir or Path(".")) / v

    nominal = load_params(path_of("params"))
    truth = load_params(path_of("truth_params")) if model.get("truth_params") else nominal
    acts = ()
    if with_actuators:
        nominal_acts = load_actuators(path_of("params"))
        if nominal_acts is None:
            raise ScenarioError("actuators enabled, but the parameter file has no [actuators]", key="actuators.enabled")
        truth_acts = load_actuators(path_of("truth_params")) if model.get("truth_params") else nominal_acts
        if truth_acts is None or truth_acts.command_names != nominal_acts.command_names:
            raise ScenarioError("the truth parameter file must have the same actuators as the nominal one",
                                key="model.truth_params")
        acts = (nominal_acts, truth_acts)
    scale = model.get("truth_scale", {})
    if not isinstance(scale, dict):
        raise ScenarioError("expected a table of multipliers", key="model.truth_scale")
    if scale:
        names = {f.name for f in dataclasses.fields(AirshipParams)}
        known_keys(scale, names, "model.truth_scale", error=ScenarioError, what="parameter")
        changes = {}
        for key, factor in scale.items():
            factor = number(factor, f"model.truth_scale.{key}", error=ScenarioError)
            value = getattr(truth, key)
            changes[key] = tuple(factor * a for a in value) if isinstance(value, tuple) else factor * value
        try:
            truth = dataclasses.replace(truth, **changes)
        except ParameterError as exc:
            raise ScenarioError(str(exc), key=f"model.truth_scale.{exc.key}") from None
    return (nominal, truth, *acts)


def scenario_from_dict(doc: dict, base_dir: Path | None = None, source: str | None = None) -> Scenario:
    if doc.get("schema") != SCHEMA:
        raise ScenarioError(f"expected schema = \"{SCHEMA}\", got {doc.get('schema')!r}", key="schema")
    for section, value in doc.items():
        if section == "schema":
            continue
        if section not in _SECTIONS:
            raise ScenarioError(f"unknown section (expected one of: {', '.join(_SECTIONS)})", key=section)
        if not isinstance(value, dict):
            raise ScenarioError("expected a table", key=section)
        if _SECTIONS[section] is not None:
            known_keys(value, _SECTIONS[section], section, error=ScenarioError)
    sc = doc.get("scenario", {})
    name = sc.get("name", "unnamed")
    if not isinstance(name, str):
        raise ScenarioError(f"expected a string, got {name!r}", key="scenario.name")
    if "trajectory" not in doc:
        raise ScenarioError("missing section", key="trajectory")
    init = doc.get("initial", {})
    bounds = doc.get("bounds", {})
    ctrl = doc.get("controller", {})
    gains = doc.get("gains", {})
    for key, table in gains.items():
        if not isinstance(table, dict):
            raise ScenarioError("expected a table of gains", key=f"gains.{key}")
    act = doc.get("actuators", {})
    enabled = act.get("enabled", bool(act))
    if not isinstance(enabled, bool):
        raise ScenarioError(f"expected true or false, got {enabled!r}", key="actuators.enabled")
    nominal, truth, *acts = _params(doc.get("model", {}), base_dir, with_actuators=enabled)
    if enabled and doc.get("limits"):
        raise ScenarioError("give [limits] (a wrench box) or [actuators], not both: the actuators' own limits "
                            "bound the wrench", key="limits")
    sensors = make_sensors(doc.get("sensors"))
    scenario = Scenario(
        name=name,
        duration_s=_num(sc, "duration_s", "scenario", le=MAX_DURATION_S),
        control_rate_hz=_num(sc, "control_rate_hz", "scenario", 100.0, ge=MIN_RATE_HZ, le=MAX_CONTROL_RATE_HZ),
        physics_rate_hz=_num(sc, "physics_rate_hz", "scenario", 200.0, ge=MIN_RATE_HZ, le=MAX_PHYSICS_RATE_HZ),
        trajectory=_trajectory(doc["trajectory"], base_dir),
        y0=np.array(_vec(init, "position_ned_m", "initial", 3) + _vec(init, "attitude_rad", "initial", 3)),
        x0=np.array(_vec(init, "velocity_frd_m_s", "initial", 3) + _vec(init, "rates_frd_rad_s", "initial", 3)),
        bound=PrescribedBound(_vec(bounds, "initial", "bounds", 6), _vec(bounds, "final", "bounds", 6),
                              _vec(bounds, "decay_rate_per_s", "bounds", 6)),
        disturbance=make_disturbance(doc.get("disturbance")),
        nominal_params=nominal,
        truth_params=truth,
        law=ctrl.get("law", "ftss"),
        # the paper's FTSDO differentiates the velocity it is given: with sensors that is noise
        # (measured: it diverges within seconds on stratosphere_wind.toml), so not the default
        observer=ctrl.get("observer", "paper" if sensors is None else "accel-free"),
        gains={k: dict(v) for k, v in gains.items()},
        limits=_limits(doc.get("limits")),
        wind=make_wind(doc.get("wind")),
        sensors=sensors,
        estimator=_estimator(doc.get("estimator")),
        actuators=acts[0] if acts else None,
        truth_actuators=acts[1] if acts else None,
        faults=make_faults(act.get("fault"), acts[1] if acts else None) if enabled else (),
        governor=_governor(act) if enabled else None,
        weathervane=_controller_option(Weathervane, ctrl.get("weathervane"), "weathervane"),
        trim=_controller_option(Trim, ctrl.get("trim"), "trim"),
        allocation_smoothing=tuple(numbers(act.get("smoothing", [0.0, 0.0]), "actuators.smoothing", 2, ge=0, le=100,
                                           error=ScenarioError,
                                           expected="2 numbers >= 0: the propellers' and the fins' smoothing")),
        tilt_time_constant_s=_num(act, "tilt_time_constant_s", "actuators", 0.0, ge=0, le=600),
        source=source,
    )
    validate_scenario(scenario)
    return _with_gain_rule(scenario)


def _with_gain_rule(s: Scenario) -> Scenario:
    """``s`` with the gain rule's tables for the laws it rules (docs/decisions.md §28): every
    law of :data:`RULED_LAWS` without a ``[gains.<law>]`` table when the scenario has actuators,
    and any table saying ``rule = "authority"`` (its other keys override the rule's);
    ``rule = "paper"`` keeps the law's own defaults (Table 1) for the keys a table does not name."""
    tables = {k: dict(v) for k, v in s.gains.items()}
    ruled = []
    for law, table in tables.items():
        rule = table.pop("rule", None)
        if rule is None:
            continue
        one_of(rule, f"gains.{law}.rule", ("authority", "paper"), error=ScenarioError, what="gain rule")
        if rule == "authority":
            if law not in RULED_LAWS:
                raise ScenarioError(f"the gain rule derives gains for {', '.join(RULED_LAWS)} only", key=f"gains.{law}.rule")
            ruled.append(law)
    if s.actuators is not None:
        ruled += [law for law in RULED_LAWS if law not in s.gains]
    if not ruled:
        return dataclasses.replace(s, gains=tables)
    if s.actuators is None:
        raise ScenarioError("the gain rule derives gains from the actuators' authority: the scenario has no "
                            "[actuators]", key=f"gains.{ruled[0]}.rule")
    try:
        rule = derive_for(s.nominal_params, s.actuators, s.trajectory, s.bound.final, s.duration_s, s.expected_air,
                          into_wind=s.weathervane is not None)
    except ValueError as exc:  # an axis without any actuator on it
        raise ScenarioError(str(exc), key=f"gains.{ruled[0]}") from None
    for law in ruled:
        tables[law] = {**rule.gains[law], **tables.get(law, {})}
    return dataclasses.replace(s, gains=tables, gain_rule=rule, ruled_laws=tuple(ruled))


def _limits(table) -> WrenchLimits:
    try:
        return WrenchLimits.from_table(table)
    except ConfigError as exc:
        raise ScenarioError(exc.message, key=exc.key) from None


def _governor(table: dict) -> BoundGovernor | None:
    on = table.get("bound_governor", True)
    if not isinstance(on, bool):
        raise ScenarioError(f"expected true or false, got {on!r}", key="actuators.bound_governor")
    if not on:
        return None
    return BoundGovernor(
        number(table.get("governor_time_constant_s", 2.0), "actuators.governor_time_constant_s", gt=0,
               error=ScenarioError),
        number(table.get("governor_threshold", 0.5), "actuators.governor_threshold", ge=0, lt=1, error=ScenarioError))


def _controller_option(cls, table, name: str):
    """``[controller.<name>]`` as ``cls`` (core/weathervane.py, core/trim.py); absent: None, off."""
    if table is None:
        return None
    try:
        return from_table(cls, table, f"controller.{name}")
    except ConfigError as exc:
        raise ScenarioError(exc.message, key=exc.key) from None


def _estimator(table) -> EstimatorSpec:
    try:
        return from_table(EstimatorSpec, table, "estimator")
    except ConfigError as exc:
        raise ScenarioError(exc.message, key=exc.key) from None


COMPONENTS = ("north", "east", "down", "roll", "pitch", "yaw")


def validate_scenario(s: Scenario) -> None:
    """Cross-field checks: rates, law/observer names, initial error inside its bound."""
    number(s.duration_s, "scenario.duration_s", gt=0, le=MAX_DURATION_S, error=ScenarioError)  # (replace() too)
    number(s.control_rate_hz, "scenario.control_rate_hz", ge=MIN_RATE_HZ, le=MAX_CONTROL_RATE_HZ, error=ScenarioError)
    number(s.physics_rate_hz, "scenario.physics_rate_hz", ge=MIN_RATE_HZ, le=MAX_PHYSICS_RATE_HZ, error=ScenarioError)
    if s.duration_s * s.physics_rate_hz > MAX_PHYSICS_STEPS:
        raise ScenarioError(f"{s.duration_s:g} s at {s.physics_rate_hz:g} Hz is {s.duration_s * s.physics_rate_hz:.3g} "
                            f"physics steps; at most {MAX_PHYSICS_STEPS:g} in one flight", key="scenario.duration_s")
    ratio = s.physics_rate_hz / s.control_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(f"physics rate {s.physics_rate_hz} Hz must be an integer multiple of the control "
                            f"rate {s.control_rate_hz} Hz", key="scenario.physics_rate_hz")
    one_of(s.law, "controller.law", LAWS, error=ScenarioError, what="law")
    if s.sensors is not None:
        s.sensors.schedule(s.control_dt)  # whole numbers of control periods, or a named error
    one_of(s.observer, "controller.observer", OBSERVERS, error=ScenarioError, what="observer")
    if s.y0.shape != (6,) or s.x0.shape != (6,) or not (np.all(np.isfinite(s.y0)) and np.all(np.isfinite(s.x0))):
        raise ScenarioError("initial state must be finite", key="initial")
    if abs(s.y0[4]) >= MAX_PITCH_RAD:
        raise ScenarioError(f"initial pitch {s.y0[4]} rad is beyond the model's domain "
                            f"(|pitch| < {math.degrees(MAX_PITCH_RAD):.0f}°)", key="initial.attitude_rad")
    if s.trim is not None:
        pendulum_stiffness(s.nominal_params.weight_n, s.nominal_params.cg_offset_frd_m[2])
    y_c = s.trajectory.evaluate(0.0)[0]
    e1 = s.y0 - y_c
    e1[3:] = wrap_angle(e1[3:])
    varpi0 = s.bound.evaluate(0.0)[0]
    for i, (e, w) in enumerate(zip(e1, varpi0)):
        if abs(e) >= w:
            unit = "m" if i < 3 else "rad"
            raise ScenarioError(
                f"initial {COMPONENTS[i]} error |{e:.6g}| {unit} is not inside its bound {w:.6g} {unit}: the error "
                f"transformation (eq. 33) needs |e1(0)| < ϖ(0)", key="bounds.initial")
