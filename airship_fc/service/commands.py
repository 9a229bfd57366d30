"""The command microservice (mavlink.io/en/services/command.html; ArduPilot's
``GCS_Common.cpp`` handle_command_*): COMMAND_LONG and COMMAND_INT, each answered by exactly
one COMMAND_ACK, then (for a request) the messages asked for. A command not in the table is
UNSUPPORTED; a value that cannot be meant (NaN, out of range) is DENIED, never raised.

Each handler decodes its command's parameters and calls the part that owns what it asks:
modes (:class:`~airship_fc.service.modes.ModeMachine` through ``set_mode``), arming
(:class:`~airship_fc.service.arming.Arming`), the mission (:class:`~airship_fc.service.
mission_control.MissionControl`), the message intervals (:class:`~airship_fc.service.streams.
Streams`), home (:class:`~airship_fc.service.vehicle_state.VehicleStateIntake`).
"""

from __future__ import annotations

import math
from typing import Callable

from airship_fc import __version__
from airship_fc.mavlink import messages, mode_codes
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.link import mavlink
from airship_fc.service.arming import FORCE_ARM
from airship_fc.service.mission_items import check_yaw

MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT"})
INT32_MAX = 2**31 - 1


class CommandProtocol:
    """``send(msg)``; ``say(text)`` a STATUSTEXT; ``set_mode(mode)`` the operator's mode request
    (raises PermissionError naming why for a vehicle the service does not control);
    ``current_mode()`` the CURRENT_MODE message."""

    def __init__(self, send: Callable, say: Callable[[str], None], set_mode: Callable[[Mode], None],
                 current_mode: Callable, arming, missions, streams, intake):
        self.send, self.say, self.set_mode, self.current_mode = send, say, set_mode, current_mode
        self.arming, self.missions, self.streams, self.intake = arming, missions, streams, intake
        #: command id -> handler(msg) -> MAV_RESULT, or (MAV_RESULT, messages sent after the ACK)
        self.handlers = {mavlink.MAV_CMD_DO_SET_MODE: self.do_set_mode,
                         mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
                         mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: self.do_set_mission_current,
                         mavlink.MAV_CMD_GET_HOME_POSITION: self.get_home_position,
                         mavlink.MAV_CMD_REQUEST_MESSAGE: self.request_message,
                         mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.autopilot_capabilities,
                         mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: streams.set_interval,
                         mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: streams.get_interval,
                         mavlink.MAV_CMD_DO_REPOSITION: self.do_reposition,
                         mavlink.MAV_CMD_DO_SET_STANDARD_MODE: self.do_set_standard_mode,
                         mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: self.return_to_launch}

    def handle(self, msg, now_s: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = self.handlers.get(msg.command)
        result = mavlink.MAV_RESULT_UNSUPPORTED if handler is None else handler(msg)
        then = ()
        if isinstance(result, tuple):  # (result, messages to send after the ACK: what was requested)
            result, then = result
        self.send(messages.command_ack(msg.command, result, *src))
        for m in then:
            self.send(m)

    # -- modes and arming ------------------------------------------------------------------
    def _mode(self, mode: Mode) -> int:
        try:
            self.set_mode(mode)
        except PermissionError as exc:  # a vehicle the service does not control
            self.say(f"airship_fc: refused: {exc}"[:50])
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def _select(self, code):
        """Fly the mode ``code`` (a :class:`~airship_fc.mavlink.mode_codes.ModeCode`); a return
        is a loiter over home."""
        if code.returning:
            return self.return_to_launch(None)
        return self._mode(code.mode)

    def do_set_mode(self, msg) -> int:
        """param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (| armed, as MAVSDK sends it), param2 / param3
        the mode in PX4's layout (main, sub) or Blimp's number with param3 0 (MAVProxy's):
        mavlink/mode_codes.py. Anything else DENIED."""
        p1, p2 = msg.param1, msg.param2
        p3 = msg.param3 if math.isfinite(msg.param3) else 0.0  # (MAVSDK: NaN for what it does not set)
        if not (math.isfinite(p1) and math.isfinite(p2) and 0 <= p1 <= 0xFF and 0 <= p2 <= 0xFF
                and 0 <= p3 <= 0xFF) or not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED
        code = mode_codes.requested_by_custom(p2, p3)
        if code is None:
            return mavlink.MAV_RESULT_DENIED
        return self._select(code)

    def do_set_standard_mode(self, msg) -> int:
        """MAV_CMD_DO_SET_STANDARD_MODE, param1 = MAV_STANDARD_MODE: POSITION_HOLD is LOITER,
        MISSION is AUTO (tracking), SAFE_RECOVERY the return home; the others are not modes of
        this vehicle (UNSUPPORTED)."""
        code = mode_codes.requested_by_standard(int(msg.param1)) if math.isfinite(msg.param1) else None
        if code is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        return self._select(code)

    def return_to_launch(self, msg):
        """MAV_CMD_NAV_RETURN_TO_LAUNCH (and the Return mode): hold station over home
        (:meth:`MissionControl.return_home`)."""
        result, text = self.missions.return_home()
        return result, [messages.statustext(text[:50])] if text else []

    def arm_disarm(self, msg) -> int:
        """param1 = 1 arm, 0 disarm; param2 = 21196 forces arming past failed checks (ArduPilot's
        magic number); a failed check is answered FAILED with a STATUSTEXT "PreArm: ...", as
        ArduPilot does."""
        p1, p2 = msg.param1, msg.param2
        if not math.isfinite(p1) or p1 not in (0.0, 1.0):
            return mavlink.MAV_RESULT_DENIED
        result, text = self.arming.request(p1 == 1.0, p2 == FORCE_ARM)
        if text:
            self.say(text)
        return result

    # -- the mission -----------------------------------------------------------------------
    def do_set_mission_current(self, msg) -> int:
        """param1 = the item to fly next (MAV_CMD_DO_SET_MISSION_CURRENT; -1: unchanged)."""
        if not math.isfinite(msg.param1):
            return mavlink.MAV_RESULT_DENIED
        seq = int(msg.param1)
        if seq == -1:
            return mavlink.MAV_RESULT_ACCEPTED
        why = self.missions.set_current(seq)
        if why:
            self.say(f"Set current {seq} refused: {why}"[:50])
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def do_reposition(self, msg):
        """MAV_CMD_DO_REPOSITION: fly to a position and hold there (LOITER). COMMAND_INT: x, y
        in 1e-7 degrees, z in its frame's altitude; COMMAND_LONG (no frame): param5/6 degrees,
        param7 metres AMSL. INT32_MAX (or NaN) latitude and longitude: stay where it is
        horizontally; NaN altitude: keep it. param2 bit 0 (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        switches to LOITER; without it the command is DENIED outside LOITER. param4 the
        heading to hold, degrees (NaN: as it comes)."""
        if msg.get_type() == "COMMAND_INT":
            keep = msg.x == INT32_MAX or msg.y == INT32_MAX
            lat, lon, alt, frame = (math.nan if keep else msg.x * 1e-7), (math.nan if keep else msg.y * 1e-7), msg.z, \
                msg.frame
        else:
            lat, lon, alt, frame = msg.param5, msg.param6, msg.param7, mavlink.MAV_FRAME_GLOBAL
        flags = msg.param2 if math.isfinite(msg.param2) else 0.0
        if not check_yaw(msg.param4):  # (issue 27: an inf yaw was accepted, then raised every period)
            return mavlink.MAV_RESULT_DENIED, [messages.statustext(f"Reposition refused: yaw {msg.param4:g} deg")]
        yaw = None if math.isnan(msg.param4) else math.radians(msg.param4)
        result, text = self.missions.reposition(lat, lon, alt, frame, yaw,
                                                bool(int(flags) & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE))
        return result, [messages.statustext(text[:50])] if text else []

    # -- requests --------------------------------------------------------------------------
    def get_home_position(self, msg):
        """MAV_CMD_GET_HOME_POSITION (what MAVProxy asks every 2 s until it has one): the home
        position is sent, or FAILED while it is not known."""
        home = self.intake.home()
        if home is None:
            return mavlink.MAV_RESULT_FAILED
        return mavlink.MAV_RESULT_ACCEPTED, [messages.home_position(home)]

    def request_message(self, msg):
        """MAV_CMD_REQUEST_MESSAGE, param1 = the message id: HOME_POSITION, MISSION_CURRENT,
        AUTOPILOT_VERSION, AVAILABLE_MODES (param2 0: all) and CURRENT_MODE are sent once, after
        the ACK; others are UNSUPPORTED."""
        mid = int(msg.param1) if math.isfinite(msg.param1) else -1
        if mid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return self.get_home_position(msg)
        if mid == mavlink.MAVLINK_MSG_ID_MISSION_CURRENT:
            return mavlink.MAV_RESULT_ACCEPTED, [self.missions.current_message()]
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mavlink.MAV_RESULT_ACCEPTED, [messages.autopilot_version(__version__)]
        if mid == mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES:  # param2: 0 all, else the mode's index (from 1)
            n = len(mode_codes.MODES)
            which = int(msg.param2) if math.isfinite(msg.param2) else -1
            if not 0 <= which <= n:
                return mavlink.MAV_RESULT_DENIED
            return mavlink.MAV_RESULT_ACCEPTED, [mode_codes.available_modes(i) for i in
                                                 (range(1, n + 1) if which == 0 else (which,))]
        if mid == mavlink.MAVLINK_MSG_ID_CURRENT_MODE:
            return mavlink.MAV_RESULT_ACCEPTED, [self.current_mode()]
        return mavlink.MAV_RESULT_UNSUPPORTED

    def autopilot_capabilities(self, msg):
        """MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (param1 = 1): AUTOPILOT_VERSION."""
        if msg.param1 != 1.0:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED, [messages.autopilot_version(__version__)]
