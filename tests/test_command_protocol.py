"""The ground-station microservices of the control service, in-process: the command protocol
(COMMAND_LONG / COMMAND_INT -> COMMAND_ACK, ``service/commands.py``), the message intervals
(``service/streams.py``) and the FTP refusal (``service/ftp.py``), checked against
mavlink.io/en/services/command.html, the MAV_CMD_SET/GET_MESSAGE_INTERVAL and MESSAGE_INTERVAL
definitions (mavlink.io/en/messages/common.html, guide/message_rates.html) and
mavlink.io/en/services/ftp.html.

No socket, no process, no clock: a :class:`ControlService` is built (lockstep, so a state is
served the moment it arrives), each message a ground station (or the vehicle) would send is
packed with its own MAVLink identity and handed to the service's endpoint as the datagram its
socket would deliver, and every frame the service sends is parsed back as the ground station
would read it. The real-UDP tests (test_missions.py, test_commands.py, test_security.py) cover
the same services end to end; these check what those do not: every command, both encodings,
addressing, hostile values, what the intervals do to the periods, and every FTP opcode.
"""

import math
import struct

import numpy as np
import pytest

from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.link import mavlink
from airship_fc.mavlink.mode_codes import custom_mode
from airship_fc.scenario import paper_scenario
from airship_fc.service.config import ServiceConfig
from airship_fc.service.service import ControlService

pytestmark = pytest.mark.unit

SCENARIO = paper_scenario()
SERVICE = (1, 1)  # ServiceConfig's defaults: system 1, the autopilot's component (an airframe under it)
GCS = (255, 190)  # MAVProxy's identity
OTHER_GCS = (42, 77)  # a second listed command source (not the default 255: the ACK must follow the sender)
VEHICLE = (1, 158)  # the airship's airframe (the SITL's component), under the service
ADDR = ("127.0.0.1", 14550)  # where the datagrams "come from" (the endpoint only records it)
NAN, INF = float("nan"), float("inf")
HOME_47_8 = (47.0, 8.0, 0.0)
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FORCE_ARM = 21196.0  # ArduPilot's magic number in MAV_CMD_COMPONENT_ARM_DISARM param2
ACCEPTED, DENIED, FAILED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_FAILED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
#: the service's streams and their documented default intervals (docs/mavlink.md: 10, 1, 1, 0.5 Hz;
#: as the vehicle's autopilot also its position and attitude at 10 Hz, its landed state at 1 Hz)
STREAM_DEFAULTS_US = {mavlink.MAVLINK_MSG_ID_AIRSHIP_CONTROL_STATUS: 100_000,
                      mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1_000_000,
                      mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
                      mavlink.MAVLINK_MSG_ID_CURRENT_MODE: 2_000_000,
                      mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 100_000,
                      mavlink.MAVLINK_MSG_ID_ATTITUDE: 100_000,
                      mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1_000_000,
                      mavlink.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000}
STREAM_NAMES = {mavlink.MAVLINK_MSG_ID_AIRSHIP_CONTROL_STATUS: "AIRSHIP_CONTROL_STATUS",
                mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "MISSION_CURRENT",
                mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS", mavlink.MAVLINK_MSG_ID_CURRENT_MODE: "CURRENT_MODE",
                mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
                mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE", mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE",
                mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION"}


# -- the bench -----------------------------------------------------------------------------
class Bench:
    """A control service built in-process (lockstep, disarmed at start unless told otherwise,
    ground stations 255 and 42 listed as command sources). :meth:`deliver` hands it one message
    as the UDP datagram its socket would deliver; every frame it sends is parsed back into
    :attr:`sent` by a separate MAVLink instance, as the ground station reads it."""

    def __init__(self, **config):
        options = {"lockstep": True, "arm_at_start": False, "command_sources": ((255, 0), (42, 0))}
        options.update(config)
        self.svc = ControlService(ServiceConfig(**options), SCENARIO)
        self.sent: list = []
        self._reader = mavlink.MAVLink(None)
        self._senders: dict = {}
        self.svc.link.endpoint.frame_sink = self._frame

    def _frame(self, direction: str, frame: bytes) -> None:
        if direction == "out":
            self.sent.extend(self._reader.parse_buffer(frame) or [])

    def internal_errors(self) -> dict:
        return {k: n for k, n in self.svc.link.endpoint.rejected.items() if k.startswith("internal_error")}

    def deliver(self, msg, src=GCS) -> list:
        """``msg`` sent by ``src`` (system, component): what the service sent in answer. A
        handler that raised (the link counts it and stays up) fails the test: a ground
        station's input is answered or refused, never an internal error."""
        mav = self._senders.setdefault(src, mavlink.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
        before, errors = len(self.sent), self.internal_errors()
        self.svc.link.endpoint._on_datagram(msg.pack(mav), ADDR)
        assert self.internal_errors() == errors, f"handling {msg.get_type()} raised: {self.internal_errors()}"
        return self.sent[before:]

    def vehicle_ready(self) -> None:
        """The airship's HEARTBEAT and one valid state where the scenario's reference starts:
        every arming check passes (heard, a fresh state, near the reference)."""
        self.deliver(messages.airframe_heartbeat(), src=VEHICLE)
        y = self.svc.controller.reference.evaluate(0.0)[0]
        self.deliver(messages.airship_state(0, 0, list(y), [0.0] * 6), src=VEHICLE)
        assert self.svc.intake.state is not None and self.svc.link.heard.is_set()

    def snapshot(self):
        """What a command may change: mode, requested mode, armed, the streams' intervals, the arming log."""
        m = self.svc.modes
        return (m.mode, m.requested, m.armed, {k: tuple(v) for k, v in self.svc.streams.intervals.items()},
                [e for _, e in self.svc.arming.log])

    def serve_periods(self, n: int) -> list:
        """The streams of the next ``n`` control periods, as the end of a served period runs them
        (its step and count set first); [(period, messages sent)], for :func:`sends`."""
        first = self.svc.stats.periods + 1
        periods = []
        for k in range(first, first + n):
            self.svc.events.step = self.svc.modes.period_step = k
            self.svc.stats.periods = k
            start = len(self.sent)
            self.svc.streams.period(k)
            periods.append((k, self.sent[start:]))
        return periods


def sends(periods, kind: str) -> list[int]:
    """The periods (from :meth:`Bench.serve_periods`) in which a ``kind`` message was sent."""
    return [k for k, out in periods if any(m.get_type() == kind for m in out)]


def command_long(command, *params, target=SERVICE, confirmation=0):
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(*target, command, confirmation, *p)


def command_int(command, *params, target=SERVICE, frame=mavlink.MAV_FRAME_GLOBAL):
    """COMMAND_INT of the same command: params 1-4 as floats, 5 and 6 as integers x, y, 7 as z."""
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    x, y = (int(v) if math.isfinite(v) else 0 for v in p[4:6])
    return mavlink.MAVLink_command_int_message(*target, frame, command, 0, 0, *p[:4], x, y, p[6])


def acks(replies) -> list:
    return [m for m in replies if m.get_type() == "COMMAND_ACK"]


def the_ack(replies, command, to=GCS):
    """The one COMMAND_ACK of ``replies``, checked to be from the service, to ``to``, for ``command``."""
    got = acks(replies)
    assert len(got) == 1, f"{len(got)} COMMAND_ACKs for command {command}: {replies}"
    ack = got[0]
    assert (ack.get_srcSystem(), ack.get_srcComponent()) == SERVICE
    assert (ack.target_system, ack.target_component) == to, "the ACK is addressed to the command's sender"
    assert ack.command == command, "the ACK echoes the command id"
    return ack


def of_type(replies, kind: str) -> list:
    return [m for m in replies if m.get_type() == kind]


def interval_of(bench, mid: int) -> int:
    """GET_MESSAGE_INTERVAL: the MESSAGE_INTERVAL.interval_us the service reports for ``mid``."""
    out = bench.deliver(command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid))
    assert the_ack(out, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL).result == ACCEPTED
    reports = of_type(out, "MESSAGE_INTERVAL")
    assert len(reports) == 1 and reports[0].message_id == mid, reports
    return reports[0].interval_us


def set_interval(bench, mid: int, us: float) -> int:
    out = bench.deliver(command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, us))
    assert [m.get_type() for m in out] == ["COMMAND_ACK"], out  # nothing but the answer
    return the_ack(out, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result


def ftp_request(opcode: int, seq: int = 0, session: int = 0, data: bytes = b"", target=SERVICE):
    """FILE_TRANSFER_PROTOCOL with an FTP header (ftp.html, "Payload": seq_number, session,
    opcode, size, req_opcode, burst_complete, padding, offset) and ``data`` (a path)."""
    payload = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, 0) + data
    return mavlink.MAVLink_file_transfer_protocol_message(0, *target, list(payload.ljust(251, b"\0")))


