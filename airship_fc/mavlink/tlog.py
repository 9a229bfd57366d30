"""MAVLink telemetry logs (tlog, MAVProxy's format): writing, reading, and what a recorded
flight says about its vehicle.

A tlog is a sequence of records: an 8-byte big-endian microsecond UNIX timestamp, then one raw
MAVLink frame. :class:`TlogWriter` appends them (flushed at least once a second: a crash
loses at most ~1 s); :func:`read_tlog` yields ``(t_unix_s, message)`` and names the byte
offset of a truncated record; :class:`TlogFlight` is a whole log read once, with its vehicle
identified, its vehicle states decoded by the same :class:`~airship_fc.mavlink.state.StateAssembler`
the service uses, and (for our own flights) its states and setpoints by lockstep step. Log
readers (``airship-fc plot``, ``airship-replay``, ``--rerun``) all go through it.
"""

from __future__ import annotations

import math
import re
import struct
import time
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from airship_fc.errors import LinkError
from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.mavlink.enums import COMP_ID_ONBOARD_COMPUTER, MAV_TYPE_AIRSHIP, NON_VEHICLE_TYPES, Law
from airship_fc.mavlink.state import StateAssembler, VehicleState, airship_state_vectors, is_null_fix
from airship_fc.runtime.logfile import FlushingFile

#: the source of a gap state: the vehicle said it had no position fix (docs/telemetry.md)
NO_FIX = "no position fix"
_BANNER = re.compile(r"airship_fc: law \S+, observer (\S+)$")  # messages.controller_banner


class TlogWriter:
    """Appends frames to a tlog; flushed at least once a second while written."""

    def __init__(self, path):
        self.path = path
        self._fh = FlushingFile(path, "ab")
        self.frames = 0

    def write(self, frame: bytes, t_unix: float | None = None) -> None:
        usec = int((time.time() if t_unix is None else t_unix) * 1e6)
        self._fh.write(struct.pack(">Q", usec) + frame)
        self.frames += 1

    def close(self) -> None:
        self._fh.close()


def read_tlog(path) -> Iterator[tuple[float, object]]:
    """Yield ``(t_unix_s, message)`` from a tlog; raises :class:`LinkError` naming the offset of
    a truncated record (what was read before it is still yielded)."""
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    with open(path, "rb") as fh:
        data = fh.read()
    off = 0
    while off < len(data):
        if off + 8 > len(data):
            raise LinkError(f"{path}: truncated timestamp at byte offset {off}")
        (usec,) = struct.unpack(">Q", data[off:off + 8])
        start = off + 8
        if start >= len(data):
            raise LinkError(f"{path}: timestamp without a frame at byte offset {off}")
        magic = data[start]
        if magic == mavlink.PROTOCOL_MARKER_V2:
            if start + mavlink.HEADER_LEN_V2 > len(data):
                raise LinkError(f"{path}: truncated MAVLink 2 header at byte offset {start}")
            length = data[start + 1]
            signed = data[start + 2] & mavlink.MAVLINK_IFLAG_SIGNED
            size = mavlink.HEADER_LEN_V2 + 2 + length + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
        elif magic == mavlink.PROTOCOL_MARKER_V1:
            if start + mavlink.HEADER_LEN_V1 > len(data):
                raise LinkError(f"{path}: truncated MAVLink 1 header at byte offset {start}")
            size = mavlink.HEADER_LEN_V1 + 2 + data[start + 1]
        else:
            raise LinkError(f"{path}: no MAVLink frame at byte offset {start} (byte 0x{magic:02x})")
        if start + size > len(data):
            raise LinkError(f"{path}: truncated frame at byte offset {start} ({len(data) - start} of {size} bytes)")
        frame = data[start:start + size]
        off = start + size
        for m in mav.parse_buffer(frame) or []:
            yield usec * 1e-6, m


@dataclass
class OwnRecords:
    """What our own service and SITL put in a tlog, by lockstep/control step:
    ``states[step] = (y, x, time_s)`` (AIRSHIP_STATE, the first of re-sent copies),
    ``setpoints[step] = (wrench, valid_mask)`` (AIRSHIP_WRENCH_SETPOINT, the last sent),
    ``law`` from the first AIRSHIP_CONTROL_STATUS (a law name, or None), ``observer`` from the
    service's start-up STATUSTEXT (``messages.controller_banner``; None in older logs)."""

    states: dict = field(default_factory=dict)
    setpoints: dict = field(default_factory=dict)
    law: str | None = None
    observer: str | None = None


