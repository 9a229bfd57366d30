"""The control service's options: the ``[service]`` and ``[telemetry]`` tables of
``airship-fc run --config FILE`` (command-line flags override them, ``service.cli``).

One declarative table: every field states its default and its rule (``airship_fc.validate``),
so a wrong key or value stops the service with one line naming ``service.<key>`` and the file.
"""

from __future__ import annotations

from dataclasses import dataclass

from airship_fc.core.laws import LAWS
from airship_fc.core.observers import OBSERVERS
from airship_fc.errors import ConfigError
from airship_fc.files import read_toml
from airship_fc.runtime.realtime import check_priority
from airship_fc.service.state_filter import MODES as STATE_FILTER_MODES
from airship_fc.telemetry.config import TelemetryConfig
from airship_fc.validate import (
    Custom,
    Flag,
    Integer,
    Items,
    Number,
    Numbers,
    Text,
    check,
    check_fields,
    from_table,
    integer,
    known_keys,
    one_of,
)

_ID = Integer(ge=1, le=255)
_SECONDS = Number(gt=0, optional=True)


def _named(registry, what):
    return Custom(lambda v, key, error: None if v is None else one_of(v, key, registry, error=error, what=what))


def _command_sources(value, key, error) -> tuple[tuple[int, int], ...]:
    if not isinstance(value, (list, tuple)):
        raise error(f"expected a list of [system, component] pairs, got {value!r}", key=key)
    pairs = "[system 1-255, component 0-255] pairs"
    out = []
    for src in value:
        if not isinstance(src, (list, tuple)) or len(src) != 2:
            raise error(f"expected {pairs}, got {src!r}", key=key)
        out.append((integer(src[0], key, ge=1, le=255, error=error, expected=pairs),
                    integer(src[1], key, ge=0, le=255, error=error, expected=pairs)))
    return tuple(out)


