"""The telemetry log (``.jsonl``): exactly the samples that went onto Zenoh, one per line.

A header line ``{"schema": "airship_fc.telemetry-log/1", "vehicle_id", "created_unix_s",
"payload_schema"}``, then one line per sample ``{"key": ..., "payload": {...}}``. Written line
by line and flushed at least once a second while written, so a crash loses at most ~1 s; a
damaged line is reported with its line number and byte offset, after everything before it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

from airship_fc.errors import AirshipFcError
from airship_fc.runtime.logfile import FlushingFile
from airship_fc.telemetry.schema import SCHEMA

LOG_SCHEMA = "airship_fc.telemetry-log/1"


class TelemetryLogError(AirshipFcError, ValueError):
    """A telemetry log line cannot be read; ``offset`` is its byte offset, ``line`` its number."""

    def __init__(self, message: str, path, line: int, offset: int):
        self.line = line
        self.offset = offset
        super().__init__(f"{path}: line {line} (byte offset {offset}): {message}")



@dataclass
class TelemetryLogWriter:
    """Appends samples to a ``.jsonl`` telemetry log (header first)."""

    path: str
    vehicle_id: str

    def __post_init__(self):
        self._fh = FlushingFile(self.path, "a", encoding="utf-8")
        if self._fh.tell() == 0:
            self._fh.write(json.dumps({"schema": LOG_SCHEMA, "vehicle_id": self.vehicle_id,
                                       "created_unix_s": time.time(), "payload_schema": SCHEMA}) + "\n")
            self._fh.flush()
        self.records = 0

    def write(self, key_expr: str, payload_json: str) -> None:
        self._fh.write('{"key": ' + json.dumps(key_expr) + ', "payload": ' + payload_json + "}\n")
        self.records += 1

    def close(self) -> None:
        self._fh.close()


def read_telemetry_log(path, strict: bool = True):
    """Yield ``(key, payload)`` from a telemetry log.

    A line that is not a complete JSON record raises :class:`TelemetryLogError` naming its
    line and byte offset — after everything before it has been yielded. With
    ``strict=False`` the reader stops there silently and sets ``read_telemetry_log.error``.
    """
    offset = 0
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            start = offset
            offset += len(raw)
            try:
                if not raw.endswith(b"\n"):
                    raise ValueError("truncated line (no newline at the end of the file)")
                rec = json.loads(raw.decode("utf-8"))
                if number == 1:
                    if rec.get("schema") != LOG_SCHEMA:
                        raise ValueError(f"not a telemetry log (schema {rec.get('schema')!r}, expected {LOG_SCHEMA!r})")
                    continue
                if not isinstance(rec, dict) or "key" not in rec or "payload" not in rec:
                    raise ValueError("expected an object with 'key' and 'payload'")
            except (ValueError, UnicodeDecodeError) as exc:
                err = TelemetryLogError(str(exc), path, number, start)
                if strict:
                    raise err from None
                read_telemetry_log.error = err
                return
            yield rec["key"], rec["payload"]
    read_telemetry_log.error = None


read_telemetry_log.error = None
