"""The service's parameters: what a ground station reads and sets over the MAVLink parameter
microservice (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE), and the
file they persist in (docs/parameters.md is generated from :func:`reference_table`).

A parameter is one number of a *group*: a frozen, validated object of the product (a law's or
observer's gains, the bound schedule, the service's failsafe settings, the telemetry rates).
Its name is stable (at most 16 characters, like ArduPilot's), and so is its index: the table
is built in a fixed order from the groups' fields. Setting one builds the group anew with that
field changed, through the same validation the scenario and config files go through, so a
value the files would refuse is refused here with the same message; nothing is half-applied.
Parameters whose change would move the vehicle's goal (the bound schedule) are refused while
tracking: ``in_flight`` says which.

The file is ArduPilot's/MAVProxy's ``.parm`` format (``NAME VALUE`` per line, ``#`` comments),
holding the values set over MAVLink; it is written whole to a temporary file, fsynced and
renamed over the old one, so a crash leaves the old file or the new, never a torn one.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from airship_fc.errors import ConfigError
from airship_fc.telemetry.config import DEFAULT_RATES_HZ
from airship_fc.validate import Number, check, check_fields

AXES = ("N", "E", "D", "R", "P", "Y")  # north, east, down; roll, pitch, yaw
BODY_AXES = ("FX", "FY", "FZ", "MX", "MY", "MZ")  # body FRD force and torque
_SHORT = {"nns_epsilon": "NNS_EPS", "anti_windup_rate": "AW_RATE", "decay_rate_per_s": "LAM", "initial": "W0",
          "final": "WT", "failsafe_periods": "PERIODS", "bound_recovery_periods": "RECOV_PER",
          "mission_speed_m_s": "SPEED", "mission_accel_m_s2": "ACCEL", "mission_radius_m": "RADIUS",
          "mission_yaw_rate_deg_s": "YAW_RATE", "mission_yaw_accel_deg_s2": "YAW_ACCEL",
          "reference": "REF", "observer": "OBS", "magnitude": "MAG", "rate_per_s": "RATE",
          "mission_max_distance_m": "MAX_DIST"}
MAX_NAME = 16


@dataclass(frozen=True)
class Param:
    """One parameter: ``name`` (≤ 16 characters), the ``group`` and ``field`` it sets (``axis``
    its element of a 6-vector field), ``unit``, ``integer`` (sent as MAV_PARAM_TYPE_INT32,
    else REAL32), ``in_flight`` (may change while tracking)."""

    name: str
    group: str
    field: str
    axis: int | None
    unit: str
    description: str
    integer: bool = False
    in_flight: bool = True


@dataclass
class Group:
    """A group of parameters: ``get()`` its current object, ``apply(new)`` installs a new one
    (validated by its constructor), ``prefix`` of its parameter names, per field its unit and
    description (a field holding a tuple is a 6-vector: one parameter per axis)."""

    key: str
    prefix: str
    get: Callable[[], object]
    apply: Callable[[object], None]
    fields: dict  # field -> (unit, description)
    in_flight: bool = True
    axes: tuple = AXES  # the names of a 6-vector's elements (NED/attitude; body wrench axes: BODY_AXES)


class ParamRefused(ConfigError):
    """A PARAM_SET or a parameter file line that cannot be applied; the message says why."""


#: parameter-name prefixes of the laws' and observers' gains ([gains.*] of a scenario)
LAW_PREFIXES = {"ftss": "FTSS", "ft": "FT", "sm": "SM", "pid": "PID"}
OBSERVER_PREFIXES = {"accel-free": "AFO", "paper": "PDO"}
#: what each gain is (docs/laws.md, the paper's Table 1); units: the laws work on errors in m
#: and rad, so their gains are 1/s-like rates or exponents
_GAIN_TEXT = {
    ("ftss", "alpha1"): ("1/s", "step-1 gain α1 (ψ1 of eq. 35), the sig^p1 term"),
    ("ftss", "beta1"): ("1/s", "step-1 gain β1 (ψ1 of eq. 35), the sig^g1 term"),
    ("ftss", "alpha2"): ("1/s", "step-2 gain α2 (ψ2 of eq. 41), the sig^p2 term"),
    ("ftss", "beta2"): ("1/s", "step-2 gain β2 (ψ2 of eq. 41), the sig^g2 term"),
    ("ftss", "p1"): ("", "step-1 exponent p1, 0 < p1 < 1 (Lemma 3)"),
    ("ftss", "g1"): ("", "step-1 exponent g1 > 1 (Lemma 3)"),
    ("ftss", "p2"): ("", "step-2 exponent p2, 0 < p2 < 1"),
    ("ftss", "g2"): ("", "step-2 exponent g2 > 1"),
    ("ftss", "nns_epsilon"): ("", "NNS regularisation of ‖ξ‖^(p-1) (docs/decisions.md §18)"),
    ("ftss", "anti_windup_rate"): ("1/s", "anti-windup rate k_χ (0: the paper's law)"),
    ("ft", "k_a"): ("", "FT1 = k_a, gain of sig^a(e2) (eq. 65)"),
    ("ft", "a"): ("", "FT1' = a, 0 < a < 1"),
    ("ft", "k_b"): ("", "FT2 = k_b, gain of sig^b(ε)"),
    ("ft", "b"): ("", "FT2' = b, 0 < b < 1"),
    ("ft", "k_c"): ("", "k_c of the sliding variable ε (eq. 66)"),
    ("sm", "c"): ("1/s", "sliding-surface slope c (eq. 67)"),
    ("sm", "rho"): ("", "reaching gain ρ"),
    ("sm", "k"): ("", "reaching gain k"),
    ("sm", "eth"): ("", "reaching exponent ð"),
    ("pid", "pos_p"): ("1/s", "position-to-velocity P gain"),
    ("pid", "vel_p"): ("1/s", "velocity P gain (per unit mass/inertia)"),
    ("pid", "vel_i"): ("1/s²", "velocity I gain"),
    ("pid", "vel_imax"): ("m/s², rad/s²", "integrator limit"),
    ("pid", "vel_max"): ("m/s, rad/s", "velocity demand limit"),
    ("pid", "ff"): ("", "reference feed-forward (1: full)"),
}
BOUND_FIELDS = {"initial": ("m, rad", "bound Ω_0 at the start of tracking (eq. 32)"),
                "final": ("m, rad", "bound Ω_t it shrinks to"),
                "decay_rate_per_s": ("1/s", "decay rate λ of the bound")}
SERVICE_FIELDS = {"failsafe_periods": ("periods", "control periods without a valid state before failsafe"),
                  "bound_recovery_periods": ("periods", "periods outside the bound before it is re-armed")}
MISSION_FIELDS = {"mission_speed_m_s": ("m/s", "peak speed of a mission's reference (DO_CHANGE_SPEED changes it)"),
                  "mission_accel_m_s2": ("m/s²", "peak acceleration of a mission's reference (capped by the "
                                                 "actuators' authority)"),
                  "mission_yaw_rate_deg_s": ("deg/s", "peak yaw rate of a mission's turns"),
                  "mission_yaw_accel_deg_s2": ("deg/s²", "peak yaw acceleration of a mission's turns (capped by "
                                                         "the actuators' authority)"),
                  "mission_radius_m": ("m", "acceptance radius of an item that gives none"),
                  "mission_max_distance_m": ("m", "how far from home a mission item may be")}


@dataclass(frozen=True)
class TelemetryRates:
    """The Zenoh telemetry rates per topic (``[telemetry] rates_hz``) as one parameter group:
    Hz, 0 off, validated as the config file's table is (>= 0; at most 100 Hz)."""

    state: float = check(DEFAULT_RATES_HZ["state"], Number(ge=0, le=100))
    reference: float = check(DEFAULT_RATES_HZ["reference"], Number(ge=0, le=100))
    errors: float = check(DEFAULT_RATES_HZ["errors"], Number(ge=0, le=100))
    observer: float = check(DEFAULT_RATES_HZ["observer"], Number(ge=0, le=100))
    wrench: float = check(DEFAULT_RATES_HZ["wrench"], Number(ge=0, le=100))
    status: float = check(DEFAULT_RATES_HZ["status"], Number(ge=0, le=100))

    def __post_init__(self) -> None:
        check_fields(self, "telemetry.rates_hz.")

    @classmethod
    def of(cls, rates_hz: dict) -> "TelemetryRates":
        return cls(**{k: float(v) for k, v in rates_hz.items()})

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


