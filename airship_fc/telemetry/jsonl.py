"""The older telemetry log (``.jsonl``), read for flights logged before the MCAP flight log
(``mcap_log``) replaced it; nothing writes it any more.

A header line ``{"schema": "airship_fc.telemetry-log/1", "vehicle_id", "created_unix_s",
"payload_schema"}``, then one line per sample ``{"key": ..., "payload": {...}}``; a damaged
line is reported with its line number and byte offset, after everything before it.
"""

from __future__ import annotations

import json

from airship_fc.errors import AirshipFcError

LOG_SCHEMA = "airship_fc.telemetry-log/1"


class TelemetryLogError(AirshipFcError, ValueError):
    """A telemetry log line cannot be read; ``offset`` is its byte offset, ``line`` its number."""

    def __init__(self, message: str, path, line: int, offset: int):
        self.line = line
        self.offset = offset
        super().__init__(f"{path}: line {line} (byte offset {offset}): {message}")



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
