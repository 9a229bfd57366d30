"""Actuators: what the airship can really push with, and how a wrench is shared among them.

An :class:`ActuatorSet` (``[actuators]`` of a parameter file, docs/model.md "Actuators") is a
list of propellers and fins in body FRD about the centre of volume:

- a **propeller** pushes along its axis with a thrust in ``thrust_range_n`` (negative: reversed
  pitch); a *vectored* one turns its axis about ``tilt_axis_frd`` within ``±tilt_max_rad``.
  Thrust follows its command with a first-order lag; the tilt is rate limited.
- a **fin** (an all-moving tail surface) deflects within ``±deflection_max_rad`` at a limited
  rate; its force is ``q S C_Lα δ`` along ``force_axis_frd`` with ``q = ½ ρ V_a²`` from the
  airspeed V_a, so it is worth nothing in still air and little at 19 km.

Allocation works on *virtual* inputs ``u`` in which the wrench is linear, ``τ = B(V_a) u``: one
per fixed propeller (its thrust), two per vectored propeller (the force components along its
axis and along the tilt direction) and one per fin (its deflection);
:mod:`airship_fc.core.allocation` shares a wrench among them; their dynamics are
:mod:`airship_fc.core.actuator_dynamics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from airship_fc.errors import ParameterError
from airship_fc.validate import known_keys, number, numbers

AXES = ("fx", "fy", "fz", "mx", "my", "mz")


def _unit(v, key: str) -> tuple[float, float, float]:
    v = numbers(v, key, 3, error=ParameterError)
    n = math.sqrt(sum(c * c for c in v))
    if n < 1e-9:
        raise ParameterError("must not be the zero vector", key=key)
    return tuple(c / n for c in v)


def _choices(a: float, b: float, mag: float, lo: float, hi: float, tilt_max: float):
    """The forward (t1, λ1) and the reversed (t2, λ2) thrust and tilt for the force (a, b) of
    magnitude ``mag``, each clamped, with their squared force errors err1, err2."""
    lam1 = min(max(math.atan2(b, a), -tilt_max), tilt_max)
    t1 = min(max(mag, lo), hi)
    err1 = (t1 * math.cos(lam1) - a) ** 2 + (t1 * math.sin(lam1) - b) ** 2
    lam2 = min(max(math.atan2(-b, -a), -tilt_max), tilt_max)
    t2 = min(max(-mag, lo), hi)
    err2 = (t2 * math.cos(lam2) - a) ** 2 + (t2 * math.sin(lam2) - b) ** 2
    return t1, lam1, err1, t2, lam2, err2


def thrust_and_tilt(a: float, b: float, lo: float, hi: float, tilt_max: float) -> tuple[float, float]:
    """Thrust and tilt that come closest to the force (a along the axis, b along the tilt
    direction) within the thrust range [lo, hi] and ±tilt_max: forward thrust at atan2(b, a) or
    reversed thrust at atan2(-b, -a), each clamped, whichever lands nearer (a reversed propeller
    gives less, so near the tilt plane's normal the forward one usually wins; a tie: forward)."""
    mag = math.sqrt(a * a + b * b)  # not math.hypot: CPython's rounds differently from the C library's (numba)
    if mag == 0.0:
        return 0.0, 0.0
    t1, lam1, err1, t2, lam2, err2 = _choices(a, b, mag, lo, hi, tilt_max)
    return (t2, lam2) if err2 < err1 else (t1, lam1)


#: a vectored propeller asked for less than this share of its largest thrust keeps its tilt
#: (the direction of a near-zero force is noise); and a tilt change of 1 rad costs as much as this
#: share of its largest thrust of force error (between equally good forward and reversed choices)
TILT_HOLD_FRACTION = 0.05


def thrust_at_tilt(a: float, b: float, lo: float, hi: float, tilt_max: float, now: float) -> tuple[float, float]:
    """:func:`thrust_and_tilt` with the present tilt ``now`` (rad): below
    :data:`TILT_HOLD_FRACTION` of the largest thrust the tilt stays and the thrust is the force's
    component along it; above, of the forward and the reversed choice the one whose force error
    plus the tilt change's cost is least (a force along ±90° is met tilted up and forward, or
    down and reversed: without the cost the choice flips with the sign of a small a, and the
    swivel sweeps 180°)."""
    big = max(abs(lo), abs(hi))
    now = min(max(now, -tilt_max), tilt_max)
    mag = math.sqrt(a * a + b * b)
    if mag < TILT_HOLD_FRACTION * big:
        return min(max(a * math.cos(now) + b * math.sin(now), lo), hi), now
    kappa = (TILT_HOLD_FRACTION * big) ** 2
    t1, lam1, err1, t2, lam2, err2 = _choices(a, b, mag, lo, hi, tilt_max)
    c1 = err1 + kappa * (lam1 - now) ** 2
    c2 = err2 + kappa * (lam2 - now) ** 2
    return (t2, lam2) if c2 < c1 else (t1, lam1)


def commands_from_virtual_inputs(u, vectored, thrust_lo, thrust_hi, tilt_max, fin_max, now) -> np.ndarray:
    """:meth:`ActuatorSet.commands_from_virtual` on the set's layout arrays: per propeller
    ``vectored`` (0/1), its thrust range and tilt limit; per fin its deflection limit. With
    ``now`` (the present positions, command order; empty: none) a tilt moves only as
    :func:`thrust_at_tilt` lets it."""
    out = np.empty(len(u))
    i = 0
    for n in range(len(vectored)):
        if vectored[n]:
            if now.shape[0] > 0:
                out[i], out[i + 1] = thrust_at_tilt(u[i], u[i + 1], thrust_lo[n], thrust_hi[n], tilt_max[n], now[i + 1])
            else:
                out[i], out[i + 1] = thrust_and_tilt(u[i], u[i + 1], thrust_lo[n], thrust_hi[n], tilt_max[n])
            i += 2
        else:
            out[i] = min(max(u[i], thrust_lo[n]), thrust_hi[n])
            i += 1
    for f in range(len(fin_max)):
        out[i] = min(max(u[i], -fin_max[f]), fin_max[f])
        i += 1
    return out


def virtual_inputs(c, vectored) -> np.ndarray:
    """:meth:`ActuatorSet.virtual_from_commands`: a vectored propeller's (thrust, tilt) becomes
    (T cos λ, T sin λ); the other commands are their own virtual inputs."""
    out = np.empty(len(c))
    i = 0
    for n in range(len(vectored)):
        if vectored[n]:
            t, lam = c[i], c[i + 1]
            out[i], out[i + 1] = t * math.cos(lam), t * math.sin(lam)
            i += 2
        else:
            out[i] = c[i]
            i += 1
    for j in range(i, len(c)):
        out[j] = c[j]
    return out


def effectiveness_matrix(props, fins, q):
    """B (6, n_virtual) at dynamic pressure ``q``: the propellers' static columns, then the
    fins' columns per unit q·δ times q."""
    return np.ascontiguousarray(np.hstack((props, q * fins)))


def actuator_wrench(props, fins, v, q):
    """Body FRD wrench (6,) of the virtual inputs ``v``: the propellers' static columns times
    their inputs plus the fins' columns per unit q·δ times the dynamic pressure ``q``."""
    n = props.shape[1]
    return props @ v[:n] + q * (fins @ v[n:])


def propeller_power_w(thrust_n, diameter_m, figure_of_merit, motor_efficiency, air_density_kg_m3):
    """Momentum theory (static, no inflow): P = |T|^1.5 / (FM η √(2ρA)), A the disc area."""
    area = math.pi * 0.25 * diameter_m ** 2
    return abs(thrust_n) ** 1.5 / (figure_of_merit * motor_efficiency * math.sqrt(2.0 * air_density_kg_m3 * area))


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@dataclass(frozen=True)
class Propeller:
    """One propeller. Positions m FRD from the CV; thrust N; tilt rad; time constant s; rate rad/s."""

    name: str
    position_frd_m: tuple
    axis_frd: tuple
    thrust_range_n: tuple
    diameter_m: float
    time_constant_s: float
    tilt_axis_frd: tuple | None = None
    tilt_max_rad: float = 0.0
    tilt_rate_rad_s: float = 0.0
    figure_of_merit: float = 0.7
    motor_efficiency: float = 0.9
    source: str = ""

    @property
    def vectored(self) -> bool:
        return self.tilt_axis_frd is not None and self.tilt_max_rad > 0

    @property
    def tilt_direction_frd(self) -> tuple:
        """Where the thrust turns for a positive tilt: tilt axis × thrust axis."""
        return _cross(self.tilt_axis_frd, self.axis_frd)

    @property
    def max_abs_thrust_n(self) -> float:
        return max(abs(self.thrust_range_n[0]), abs(self.thrust_range_n[1]))

    def electric_power_w(self, thrust_n: float, air_density_kg_m3: float) -> float:
        """Momentum theory (static, no inflow): P = |T|^1.5 / (FM η √(2ρA)); conservative in
        forward flight, where the inflow lowers the induced power (docs/model.md)."""
        return propeller_power_w(thrust_n, self.diameter_m, self.figure_of_merit, self.motor_efficiency,
                                 air_density_kg_m3)


@dataclass(frozen=True)
class Fin:
    """One all-moving fin: centre of pressure m FRD, force direction for positive deflection,
    area m², lift slope 1/rad, deflection rad, rate rad/s."""

    name: str
    position_frd_m: tuple
    force_axis_frd: tuple
    area_m2: float
    lift_slope_per_rad: float
    deflection_max_rad: float
    rate_rad_s: float
    source: str = ""


_PROP_KEYS = {"name", "position_frd_m", "axis_frd", "thrust_range_n", "diameter_m", "time_constant_s",
              "tilt_axis_frd", "tilt_max_rad", "tilt_rate_rad_s", "figure_of_merit", "motor_efficiency", "source"}
_FIN_KEYS = {"name", "position_frd_m", "force_axis_frd", "area_m2", "lift_slope_per_rad", "deflection_max_rad",
             "rate_rad_s", "source"}


def _propeller(t: dict, key: str) -> Propeller:
    known_keys(t, _PROP_KEYS, key, error=ParameterError)
    for k in ("name", "position_frd_m", "axis_frd", "thrust_range_n", "diameter_m", "time_constant_s", "source"):
        if k not in t:
            raise ParameterError("missing", key=f"{key}.{k}")
    lo, hi = numbers(t["thrust_range_n"], f"{key}.thrust_range_n", 2, error=ParameterError)
    if not lo <= 0.0 < hi:
        raise ParameterError(f"expected [min <= 0, max > 0] N, got {[lo, hi]}", key=f"{key}.thrust_range_n")
    tilt_axis = t.get("tilt_axis_frd")
    axis = _unit(t["axis_frd"], f"{key}.axis_frd")
    tilt_max = number(t.get("tilt_max_rad", 0.0), f"{key}.tilt_max_rad", ge=0, le=math.pi / 2, error=ParameterError)
    if tilt_axis is not None:
        tilt_axis = _unit(tilt_axis, f"{key}.tilt_axis_frd")
        if abs(sum(a * b for a, b in zip(axis, tilt_axis))) > 1e-6:
            raise ParameterError("must be perpendicular to axis_frd", key=f"{key}.tilt_axis_frd")
        if tilt_max <= 0:
            raise ParameterError("a vectored propeller needs tilt_max_rad > 0", key=f"{key}.tilt_max_rad")
    return Propeller(
        name=str(t["name"]), position_frd_m=numbers(t["position_frd_m"], f"{key}.position_frd_m", 3,
                                                    error=ParameterError),
        axis_frd=axis, thrust_range_n=(lo, hi),
        diameter_m=number(t["diameter_m"], f"{key}.diameter_m", gt=0, error=ParameterError),
        time_constant_s=number(t["time_constant_s"], f"{key}.time_constant_s", gt=0, error=ParameterError),
        tilt_axis_frd=tilt_axis, tilt_max_rad=tilt_max,
        tilt_rate_rad_s=(0.0 if tilt_axis is None else
                         number(t.get("tilt_rate_rad_s"), f"{key}.tilt_rate_rad_s", gt=0, error=ParameterError,
                                expected="a tilt rate > 0 rad/s for a vectored propeller")),
        figure_of_merit=number(t.get("figure_of_merit", 0.7), f"{key}.figure_of_merit", gt=0, le=1,
                               error=ParameterError),
        motor_efficiency=number(t.get("motor_efficiency", 0.9), f"{key}.motor_efficiency", gt=0, le=1,
                                error=ParameterError),
        source=str(t["source"]))


def _fin(t: dict, key: str) -> Fin:
    known_keys(t, _FIN_KEYS, key, error=ParameterError)
    for k in _FIN_KEYS:
        if k not in t:
            raise ParameterError("missing", key=f"{key}.{k}")
    return Fin(
        name=str(t["name"]), position_frd_m=numbers(t["position_frd_m"], f"{key}.position_frd_m", 3,
                                                    error=ParameterError),
        force_axis_frd=_unit(t["force_axis_frd"], f"{key}.force_axis_frd"),
        area_m2=number(t["area_m2"], f"{key}.area_m2", gt=0, error=ParameterError),
        lift_slope_per_rad=number(t["lift_slope_per_rad"], f"{key}.lift_slope_per_rad", gt=0, error=ParameterError),
        deflection_max_rad=number(t["deflection_max_rad"], f"{key}.deflection_max_rad", gt=0, le=math.pi / 4,
                                  error=ParameterError),
        rate_rad_s=number(t["rate_rad_s"], f"{key}.rate_rad_s", gt=0, error=ParameterError),
        source=str(t["source"]))


@dataclass(frozen=True)
class ActuatorSet:
    """The propellers and fins of one airship, and the air density their forces use.

    ``commands`` (what is sent to the vehicle, in this order): per propeller its thrust N and,
    if vectored, its tilt rad; per fin its deflection rad — :attr:`command_names` names them.
    """

    propellers: tuple = ()
    fins: tuple = ()
    air_density_kg_m3: float = 0.104
    _columns: tuple = field(default=(), repr=False, compare=False)
    #: (vectored 0/1, thrust low, thrust high, tilt limit) per propeller and the fins'
    #: deflection limits, as arrays: what the module functions above take
    layout: tuple = field(default=(), repr=False, compare=False)

    def __post_init__(self):
        names = [a.name for a in self.propellers + self.fins]
        if len(set(names)) != len(names):
            raise ParameterError(f"actuator names must be unique, got {names}", key="actuators")
        if not names:
            raise ParameterError("an actuator set needs at least one propeller or fin", key="actuators")
        object.__setattr__(self, "_columns", self._build_columns())
        object.__setattr__(self, "layout", (np.array([1 if p.vectored else 0 for p in self.propellers], dtype=np.int64),
                                            np.array([p.thrust_range_n[0] for p in self.propellers], dtype=float),
                                            np.array([p.thrust_range_n[1] for p in self.propellers], dtype=float),
                                            np.array([p.tilt_max_rad for p in self.propellers], dtype=float),
                                            np.array([f.deflection_max_rad for f in self.fins], dtype=float)))

    @classmethod
    def from_table(cls, table: dict, air_density_kg_m3: float) -> "ActuatorSet":
        if not isinstance(table, dict):
            raise ParameterError("expected a table with [[actuators.propeller]] and [[actuators.fin]]",
                                 key="actuators")
        known_keys(table, {"propeller", "fin"}, "actuators", error=ParameterError)
        props = table.get("propeller", [])
        fins = table.get("fin", [])
        for key, lst in (("actuators.propeller", props), ("actuators.fin", fins)):
            if not isinstance(lst, list) or not all(isinstance(t, dict) for t in lst):
                raise ParameterError("expected an array of tables", key=key)
        return cls(tuple(_propeller(t, f"actuators.propeller[{i}]") for i, t in enumerate(props)),
                   tuple(_fin(t, f"actuators.fin[{i}]") for i, t in enumerate(fins)), float(air_density_kg_m3))

    # -- structure ----------------------------------------------------------------------
    @property
    def names(self) -> tuple:
        return tuple(a.name for a in self.propellers + self.fins)

    @property
    def command_names(self) -> tuple:
        out = []
        for p in self.propellers:
            out.append(f"{p.name}.thrust_n")
            if p.vectored:
                out.append(f"{p.name}.tilt_rad")
        out += [f"{f.name}.deflection_rad" for f in self.fins]
        return tuple(out)

    @property
    def n_commands(self) -> int:
        return len(self.command_names)

    @property
    def n_virtual(self) -> int:
        return sum(2 if p.vectored else 1 for p in self.propellers) + len(self.fins)

    def command_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limit of every command (N or rad)."""
        lo, hi = [], []
        for p in self.propellers:
            lo.append(p.thrust_range_n[0])
            hi.append(p.thrust_range_n[1])
            if p.vectored:
                lo.append(-p.tilt_max_rad)
                hi.append(p.tilt_max_rad)
        for f in self.fins:
            lo.append(-f.deflection_max_rad)
            hi.append(f.deflection_max_rad)
        return np.array(lo), np.array(hi)

    def virtual_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box of the virtual inputs: the bounding box of each propeller's reachable forces
        (along its axis within the thrust range; across it up to max|T| sin(tilt_max)), and the
        fins' deflection range."""
        lo, hi = [], []
        for p in self.propellers:
            lo.append(p.thrust_range_n[0])
            hi.append(p.thrust_range_n[1])
            if p.vectored:
                b = p.max_abs_thrust_n * math.sin(p.tilt_max_rad)
                lo.append(-b)
                hi.append(b)
        for f in self.fins:
            lo.append(-f.deflection_max_rad)
            hi.append(f.deflection_max_rad)
        return np.array(lo), np.array(hi)

    def unit_columns(self):
        """(static columns of the propellers' virtual inputs (6, n_p), fin columns per unit q·δ
        (6, n_f)), computed once."""
        return self._columns

    def _build_columns(self):
        props, fins = [], []
        for p in self.propellers:
            dirs = [p.axis_frd] + ([p.tilt_direction_frd] if p.vectored else [])
            for d in dirs:
                props.append(tuple(d) + _cross(p.position_frd_m, d))
        for f in self.fins:
            k = f.area_m2 * f.lift_slope_per_rad
            d = tuple(k * c for c in f.force_axis_frd)
            fins.append(d + _cross(f.position_frd_m, d))
        # C order: numpy and numba then hand the same layouts to BLAS, and round alike (core/linalg.py)
        return np.ascontiguousarray(np.array(props).T.reshape(6, -1)), np.ascontiguousarray(np.array(fins).T.reshape(6, -1))

    def effectiveness(self, airspeed_m_s: float) -> np.ndarray:
        """B (6, n_virtual): the wrench (N, N·m) per unit of each virtual input at airspeed V_a."""
        props, fins = self.unit_columns()
        return effectiveness_matrix(props, fins, 0.5 * self.air_density_kg_m3 * airspeed_m_s * airspeed_m_s)

    # -- virtual inputs <-> commands <-> wrench -------------------------------------------
    def commands_from_virtual(self, u) -> np.ndarray:
        """Commands each actuator can take for virtual inputs ``u``: a vectored propeller's
        force (a, b) becomes the thrust and tilt within their ranges that come closest to it
        (forward or reversed thrust, never tilting past ±tilt_max); fins clamped."""
        return commands_from_virtual_inputs(np.asarray(u, dtype=float), *self.layout, np.zeros(0))

    def virtual_from_commands(self, c) -> np.ndarray:
        """The virtual inputs actuator positions ``c`` (thrust, tilt, deflection) amount to."""
        return virtual_inputs(np.asarray(c, dtype=float), self.layout[0])

    def wrench(self, positions, airspeed_m_s: float) -> np.ndarray:
        """Body FRD wrench (6,) N, N·m of actuator positions (thrust N, tilt rad, deflection rad)."""
        props, fins = self._columns
        q = 0.5 * self.air_density_kg_m3 * airspeed_m_s * airspeed_m_s
        return actuator_wrench(props, fins, self.virtual_from_commands(positions), q)

    def thrusts(self, positions) -> list:
        """The propellers' thrusts (N) in ``positions``."""
        out, i = [], 0
        for p in self.propellers:
            out.append(float(positions[i]))
            i += 2 if p.vectored else 1
        return out

    def electric_power_w(self, positions) -> float:
        return sum(p.electric_power_w(t, self.air_density_kg_m3) for p, t in zip(self.propellers,
                                                                                  self.thrusts(positions)))

    def authority(self, airspeed_m_s: float) -> np.ndarray:
        """Per axis, the largest |τ_i| the box can produce alone (N, N·m): Σ_j |B_ij| max|u_j|."""
        lo, hi = self.virtual_bounds()
        return np.abs(self.effectiveness(airspeed_m_s)) @ np.maximum(np.abs(lo), np.abs(hi))

    def command_index(self, name: str) -> list[int]:
        """Indices in the command vector of the actuator ``name`` (thrust[, tilt] or deflection)."""
        idx = [i for i, n in enumerate(self.command_names) if n.split(".")[0] == name]
        if not idx:
            raise ParameterError(f"no actuator named {name!r} (have: {', '.join(self.names)})", key="actuators")
        return idx