def ftp_header(msg) -> dict:
    payload = bytes(msg.payload)
    seq, session, opcode, size, req_opcode, burst, _, offset = struct.unpack_from("<HBBBBBBI", payload)
    return {"seq": seq, "session": session, "opcode": opcode, "size": size, "req_opcode": req_opcode,
            "burst_complete": burst, "offset": offset, "data": payload[12:12 + size]}


def the_ftp_reply(replies, to=GCS) -> dict:
    """The one FTP reply of ``replies``, checked to be from the service to ``to``; its header."""
    assert [m.get_type() for m in replies] == ["FILE_TRANSFER_PROTOCOL"], replies
    m = replies[0]
    assert (m.get_srcSystem(), m.get_srcComponent()) == SERVICE
    assert (m.target_network, m.target_system, m.target_component) == (0, *to)
    return ftp_header(m)


# -- every command: one ACK, to its sender ---------------------------------------------------
#: a typical COMMAND_LONG of every command the service handles (params 1-7)
HANDLED = {
    mavlink.MAV_CMD_DO_SET_MODE: (CUSTOM, Mode.LOITER),
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (0,),
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: (-1,),
    mavlink.MAV_CMD_GET_HOME_POSITION: (),
    mavlink.MAV_CMD_REQUEST_MESSAGE: (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,),
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (1,),
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 500_000),
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: (mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,),
    mavlink.MAV_CMD_DO_REPOSITION: (-1, 0, 0, NAN, 47.0, 8.0, 19_000.0),
    mavlink.MAV_CMD_DO_SET_STANDARD_MODE: (mavlink.MAV_STANDARD_MODE_POSITION_HOLD,),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: (),
}
#: commands the service does not implement: a takeoff, flight termination, the largest id
UNKNOWN = (mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_FLIGHTTERMINATION, 0xFFFF)


def command_name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"cmd{command}"


def test_the_table_here_covers_every_command_the_service_handles():
    """Every handler of the command table is exercised below (a command added to the service
    without a test here fails this), and none of the UNKNOWN ones is handled."""
    handlers = set(Bench().svc.commands.handlers)
    assert handlers == set(HANDLED)
    assert not handlers & set(UNKNOWN)


@pytest.mark.parametrize("sender", [GCS, OTHER_GCS], ids=["gcs255", "gcs42"])
@pytest.mark.parametrize("form", ["long", "int"])
@pytest.mark.parametrize("command", sorted(HANDLED) + list(UNKNOWN), ids=command_name)
def test_every_command_gets_exactly_one_ack_addressed_to_its_sender_echoing_the_command(command, form, sender):
    """command.html: each COMMAND_LONG / COMMAND_INT is acknowledged by one COMMAND_ACK whose
    target is the system and component that sent it (COMMAND_ACK.target_system: "the ID of the
    system that sent the command") and whose command is the one received; a message a request
    asks for comes after its ACK (docs/mavlink.md, "Commands")."""
    bench = Bench(home=(47.0, 8.0, 0.0))
    make = command_long if form == "long" else command_int
    out = bench.deliver(make(command, *HANDLED.get(command, ())), src=sender)
    the_ack(out, command, to=sender)
    if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
                   mavlink.MAV_CMD_GET_HOME_POSITION, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
        assert out[0].get_type() == "COMMAND_ACK" and len(out) == 2, out  # the ACK, then what was asked


MAVSDK = (245, 190)  # MAVSDK's default ground-station identity
STRANGER = (7, 190)  # not in the bench's list


@pytest.mark.parametrize("sender", [GCS, MAVSDK, STRANGER], ids=["mavproxy-qgc", "mavsdk", "other"])
def test_by_default_any_ground_station_may_command(sender):
    """No command_sources (the default, as ArduPilot and PX4): MAVProxy's and QGC's 255, MAVSDK's
    245 and any other sender are each obeyed — a mode change accepted and in force."""
    bench = Bench(command_sources=())
    bench.vehicle_ready()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.LOITER), src=sender)
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE, to=sender).result == ACCEPTED
    assert bench.svc.modes.requested == Mode.LOITER
    assert "command_from_unlisted_source" not in bench.svc.link.rejected_by_reason()


