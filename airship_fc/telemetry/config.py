"""The ``[telemetry]`` configuration of the service: whether and where to publish over Zenoh,
at which rates per topic, and where to log. Validated field by field (``airship_fc.validate``);
imports no zenoh (the configuration is read by processes that never open a session)."""

from __future__ import annotations

from dataclasses import dataclass

from airship_fc.errors import ConfigError
from airship_fc.validate import Custom, Flag, Integer, Items, Number, Text, check, check_fields, number

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: per topic, Hz. An airship's motion has time constants of seconds to minutes: 10 Hz shows all
#: of it to an operator (ArduPilot's ground-station streams default to 2-10 Hz), and it keeps the
#: flight log, which is exactly this stream, under 20 MB per flight hour (docs/telemetry.md
#: "Size": 25 Hz measured 30 MB/h in wind with sensors and actuators).
DEFAULT_RATES_HZ = {"state": 10.0, "reference": 5.0, "errors": 10.0, "observer": 5.0, "wrench": 10.0,
                    "status": 1.0}


def _rates(value, key_, error) -> dict:
    if not isinstance(value, dict):
        raise error(f"expected a table of topic = rate in Hz, got {value!r}", key=key_)
    rates = dict(DEFAULT_RATES_HZ)
    for topic, rate in value.items():
        if topic not in DEFAULT_RATES_HZ:
            raise error(f"unknown topic (expected one of: {', '.join(DEFAULT_RATES_HZ)})", key=f"{key_}.{topic}")
        rates[topic] = number(rate, f"{key_}.{topic}", ge=0, expected="a rate >= 0 Hz", error=error)
    return rates


def _log_path(value, key_, error):
    if value is None:
        return None
    if not isinstance(value, str) or not value.endswith(".mcap"):
        hint = " (.jsonl telemetry logs are read, no longer written: the MCAP log replaces them)" \
            if isinstance(value, str) and value.endswith(".jsonl") else ""
        raise error(f"expected a path ending in .mcap, got {value!r}{hint}", key=key_)
    return value


def _vehicle_id(value, key_, error) -> str:
    if not isinstance(value, str) or not value or any(c in value for c in "/*$?#"):
        raise error(f"expected a non-empty key chunk without / * $ ? #, got {value!r}", key=key_)
    return value


@dataclass(frozen=True)
class TelemetryConfig:
    """``[telemetry]``: ``enabled``, ``vehicle_id``, ``mode`` (peer | client), ``listen`` and
    ``connect`` endpoint lists, ``rates_hz`` per topic, ``queue_size`` of the hand-off, ``log``
    (the flight log, ``.mcap``: written even with ``enabled = false``) and its policy
    ``log_*`` (``mcap_log.LogPolicy``: rotation, the series' disk budget, the MAVLink frames)."""

    enabled: bool = check(True, Flag())
    vehicle_id: str = check("1", Custom(_vehicle_id))
    mode: str = check("peer", Text(choices=("peer", "client")))
    listen: tuple[str, ...] = check((DEFAULT_ENDPOINT,), Items('endpoint strings like "tcp/127.0.0.1:7447"'))
    connect: tuple[str, ...] = check((), Items('endpoint strings like "tcp/127.0.0.1:7447"'))
    rates_hz: dict = check(rule=Custom(_rates), default_factory=lambda: dict(DEFAULT_RATES_HZ))
    queue_size: int = check(1000, Integer(ge=1))
    log: str | None = check(None, Custom(_log_path))
    log_rotate_mb: float = check(64.0, Number(gt=0))
    log_rotate_s: float = check(3600.0, Number(ge=0))
    log_max_total_mb: float = check(4096.0, Number(ge=0))
    log_mavlink: str = check("streams", Text(choices=("all", "streams", "off")))
    log_stream_hz: float = check(0.2, Number(gt=0))
    log_flush_s: float = check(1.0, Number(gt=0))

    def log_policy(self):
        from airship_fc.telemetry.mcap_log import LogPolicy

        return LogPolicy(rotate_mb=self.log_rotate_mb, rotate_s=self.log_rotate_s, max_total_mb=self.log_max_total_mb,
                         mavlink=self.log_mavlink, stream_hz=self.log_stream_hz, flush_s=self.log_flush_s)

    def __post_init__(self) -> None:
        check_fields(self, "telemetry.")
        if self.mode == "client" and not self.connect:
            raise ConfigError("client mode needs a router address in connect", key="telemetry.connect")
