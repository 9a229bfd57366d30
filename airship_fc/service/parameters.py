"""The service's parameters: what a ground station reads and sets over the MAVLink parameter
microservice (PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE), and the
file they persist in. Which parameters there are is declared in
:mod:`airship_fc.service.param_groups`; docs/parameters.md is generated from it
(``python -m tools.param_docs``).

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
from airship_fc.files import read_text

AXES = ("N", "E", "D", "R", "P", "Y")  # north, east, down; roll, pitch, yaw
BODY_AXES = ("FX", "FY", "FZ", "MX", "MY", "MZ")  # body FRD force and torque
_SHORT = {"nns_epsilon": "NNS_EPS", "anti_windup_rate": "AW_RATE", "decay_rate_per_s": "LAM", "initial": "W0",
          "final": "WT", "failsafe_periods": "PERIODS", "bound_recovery_periods": "RECOV_PER",
          "mission_speed_m_s": "SPEED", "mission_accel_m_s2": "ACCEL", "mission_radius_m": "RADIUS",
          "mission_yaw_rate_deg_s": "YAW_RATE", "mission_yaw_accel_deg_s2": "YAW_ACCEL",
          "reference": "REF", "observer": "OBS", "magnitude": "MAG", "rate_per_s": "RATE",
          "mission_max_distance_m": "MAX_DIST", "mission_home_item": "HOME_ITEM", "plausible_accel_m_s2": "ACC_MAX",
          "axis_rate": "AX_RATE", "velocity_scale": "V_SCALE",
          "state_pos_std_m": "POS_STD", "state_vel_std_m_s": "VEL_STD", "state_att_std_rad": "ATT_STD",
          "state_rate_std_rad_s": "RATE_STD"}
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
    limits: str = ""  # the range in words ("> 0 and <= 1000"), as the validation checks it
    why: str = ""  # why the range is what it is


def field_rule(obj, field: str):
    """The validation rule of ``field`` of the dataclass ``obj`` (validate.check), or None."""
    for f in dataclasses.fields(obj):
        if f.name == field:
            return f.metadata.get("check")
    return None


@dataclass
class Group:
    """A group of parameters: ``get()`` its current object, ``apply(new)`` installs a new one
    (validated by its constructor), ``prefix`` of its parameter names, per field its unit and
    description (a field holding a tuple is a 6-vector: one parameter per axis)."""

    key: str
    prefix: str
    get: Callable[[], object]
    apply: Callable[[object], None]
    fields: dict  # field -> (unit, description[, limits, why]: when the field's own rule does not say)
    in_flight: bool = True
    axes: tuple = AXES  # the names of a 6-vector's elements (NED/attitude; body wrench axes: BODY_AXES)


class ParamRefused(ConfigError):
    """A PARAM_SET or a parameter file line that cannot be applied; the message says why.
    ``in_flight``: refused only because the law flies (the value itself is valid)."""

    in_flight = False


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
            for field, (unit, text, *said) in g.fields.items():
                v = getattr(obj, field)
                integer = isinstance(v, int) and not isinstance(v, bool)
                axes = range(6) if isinstance(v, tuple) else (None,)
                rule = field_rule(obj, field)
                limits, why = said if said else (rule.range_text(), rule.why) if rule is not None else ("", "")
                for a in axes:
                    self.params.append(Param(_name(g.prefix, field, a, g.axes), g.key, field, a, unit,
                                             text + ("" if a is None else f" ({g.axes[a]})"), integer, g.in_flight,
                                             limits, why))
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
        self.set_many({name: value}, tracking)
        return self.value(name)

    def set_many(self, values: dict[str, float], tracking: bool = False) -> None:
        """Apply several values at once (a parameter file): each group is built anew with all
        its changed fields together, so a rule across fields (the bound's Ω_0 ≥ Ω_∞) judges the
        values as they will be, not one at a time against the old ones; every group is built
        before any is applied. Raises :class:`ParamRefused` as :meth:`set`; then nothing changed."""
        changes: dict[str, dict] = {}  # group -> field -> new value
        named: dict[str, list] = {}  # group -> (name, value) set in it
        for name, value in values.items():
            p, value = self._checked(name, value, tracking)
            fields = changes.setdefault(p.group, {})
            if p.axis is None:
                fields[p.field] = value
            else:
                vec = list(fields.get(p.field, getattr(self.groups[p.group].get(), p.field)))
                vec[p.axis] = value
                fields[p.field] = tuple(vec)
            named.setdefault(p.group, []).append((name, value))
        built = {}
        for key, fields in changes.items():
            try:
                built[key] = dataclasses.replace(self.groups[key].get(), **fields)
            except ConfigError as exc:  # the key it names is the scenario's (gains.ftss.p1): said as well
                what = named[key]
                text = f"{what[0][1]:g}" if len(what) == 1 else ", ".join(f"{n} {v:g}" for n, v in what)
                raise ParamRefused(f"{text} refused: {exc.message} ({exc.key})",
                                   key=", ".join(n for n, _ in what)) from None
        for key, new in built.items():
            self.groups[key].apply(new)

    def _checked(self, name: str, value: float, tracking: bool) -> tuple[Param, float]:
        """The parameter and ``value`` as it will be set (an integer's as int), or ParamRefused."""
        p = self.by_name.get(name)
        if p is None:
            raise ParamRefused("no such parameter", key=name)
        if not math.isfinite(value):
            raise ParamRefused(f"{value} is not a finite number", key=name)
        if tracking and not p.in_flight:
            refused = ParamRefused("cannot change while tracking: switch to standby first", key=name)
            refused.in_flight = True
            raise refused
        if p.integer:
            if value != round(value):
                raise ParamRefused(f"must be an integer, got {value}", key=name)
            value = int(round(value))
        return p, value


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


def load_parm(path: str | Path) -> tuple[dict[str, float], list[str]]:
    """``NAME VALUE`` lines (``#`` comments, blank lines) -> ({name: value}, problems): a line
    that cannot be read is skipped and named in ``problems`` ("file:line: why"); a file that
    cannot be read at all (not a regular file, too large, not UTF-8: :mod:`airship_fc.files`)
    is one problem. A missing file is empty."""
    path = Path(path)
    if not path.exists():
        return {}, []
    try:
        text = read_text(path, ParamRefused, "parameter")
    except ParamRefused as exc:
        return {}, [str(exc)]
    out, problems = {}, []
    for n, line in enumerate(text.splitlines(), 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        parts = text.replace(",", " ").split()
        try:
            if len(parts) != 2 or len(parts[0]) > MAX_NAME:
                raise ValueError
            value = float(parts[1])
        except ValueError:
            problems.append(f"{path}:{n}: expected NAME VALUE (a name of at most {MAX_NAME} characters)")
            continue
        if not math.isfinite(value):
            problems.append(f"{path}:{n}: {parts[0]}: {value} is not a finite number")
            continue
        out[parts[0]] = value
    return out, problems