def test_a_sender_outside_the_list_is_answered_denied_for_each_service_and_counted():
    """With command_sources listed (the bench: 255 and 42), a sender outside it gets, addressed to
    it, COMMAND_ACK DENIED for a command (either form), PARAM_ERROR PERMISSION_DENIED for a
    parameter set or read (naming the parameter), MISSION_ACK DENIED for a mission upload; each is
    counted; nothing changes (mode, parameters, mission)."""
    bench = Bench()
    bench.vehicle_ready()
    before, value = bench.snapshot(), bench.svc.parameters.table.value("FTSS_ALPHA1")
    for make in (command_long, command_int):
        (ack,) = bench.deliver(make(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.LOITER), src=STRANGER)
        assert (ack.get_type(), ack.command, ack.result) == ("COMMAND_ACK", mavlink.MAV_CMD_DO_SET_MODE, DENIED)
        assert (ack.target_system, ack.target_component) == STRANGER
    for request in (mavlink.MAVLink_param_set_message(*SERVICE, b"FTSS_ALPHA1", 0.5, mavlink.MAV_PARAM_TYPE_REAL32),
                    mavlink.MAVLink_param_request_read_message(*SERVICE, b"FTSS_ALPHA1", -1)):
        (err,) = bench.deliver(request, src=STRANGER)
        assert (err.get_type(), err.param_id, err.param_index, err.error) == \
            ("PARAM_ERROR", "FTSS_ALPHA1", -1, mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED)
        assert (err.target_system, err.target_component) == STRANGER
    (ack,) = bench.deliver(mavlink.MAVLink_mission_count_message(*SERVICE, 3, mavlink.MAV_MISSION_TYPE_MISSION),
                           src=STRANGER)
    assert (ack.get_type(), ack.type, ack.target_system, ack.target_component) == \
        ("MISSION_ACK", mavlink.MAV_MISSION_DENIED) + STRANGER
    assert bench.snapshot() == before and bench.svc.parameters.table.value("FTSS_ALPHA1") == value
    assert bench.svc.link.rejected_by_reason()["command_from_unlisted_source"] == 5


@pytest.mark.parametrize("form", ["long", "int"])
@pytest.mark.parametrize("command", UNKNOWN, ids=command_name)
def test_an_unknown_command_is_unsupported_and_changes_nothing(command, form):
    """MAV_RESULT_UNSUPPORTED ("command is not supported (unknown)") for a command not in the
    table — nothing else sent, no mode, arming or stream changed. A flight termination the
    service cannot do must be refused, not silently accepted."""
    bench = Bench()
    before = bench.snapshot()
    make = command_long if form == "long" else command_int
    out = bench.deliver(make(command, 1, 1, 1, 1, 1, 1, 1))
    assert the_ack(out, command).result == UNSUPPORTED
    assert len(out) == 1 and bench.snapshot() == before


@pytest.mark.parametrize("value", [NAN, INF, -INF], ids=["nan", "inf", "-inf"])
@pytest.mark.parametrize("form", ["long", "int"])
@pytest.mark.parametrize("command", sorted(HANDLED), ids=command_name)
def test_a_command_whose_every_parameter_is_not_finite_is_answered_once_never_raised(command, form, value):
    """commands.py: "a value that cannot be meant (NaN, out of range) is DENIED, never raised".
    Whatever the handler, one ACK comes back (the ground station is not left to time out) and
    no handler raises (Bench.deliver fails on an internal error); nothing is armed."""
    bench = Bench(home=(47.0, 8.0, 0.0))
    make = command_long if form == "long" else command_int
    out = bench.deliver(make(command, *[value] * 7))
    the_ack(out, command)
    assert not bench.svc.modes.armed


@pytest.mark.parametrize("target", [(2, 1), (1, 158), (1, 190), (255, 0)], ids=["other-system", "the-airframe",
                                                                            "other-component", "the-gcs"])
def test_a_command_or_ftp_request_addressed_to_another_system_or_component_is_not_answered(target):
    """vehicle_link.py: the microservices get only what is addressed to this component (or to
    all): a COMMAND_LONG, COMMAND_INT or FTP request for another system or component gets no
    answer at all (it is another node's to answer) and changes nothing."""
    bench = Bench()
    before = bench.snapshot()
    for msg in (command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.STANDBY, target=target),
                command_int(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM, target=target),
                command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYS_STATUS, -1,
                             target=target),
                ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, data=b"@PARAM/param.pck", target=target)):
        assert bench.deliver(msg) == [], msg
    assert bench.snapshot() == before
    assert bench.svc.ftp.answered == 0


@pytest.mark.parametrize("target", [(0, 0), (1, 0), (0, 1)], ids=["broadcast", "all-components", "any-system"])
def test_a_command_or_ftp_request_to_all_is_answered_like_one_to_this_component(target):
    """Target 0 is "all" (broadcast system or component): answered as if addressed to 1/1,
    the answer still addressed to the sender."""
    bench = Bench()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.STANDBY, target=target))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == ACCEPTED and bench.svc.modes.mode == Mode.STANDBY
    reply = the_ftp_reply(bench.deliver(ftp_request(mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, seq=5, target=target)))
    assert reply["opcode"] == mavlink.MAV_FTP_OPCODE_NAK and reply["seq"] == 6


# -- COMMAND_INT and COMMAND_LONG alike ------------------------------------------------------
ALIKE = [
    ("set-mode-loiter", False, mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM, Mode.LOITER)),
    ("set-mode-standby", False, mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM, Mode.STANDBY)),
    ("set-mode-failsafe", False, mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM, Mode.FAILSAFE)),
    ("set-mode-no-flag", False, mavlink.MAV_CMD_DO_SET_MODE, (0, Mode.LOITER)),
    ("standard-mode-hold", False, mavlink.MAV_CMD_DO_SET_STANDARD_MODE, (mavlink.MAV_STANDARD_MODE_POSITION_HOLD,)),
    ("standard-mode-alt", False, mavlink.MAV_CMD_DO_SET_STANDARD_MODE, (mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD,)),
    ("arm-not-ready", False, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
    ("arm-ready", True, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
    ("arm-forced", False, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, FORCE_ARM)),
    ("disarm", True, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0,)),
    ("set-interval", False, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 250_000)),
    ("interval-off", False, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_SYS_STATUS, -1)),
    ("get-interval", False, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, (mavlink.MAVLINK_MSG_ID_CURRENT_MODE,)),
    ("request-version", False, mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
    ("request-modes", False, mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)),
    ("request-current-mode", True, mavlink.MAV_CMD_REQUEST_MESSAGE, (mavlink.MAVLINK_MSG_ID_CURRENT_MODE,)),
    ("capabilities", False, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
    ("unknown", False, mavlink.MAV_CMD_NAV_TAKEOFF, ()),
]


