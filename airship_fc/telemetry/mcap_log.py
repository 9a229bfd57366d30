"""Flight logs in MCAP: indexed, chunked, zstd-compressed, self-describing (docs/telemetry.md "Logs").

**Channels** (an MCAP topic is the Zenoh key): ``airship/<vehicle>/<topic>`` the telemetry
samples exactly as published (message encoding ``json``, schema encoding ``jsonschema`` with
``schema.json_schema(topic)``: Foxglove and the ``mcap`` tools read them unchanged);
``airship/<vehicle>/mavlink/in`` and ``.../out`` the raw MAVLink frames (encoding ``mavlink``,
no schema); the SITL's ``airship/<vehicle>/truth``. The run's description goes in an MCAP
metadata record ``airship_fc`` (version, scenario, law, clock) and attachments (the scenario file).

**Time** is integer: ``log_time = epoch_ns + n × period_ns`` from the writer's integer period
counter ``n`` (the service: the periods it served; the SITL and a simulation: the step), so
nothing drifts over weeks and the log's time never runs back (a sample's ``step`` follows the
reference and restarts with a rebooted vehicle); ``publish_time`` is the wall clock.

**Rotation**: a log is a *series* ``flight.mcap``, ``flight.0001.mcap``, … A new file starts
when the open one holds ``rotate_mb`` or ``rotate_s`` of log time; the old one is finished
first (summary and index written), every file carries its schemas, channels and metadata, so
each reads alone, and each message is written to exactly one file. A log that exists is never
overwritten: a restarted service continues the series.

**Disk**: the series is kept under ``max_total_mb`` by deleting its oldest finished files,
never the open one; each deletion is a warning, counted (``deleted_files``) and named in the
next file's metadata.

**Crash**: the chunk in progress is closed (compressed, written, handed to the OS) at least
every ``flush_s`` wall seconds, so a SIGKILL leaves every closed chunk readable and loses at
most ~``flush_s`` of what reached the writer (plus what its caller's queue held); :class:`~airship_fc.telemetry.mcap_read.LogReader` reads a file without its summary by scanning it and
says where it stopped.
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import mcap.writer
import zstandard
from mcap.writer import CompressionType, IndexType, Writer

from airship_fc.errors import AirshipFcError
from airship_fc.telemetry.schema import SCHEMA, json_schema

log = logging.getLogger(__name__)

#: zstd level of the chunks. mcap's writer calls ``zstandard.compress(data)`` (level 3) and has no
#: option for it, so its module's reference is pointed at a compressor of this level whose
#: parameters are sized for 64 KB inputs (a real-time chunk, a second, is ~25 KB). Measured
#: (docs/telemetry.md "Size"): level 3 22.2 MB/h, 9 20.7, 15 19.2 on the same flight; the 64 KB
#: sizing gives the same file in real time, 12 % less in lockstep's 1 MB chunks, and 3 MB of
#: RSS where a one-shot level-15 call leaves 20 MB resident. One compressor per thread (they are
#: not thread-safe).
ZSTD_LEVEL = 15
_compressors = threading.local()


class _Zstd:
    @staticmethod
    def compress(data: bytes) -> bytes:
        c = getattr(_compressors, "c", None)
        if c is None:
            params = zstandard.ZstdCompressionParameters.from_level(ZSTD_LEVEL, source_size=1 << 16)
            c = _compressors.c = zstandard.ZstdCompressor(compression_params=params)
        return c.compress(data)


mcap.writer.zstandard = _Zstd

PROFILE = "airship_fc"
MAGIC = b"\x89MCAP0\r\n"
_SERIES = re.compile(r"^(?P<stem>.+?)(?:\.(?P<index>\d{4,}))?\.mcap$")
class LogFileError(AirshipFcError, ValueError):
    """An MCAP log cannot be written or read (a path, a damaged file, a foreign file)."""


@dataclass(frozen=True)
class LogPolicy:
    """Rotation, disk use and flushing (``[telemetry] log_*`` in the service's configuration)."""

    rotate_mb: float = 64.0        # a new file after this many bytes in the open one
    rotate_s: float = 3600.0       # ... or this much log time
    max_total_mb: float = 4096.0   # the series' budget: oldest finished files deleted beyond it (0: none)
    flush_s: float = 1.0           # wall seconds between chunk closes at most: what a crash loses
    chunk_mb: float = 1.0          # a chunk closes at this uncompressed size too
    mavlink: str = "streams"       # all | streams (periodic streams at stream_hz, the rest all) | off
    stream_hz: float = 0.2


def series_files(path) -> list[Path]:
    """The files of a log: ``path`` a folder (its ``*.mcap``) or a file and its rotated
    successors (``stem.NNNN.mcap``), in series order."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"), key=_series_key)
    else:
        m = _SERIES.match(path.name)
        if m is None:
            raise LogFileError(f"{path}: an MCAP log's name ends in .mcap")
        stem = m.group("stem")
        files = [p for p in path.parent.glob(f"{glob_escape(stem)}*.mcap") if _stem(p) == stem]
        files.sort(key=_series_key)
    return files


def glob_escape(s: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", s)


def _stem(p: Path) -> str | None:
    m = _SERIES.match(p.name)
    return None if m is None else m.group("stem")


def _series_key(p: Path):
    m = _SERIES.match(p.name)
    return (m.group("stem"), int(m.group("index") or 0)) if m else (p.name, 0)


def _first_free_index(path: Path) -> int:
    """0 (``path`` itself) for a new series, else the index after the series' last file."""
    files = series_files(path)
    if not files:
        return 0
    return max(int(_SERIES.match(p.name).group("index") or 0) for p in files) + 1


def _series_path(path: Path, index: int) -> Path:
    return path if index == 0 else path.with_name(f"{_stem(path)}.{index:04d}.mcap")


class LogWriter:
    """Writes one log series (see the module's description). ``period_ns`` the control period;
    ``epoch_ns`` the wall time of step 0 (default now); ``metadata`` string values added to the
    ``airship_fc`` record; ``attachments`` {name: (media type, bytes)} in every file;
    ``streams`` {MAVLink message id: name} of the periodic streams ``policy.mavlink = "streams"``
    thins out (``mavlink.enums.PERIODIC_STREAMS``; without it every frame is kept).
    Not thread-safe: one writer thread (the telemetry publisher's)."""

    def __init__(self, path, period_ns: int, vehicle_id: str = "1", epoch_ns: int | None = None,
                 metadata: dict | None = None, attachments: dict | None = None, policy: LogPolicy = LogPolicy(),
                 clock=time.monotonic, streams: dict[int, str] | None = None):
        path = Path(path)
        if path.suffix != ".mcap":
            raise LogFileError(f"{path}: an MCAP log's name ends in .mcap")
        if not path.parent.is_dir():
            raise LogFileError(f"{path}: no such folder {path.parent}")
        self.first_path, self.period_ns, self.vehicle_id = path, int(period_ns), vehicle_id
        self.epoch_ns = time.time_ns() if epoch_ns is None else int(epoch_ns)
        self.policy, self._clock, self.streams = policy, clock, dict(streams or {})
        self.metadata = {"schema": SCHEMA, "vehicle_id": vehicle_id, "epoch_unix_ns": str(self.epoch_ns),
                         "period_ns": str(self.period_ns), "mavlink": policy.mavlink,
                         "stream_hz": str(policy.stream_hz), **{k: str(v) for k, v in (metadata or {}).items()}}
        self.attachments = dict(attachments or {})
        self.files: list[Path] = []
        self.messages = 0
        self.deleted_files: list[str] = []
        self.decimated: dict[str, int] = {}  # MAVLink frames left out, by message, since the start
        self._file_decimated: dict[str, int] = {}  # ... in the open file (its airship_fc.decimated record)
        self._last_kept: dict = {}
        self._writer = None
        self._index = _first_free_index(path)
        self._open()

    # -- files -------------------------------------------------------------------------
    def _open(self) -> None:
        path = _series_path(self.first_path, self._index)
        self._index += 1
        self._fh = open(path, "xb")
        self.files.append(path)
        # every index, message indexes too (16 bytes a message, uncompressed: a fifth of the log):
        # Foxglove's reader (@mcap/core) refuses a chunk index without them ("Encountered a chunk
        # index without message indexes"), measured with it
        self._writer = Writer(self._fh, chunk_size=int(self.policy.chunk_mb * 1e6), compression=CompressionType.ZSTD,
                              index_types=IndexType.ALL)
        self._writer.start(profile=PROFILE, library="airship_fc")
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self._file_start_ns: int | None = None
        meta = dict(self.metadata, file_index=str(self._index - 1),
                    deleted_before=json.dumps(self.deleted_files))
        self._writer.add_metadata("airship_fc", meta)
        for name, (media_type, data) in self.attachments.items():
            self._writer.add_attachment(time.time_ns(), self.epoch_ns, name, media_type, data)
        self._last_flush = self._clock()

    def _finish(self) -> None:
        if self._writer is None:
            return
        if self._file_decimated:
            self._writer.add_metadata("airship_fc.decimated",
                                      {k: str(v) for k, v in sorted(self._file_decimated.items())})
            self._file_decimated = {}
        self._writer.finish()
        self._fh.close()
        self._writer = None

    def _rotate_if_due(self, log_time_ns: int) -> None:
        p = self.policy
        if self._file_start_ns is None:
            self._file_start_ns = log_time_ns
            return
        if (self._fh.tell() >= p.rotate_mb * 1e6 or
                (p.rotate_s > 0 and log_time_ns - self._file_start_ns >= p.rotate_s * 1e9)):
            self._finish()
            self._enforce_budget()
            self._open()
            self._file_start_ns = log_time_ns

    def _enforce_budget(self) -> None:
        budget = self.policy.max_total_mb * 1e6
        if budget <= 0:
            return
        files = series_files(self.first_path)
        total = sum(f.stat().st_size for f in files)
        while files and total > budget:
            oldest = files.pop(0)
            total -= oldest.stat().st_size
            oldest.unlink()
            self.deleted_files.append(oldest.name)
            log.warning("log %s deleted: the series exceeds max_total_mb = %g", oldest, self.policy.max_total_mb)

    # -- messages ----------------------------------------------------------------------
    def time_ns(self, period: int | None) -> int:
        """The log time of period ``period`` (integer arithmetic; None: the epoch)."""
        return self.epoch_ns + (0 if period is None else int(period)) * self.period_ns

    def _channel(self, topic: str, encoding: str, schema: dict | None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = self._writer.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            cid = self._writer.register_channel(topic, encoding, sid)
            self._channels[topic], self._seq[cid] = cid, 0
        return cid

    def write(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None,
              encoding: str = "json", schema: dict | None = None) -> None:
        self._rotate_if_due(log_time_ns)
        cid = self._channel(topic, encoding, schema)
        seq = self._seq[cid]
        self._seq[cid] = seq + 1
        self._writer.add_message(cid, log_time_ns, data, time.time_ns() if publish_time_ns is None else publish_time_ns,
                                 sequence=seq & 0xFFFFFFFF)
        self.messages += 1
        if self._clock() - self._last_flush >= self.policy.flush_s:
            self.flush()

    def telemetry(self, topic: str, period: int | None, payload_json: str, wall_ns: int) -> None:
        """A telemetry sample as published (its key is ``airship/<vehicle>/<topic>``) in period ``period``."""
        self.write(f"airship/{self.vehicle_id}/{topic}", self.time_ns(period), payload_json.encode(), wall_ns,
                   schema=_schema(topic))

    def mavlink(self, direction: str, frame: bytes, period: int | None, wall_ns: int) -> None:
        """A raw MAVLink frame sent (``out``) or received (``in``), under the policy."""
        p = self.policy
        if p.mavlink == "off":
            return
        t = self.time_ns(period)
        if p.mavlink == "streams":
            ident = _frame_ident(frame)
            name = self.streams.get(ident[2]) if ident else None
            if name is not None:
                key = (direction, *ident)
                last = self._last_kept.get(key)
                if last is not None and (p.stream_hz <= 0 or t - last < 1e9 / p.stream_hz):
                    self.decimated[name] = self.decimated.get(name, 0) + 1
                    self._file_decimated[name] = self._file_decimated.get(name, 0) + 1
                    return
                self._last_kept[key] = t
        self.write(f"airship/{self.vehicle_id}/mavlink/{direction}", t, frame, wall_ns, encoding="mavlink")

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS."""
        if self._writer is not None:
            self._writer.flush()
        self._last_flush = self._clock()

    def close(self) -> None:
        self._finish()


_SCHEMAS: dict[str, dict] = {}


def _schema(topic: str) -> dict:
    s = _SCHEMAS.get(topic)
    if s is None:
        s = _SCHEMAS[topic] = json_schema(topic)
    return s


#: the first byte of a MAVLink 2 and a MAVLink 1 frame (the protocol's STX; this layer does not
#: import the dialect, docs/architecture.md)
MAVLINK2_STX, MAVLINK1_STX = 0xFD, 0xFE


def _frame_ident(frame: bytes):
    """(system, component, message id) from a MAVLink 1 or 2 frame's header, or None."""
    if len(frame) >= 10 and frame[0] == MAVLINK2_STX:
        return frame[5], frame[6], frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == MAVLINK1_STX:
        return frame[3], frame[4], frame[5]
    return None