@dataclass(frozen=True)
class ServiceConfig:
    """Options of the service (``[service]`` table of ``--config FILE``; command-line flags win)."""

    connection: str = check("udpout:127.0.0.1:14560", Text())
    #: ground stations: they get everything the service sends, and may command it
    outputs: tuple[str, ...] = check((), Items('MAVLink URLs like "udp:127.0.0.1:14550"'))
    rate_hz: float | None = check(None, Number(gt=0, optional=True, message="must be a positive number of Hz"))
    law: str | None = check(None, _named(LAWS, "law"))  # default: the scenario's
    observer: str | None = check(None, _named(OBSERVERS, "observer"))
    scenario: str | None = check(None, Text(optional=True))
    mode: str = check("tracking", Text(choices=("standby", "tracking", "loiter")))  # at start
    lockstep: bool = check(False, Flag())
    #: with a scenario that has actuators: send the allocation's commands (AIRSHIP_ACTUATOR_SETPOINT)
    #: or the law's wrench (AIRSHIP_WRENCH_SETPOINT), which the vehicle then allocates itself
    setpoint: str = check("actuators", Text(choices=("actuators", "wrench")))
    #: failsafe after this many control periods without a valid state: 0.5 s at 100 Hz, above
    #: the 0.1 s gaps of the 10 Hz ATTITUDE + position streams of the fallback sources
    failsafe_periods: int = check(50, Integer(ge=1, le=1000,
                                              why="at most 10 s at 100 Hz: longer, the airship flies blind"))
    #: failsafe when the law asks a wrench whose acceleration |M⁻¹τ| passes this (m/s², rad/s²)
    #: on any axis (service/failsafes.py): no airship comes near a thousand g
    plausible_accel_m_s2: float = check(1e4, Number(ge=1, le=1e6, why="1 m/s² to 1e5 g: the default, a thousand "
                                                                        "g, no airship comes near"))
    #: re-arm the prescribed bound after this many periods outside it (docs/decisions.md §13)
    bound_recovery_periods: int = check(100, Integer(ge=1, le=100_000, why="at most ~17 min at 100 Hz"))
    system_id: int = check(1, _ID)
    #: None (auto): 1, the autopilot, unless the vehicle has its own on component 1 (then 191, its
    #: companion); a number: that component (docs/decisions.md §30)
    component_id: int | None = check(None, Integer(ge=1, le=255, optional=True))
    vehicle_system_id: int | None = check(None, Integer(ge=1, le=255, optional=True))  # default: first heard
    #: control a vehicle whose HEARTBEAT type is not MAV_TYPE_AIRSHIP (a multicopter SITL, a
    #: test rig); off: such a vehicle is refused, never sent a setpoint
    allow_non_airship: bool = check(False, Flag())
    #: armed at start (the SITL demo flies at once); false: a ground station arms it
    #: (MAV_CMD_COMPONENT_ARM_DISARM, after the arming checks)
    arm_at_start: bool = check(True, Flag())
    #: missions (docs/mavlink.md, "Missions"): the reference's peak speed, acceleration, yaw rate
    #: and yaw acceleration (the accelerations capped further by what the actuators can give,
    #: when there are any), the acceptance radius of an item that gives none, how far from home
    #: an item may be
    mission_speed_m_s: float = check(3.0, Number(ge=0.01, le=20, why="1 cm/s to 20 m/s, an airship's top speed"))
    mission_accel_m_s2: float = check(0.02, Number(ge=1e-4, le=1,
                                                   why="0.1 mm/s² (a 3 m/s reference in 8 h) to 1 m/s²"))
    mission_yaw_rate_deg_s: float = check(1.0, Number(ge=0.01, le=30, why="a turn in at most 10 h; at most 30 °/s"))
    mission_yaw_accel_deg_s2: float = check(0.05, Number(ge=1e-4, le=30, why="as the yaw rate"))
    mission_radius_m: float = check(5.0, Number(ge=0.1, le=1000, why="below 0.1 m no GNSS tells it is reached; 1 km"))
    mission_max_distance_m: float = check(20_000.0, Number(ge=1, le=1_000_000, why="1 m to 1000 km from home"))
    #: 0: item 0 is the mission's first item, flown (the mission protocol; PX4, MAVSDK, QGroundControl);
    #: 1: item 0 is home, kept and never flown (ArduPilot's convention: MAVProxy's wp files); 2 (auto):
    #: home when it is the home position itself (an absolute-altitude waypoint within 1 m of home)
    mission_home_item: int = check(2, Integer(ge=0, le=2, why="0: item 0 flown; 1: item 0 is home; 2: auto"))
    #: a vehicle that streams its state (no [sensors]): auto | ekf | off (service/state_filter.py,
    #: docs/estimation.md); the measurement σ of each group (0: estimated from the stream)
    state_filter: str = check("auto", Text(choices=STATE_FILTER_MODES))
    state_pos_std_m: float = check(0.0, Number(ge=0, le=100, why="0: estimated; at most 100 m"))
    state_vel_std_m_s: float = check(0.0, Number(ge=0, le=10, why="0: estimated; at most 10 m/s"))
    state_att_std_rad: float = check(0.0, Number(ge=0, le=0.5, why="0: estimated; at most 0.5 rad (29°)"))
    state_rate_std_rad_s: float = check(0.0, Number(ge=0, le=0.5, why="0: estimated; at most 0.5 rad/s"))
    home: tuple[float, float, float] | None = check(None, Numbers(3, optional=True, expected="[lat_deg, lon_deg, alt_m]"))
    status_rate_hz: float = check(10.0, Number(gt=0))
    duration_s: float | None = check(None, _SECONDS)
    connect_timeout_s: float = check(10.0, Number(gt=0))
    tlog: str | None = check(None, Text(optional=True))
    #: the parameters set over MAVLink, persisted (NAME VALUE lines) and loaded at start
    params_file: str | None = check(None, Text(optional=True))
    record: str | None = check(None, Text(optional=True))
    #: SCHED_FIFO priority of the control thread (1-99); None: normal scheduling
    realtime_priority: int | None = check(None, Custom(lambda v, key, error: check_priority(v, key)))
    #: who may command (commands, parameters, missions): [system, component] pairs, component 0 =
    #: any component; empty (the default): any sender, as ArduPilot and PX4 (signing narrows it)
    command_sources: tuple = check((), Custom(_command_sources))
    signing_key_file: str | None = check(None, Text(optional=True))  # MAVLink 2 signing (mavlink/signing.py)
    accept_unsigned_telemetry: bool = check(True, Flag())  # with signing on: vehicle telemetry may come unsigned
    telemetry: TelemetryConfig = check(rule=None, default_factory=TelemetryConfig)

    def __post_init__(self) -> None:
        check_fields(self, "service.")


def load_config(path: str | None) -> ServiceConfig:
    """Read ``[service]`` and ``[telemetry]`` from a TOML file; unknown sections and keys are
    errors naming them and the file."""
    if path is None:
        return ServiceConfig()
    doc = read_toml(path, ConfigError, "config")
    try:
        known_keys(doc, ("service", "telemetry"), what="section")
    except ConfigError as exc:
        raise exc.with_source(path) from None
    telemetry = from_table(TelemetryConfig, doc.get("telemetry"), "telemetry", source=path)
    return from_table(ServiceConfig, doc.get("service"), "service", source=path, telemetry=telemetry)