@pytest.mark.parametrize("ready, command, params", [a[1:] for a in ALIKE], ids=[a[0] for a in ALIKE])
def test_command_int_and_command_long_of_the_same_command_behave_alike(ready, command, params):
    """command.html: a command that is not positional "can be used in either message": the
    same handler, so the same answer (every field of every message sent) and the same effect
    on the service (mode, arming, intervals) from COMMAND_INT as from COMMAND_LONG."""
    outcome = {}
    for form, make in (("long", command_long), ("int", command_int)):
        bench = Bench()
        if ready:
            bench.vehicle_ready()
        out = bench.deliver(make(command, *params))
        the_ack(out, command)
        outcome[form] = ([m.to_dict() for m in out], bench.snapshot())
    assert outcome["int"] == outcome["long"]


def test_a_command_resent_with_a_higher_confirmation_is_answered_each_time_and_acts_once():
    """command.html: a sender that got no ACK resends with confirmation incremented: each copy
    is answered (its ACK may have been the one lost), and arming twice is one arming — the
    summary's arming log, which the operator reads, has it once."""
    bench = Bench()
    bench.vehicle_ready()
    for confirmation in range(3):
        out = bench.deliver(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, confirmation=confirmation))
        assert the_ack(out, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
    assert bench.svc.modes.armed
    assert [e for _, e in bench.svc.summary()["arming"]] == ["armed"]


# -- modes -----------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", [Mode.STANDBY, Mode.LOITER, Mode.TRACKING], ids=lambda m: m.label)
def test_set_mode_to_a_requestable_mode_is_accepted_and_current_mode_then_says_so(mode):
    """MAV_CMD_DO_SET_MODE (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 AIRSHIP_MODE):
    STANDBY, LOITER and TRACKING are ACCEPTED; the mode is then the one asked for, and the
    CURRENT_MODE a ground station requests says so (custom and intended mode)."""
    bench = Bench(mode="loiter" if mode == Mode.TRACKING else "tracking")
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, mode))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == ACCEPTED
    assert bench.svc.modes.mode == bench.svc.modes.requested == mode
    out = bench.deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CURRENT_MODE))
    (now,) = of_type(out, "CURRENT_MODE")
    assert (now.custom_mode, now.intended_custom_mode) == (custom_mode(mode), custom_mode(mode))


@pytest.mark.parametrize("p1, p2", [(0, Mode.LOITER), (CUSTOM, Mode.FAILSAFE), (CUSTOM, 2), (CUSTOM, 0),
                                    (CUSTOM, 1e9), (CUSTOM, -Mode.LOITER), (NAN, Mode.LOITER), (CUSTOM, NAN),
                                    (-1, Mode.STANDBY)],
                         ids=["no-custom-flag", "failsafe", "not-a-mode", "zero", "huge", "negative", "nan-flag",
                              "nan-mode", "negative-base-mode"])
def test_set_mode_denies_what_is_not_a_mode_the_operator_may_ask_for(p1, p2):
    """DENIED, mode unchanged: without the custom-mode flag param2 is not an AIRSHIP_MODE;
    FAILSAFE is entered on its own, never requested (modes.py); a number that is no mode, or
    NaN, cannot be meant. param1 is a MAV_MODE (uint8): -1 is out of range, not "all flags"."""
    bench = Bench()
    before = bench.snapshot()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, p1, p2))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == DENIED
    assert bench.snapshot() == before


def test_a_mode_asked_for_in_failsafe_is_accepted_as_where_the_service_returns():
    """modes.py: in FAILSAFE a mode command "only changes where the service returns to":
    ACCEPTED, the service stays in FAILSAFE, and CURRENT_MODE tells both (custom_mode the
    failsafe, intended_custom_mode the one asked for)."""
    bench = Bench(failsafe_periods=2)
    assert the_ack(bench.deliver(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM)),
                   mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
    for _ in range(2):  # two states that are not finite: lockstep failsafe
        bench.deliver(messages.airship_state(0, 0, [0.0] * 6, [NAN] * 6), src=VEHICLE)
    assert bench.svc.modes.mode == Mode.FAILSAFE
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.LOITER))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == ACCEPTED
    assert bench.svc.modes.mode == Mode.FAILSAFE and bench.svc.modes.requested == Mode.LOITER
    (now,) = of_type(bench.deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CURRENT_MODE)),
                     "CURRENT_MODE")
    assert (now.custom_mode, now.intended_custom_mode) == (custom_mode(Mode.FAILSAFE), custom_mode(Mode.LOITER))


def test_a_vehicle_that_is_not_an_airship_may_be_stood_down_but_never_flown():
    """A HEARTBEAT of another vehicle type refuses the vehicle (service.py): a flying mode —
    by DO_SET_MODE or DO_SET_STANDARD_MODE — is DENIED with a STATUSTEXT saying why, STANDBY
    is still ACCEPTED (standing down is always allowed)."""
    bench = Bench()
    bench.deliver(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                    0, 0, mavlink.MAV_STATE_STANDBY, 3), src=VEHICLE)
    assert bench.svc.modes.refused is not None
    for command, params in ((mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM, Mode.LOITER)),
                            (mavlink.MAV_CMD_DO_SET_MODE, (CUSTOM, Mode.TRACKING)),
                            (mavlink.MAV_CMD_DO_SET_STANDARD_MODE, (mavlink.MAV_STANDARD_MODE_MISSION,))):
        out = bench.deliver(command_long(command, *params))
        assert the_ack(out, command).result == DENIED
        assert any("refused" in m.text for m in of_type(out, "STATUSTEXT")), out
        assert bench.svc.modes.mode == Mode.STANDBY
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, Mode.STANDBY))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == ACCEPTED


