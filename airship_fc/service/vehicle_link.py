"""The control service's MAVLink side: one endpoint towards the vehicle (plus ground-station
outputs), the vehicle identified by its heartbeat, its states decoded and validated, commands
authorised, handled and acknowledged, and what the service sends encoded.

The service hands in three callbacks (a valid state, a rejected state, a mode request) and
calls the ``send_*`` methods; it never touches a MAVLink message itself.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections import Counter
from typing import Callable

from airship_fc import __version__
from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import ALL_AXES_VALID, COMP_ID_AUTOPILOT, NON_VEHICLE_TYPES, Mode
from airship_fc.mavlink.link import MavlinkEndpoint, mavlink
from airship_fc.mavlink.signing import load_key
from airship_fc.mavlink.state import Home, StateAssembler, VehicleState, sensor_output
from airship_fc.service.config import ServiceConfig
from airship_fc.service.missions import MESSAGES as MISSION_MESSAGES
from airship_fc.service.modes import REQUESTABLE

#: the messages the state assembler can use
STATE_MESSAGES = frozenset({"AIRSHIP_STATE", "ODOMETRY", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"})


INT32_MAX = 2**31 - 1
PARAM_MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
#: MAVLink FTP opcodes and error codes (mavlink.io/en/services/ftp.html, "Payload")
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS, FTP_ACK, FTP_NAK = 1, 2, 128, 129
FTP_FILE_OPS = frozenset({3, 4, 5, 15, 16})  # ListDirectory, OpenFileRO, ReadFile, BurstReadFile, ListDirectoryWithTime
FTP_ERR_UNKNOWN_COMMAND, FTP_ERR_FILE_NOT_FOUND = 7, 10


class VehicleLink:
    """``on_state(state)`` is called for every valid decoded state of the vehicle,
    ``on_state_rejected()`` for every decoded state that failed validation,
    ``on_set_mode(mode)`` for an accepted mode command (STANDBY or TRACKING).

    With ``on_output`` (the service estimates its state from sensor outputs) ATTITUDE and
    LOCAL_POSITION_NED are decoded as outputs instead (``on_output(measurement, now)``),
    AIRSHIP_SIM_STEP calls ``on_sim_step(step, outputs, now)``, and the vehicle's own state
    messages are not used (counted in ``not_used``)."""

    def __init__(self, config: ServiceConfig, on_state: Callable[[VehicleState], None],
                 on_state_rejected: Callable[[], None], on_set_mode: Callable[[Mode], None],
                 on_output=None, on_sim_step=None, on_air_data=None, on_actuator_status=None, on_vehicle_type=None):
        self.config = config
        self.on_state = on_state
        self.on_state_rejected = on_state_rejected
        self.on_set_mode = on_set_mode
        self.on_output = on_output
        self.on_sim_step = on_sim_step
        #: with actuators: ``on_air_data(time_ms, velocity_frd)`` (AIRSHIP_AIR_DATA) and
        #: ``on_actuator_status(positions)`` (ACTUATOR_OUTPUT_STATUS, SI units, the set's order)
        self.on_air_data = on_air_data
        self.on_actuator_status = on_actuator_status
        #: the parameter table a ground station reads and sets, and ``on_param_set(name, value)``
        #: which applies a PARAM_SET (the service sets both)
        self.parameters = None
        self.on_param_set = None
        self.ftp_answered = 0  # MAVLink FTP requests answered "no such file" / "unknown"
        #: ``on_vehicle_type(mav_type)`` once, at the vehicle's first HEARTBEAT
        self.on_vehicle_type = on_vehicle_type
        self.vehicle_type: int | None = None
        self.not_used: Counter = Counter()  # vehicle state messages while estimating from outputs
        self.assembler = StateAssembler(home=Home(*config.home) if config.home else None)
        key = load_key(config.signing_key_file) if config.signing_key_file else None
        self.endpoint = MavlinkEndpoint(config.connection, config.system_id, config.component_id,
                                        on_message=self._on_message, outputs=tuple(config.outputs), tlog=config.tlog,
                                        signing_key=key, accept_unsigned_telemetry=config.accept_unsigned_telemetry)
        self.vehicle_system_id = config.vehicle_system_id
        self.vehicle_component_id = COMP_ID_AUTOPILOT
        self.rejected: Counter = Counter()  # what this side refused (wrong system, unlisted command source)
        self.heard = asyncio.Event()  # the vehicle's heartbeat or a valid state arrived
        #: command id -> handler(msg) -> MAV_RESULT, or (MAV_RESULT, messages sent after the ACK);
        #: a command not here is answered UNSUPPORTED
        self.commands = {mavlink.MAV_CMD_DO_SET_MODE: self._do_set_mode,
                         mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
                         mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self._do_set_mission_current,
                         mavlink.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
                         mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
                         mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._autopilot_capabilities,
                         mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
                         mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
                         mavlink.MAV_CMD_DO_REPOSITION: self._do_reposition,
                         mavlink.MAV_CMD_DO_SET_STANDARD_MODE: self._do_set_standard_mode}
        #: ``on_arm(arm, force) -> (MAV_RESULT, STATUSTEXT or None)`` (the service sets it)
        self.on_arm = None
        #: the mission microservice (:class:`~airship_fc.service.missions.MissionProtocol`,
        #: the service sets it); ``home()`` -> the home position or None; ``mission_current()``
        #: -> the MISSION_CURRENT to send (the service sets both)
        self.mission = None
        self.home = lambda: None
        self.mission_current = None
        #: ``on_reposition(lat_deg, lon_deg, alt_m, frame, yaw_rad | None, change_mode) -> (MAV_RESULT,
        #: STATUSTEXT)``; ``streams``: message id -> [interval s or None (off), default s]; the
        #: service's periodic messages, SET_MESSAGE_INTERVAL changes them (the service sets both)
        self.on_reposition = None
        self.current_mode = None  # () -> CURRENT_MODE (the service sets it)
        self.streams: dict[int, list] = {}
        self.config_period_s = 0.0  # the control period: the shortest interval a stream can have
        #: the vehicle's own HOME_POSITION (the origin of the NED state it sends), or None
        self.vehicle_home: Home | None = None

    # -- receiving -------------------------------------------------------------------------
    def _on_message(self, msg, addr) -> None:
        name = msg.get_type()
        src = msg.get_srcSystem()
        if name == "HEARTBEAT":
            if self.vehicle_system_id is None and msg.type not in NON_VEHICLE_TYPES:
                self.vehicle_system_id = src
                self.vehicle_component_id = msg.get_srcComponent()
            if src == self.vehicle_system_id:
                if self.vehicle_type is None and msg.type not in NON_VEHICLE_TYPES:
                    self.vehicle_type = msg.type
                    if self.on_vehicle_type is not None:
                        self.on_vehicle_type(msg.type)
                self.heard.set()
            return
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg)
            return
        if name in PARAM_MESSAGES:
            self._on_param(msg, name)
            return
        if name == "FILE_TRANSFER_PROTOCOL":
            self._on_ftp(msg)
            return
        if name in MISSION_MESSAGES:
            if self.mission is not None and self._for_us_from_allowed(msg):
                self.mission.handle(msg, time.monotonic())
            return
        if name == "HOME_POSITION":
            if src == self.vehicle_system_id and msg.get_srcComponent() == self.vehicle_component_id:
                self._on_vehicle_home(msg)
            return
        if name in ("AIRSHIP_AIR_DATA", "ACTUATOR_OUTPUT_STATUS"):
            self._on_actuator_message(msg, name, src)
            return
        if name not in STATE_MESSAGES and name != "AIRSHIP_SIM_STEP":
            return
        if self.vehicle_system_id is not None and src != self.vehicle_system_id:
            self.rejected["wrong_system"] += 1
            return
        if self.on_output is not None:
            self._on_sensor_message(msg, name)
            return
        before = self.assembler.rejected_total
        state = self.assembler.feed(msg, time.monotonic())
        if self.assembler.rejected_total > before:
            self.on_state_rejected()
        elif state is not None:
            self.heard.set()
            self.on_state(state)

    def _on_actuator_message(self, msg, name: str, src: int) -> None:
        if self.vehicle_system_id is not None and src != self.vehicle_system_id:
            self.rejected["wrong_system"] += 1
            return
        if name == "AIRSHIP_AIR_DATA":
            v = [float(a) for a in msg.velocity_frd]
            if not all(math.isfinite(a) and abs(a) < 200.0 for a in v):
                self.rejected["air_data_implausible"] += 1
                return
            if self.on_air_data is not None:
                self.on_air_data(int(msg.time_boot_ms), v)
        elif self.on_actuator_status is not None:
            n = bin(msg.active).count("1")
            p = [float(a) for a in msg.actuator[:n]]
            if not all(math.isfinite(a) for a in p):
                self.rejected["actuator_status_non_finite"] += 1
                return
            self.on_actuator_status(p)

    def _on_sensor_message(self, msg, name: str) -> None:
        now = time.monotonic()
        if name == "AIRSHIP_SIM_STEP":
            self.heard.set()
            self.on_sim_step(int(msg.step), int(msg.outputs), now)
            return
        try:
            m = sensor_output(msg)
        except ValueError as exc:  # non-finite or implausible: counted by reason, never used
            self.rejected[str(exc)] += 1
            self.on_state_rejected()
            return
        if m is None:
            self.not_used[name] += 1
            return
        self.heard.set()
        self.on_output(m, now)

    def _for_us_from_allowed(self, msg) -> bool:
        """Addressed to this component (or to all), from a listed command source (else counted)."""
        cfg = self.config
        if msg.target_system not in (0, cfg.system_id) or msg.target_component not in (0, cfg.component_id):
            return False  # for another system or component
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not any(s == src[0] and c in (0, src[1]) for s, c in cfg.command_sources):
            self.rejected["command_from_unlisted_source"] += 1
            return False  # not answered: an unlisted sender learns nothing
        return True

    def _on_param(self, msg, name: str) -> None:
        """The parameter microservice (mavlink.io/en/services/parameter.html): the list is sent
        whole, a read answered by name (or by index when param_index >= 0), a set answered
        with the value in force — the new one, or on refusal the unchanged one plus a
        STATUSTEXT saying why. A read of an unknown name is not answered (the spec's rule)."""
        table = self.parameters
        if table is None or not self._for_us_from_allowed(msg):
            return
        if name == "PARAM_REQUEST_LIST":
            for i in range(len(table)):
                self._send_param(i)
            return
        if name == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(table):
                    self._send_param(msg.param_index)
                else:
                    self.rejected["param_index_unknown"] += 1
                return
            pid = msg.param_id  # pymavlink: text, its NUL padding stripped
            if pid in table.by_name:
                self._send_param(table.index(pid))
            else:
                self.rejected["param_unknown"] += 1
            return
        pid = msg.param_id  # PARAM_SET
        if pid not in table.by_name:
            self.rejected["param_unknown"] += 1
            self.send_statustext(f"param {pid} unknown"[:50])
            return
        text = self.on_param_set(pid, float(msg.param_value))
        self._send_param(table.index(pid))  # the answer first, then what the operator reads
        if text:
            self.send_statustext(text[:50])

    def _on_ftp(self, msg) -> None:
        """MAVLink FTP (mavlink.io/en/services/ftp.html), which the service does not serve: every
        request is answered at once — a file or directory does not exist, other operations are
        unknown, terminating a session succeeds — so that a ground station trying FTP first
        (MAVProxy's parameter download) falls back to the parameter protocol without waiting
        for its timeouts."""
        if msg.target_network != 0 or not self._for_us_from_allowed(msg):
            return
        payload = bytes(msg.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
            reply, size, data = FTP_ACK, 0, b""
        else:
            err = FTP_ERR_FILE_NOT_FOUND if opcode in FTP_FILE_OPS else FTP_ERR_UNKNOWN_COMMAND
            reply, size, data = FTP_NAK, 1, bytes([err])
        out = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, reply, size, opcode, 0, 0, 0) + data
        self.ftp_answered += 1
        self.endpoint.send(messages.ftp_reply(msg.get_srcSystem(), msg.get_srcComponent(), out))

    def _send_param(self, index: int) -> None:
        table = self.parameters
        p = table.params[index]
        self.endpoint.send(messages.param_value(p.name, table.value(p.name), p.integer, len(table), index))

    def _on_command(self, msg) -> None:
        if not self._for_us_from_allowed(msg):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = self.commands.get(msg.command)
        result = mavlink.MAV_RESULT_UNSUPPORTED if handler is None else handler(msg)
        then = ()
        if isinstance(result, tuple):  # (result, messages to send after the ACK: what was requested)
            result, then = result
        self.endpoint.send(messages.command_ack(msg.command, result, *src))
        for m in then:
            self.endpoint.send(m)

    def _do_set_mode(self, msg) -> int:
        """param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = AIRSHIP_MODE (standby, tracking or loiter)."""
        p1, p2 = msg.param1, msg.param2
        if not (math.isfinite(p1) and math.isfinite(p2)) or not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED
        mode = int(round(p2))
        if mode not in REQUESTABLE:
            return mavlink.MAV_RESULT_DENIED
        try:
            self.on_set_mode(Mode(mode))
        except PermissionError as exc:  # a vehicle the service does not control
            self.send_statustext(f"airship_fc: refused: {exc}"[:50])
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm_disarm(self, msg) -> int:
        """param1 = 1 arm, 0 disarm; param2 = 21196 forces arming past failed checks (ArduPilot's
        magic number); a failed check is answered FAILED with a STATUSTEXT "PreArm: ...", as
        ArduPilot does."""
        p1, p2 = msg.param1, msg.param2
        if self.on_arm is None or not math.isfinite(p1) or p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED
        result, text = self.on_arm(p1 == 1.0, p2 == 21196.0)
        if text:
            self.send_statustext(text)
        return result

    def _do_set_standard_mode(self, msg) -> int:
        """MAV_CMD_DO_SET_STANDARD_MODE, param1 = MAV_STANDARD_MODE: POSITION_HOLD is LOITER,
        MISSION is AUTO (tracking); the others are not modes of this vehicle (UNSUPPORTED)."""
        mode = messages.mode_of_standard(int(msg.param1)) if math.isfinite(msg.param1) else None
        if mode is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        try:
            self.on_set_mode(mode)
        except PermissionError as exc:
            self.send_statustext(f"airship_fc: refused: {exc}"[:50])
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _do_set_mission_current(self, msg) -> int:
        """param1 = the item to fly next (MAV_CMD_DO_SET_MISSION_CURRENT; -1: unchanged)."""
        if self.mission is None or not math.isfinite(msg.param1):
            return mavlink.MAV_RESULT_DENIED
        seq = int(msg.param1)
        if seq == -1:
            return mavlink.MAV_RESULT_ACCEPTED
        why = self.mission.on_set_current(seq)
        if why:
            self.send_statustext(f"Set current {seq} refused: {why}"[:50])
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _get_home_position(self, msg):
        """MAV_CMD_GET_HOME_POSITION (what MAVProxy asks every 2 s until it has one): the home
        position is sent, or FAILED while it is not known."""
        home = self.home()
        if home is None:
            return mavlink.MAV_RESULT_FAILED
        return mavlink.MAV_RESULT_ACCEPTED, [messages.home_position(home)]

    def _request_message(self, msg):
        """MAV_CMD_REQUEST_MESSAGE, param1 = the message id: HOME_POSITION, MISSION_CURRENT,
        AUTOPILOT_VERSION, AVAILABLE_MODES (param2 0: all) and CURRENT_MODE are sent once, after
        the ACK; others are UNSUPPORTED."""
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self._get_home_position(msg)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT and self.mission_current is not None:
            return mavlink.MAV_RESULT_ACCEPTED, [self.mission_current()]
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mavlink.MAV_RESULT_ACCEPTED, [messages.autopilot_version(__version__)]
        if mid == mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES:  # param2: 0 all, else the mode's index (from 1)
            n = len(messages.MODES)
            which = int(msg.param2) if math.isfinite(msg.param2) else -1
            if not 0 <= which <= n:
                return mavlink.MAV_RESULT_DENIED
            return mavlink.MAV_RESULT_ACCEPTED, [messages.available_modes(i) for i in
                                                 (range(1, n + 1) if which == 0 else (which,))]
        if mid == mavlink.MAVLINK_MSG_ID_CURRENT_MODE and self.current_mode is not None:
            return mavlink.MAV_RESULT_ACCEPTED, [self.current_mode()]
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _autopilot_capabilities(self, msg):
        """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (param1 = 1): AUTOPILOT_VERSION."""
        if msg.param1 != 1.0:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED, [messages.autopilot_version(__version__)]

    def _set_message_interval(self, msg) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: param1 the message id (one of ``streams``, else
        UNSUPPORTED), param2 the interval in µs (-1: off, 0: its default; > 0: at most the
        control rate, what the service's loop can send)."""
        mid, us = msg.param1, msg.param2
        if not (math.isfinite(mid) and math.isfinite(us)) or int(mid) not in self.streams:
            return mavlink.MAV_RESULT_UNSUPPORTED
        stream = self.streams[int(mid)]
        if us == -1:
            stream[0] = None
        elif us == 0:
            stream[0] = stream[1]
        elif us > 0:
            stream[0] = max(us * 1e-6, self.config_period_s)
        else:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _get_message_interval(self, msg):
        """MAV_CMD_GET_MESSAGE_INTERVAL: MESSAGE_INTERVAL (µs; -1 off, 0 not streamed)."""
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        stream = self.streams.get(mid)
        us = 0 if stream is None else (-1 if stream[0] is None else int(round(stream[0] * 1e6)))
        return mavlink.MAV_RESULT_ACCEPTED, [messages.message_interval(max(0, mid), us)]

    def _do_reposition(self, msg):
        """MAV_CMD_DO_REPOSITION: fly to a position and hold there (LOITER). COMMAND_INT: x, y
        in 1e-7 degrees, z in its frame's altitude; COMMAND_LONG (no frame): param5/6 degrees,
        param7 metres AMSL. INT32_MAX (or NaN) latitude and longitude: stay where it is
        horizontally; NaN altitude: keep it. param2 bit 0 (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        switches to LOITER; without it the command is DENIED outside LOITER. param4 the
        heading to hold, degrees (NaN: as it comes)."""
        if self.on_reposition is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if msg.get_type() == "COMMAND_INT":
            keep = msg.x == INT32_MAX or msg.y == INT32_MAX
            lat, lon, alt, frame = (math.nan if keep else msg.x * 1e-7), (math.nan if keep else msg.y * 1e-7), msg.z, \
                msg.frame
        else:
            lat, lon, alt, frame = msg.param5, msg.param6, msg.param7, mavlink.MAV_FRAME_GLOBAL
        flags = msg.param2 if math.isfinite(msg.param2) else 0.0
        yaw = None if math.isnan(msg.param4) else math.radians(msg.param4)
        result, text = self.on_reposition(lat, lon, alt, frame, yaw,
                                          bool(int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE))
        return result, [messages.statustext(text[:50])] if text else []

    def _on_vehicle_home(self, msg) -> None:
        lat, lon, alt = msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3
        if (lat, lon) == (0.0, 0.0) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.rejected["home_position_invalid"] += 1
            return
        self.vehicle_home = Home(lat, lon, alt)

    # -- sending ---------------------------------------------------------------------------
    def send_setpoint(self, step: int, dt_s: float, wrench_body, valid_mask: int = ALL_AXES_VALID) -> None:
        self.endpoint.send(messages.wrench_setpoint(step, dt_s, self.vehicle_system_id or 0,
                                                    self.vehicle_component_id, wrench_body, valid_mask))

    def send_actuator_setpoint(self, step: int, dt_s: float, commands, unmet_mask: int = 0) -> None:
        self.endpoint.send(messages.actuator_setpoint(step, dt_s, self.vehicle_system_id or 0,
                                                      self.vehicle_component_id, commands, unmet_mask))

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.endpoint.send(messages.statustext(text, severity))

    def send_heartbeat(self, mode: Mode, armed: bool = True) -> None:
        self.endpoint.send(messages.service_heartbeat(mode, armed))

    def send_status(self, *args) -> None:
        """AIRSHIP_CONTROL_STATUS (arguments as :func:`airship_fc.mavlink.messages.control_status`)."""
        self.endpoint.send(messages.control_status(*args))

    # -- counters --------------------------------------------------------------------------
    def rejected_by_reason(self) -> dict:
        """Everything rejected on the way in, by reason: bad frames (endpoint), frames from the
        wrong sender (here), states that failed validation (assembler)."""
        return {**dict(self.endpoint.rejected), **dict(self.rejected), **dict(self.assembler.rejected)}

    @property
    def frames_rejected(self) -> int:
        return (sum(self.endpoint.rejected.values()) + sum(self.rejected.values())
                + sum(self.assembler.rejected.values()))
