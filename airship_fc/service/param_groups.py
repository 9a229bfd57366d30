"""The parameters a ground station reads and sets, declared: every group, its name prefix,
its fields (unit, description) and what it tunes, in the fixed order that gives each
parameter its index (docs/parameters.md is generated from this: ``python -m tools.param_docs``).

Groups: the gains of every law and every observer (the flying ones retuned live; the others
are what the next start of that law or observer takes), the bound schedule (not while
tracking), the failsafe and mission settings, the telemetry rates, and with a scenario's
``[limits]`` its wrench limits. The mechanism (names, validation, the ``.parm`` file) is
:mod:`airship_fc.service.parameters`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from airship_fc.core.bounds import MAX_BOUND, MAX_DECAY_RATE, MIN_BOUND
from airship_fc.core.gains import gains_from_dict
from airship_fc.core.laws import LAWS
from airship_fc.core.limits import WrenchLimiter
from airship_fc.core.observers import OBSERVERS
from airship_fc.service.parameters import BODY_AXES, Group, ParameterTable
from airship_fc.service.settings import Settings
from airship_fc.telemetry.config import DEFAULT_RATES_HZ
from airship_fc.validate import Number, check, check_fields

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
    ("ftss", "axis_rate"): ("", "share of the rate gains on this axis, ψ1 and ψ2 (1: the paper's law; ours)"),
    ("ftss", "velocity_scale"): ("m/s, rad/s", "step 2's norm counts this axis's ξ2 over this scale (1: the paper's)"),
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
BOUND_FIELDS = {"initial": ("m, rad", "bound Ω_0 at the start of tracking (eq. 32)",
                            f">= Ω_t, <= {MAX_BOUND:g}", "a wider bound asks nothing of the law (ξ ≈ 0)"),
                "final": ("m, rad", "bound Ω_t it shrinks to", f">= {MIN_BOUND:g}",
                          "finer than any sensor resolves: the ETF would divide by nothing"),
                "decay_rate_per_s": ("1/s", "decay rate λ of the bound", f">= 0 and <= {MAX_DECAY_RATE:g}",
                                     "faster, the bound reaches Ω_t within a period")}
SERVICE_FIELDS = {"failsafe_periods": ("periods", "control periods without a valid state before failsafe"),
                  "bound_recovery_periods": ("periods", "periods outside the bound before it is re-armed"),
                  "plausible_accel_m_s2": ("m/s², rad/s²", "failsafe past this |M⁻¹τ| the law asks (a wrench no "
                                                           "airship can mean)")}
MISSION_FIELDS = {"mission_speed_m_s": ("m/s", "peak speed of a mission's reference (DO_CHANGE_SPEED changes it)"),
                  "mission_accel_m_s2": ("m/s²", "peak acceleration of a mission's reference (capped by the "
                                                 "actuators' authority)"),
                  "mission_yaw_rate_deg_s": ("deg/s", "peak yaw rate of a mission's turns"),
                  "mission_yaw_accel_deg_s2": ("deg/s²", "peak yaw acceleration of a mission's turns (capped by "
                                                         "the actuators' authority)"),
                  "mission_radius_m": ("m", "acceptance radius of an item that gives none"),
                  "mission_max_distance_m": ("m", "how far from home a mission item may be"),
                  "mission_home_item": ("", "item 0: 0 the first item, flown (MAVSDK, QGroundControl); 1 home, never "
                                            "flown (ArduPilot's, MAVProxy's wp files); 2 home if it is the home "
                                            "position itself")}


_RATE_WHY = "0: off; at most 100 Hz, the control rate"


@dataclass(frozen=True)
class TelemetryRates:
    """The Zenoh telemetry rates per topic (``[telemetry] rates_hz``) as one parameter group:
    Hz, 0 off, validated as the config file's table is (>= 0; at most 100 Hz)."""

    state: float = check(DEFAULT_RATES_HZ["state"], Number(ge=0, le=100, why=_RATE_WHY))
    reference: float = check(DEFAULT_RATES_HZ["reference"], Number(ge=0, le=100, why=_RATE_WHY))
    errors: float = check(DEFAULT_RATES_HZ["errors"], Number(ge=0, le=100, why=_RATE_WHY))
    observer: float = check(DEFAULT_RATES_HZ["observer"], Number(ge=0, le=100, why=_RATE_WHY))
    wrench: float = check(DEFAULT_RATES_HZ["wrench"], Number(ge=0, le=100, why=_RATE_WHY))
    status: float = check(DEFAULT_RATES_HZ["status"], Number(ge=0, le=100, why=_RATE_WHY))

    def __post_init__(self) -> None:
        check_fields(self, "telemetry.rates_hz.")

    @classmethod
    def of(cls, rates_hz: dict) -> "TelemetryRates":
        return cls(**{k: float(v) for k, v in rates_hz.items()})

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