# -- arming ----------------------------------------------------------------------------------
def test_arming_is_answered_by_the_checks_of_the_moment_and_disarming_is_always_accepted():
    """MAV_CMD_COMPONENT_ARM_DISARM (arming.py, ArduPilot's semantics): arming FAILED while a
    check fails (with a "PreArm: ..." STATUSTEXT), the same command ACCEPTED once the vehicle
    is heard with a good state, again ACCEPTED when already armed (one arming); disarming is
    ACCEPTED armed or not."""
    bench = Bench()
    arm = command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    out = bench.deliver(arm)
    assert the_ack(out, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == FAILED and not bench.svc.modes.armed
    assert any(m.text.startswith("PreArm: ") for m in of_type(out, "STATUSTEXT")), out
    bench.vehicle_ready()
    for _ in range(2):
        assert the_ack(bench.deliver(arm), mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
        assert bench.svc.modes.armed
    disarm = command_int(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    for _ in range(2):
        assert the_ack(bench.deliver(disarm), mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
        assert not bench.svc.modes.armed
    assert [e for _, e in bench.svc.arming.log] == ["armed", "disarmed"]


def test_an_operators_disarm_stands_against_arming_at_start():
    """arming.py: "the operator's word stands" — with arm_at_start, a service disarmed by a
    ground station before its checks passed is not armed by the first good state; the same
    state arms a service nobody disarmed."""
    untouched, disarmed = Bench(arm_at_start=True), Bench(arm_at_start=True)
    out = disarmed.deliver(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    assert the_ack(out, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
    for bench in (untouched, disarmed):
        bench.vehicle_ready()  # a period is served with a state passing every check
    assert untouched.svc.modes.armed
    assert not disarmed.svc.modes.armed


@pytest.mark.parametrize("p1", [NAN, INF, 2.0, -1.0, 0.5], ids=["nan", "inf", "two", "minus-one", "half"])
def test_arm_disarm_with_param1_neither_arm_nor_disarm_is_denied_even_forced(p1):
    """param1 is 1 (arm) or 0 (disarm); anything else is DENIED and changes nothing, armed or
    not — ArduPilot's force number in param2 does not make it an arming."""
    bench = Bench()
    bench.vehicle_ready()
    for armed in (False, True):
        if armed:
            bench.deliver(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1))
        before = bench.snapshot()
        out = bench.deliver(command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, p1, FORCE_ARM))
        assert the_ack(out, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == DENIED
        assert bench.snapshot() == before and bench.svc.modes.armed == armed


# -- message intervals -------------------------------------------------------------------------
def test_every_stream_reports_its_documented_default_interval():
    """GET_MESSAGE_INTERVAL of each of the service's streams, before any SET: the defaults
    docs/mavlink.md gives (AIRSHIP_CONTROL_STATUS 10 Hz, MISSION_CURRENT and SYS_STATUS 1 Hz,
    CURRENT_MODE 0.5 Hz), in microseconds."""
    bench = Bench()
    assert {mid: interval_of(bench, mid) for mid in STREAM_DEFAULTS_US} == STREAM_DEFAULTS_US


@pytest.mark.parametrize("mid", sorted(STREAM_DEFAULTS_US), ids=lambda mid: STREAM_NAMES[mid])
def test_set_message_interval_changes_that_stream_only_and_get_reports_it(mid):
    """SET_MESSAGE_INTERVAL (param1 the message id, param2 the interval in µs) is ACCEPTED and
    GET_MESSAGE_INTERVAL then reports that interval for that message; the other streams keep
    theirs."""
    bench = Bench()
    assert set_interval(bench, mid, 250_000) == ACCEPTED
    expected = {**STREAM_DEFAULTS_US, mid: 250_000}
    assert {m: interval_of(bench, m) for m in STREAM_DEFAULTS_US} == expected


def test_an_interval_sets_how_often_the_stream_is_sent_in_the_control_periods():
    """The interval is in microseconds: 200 000 µs at the paper's 100 Hz loop is every 20th
    period, 50 000 µs every 5th, and the stream keeps the period it was given."""
    bench = Bench()
    dt = bench.svc.dt
    for us in (200_000, 50_000):
        set_interval(bench, mavlink.MAVLINK_MSG_ID_SYS_STATUS, us)
        at = sends(bench.serve_periods(200), "SYS_STATUS")
        gaps = {b - a for a, b in zip(at, at[1:])}
        assert gaps == {round(us * 1e-6 / dt)}, (us, at)


def test_minus_one_disables_a_stream_and_zero_restores_its_default_not_the_last_interval():
    """SET_MESSAGE_INTERVAL param2: "-1 to disable and 0 to request default rate": after -1
    the stream is not sent at all and MESSAGE_INTERVAL reports -1 ("this stream is disabled");
    after 0 it is back at its default — not the interval asked for before it was disabled."""
    bench = Bench()
    mid = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
    assert set_interval(bench, mid, 200_000) == ACCEPTED
    assert set_interval(bench, mid, -1) == ACCEPTED
    assert interval_of(bench, mid) == -1
    assert sends(bench.serve_periods(400), "MISSION_CURRENT") == []  # four default intervals: not once
    assert set_interval(bench, mid, 0) == ACCEPTED
    assert interval_of(bench, mid) == STREAM_DEFAULTS_US[mid]
    at = sends(bench.serve_periods(400), "MISSION_CURRENT")
    assert len(at) == 4 and {b - a for a, b in zip(at, at[1:])} == {100}  # 1 Hz at 100 Hz


@pytest.mark.parametrize("asked_us, sent_every", [(1_000, 1), (10_000, 1), (40_000, 4), (33_333, 3)],
                         ids=["faster-than-the-loop", "the-loop-rate", "a-multiple", "30Hz"])
def test_get_message_interval_reports_the_interval_the_stream_is_actually_sent_at(asked_us, sent_every):
    """MESSAGE_INTERVAL.interval_us: "> 0 indicates the interval at which it is sent". An
    interval the loop cannot keep is served at the closest it can (streams.py: at most the
    control rate); what GET reports is then what the ground station will see, measured here
    over the periods."""
    bench = Bench()
    mid = mavlink.MAVLINK_MSG_ID_SYS_STATUS
    assert set_interval(bench, mid, asked_us) == ACCEPTED
    at = sends(bench.serve_periods(120), "SYS_STATUS")
    assert {b - a for a, b in zip(at, at[1:])} == {sent_every}
    assert interval_of(bench, mid) == round(sent_every * bench.svc.dt * 1e6)


@pytest.mark.parametrize("mid", [mavlink.MAVLINK_MSG_ID_VFR_HUD, 99_999, NAN, -5], ids=["vfr-hud", "no-such-id", "nan", "negative"])
def test_an_interval_for_a_message_the_service_does_not_stream_is_refused_and_changes_nothing(mid):
    """Only the service's own streams have intervals here (the vehicle streams the rest):
    SET for another id is refused (UNSUPPORTED, docs/mavlink.md) and no stream changes."""
    bench = Bench()
    before = bench.snapshot()
    assert set_interval(bench, mid, 100_000) in (UNSUPPORTED, DENIED)
    assert bench.snapshot() == before


def test_get_interval_of_a_message_not_streamed_reports_it_not_available():
    """MESSAGE_INTERVAL.interval_us "0 indicates it is not available": the answer for a message
    the service does not stream (VFR_HUD), for the id asked."""
    assert interval_of(Bench(), mavlink.MAVLINK_MSG_ID_VFR_HUD) == 0


@pytest.mark.parametrize("us", [-2, -1_000_000, NAN, -INF], ids=["minus-two", "minus-a-second", "nan", "-inf"])
def test_a_negative_or_undefined_interval_other_than_minus_one_is_refused_and_changes_nothing(us):
    """Only -1 (off), 0 (default) and a positive interval mean something; the rest is refused
    and the stream keeps its interval."""
    bench = Bench()
    mid = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
    assert set_interval(bench, mid, us) in (DENIED, UNSUPPORTED)
    assert interval_of(bench, mid) == STREAM_DEFAULTS_US[mid]


@pytest.mark.parametrize("mid", [NAN, 70_000, 2.0**24], ids=["nan", "past-uint16", "past-24-bits"])
def test_get_message_interval_of_an_id_that_cannot_be_answered_is_refused_not_raised(mid):
    """commands.py: "a value that cannot be meant (NaN, out of range) is DENIED, never raised".
    GET_MESSAGE_INTERVAL of NaN, or of an id MESSAGE_INTERVAL.message_id (uint16) cannot carry:
    one ACK; if it is ACCEPTED, the MESSAGE_INTERVAL that must follow is about the id asked
    (not another message's). Bench.deliver fails if the handler raises."""
    bench = Bench()
    out = bench.deliver(command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid))
    ack = the_ack(out, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL)
    if ack.result == ACCEPTED:
        reports = of_type(out, "MESSAGE_INTERVAL")
        assert len(reports) == 1 and reports[0].message_id == mid, (mid, [m.to_dict() for m in reports])
    else:
        assert ack.result in (DENIED, UNSUPPORTED) and of_type(out, "MESSAGE_INTERVAL") == []


def test_the_deprecated_request_data_stream_is_not_served_and_changes_no_interval():
    """REQUEST_DATA_STREAM (which SET_MESSAGE_INTERVAL "replaces") is not served: MAVProxy
    sends it at connection; it is not answered, raises nothing, and leaves every stream at
    its interval."""
    bench = Bench()
    before = bench.snapshot()
    for start_stop in (1, 0):
        msg = mavlink.MAVLink_request_data_stream_message(*SERVICE, mavlink.MAV_DATA_STREAM_ALL, 50, start_stop)
        assert bench.deliver(msg) == []
    assert bench.snapshot() == before


# -- MAV_CMD_REQUEST_MESSAGE -------------------------------------------------------------------
ONE_SHOT = [("home", mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, "HOME_POSITION", [None]),
            ("mission-current", mavlink.MAVLINK_MSG_ID_MISSION_CURRENT, 0, "MISSION_CURRENT", [None]),
            ("autopilot-version", mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, "AUTOPILOT_VERSION", [None]),
            ("current-mode", mavlink.MAVLINK_MSG_ID_CURRENT_MODE, 0, "CURRENT_MODE", [None]),
            ("all-modes", mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 0, "AVAILABLE_MODES", [1, 2, 3, 4, 5]),
            ("second-mode", mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 2, "AVAILABLE_MODES", [2])]


@pytest.mark.parametrize("mid, p2, kind, indices", [o[1:] for o in ONE_SHOT], ids=[o[0] for o in ONE_SHOT])
def test_request_message_sends_the_message_once_after_its_ack_and_starts_no_stream(mid, p2, kind, indices):
    """MAV_CMD_REQUEST_MESSAGE is "a one-shot version of MAV_CMD_SET_MESSAGE_INTERVAL": ACK
    ACCEPTED, then the message once (AVAILABLE_MODES: param2 0 each mode once, else the mode of
    that index), nothing else; no stream's interval changes and none is sent again in the
    following periods unless it is a stream anyway."""
    bench = Bench(home=(47.0, 8.0, 0.0))
    before = bench.snapshot()
    out = bench.deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mid, p2))
    assert the_ack(out, mavlink.MAV_CMD_REQUEST_MESSAGE).result == ACCEPTED
    assert out[0].get_type() == "COMMAND_ACK" and [m.get_type() for m in out[1:]] == [kind] * len(indices)
    if kind == "AVAILABLE_MODES":
        assert [m.mode_index for m in out[1:]] == indices
    assert bench.snapshot() == before
    if mid not in STREAM_DEFAULTS_US:
        assert sends(bench.serve_periods(300), kind) == []


@pytest.mark.parametrize("mid", [mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL, 99_999,
                                 NAN, -1], ids=["vfr-hud", "message-interval", "no-such-id", "nan", "negative"])
def test_request_message_for_a_message_not_served_is_unsupported_and_sends_nothing(mid):
    """docs/mavlink.md: REQUEST_MESSAGE of a message other than the listed ones is UNSUPPORTED,
    and nothing but the ACK is sent."""
    out = Bench().deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mid))
    assert the_ack(out, mavlink.MAV_CMD_REQUEST_MESSAGE).result == UNSUPPORTED and len(out) == 1


