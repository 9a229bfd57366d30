"""A simulated flight's MCAP log: the telemetry the service would have published, at the
telemetry rates, built by the same payload builders, plus the truth (docs/telemetry.md "Logs").

:class:`SimulationLog` takes a flight's rows window by window (``simulation.fly_windows``) or
all at once (a :class:`~airship_fc.simulation.SimulationResult`), so a flight of days is logged
in bounded memory. Sample ``k`` of a topic is logged when ``k`` is a multiple of its period in
control steps (``TelemetryOut``'s decimation); its log time is ``epoch + k × period``. The
state is the controller's view (the estimate, with sensors); the truth has its own channel.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from airship_fc.errors import AirshipFcError
from airship_fc.telemetry import payloads
from airship_fc.telemetry.config import DEFAULT_RATES_HZ
from airship_fc.telemetry.mcap_log import LogPolicy, LogWriter, series_files


def open_log(path, scenario, law: str, observer: str, rotate_s: float = 3600.0) -> LogWriter:
    """The MCAP log of a simulated flight: a new series (a name in use is refused rather than
    continued: two flights would mix), rotated every ``rotate_s`` of flight, no disk budget."""
    from airship_fc import __version__

    path = Path(path)
    if path.suffix == ".mcap" and path.parent.is_dir() and series_files(path):
        raise AirshipFcError(f"{path}: a log of that name is there already ({len(series_files(path))} files): "
                             "a simulated flight starts a new one (remove them or choose another name)")
    attachments = {}
    if scenario.source and Path(scenario.source).is_file():
        attachments["scenario.toml"] = ("text/plain", Path(scenario.source).read_bytes())
    return LogWriter(path, round(scenario.control_dt * 1e9), metadata={
        "writer": "airship-fc simulate", "version": __version__, "law": law, "observer": observer,
        "scenario": scenario.name, "lockstep": "True", "control_rate_hz": f"{scenario.control_rate_hz:g}"},
        attachments=attachments, policy=LogPolicy(rotate_s=rotate_s, max_total_mb=0))


class SimulationLog:
    """Writes a simulated flight to ``writer`` (a :class:`LogWriter`): ``rates_hz`` per topic
    (the service's defaults), ``truth_hz`` for the truth channel (0: none)."""

    def __init__(self, writer: LogWriter, dt: float, law: str, observer: str, rates_hz: dict | None = None,
                 truth_hz: float = 10.0, vehicle_id: str = "1"):
        self.writer, self.dt, self.law, self.observer, self.vid = writer, dt, law, observer, vehicle_id
        rates = dict(DEFAULT_RATES_HZ) | dict(rates_hz or {})
        if truth_hz > 0:
            rates["truth"] = truth_hz
        self.every = {t: max(1, round(1.0 / (r * dt))) for t, r in rates.items() if r > 0}
        self.seq = dict.fromkeys(self.every, 0)
        self.samples = 0
        self.violations = 0
        self.max_normalized_error = 0.0

    def window(self, k0: int, rows: dict) -> None:
        """The rows of periods ``k0 .. k0 + len - 1`` (SimulationResult's names)."""
        n = len(rows["e1"])
        ne = np.abs(rows["e1"]) / rows["varpi"]
        finite = ne[np.isfinite(ne).all(axis=1)]
        if finite.size:
            self.max_normalized_error = max(self.max_normalized_error, float(finite.max()))
        self.violations += int(np.count_nonzero(rows["violation"]))
        est = rows.get("y_est")
        due = sorted((i, order, topic) for order, (topic, every) in enumerate(self.every.items())
                     for i in range(-k0 % every, n, every))  # in time order, as the service logs
        for i, _, topic in due:
            fields = self._fields(topic, rows, i, k0 + i, est is not None)
            if fields is not None:
                self._write(topic, k0 + i, fields)

    def result(self, result) -> None:
        """A whole :class:`SimulationResult` (a flight that fitted in memory)."""
        rows = {name: getattr(result, name) for name in ("y", "x", "y_ref", "y_ref_dot", "e1", "varpi", "wrench",
                                                         "disturbance", "delta_hat", "violation")}
        for name in ("y_est", "x_est", "demand", "commands", "positions", "airspeed", "power_w", "unmet"):
            v = getattr(result, name, None)
            if v is not None:
                rows[name] = v
        self.window(0, rows)

    def _fields(self, topic: str, rows: dict, i: int, k: int, estimated: bool):
        if topic == "state":
            y, x = (rows["y_est"][i], rows["x_est"][i]) if estimated else (rows["y"][i], rows["x"][i])
            if not math.isfinite(y[0]):  # no estimate yet: the service publishes no state either
                return None
            return payloads.state(y, x, "estimator" if estimated else "truth")
        if topic == "reference":
            return payloads.reference(np.vstack([rows["y_ref"][i], rows["y_ref_dot"][i]]))
        if topic == "errors":
            if not math.isfinite(rows["e1"][i][0]):
                return None
            return payloads.errors(rows["e1"][i], rows["varpi"][i], bool(rows["violation"][i]))
        if topic == "observer":
            return payloads.observer(self.observer, rows["delta_hat"][i])
        if topic == "wrench":
            # saturated_axes stays empty: a simulation records whether the allocation met the
            # law's wrench (the status' allocation count), not which axes it missed
            act = None if "commands" not in rows else (rows["demand"][i], rows["commands"][i], rows["positions"][i])
            return payloads.wrench(rows["wrench"][i], 0x3F, [], act)
        if topic == "status":
            return payloads.status(mode="tracking", failsafe_flags=[], law=self.law, observer=self.observer,
                                   lockstep=True, control_rate_hz=1.0 / self.dt, periods=k + 1, overruns=0,
                                   state_source="estimator" if estimated else "truth")
        if topic == "truth":
            q = np.concatenate([rows["y"][i], rows["x"][i]])
            act = None
            if "positions" in rows:
                act = (rows["positions"][i], rows["airspeed"][i], rows["power_w"][i])
            return payloads.truth(q, rows["disturbance"][i], rows["wrench"][i], act)
        raise ValueError(f"unknown topic {topic!r}")

    def _write(self, topic: str, k: int, fields: dict) -> None:
        wall = time.time()
        seq = self.seq[topic]
        self.seq[topic] = seq + 1
        text = json.dumps(payloads.envelope(topic, self.vid, seq, k, k * self.dt, wall, fields), allow_nan=False,
                          separators=(",", ":"))
        self.writer.telemetry(topic, k, text, int(wall * 1e9))
        self.samples += 1