LIMIT_FIELDS = {"magnitude": ("N, N·m", "[limits] largest |force| / |torque| the actuators deliver, body axis",
                              "> 0", "a limit, not an off switch"),
                "rate_per_s": ("N/s, N·m/s", "[limits] largest change of force / torque per second, body axis",
                               "> 0", "a limit, not an off switch")}
STATE_FIELDS = {"state_pos_std_m": ("m", "position noise σ of the vehicle's state stream (0: estimated from it)"),
                "state_vel_std_m_s": ("m/s", "velocity noise σ of the vehicle's state stream (0: estimated)"),
                "state_att_std_rad": ("rad", "attitude noise σ of the vehicle's state stream (0: estimated)"),
                "state_rate_std_rad_s": ("rad/s", "body-rate noise σ of the vehicle's state stream (0: estimated)")}
TELEMETRY_FIELDS = {name: ("Hz", f"Zenoh telemetry rate of the {name} topic (0: off)")
                    for name in DEFAULT_RATES_HZ}


def gains_fields(name: str, gains) -> dict:
    """{field: (unit, description)} of the gains object of law or observer ``name`` (its
    class's fields, in order)."""
    return {f.name: _GAIN_TEXT.get((name, f.name), ("", f"gain {f.name}")) for f in dataclasses.fields(gains)}


@dataclass
class Tunables:
    """What the parameters tune: the ``controller`` flying ``law`` and ``observer`` (by name),
    the scenario's ``[gains.*]`` (the gains a law or observer not flying starts from), the
    ``settings`` in force, and ``on_settings(config)``: the parts that keep a setting of
    their own (the mode machine's failsafe periods, the telemetry's rates) told of a change."""

    controller: object
    law: str
    observer: str
    scenario_gains: dict
    settings: Settings
    on_settings: Callable


def parameter_table(t: Tunables) -> ParameterTable:
    """The table of every group, in order."""
    ctrl, groups = t.controller, []
    # (group key, name prefix, law/observer name, its gains, the flying object or None);
    # [gains.observer] is the flying observer's, another one starts from its defaults
    sets = [(f"gains.{name}", prefix, name,
             ctrl.law.gains if name == t.law else gains_from_dict(LAWS[name][1], t.scenario_gains.get(name),
                                                                   f"gains.{name}"),
             ctrl.law if name == t.law else None) for name, prefix in LAW_PREFIXES.items()]
    sets += [(f"gains.observer.{name}", prefix, name,
              ctrl.observer.gains if name == t.observer else OBSERVERS[name][1](),
              ctrl.observer if name == t.observer else None) for name, prefix in OBSERVER_PREFIXES.items()]
    gains = {key: g for key, _, _, g, _ in sets}

    def setter(key, live):
        def apply(new):
            gains[key] = new
            if live is not None:
                live.retune(new)
        return apply

    for key, prefix, name, g, live in sets:
        groups.append(Group(key, prefix, lambda k=key: gains[k], setter(key, live), gains_fields(name, g)))

    def set_bound(new):
        ctrl.base_bound = ctrl.bound = new

    groups.append(Group("bounds", "BND", lambda: ctrl.base_bound, set_bound, BOUND_FIELDS, in_flight=False))

    def set_config(new):
        t.settings.replace(new)
        t.on_settings(new)

    groups.append(Group("service", "FS", lambda: t.settings.current, set_config, SERVICE_FIELDS))
    groups.append(Group("mission", "MIS", lambda: t.settings.current, set_config, MISSION_FIELDS))

    def set_rates(new: TelemetryRates):
        cfg = t.settings.current
        set_config(dataclasses.replace(cfg, telemetry=dataclasses.replace(cfg.telemetry, rates_hz=new.as_dict())))

    groups.append(Group("telemetry", "TEL", lambda: TelemetryRates.of(t.settings.current.telemetry.rates_hz),
                        set_rates, TELEMETRY_FIELDS))
    groups.append(Group("state_filter", "EST", lambda: t.settings.current, set_config, STATE_FIELDS))
    if ctrl.limiter is not None:  # a scenario with [limits]: its wrench limits (not while tracking)
        def set_limits(new):
            ctrl.limiter = WrenchLimiter(new, ctrl.dt)

        groups.append(Group("limits", "LIM", lambda: ctrl.limiter.limits, set_limits, LIMIT_FIELDS,
                            in_flight=False, axes=BODY_AXES))
    return ParameterTable(groups)