@pytest.mark.parametrize("index", [6, -1, NAN], ids=["past-the-last", "negative", "nan"])
def test_request_message_for_a_mode_index_that_does_not_exist_is_denied_and_sends_nothing(index):
    """AVAILABLE_MODES by index (1..number_modes; 0 all): another index is DENIED, no message."""
    out = Bench().deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, index))
    assert the_ack(out, mavlink.MAV_CMD_REQUEST_MESSAGE).result == DENIED and len(out) == 1


def test_the_home_position_requested_before_home_is_known_fails_and_none_is_sent():
    """docs/mavlink.md ("Home"): HOME_POSITION requested while home is unknown is FAILED (what
    a ground station waits on before uploading a mission), and no HOME_POSITION is sent — by
    REQUEST_MESSAGE and by GET_HOME_POSITION alike."""
    bench = Bench()
    for msg in (command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION),
                command_long(mavlink.MAV_CMD_GET_HOME_POSITION)):
        out = bench.deliver(msg)
        assert the_ack(out, msg.command).result == FAILED and len(out) == 1


# -- FTP ---------------------------------------------------------------------------------------
#: operations on a path: nothing exists here, so FileNotFound ("File/directory not found")
PATH_OPS = {"ListDirectory": mavlink.MAV_FTP_OPCODE_LISTDIRECTORY, "OpenFileRO": mavlink.MAV_FTP_OPCODE_OPENFILERO}
#: operations on a session: none is open (FileNotFound, or InvalidSession "Session is not currently open")
SESSION_OPS = {"ReadFile": mavlink.MAV_FTP_OPCODE_READFILE, "BurstReadFile": mavlink.MAV_FTP_OPCODE_BURSTREADFILE}
#: operations the service does not implement (ftp.py: "other operations are unknown")
UNKNOWN_OPS = {"CreateFile": mavlink.MAV_FTP_OPCODE_CREATEFILE, "WriteFile": mavlink.MAV_FTP_OPCODE_WRITEFILE,
               "RemoveFile": mavlink.MAV_FTP_OPCODE_REMOVEFILE, "CreateDirectory": mavlink.MAV_FTP_OPCODE_CREATEDIRECTORY,
               "RemoveDirectory": mavlink.MAV_FTP_OPCODE_REMOVEDIRECTORY, "OpenFileWO": mavlink.MAV_FTP_OPCODE_OPENFILEWO,
               "TruncateFile": mavlink.MAV_FTP_OPCODE_TRUNCATEFILE, "Rename": mavlink.MAV_FTP_OPCODE_RENAME,
               "CalcFileCRC32": mavlink.MAV_FTP_OPCODE_CALCFILECRC, "opcode-42": 42}