LIMIT_FIELDS = {"magnitude": ("N, N·m", "[limits] largest |force| / |torque| the actuators deliver, body axis"),
                "rate_per_s": ("N/s, N·m/s", "[limits] largest change of force / torque per second, body axis")}
TELEMETRY_FIELDS = {name: ("Hz", f"Zenoh telemetry rate of the {name} topic (0: off)")
                    for name in DEFAULT_RATES_HZ}


def gains_fields(name: str, gains) -> dict:
    """{field: (unit, description)} of the gains object of law or observer ``name`` (its
    class's fields, in order)."""
    return {f.name: _GAIN_TEXT.get((name, f.name), ("", f"gain {f.name}")) for f in dataclasses.fields(gains)}


def _name(prefix: str, field: str, axis: int | None, axes=AXES) -> str:
    base = _SHORT.get(field, field.upper())
    name = f"{prefix}_{base}" + (f"_{axes[axis]}" if axis is not None else "")
    if len(name) > MAX_NAME:
        raise ValueError(f"parameter name {name!r} is longer than {MAX_NAME} characters: add it to _SHORT")
    return name


class ParameterTable:
    """The parameters of ``groups`` in a fixed order: ``params`` (index = position), ``value(name)``,
    ``set(name, value, tracking)`` -> the value now in force (raises :class:`ParamRefused`)."""

    def __init__(self, groups: list[Group]):
        self.groups = {g.key: g for g in groups}
        self.params: list[Param] = []
        for g in groups:
            obj = g.get()
            for field, (unit, text) in g.fields.items():
                v = getattr(obj, field)
                integer = isinstance(v, int) and not isinstance(v, bool)
                axes = range(6) if isinstance(v, tuple) else (None,)
                for a in axes:
                    self.params.append(Param(_name(g.prefix, field, a, g.axes), g.key, field, a, unit,
                                             text + ("" if a is None else f" ({g.axes[a]})"), integer, g.in_flight))
        self.by_name = {p.name: p for p in self.params}
        if len(self.by_name) != len(self.params):
            raise ValueError("two parameters share a name")

    def __len__(self) -> int:
        return len(self.params)

    def index(self, name: str) -> int:
        return self.params.index(self.by_name[name])

    def value(self, name: str) -> float:
        p = self.by_name[name]
        v = getattr(self.groups[p.group].get(), p.field)
        return float(v if p.axis is None else v[p.axis])

    def set(self, name: str, value: float, tracking: bool = False) -> float:
        """Apply ``value`` to parameter ``name``; returns the value in force. Raises
        :class:`ParamRefused` naming why (unknown name, not a number, refused by the group's
        validation, not while tracking); then nothing changed."""
        p = self.by_name.get(name)
        if p is None:
            raise ParamRefused("no such parameter", key=name)
        if not math.isfinite(value):
            raise ParamRefused(f"{value} is not a finite number", key=name)
        if tracking and not p.in_flight:
            raise ParamRefused("cannot change while tracking: switch to standby first", key=name)
        if p.integer:
            if value != round(value):
                raise ParamRefused(f"must be an integer, got {value}", key=name)
            value = int(round(value))
        g = self.groups[p.group]
        obj = g.get()
        if p.axis is None:
            new_field = value
        else:
            vec = list(getattr(obj, p.field))
            vec[p.axis] = value
            new_field = tuple(vec)
        try:
            new = dataclasses.replace(obj, **{p.field: new_field})
        except ConfigError as exc:  # the key it names is the scenario's (gains.ftss.p1): said as well
            raise ParamRefused(f"{value:g} refused: {exc.message} ({exc.key})", key=name) from None
        g.apply(new)
        return self.value(name)