@dataclass
class TlogFlight:
    """A tlog read once: ``messages`` [(t_unix_s, msg)], ``damage`` (the LinkError that ended
    the reading early, or None), the vehicle (``vehicle_system``, ``vehicle_type`` from its
    first HEARTBEAT that is not a GCS, companion or peripheral)."""

    path: str
    messages: list
    damage: LinkError | None = None
    vehicle_system: int | None = None
    vehicle_type: int | None = None
    note: str | None = None  # what the log left out (an MCAP log's decimated streams)
    #: the control service's component: the one that sent AIRSHIP_CONTROL_STATUS (1 when it is the
    #: autopilot, 191 beside another; docs/decisions.md §30), 191 if none did
    controller_component: int = COMP_ID_ONBOARD_COMPUTER

    @classmethod
    def read(cls, path) -> "TlogFlight":
        messages, damage = [], None
        try:
            for t, m in read_tlog(path):
                messages.append((t, m))
        except LinkError as exc:
            damage = exc
        return cls._of(path, messages, damage)

    @classmethod
    def from_frames(cls, path, frames, damage: str | None = None) -> "TlogFlight":
        """From ``(t_unix_s, frame)`` pairs (an MCAP log's MAVLink channels)."""
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        messages = [(t, m) for t, frame in frames for m in (mav.parse_buffer(frame) or [])]
        return cls._of(path, messages, None if damage is None else LinkError(damage))

    @classmethod
    def _of(cls, path, messages, damage) -> "TlogFlight":
        flight = cls(str(path), messages, damage)
        for _, m in messages:
            if m.get_type() == "AIRSHIP_CONTROL_STATUS":
                flight.controller_component = m.get_srcComponent()
                break
        for _, m in messages:
            if m.get_type() == "HEARTBEAT" and m.type not in NON_VEHICLE_TYPES \
                    and m.get_srcComponent() != flight.controller_component:
                flight.vehicle_system, flight.vehicle_type = m.get_srcSystem(), m.type
                break
        return flight

    @property
    def is_airship(self) -> bool | None:
        return None if self.vehicle_type is None else self.vehicle_type == MAV_TYPE_AIRSHIP

    def of_vehicle(self) -> Iterator[tuple[float, object]]:
        """The messages the vehicle itself sent (its system, not the control service on it)."""
        for t, m in self.messages:
            if ((self.vehicle_system is None or m.get_srcSystem() == self.vehicle_system)
                    and m.get_srcComponent() != self.controller_component):
                yield t, m

    def vehicle_states(self, assembler: StateAssembler | None = None) -> Iterator[tuple[float, object, VehicleState | None]]:
        """``(t, message, state or None)`` for every message of the vehicle's system, fed in
        order through ``assembler`` — the decoding the service does live.

        A GLOBAL_POSITION_INT without a fix (lat = lon = 0), which the assembler refuses and
        counts, yields a *gap* instead: a state of source :data:`NO_FIX` with NaN position and
        velocity and the last ATTITUDE's attitude and rates, so that a viewer shows the span
        as a gap (and still the attitude) rather than dropping it or inventing a position."""
        asm = assembler or StateAssembler()
        attitude = None
        for t, m in self.messages:
            if self.vehicle_system is not None and m.get_srcSystem() != self.vehicle_system:
                continue
            state = asm.feed(m, t)
            name = m.get_type()
            if name == "ATTITUDE":
                attitude = m
            elif state is None and name == "GLOBAL_POSITION_INT" and is_null_fix(m) and attitude is not None:
                a = (attitude.roll, attitude.pitch, attitude.yaw, attitude.rollspeed, attitude.pitchspeed,
                     attitude.yawspeed)
                if all(map(math.isfinite, a)):
                    nan = float("nan")
                    state = VehicleState(y=np.array([nan, nan, nan, *a[:3]]), x=np.array([nan, nan, nan, *a[3:]]),
                                         source=NO_FIX, time_s=attitude.time_boot_ms * 1e-3, received_s=t)
            yield t, m, state

    def own_records(self) -> OwnRecords:
        rec = OwnRecords()
        for _, m in self.messages:
            name = m.get_type()
            if name == "AIRSHIP_STATE":
                y, x = airship_state_vectors(m)
                rec.states.setdefault(int(m.step), (y, x, m.time_usec * 1e-6))
            elif name == "AIRSHIP_WRENCH_SETPOINT":
                rec.setpoints[int(m.step)] = (list(m.force) + list(m.torque), m.valid_mask)
            elif (name == "STATUSTEXT" and rec.observer is None
                  and m.get_srcComponent() == self.controller_component):
                found = _BANNER.match(m.text)
                if found:
                    rec.observer = found.group(1)
            elif name == "AIRSHIP_CONTROL_STATUS" and rec.law is None:
                try:
                    rec.law = Law(m.law).law_name
                except ValueError:  # a law id this version does not know
                    pass
        return rec
