"""The ``[telemetry]`` configuration of the service: whether and where to publish over Zenoh,
at which rates per topic, and where to log. Validated field by field (``airship_fc.validate``);
imports no zenoh (the configuration is read by processes that never open a session)."""

from __future__ import annotations

from dataclasses import dataclass

from airship_fc.errors import ConfigError
from airship_fc.validate import Custom, Flag, Integer, Items, Text, check, check_fields, number

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_RATES_HZ = {"state": 25.0, "reference": 10.0, "errors": 25.0, "observer": 10.0, "wrench": 25.0,
                    "status": 2.0}


def _rates(value, key_, error) -> dict:
    if not isinstance(value, dict):
        raise error(f"expected a table of topic = rate in Hz, got {value!r}", key=key_)
    rates = dict(DEFAULT_RATES_HZ)
    for topic, rate in value.items():
        if topic not in DEFAULT_RATES_HZ:
            raise error(f"unknown topic (expected one of: {', '.join(DEFAULT_RATES_HZ)})", key=f"{key_}.{topic}")
        rates[topic] = number(rate, f"{key_}.{topic}", ge=0, expected="a rate >= 0 Hz", error=error)
    return rates


def _vehicle_id(value, key_, error) -> str:
    if not isinstance(value, str) or not value or any(c in value for c in "/*$?#"):
        raise error(f"expected a non-empty key chunk without / * $ ? #, got {value!r}", key=key_)
    return value


@dataclass(frozen=True)
class TelemetryConfig:
    """``[telemetry]``: ``enabled``, ``vehicle_id``, ``mode`` (peer | client), ``listen`` and
    ``connect`` endpoint lists, ``rates_hz`` per topic, ``queue_size`` of the hand-off, ``log``
    (telemetry log path)."""

    enabled: bool = check(True, Flag())
    vehicle_id: str = check("1", Custom(_vehicle_id))
    mode: str = check("peer", Text(choices=("peer", "client")))
    listen: tuple[str, ...] = check((DEFAULT_ENDPOINT,), Items('endpoint strings like "tcp/127.0.0.1:7447"'))
    connect: tuple[str, ...] = check((), Items('endpoint strings like "tcp/127.0.0.1:7447"'))
    rates_hz: dict = check(rule=Custom(_rates), default_factory=lambda: dict(DEFAULT_RATES_HZ))
    queue_size: int = check(1000, Integer(ge=1))
    log: str | None = check(None, Text(optional=True))

    def __post_init__(self) -> None:
        check_fields(self, "telemetry.")
        if self.mode == "client" and not self.connect:
            raise ConfigError("client mode needs a router address in connect", key="telemetry.connect")