NAKED = {**{n: (op, {mavlink.MAV_FTP_ERR_FILENOTFOUND}) for n, op in PATH_OPS.items()},
         **{n: (op, {mavlink.MAV_FTP_ERR_FILENOTFOUND, mavlink.MAV_FTP_ERR_INVALIDSESSION}) for n, op in SESSION_OPS.items()},
         **{n: (op, {mavlink.MAV_FTP_ERR_UNKNOWNCOMMAND}) for n, op in UNKNOWN_OPS.items()}}


@pytest.mark.parametrize("sender", [GCS, OTHER_GCS], ids=["gcs255", "gcs42"])
@pytest.mark.parametrize("opcode, errors", list(NAKED.values()), ids=list(NAKED))
def test_every_ftp_request_gets_one_nak_with_its_error_and_seq_plus_one(opcode, errors, sender):
    """ftp.html: the server answers each request with one FILE_TRANSFER_PROTOCOL to the
    requester: a NAK whose size is 1 and data[0] the error (FileNotFound for a path that does
    not exist, UnknownCommand for an operation not implemented), req_opcode the request's,
    session echoed, seq_number the request's + 1 (ArduPilot and PX4), burst_complete 0."""
    bench = Bench()
    reply = the_ftp_reply(bench.deliver(ftp_request(opcode, seq=1234, session=3, data=b"@PARAM/param.pck"),
                                        src=sender), to=sender)
    assert reply["opcode"] == mavlink.MAV_FTP_OPCODE_NAK and reply["req_opcode"] == opcode
    assert reply["size"] == 1 and reply["data"][0] in errors, reply
    assert (reply["seq"], reply["session"], reply["burst_complete"]) == (1235, 3, 0)


@pytest.mark.parametrize("opcode", [mavlink.MAV_FTP_OPCODE_TERMINATESESSION, mavlink.MAV_FTP_OPCODE_RESETSESSION],
                         ids=["TerminateSession", "ResetSessions"])
def test_ending_ftp_sessions_is_acked_with_no_data(opcode):
    """ftp.html: ResetSessions "sends an ACK reply with no data"; terminating a session succeeds
    (ftp.py) — size 0, req_opcode the request's, seq_number + 1."""
    reply = the_ftp_reply(Bench().deliver(ftp_request(opcode, seq=7, session=2)))
    assert (reply["opcode"], reply["req_opcode"], reply["size"]) == (mavlink.MAV_FTP_OPCODE_ACK, opcode, 0)
    assert (reply["seq"], reply["session"]) == (8, 2)


def test_the_ftp_none_opcode_is_acked():
    """ftp.html, OpCodes: 0 "None — Ignored, always ACKed" (MAV_FTP_OPCODE_NONE: "None.
    Ignored, always ACKed"): an ACK, not a NAK."""
    reply = the_ftp_reply(Bench().deliver(ftp_request(mavlink.MAV_FTP_OPCODE_NONE, seq=10)))
    assert reply["opcode"] == mavlink.MAV_FTP_OPCODE_ACK and reply["req_opcode"] == mavlink.MAV_FTP_OPCODE_NONE
    assert reply["seq"] == 11


def test_the_ftp_sequence_number_wraps_at_16_bits():
    """seq_number is a uint16 (0-65535): the answer to 65535 is 0, not a packing error."""
    reply = the_ftp_reply(Bench().deliver(ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, seq=65535, data=b"x")))
    assert reply["seq"] == 0 and reply["opcode"] == mavlink.MAV_FTP_OPCODE_NAK


def test_a_resent_ftp_request_gets_the_same_answer_again():
    """ftp.html, Timeouts: a request received again with the same sequence number means the
    answer was lost: it is sent again, with the same sequence number ("not iterated")."""
    bench = Bench()
    request = ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, seq=41, data=b"@PARAM/param.pck")
    first, again = (the_ftp_reply(bench.deliver(request)) for _ in range(2))
    assert first == again and first["seq"] == 42


def test_ftp_refusals_are_counted_in_the_summary():
    """The refusal is counted where an operator reads it: the summary's
    parameters.ftp_answered (what MAVProxy's parameter download asked by FTP first) counts
    every request answered, and not the ones addressed to another component."""
    bench = Bench()
    session = [ftp_request(mavlink.MAV_FTP_OPCODE_RESETSESSION, seq=0),
               ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, seq=1, data=b"@PARAM/param.pck?withdefaults=1"),
               ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, seq=1, data=b"@PARAM/param.pck?withdefaults=1"),
               ftp_request(mavlink.MAV_FTP_OPCODE_TERMINATESESSION, seq=3)]
    for request in session:
        assert len(bench.deliver(request)) == 1
    assert bench.deliver(ftp_request(mavlink.MAV_FTP_OPCODE_OPENFILERO, target=VEHICLE)) == []
    assert bench.svc.summary()["parameters"]["ftp_answered"] == len(session)


# -- DO_REPOSITION: every field in range (issue 27) ------------------------------------------
@pytest.mark.parametrize("form", ["long", "int"])
@pytest.mark.parametrize("yaw, lat, lon, alt, why", [
    pytest.param(INF, 47.0, 8.0, 19_000.0, "yaw", id="yaw-inf"),
    pytest.param(-INF, 47.0, 8.0, 19_000.0, "yaw", id="yaw-minus-inf"),
    pytest.param(1e9, 47.0, 8.0, 19_000.0, "yaw", id="yaw-huge"),
    pytest.param(NAN, 47.0, 8.0, 1e38, "altitude", id="alt-1e38"),
    pytest.param(NAN, 47.0, 8.0, -1e38, "altitude", id="alt-minus-1e38"),
    pytest.param(NAN, 47.0, 8.0, 80_000.0, "above home", id="alt-past-the-stratopause"),
])
def test_a_reposition_with_a_field_out_of_range_is_denied_and_changes_nothing(form, yaw, lat, lon, alt, why):
    """Issue 27: DO_REPOSITION with yaw = inf was ACCEPTED, then raised every period (FAILSAFE
    with zero wrench, 501 internal errors in 5 s); altitudes of 1e38 m were accepted. Now each
    is DENIED with a STATUSTEXT naming the field; the mode and the hold point are unchanged, and
    the next period runs without an internal error."""
    bench = Bench(home=(47.0, 8.0, 0.0), arm_at_start=True)
    bench.vehicle_ready()
    before = bench.snapshot()
    make = command_long if form == "long" else command_int
    scale = 1.0 if form == "long" else 1e7
    out = bench.deliver(make(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw,
                             lat * scale, lon * scale, alt))
    assert the_ack(out, mavlink.MAV_CMD_DO_REPOSITION).result == DENIED
    assert any(why in m.text for m in of_type(out, "STATUSTEXT")), out
    assert bench.snapshot() == before and bench.svc.modes.mode != Mode.LOITER
    y = bench.svc.controller.reference.evaluate(0.0)[0]
    bench.deliver(messages.airship_state(10_000, 1, list(y), [0.0] * 6), src=VEHICLE)  # a period served
    assert bench.svc.stats.internal_errors == {} and bench.svc.modes.mode != Mode.FAILSAFE