def save_parm(path: str | Path, values: dict[str, float]) -> None:
    """Write ``values`` to ``path`` atomically: a temporary file in the same directory,
    fsynced, renamed over ``path``, the directory fsynced (the old file or the new survives a
    crash, never a torn one)."""
    path = Path(path)
    text = "# airship_fc parameters set over MAVLink (NAME VALUE); loaded at start\n" + "".join(
        f"{name} {value!r}\n" for name, value in sorted(values.items()))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def load_parm(path: str | Path) -> dict[str, float]:
    """``NAME VALUE`` lines (``#`` comments, blank lines) -> {name: value}; a malformed line
    raises :class:`ParamRefused` naming the file and line. A missing file is empty."""
    path = Path(path)
    if not path.exists():
        return {}
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.replace(",", " ").split()
        try:
            if len(parts) != 2:
                raise ValueError
            out[parts[0]] = float(parts[1])
        except ValueError:
            raise ParamRefused(f"{path}:{n}: expected NAME VALUE, got {line!r}") from None
    return out


def reference_table(table: ParameterTable) -> str:
    """The Markdown reference of every parameter (docs/parameters.md): name, unit, default
    (the value in ``table`` now: build it from the defaults), in flight, description."""
    lines = ["| # | name | unit | default | in flight | description |", "|---|---|---|---|---|---|"]
    for i, p in enumerate(table.params):
        v = table.value(p.name)
        lines.append(f"| {i} | `{p.name}` | {p.unit or '—'} | {int(v) if p.integer else format(v, 'g')} | "
                     f"{'yes' if p.in_flight else 'no'} | {p.description} |")
    return "\n".join(lines) + "\n"


HEADER = """# Parameters

The service's parameters, as a ground station reads and sets them over the MAVLink parameter
microservice (docs/mavlink.md, "Parameters"). Generated by `python -m
airship_fc.service.parameters` from the code (a test checks it is current); the defaults are
those of the paper's scenario with the service's default law and observer — a scenario file's
`[gains.*]` and `[bounds]` change them, and values set over MAVLink persist in `--params FILE`.
A value is validated exactly as the same key in a scenario file is; "in flight: no" means the
service refuses it while tracking (switch to standby first). Integer parameters are sent as
MAV_PARAM_TYPE_INT32 with C-cast encoding (the value as a float, as ArduPilot does), the rest
as REAL32. Axes: N, E, D (m), R, P, Y (roll, pitch, yaw; rad).

A scenario with `[limits]` (the wrench limiter) has twelve more, after these: `LIM_MAG_FX` …
`LIM_MAG_MZ` (largest |force| N / |torque| N·m per body FRD axis) and `LIM_RATE_FX` …
`LIM_RATE_MZ` (per second), not in flight. The actuator set's own limits (propeller thrust,
tilt and fin ranges) and the estimator's noise settings are not parameters yet: they are built
into the allocator and the filter at start; change them in the scenario file.

"""


def main() -> int:  # pragma: no cover - a maintainer's tool; the test compares its output
    """Write docs/parameters.md (run from the repository root)."""
    from airship_fc.scenario import paper_scenario
    from airship_fc.service.config import ServiceConfig
    from airship_fc.service.service import ControlService

    table = ControlService(ServiceConfig(), paper_scenario()).parameters
    Path("docs/parameters.md").write_text(HEADER + reference_table(table))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