def test_a_reposition_in_range_is_accepted_and_flown_in_loiter():
    """The same command with its fields in range: ACCEPTED, LOITER, and periods served without error."""
    bench = Bench(home=(47.0, 8.0, 0.0), arm_at_start=True)
    bench.vehicle_ready()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                                     0, 90.0, 47.0001, 8.0001, 50.0))
    assert the_ack(out, mavlink.MAV_CMD_DO_REPOSITION).result == ACCEPTED
    assert bench.svc.modes.mode == Mode.LOITER
    y = bench.svc.controller.reference.evaluate(0.0)[0]
    for step in (1, 2, 3):
        bench.deliver(messages.airship_state(10_000 * step, step, list(y), [0.0] * 6), src=VEHICLE)
    assert bench.svc.stats.internal_errors == {} and bench.svc.modes.mode == Mode.LOITER


# -- the modes as MAVSDK and MAVProxy encode them (docs/decisions.md §30) ------------------------
#: MAVSDK's names for PX4-layout custom modes (MAVSDK core/flight_mode.cpp, to_flight_mode_from_px4_mode;
#: px4_custom_mode.h: main mode in bits 16-23, AUTO's sub mode in bits 24-31)
MAVSDK_NAMES = {(1, 0): "Manual", (4, 3): "Hold", (4, 4): "Mission", (4, 5): "ReturnToLaunch"}


def mavsdk_name(custom: int) -> str:
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    return MAVSDK_NAMES.get((main, sub if main == 4 else 0), "Unknown")


@pytest.mark.parametrize("p1, p2, p3, mode, returning, name", [
    (CUSTOM | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4, 3, Mode.LOITER, False, "Hold"),  # MAVSDK action.hold
    (CUSTOM | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4, 4, Mode.TRACKING, False, "Mission"),  # start_mission
    (CUSTOM | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 4, 5, Mode.LOITER, True, "ReturnToLaunch"),  # return_to_launch
    (CUSTOM, 1, NAN, Mode.STANDBY, False, "Manual"),  # PX4 MANUAL, sub mode left NaN
    (CUSTOM, 1, 0, Mode.STANDBY, False, "Manual"),  # MAVProxy `mode MANUAL` (Blimp 1)
    (CUSTOM, 3, 0, Mode.LOITER, False, "Hold"),  # MAVProxy `mode LOITER` (Blimp 3; PX4's POSCTL: a hold)
    (CUSTOM, 5, 0, Mode.TRACKING, False, "Mission"),  # MAVProxy `mode AUTO` (Blimp 5)
    (CUSTOM, 4, 0, Mode.LOITER, True, "ReturnToLaunch"),  # MAVProxy `mode RTL` (Blimp 4)
], ids=["mavsdk-hold", "mavsdk-mission", "mavsdk-rtl", "px4-manual", "blimp-manual", "blimp-loiter", "blimp-auto",
        "blimp-rtl"])
def test_set_mode_as_mavsdk_and_mavproxy_send_it_flies_that_mode_and_the_heartbeat_names_it(p1, p2, p3, mode,
                                                                                          returning, name):
    """DO_SET_MODE in PX4's layout (MAVSDK for a non-ArduPilot autopilot: param2 main, param3 sub,
    params 4-7 NaN) and with Blimp's numbers (MAVProxy for an airship): ACCEPTED, the mode flown,
    and the HEARTBEAT's custom_mode decodes, as MAVSDK decodes it, to the mode's name; a return
    flies to home and holds there."""
    bench = Bench(home=HOME_47_8)
    bench.vehicle_ready()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, p1, p2, p3, NAN, NAN, NAN, NAN))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == ACCEPTED, out
    assert bench.svc.modes.mode == mode and bench.svc.modes.returning == returning
    before = len(bench.sent)
    bench.svc.link.send_heartbeat(bench.svc.modes.mode, bench.svc.modes.armed, bench.svc.modes.returning)
    (hb,) = of_type(bench.sent[before:], "HEARTBEAT")
    assert mavsdk_name(hb.custom_mode) == name and hb.base_mode & CUSTOM
    if returning:
        assert bench.svc.missions.flight.hold_target is not None
        target, _ = bench.svc.missions.flight.hold_target  # (NED m, yaw)
        np.testing.assert_allclose(target[:2], [0.0, 0.0], atol=0.5)  # over home, at the altitude it has


@pytest.mark.parametrize("p2, p3", [(4, 6), (4, 2), (6, 0), (2, 0), (8, 0), (4, 9)],
                         ids=["land", "takeoff", "offboard-or-blimp-hold", "altctl", "rattitude", "no-such-sub"])
def test_set_mode_to_a_px4_mode_this_airship_does_not_have_is_denied(p2, p3):
    bench = Bench()
    before = bench.snapshot()
    out = bench.deliver(command_long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, p2, p3))
    assert the_ack(out, mavlink.MAV_CMD_DO_SET_MODE).result == DENIED
    assert bench.snapshot() == before


def test_every_mode_a_ground_station_can_read_is_listed_with_its_custom_mode_and_mavsdks_name():
    """AVAILABLE_MODES (all): each mode's custom_mode is what the HEARTBEAT carries in it, and
    MAVSDK's decoding of it names it (the failsafe, no PX4 mode, is named only here)."""
    bench = Bench()
    out = bench.deliver(command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 0))
    modes = {m.mode_name: m for m in of_type(out, "AVAILABLE_MODES")}
    assert set(modes) == {"Manual", "Hold", "Mission", "Return", "Failsafe"}
    for name, mavsdk in (("Manual", "Manual"), ("Hold", "Hold"), ("Mission", "Mission"), ("Return", "ReturnToLaunch"),
                         ("Failsafe", "Unknown")):
        assert mavsdk_name(modes[name].custom_mode) == mavsdk, name
    assert modes["Failsafe"].properties & mavlink.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
    assert modes["Return"].standard_mode == mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY
