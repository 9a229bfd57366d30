"""The vehicle side of the MAVLink mission microservice (:mod:`airship_fc.service.mission_protocol`)
and the item checks it applies (:mod:`airship_fc.service.mission_items`), in-process: no socket,
no process, no clock. A scripted ground station packs each message with its own system/component
and the vehicle's parser reads it back (``get_srcSystem`` is the ground station's); the protocol's
replies are packed and parsed the same way, so a test sees what a ground station would receive.
Time is the argument of ``handle`` and ``tick``.

The sequences are mavlink.io/en/services/mission.html's: upload (MISSION_COUNT, MISSION_REQUEST_INT
per item, MISSION_ITEM_INT, MISSION_ACK), download (MISSION_REQUEST_LIST, MISSION_COUNT, the ground
station requesting each item), a request unanswered for 250 ms resent, at most 5 retries, an error
ending the operation with the mission in force unaltered, MISSION_CLEAR_ALL, MISSION_SET_CURRENT,
the deprecated MISSION_ITEM / MISSION_REQUEST handled the same way, plan types other than
MAV_MISSION_TYPE_MISSION refused."""

import math

import pytest

from airship_fc.mavlink.link import mavlink
from airship_fc.mavlink.state import Home, ned_to_global
from airship_fc.service.mission_items import (
    HOME_ITEM_FLOWN,
    HOME_ITEM_HOME,
    Item,
    MissionRules,
    Rejected,
    check_item,
    first_flown,
    legs_of,
)
from airship_fc.service.mission_protocol import ITEM_TIMEOUT_S, MAX_ITEMS, MAX_RETRIES, MissionProtocol

pytestmark = pytest.mark.unit

HOME = Home(47.397742, 8.545594, 0.0)
VEHICLE = (1, 1)  # the service's system / component (the autopilot)
MISSION = mavlink.MAV_MISSION_TYPE_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
REL_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
NAN = float("nan")
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED


# -- the ground station's messages ---------------------------------------------------------------
class GroundStation:
    """Builds mission messages as a ground station (``system``, ``component``) sends them: packed
    with its ids and parsed back by a separate parser, as the vehicle's link receives them."""

    def __init__(self, system: int = 255, component: int = 190):
        self.id = (system, component)
        self._out = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self._in = mavlink.MAVLink(None)

    def wire(self, msg):
        [received] = self._in.parse_buffer(msg.pack(self._out))
        return received

    def count(self, n: int, mission_type: int = MISSION):
        return self.wire(mavlink.MAVLink_mission_count_message(*VEHICLE, n, mission_type))

    def request_list(self, mission_type: int = MISSION):
        return self.wire(mavlink.MAVLink_mission_request_list_message(*VEHICLE, mission_type))

    def request_int(self, seq: int, mission_type: int = MISSION):
        return self.wire(mavlink.MAVLink_mission_request_int_message(*VEHICLE, seq, mission_type))

    def request(self, seq: int):
        return self.wire(mavlink.MAVLink_mission_request_message(*VEHICLE, seq, MISSION))

    def clear_all(self, mission_type: int = MISSION):
        return self.wire(mavlink.MAVLink_mission_clear_all_message(*VEHICLE, mission_type))

    def ack(self, result: int = ACCEPTED, mission_type: int = MISSION):
        return self.wire(mavlink.MAVLink_mission_ack_message(*VEHICLE, result, mission_type))

    def set_current(self, seq: int):
        return self.wire(mavlink.MAVLink_mission_set_current_message(*VEHICLE, seq))

    def item(self, seq: int, *position, mission_type: int = MISSION, **fields):
        """A MISSION_ITEM_INT (:func:`item_fields`)."""
        f = item_fields(seq, *position, **fields)
        return self.wire(mavlink.MAVLink_mission_item_int_message(*VEHICLE, *f, mission_type))

    def float_item(self, seq: int, *, lat: float, lon: float, alt: float, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                   command=WAYPOINT, current: int = 0):
        """A deprecated MISSION_ITEM: x, y as floats (degrees in the global frames, metres in the local)."""
        return self.wire(mavlink.MAVLink_mission_item_message(*VEHICLE, seq, frame, command, current, 1, 0.0, 0.0, 0.0,
                                                              NAN, lat, lon, alt, MISSION))


def item_fields(seq, north=300.0, east=200.0, up=500.0, *, command=WAYPOINT, frame=REL_INT, current=0, p1=0.0, p2=0.0,
                p4=NAN, x=None, y=None, z=None):
    """MISSION_ITEM_INT's fields from seq to z for an item at NED metres from HOME (``up`` above it,
    relative altitude), degE7 as ArduPilot and MAVProxy encode them; ``x``, ``y``, ``z`` override."""
    lat, lon, alt = ned_to_global(north, east, -up, HOME)
    x = round(lat * 1e7) if x is None else x
    y = round(lon * 1e7) if y is None else y
    z = alt - HOME.alt_m if z is None else z
    return seq, frame, command, current, 1, p1, p2, 0.0, p4, x, y, z


def home_item(gcs, seq=0):
    """Item 0: home, in MAV_FRAME_GLOBAL (ArduPilot's convention), never flown."""
    return gcs.item(seq, 0.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_GLOBAL)


def a_mission(gcs, north=300.0):
    """Home, two waypoints (the first holding 5 s) and a change of speed to 2 m/s."""
    return [home_item(gcs), gcs.item(1, north, 200.0, p1=5.0), gcs.item(2, north + 400.0, -100.0, 800.0),
            gcs.item(3, command=CHANGE_SPEED, frame=mavlink.MAV_FRAME_MISSION, p2=2.0, x=0, y=0, z=0.0)]


# -- the vehicle ---------------------------------------------------------------------------------
class Vehicle:
    """A MissionProtocol with recording callbacks. ``sent`` holds its messages as a ground station
    receives them (packed by the vehicle, parsed back)."""

    def __init__(self, home=HOME, rules=MissionRules(), guided=True):
        self.sent, self.accepted, self.said, self.current_requests, self.guided_items = [], [], [], [], []
        self.home, self.rules = home, rules
        self.refuse_with: Rejected | None = None  # what accept() raises
        self.set_current_error: str | None = None  # what set_current() returns
        self.guided_result = ACCEPTED
        self._out, self._in = mavlink.MAVLink(None, *VEHICLE), mavlink.MAVLink(None)
        self.protocol = MissionProtocol(self._send, lambda: self.home, lambda: self.rules, self._accept,
                                        self._set_current, self.said.append, self._guided if guided else None)

    def _send(self, msg):
        [received] = self._in.parse_buffer(msg.pack(self._out))
        self.sent.append(received)

    def _accept(self, items):
        self.accepted.append(list(items))
        if self.refuse_with is not None:
            raise self.refuse_with

    def _set_current(self, seq):
        self.current_requests.append(seq)
        return self.set_current_error

    def _guided(self, item):
        self.guided_items.append(item)
        return self.guided_result

    def receive(self, msg, now_s: float = 0.0) -> list:
        """Handle one message; the messages sent in reply."""
        self.sent = []
        self.protocol.handle(msg, now_s)
        return self.sent

    def tick(self, now_s: float) -> list:
        self.sent = []
        self.protocol.tick(now_s)
        return self.sent

    def upload(self, gcs, items, now_s: float = 0.0):
        """A whole upload answered promptly: the final MISSION_ACK."""
        replies = self.receive(gcs.count(len(items)), now_s)
        while replies and replies[-1].get_type() == "MISSION_REQUEST_INT":
            replies = self.receive(items[replies[-1].seq], now_s)
        [ack] = replies
        assert ack.get_type() == "MISSION_ACK"
        return ack


def only(replies, kind: str):
    """The single reply, checked to be a ``kind``."""
    assert [m.get_type() for m in replies] == [kind], replies
    return replies[0]


def addressed_to(msg, gcs) -> bool:
    return (msg.target_system, msg.target_component) == gcs.id


def position(item) -> tuple:
    """What a download must give back unchanged: seq, frame, command, x, y, z."""
    return item.seq, item.frame, item.command, item.x, item.y, item.z


def mission_in_force(vehicle) -> tuple:
    return list(vehicle.protocol.items), vehicle.protocol.opaque_id


@pytest.fixture
def gcs():
    return GroundStation(255, 190)


@pytest.fixture
def other():
    """A second ground station (another system) on the same link."""
    return GroundStation(246, 190)


@pytest.fixture
def vehicle():
    return Vehicle()


@pytest.fixture
def flying(vehicle, other):
    """A vehicle with a mission already in force (uploaded by ``other``), the callbacks' records reset."""
    assert vehicle.upload(other, a_mission(other, north=1000.0)).type == ACCEPTED
    vehicle.accepted.clear()
    return vehicle


# -- upload --------------------------------------------------------------------------------------
def test_an_upload_is_requested_item_by_item_in_order_and_acknowledged_accepted(vehicle, gcs):
    """MISSION_COUNT is answered with MISSION_REQUEST_INT for seq 0, each item with the request of the
    next, the last with MISSION_ACK ACCEPTED, all addressed to the uploading ground station; accept()
    is called once with the items as sent, which become the mission in force."""
    mission = a_mission(gcs)
    request = only(vehicle.receive(gcs.count(len(mission)), 0.0), "MISSION_REQUEST_INT")
    for seq, item in enumerate(mission):
        assert (request.seq, request.mission_type) == (seq, MISSION) and addressed_to(request, gcs)
        assert vehicle.accepted == []  # nothing applied before the upload is complete
        replies = vehicle.receive(item, 0.01 * seq)
        if seq < len(mission) - 1:
            request = only(replies, "MISSION_REQUEST_INT")
    ack = only(replies, "MISSION_ACK")
    assert ack.type == ACCEPTED and ack.mission_type == MISSION and addressed_to(ack, gcs)
    [accepted] = vehicle.accepted
    assert [position(i) for i in accepted] == [position(m) for m in mission]
    assert [i.param1 for i in accepted] == [0.0, 5.0, 0.0, 0.0] and accepted[3].param2 == 2.0
    assert all(isinstance(i, Item) for i in accepted) and vehicle.protocol.items == accepted
    assert vehicle.protocol.uploads == 1 and vehicle.protocol.rejected == 0
    assert vehicle.tick(10.0) == []  # the transfer is over: nothing is requested again


def test_a_repeated_mission_count_restarts_the_transfer(vehicle, gcs):
    """The same ground station sending MISSION_COUNT again (our first request lost, or it started
    over) restarts from seq 0 with the new count; the items received before are discarded."""
    only(vehicle.receive(gcs.count(3), 0.0), "MISSION_REQUEST_INT")
    vehicle.receive(home_item(gcs), 0.1)
    request = only(vehicle.receive(gcs.count(2), 0.2), "MISSION_REQUEST_INT")
    assert request.seq == 0
    mission = a_mission(gcs)[:2]
    assert only(vehicle.receive(mission[0], 0.3), "MISSION_REQUEST_INT").seq == 1
    assert only(vehicle.receive(mission[1], 0.4), "MISSION_ACK").type == ACCEPTED
    assert [position(i) for i in vehicle.accepted[0]] == [position(m) for m in mission]


def test_an_unanswered_request_is_resent_after_the_item_timeout(vehicle, gcs):
    """A request unanswered for ITEM_TIMEOUT_S (the spec's 250 ms for items) is sent again by tick,
    counted in ``resent``; the timeout restarts from the item that answers it."""
    assert ITEM_TIMEOUT_S == 0.25 and MAX_RETRIES == 5  # the spec's recommended values
    mission = a_mission(gcs)[:2]
    vehicle.receive(gcs.count(2), 0.0)
    assert vehicle.tick(ITEM_TIMEOUT_S - 0.01) == []
    resent = only(vehicle.tick(ITEM_TIMEOUT_S), "MISSION_REQUEST_INT")
    assert resent.seq == 0 and addressed_to(resent, gcs) and vehicle.protocol.resent == 1
    assert vehicle.tick(ITEM_TIMEOUT_S + 0.01) == []  # one resend per timeout, not one per tick
    assert only(vehicle.receive(mission[0], 0.4), "MISSION_REQUEST_INT").seq == 1
    assert vehicle.tick(0.4 + ITEM_TIMEOUT_S - 0.01) == []  # the deadline is the item's, not the first request's
    assert only(vehicle.tick(0.4 + ITEM_TIMEOUT_S), "MISSION_REQUEST_INT").seq == 1
    assert vehicle.protocol.resent == 2
    assert only(vehicle.receive(mission[1], 0.7), "MISSION_ACK").type == ACCEPTED


def test_an_upload_unanswered_after_max_retries_is_cancelled_and_the_mission_in_force_stays(flying, gcs):
    """A request resent MAX_RETRIES times without an item ends the upload: MISSION_ACK
    OPERATION_CANCELLED to the uploader, ``timeouts`` counted, the previous mission still in force
    and accept() never called; an item arriving afterwards is not taken."""
    before = mission_in_force(flying)
    mission = a_mission(gcs)
    flying.receive(gcs.count(len(mission)), 10.0)
    flying.receive(mission[0], 10.0)  # then silence: seq 1 is never sent
    replies, cancelled_at = [], None
    for k in range(1, 80):
        t = 10.0 + 0.025 * k
        out = flying.tick(t)
        replies += out
        if any(m.get_type() == "MISSION_ACK" for m in out):
            cancelled_at = t
            break
    assert [m.get_type() for m in replies] == ["MISSION_REQUEST_INT"] * MAX_RETRIES + ["MISSION_ACK"]
    assert all(m.seq == 1 for m in replies[:-1])
    assert replies[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED and addressed_to(replies[-1], gcs)
    assert cancelled_at == pytest.approx(10.0 + (MAX_RETRIES + 1) * ITEM_TIMEOUT_S, abs=0.03)
    assert flying.protocol.resent == MAX_RETRIES and flying.protocol.timeouts == 1
    assert mission_in_force(flying) == before and flying.accepted == []
    assert flying.receive(mission[1], 12.0) == [] and flying.tick(20.0) == []  # idle again


def test_retries_are_counted_per_item_so_a_slow_upload_that_progresses_completes(vehicle, gcs):
    """The retry budget is per request: an upload whose every item comes after MAX_RETRIES - 1
    resends is not cancelled."""
    mission = a_mission(gcs)
    t = 0.0
    replies = vehicle.receive(gcs.count(len(mission)), t)
    for item in mission:
        for _ in range(MAX_RETRIES - 1):
            t += ITEM_TIMEOUT_S
            assert only(vehicle.tick(t), "MISSION_REQUEST_INT").seq == item.seq
        t += 0.1
        replies = vehicle.receive(item, t)
    assert only(replies, "MISSION_ACK").type == ACCEPTED
    assert vehicle.protocol.timeouts == 0 and vehicle.protocol.resent == len(mission) * (MAX_RETRIES - 1)


def test_an_out_of_order_item_is_dropped_and_the_expected_one_requested_again(vehicle, gcs):
    """An item ahead of the one expected is not stored (``dropped``) and the expected one is requested
    at once; the upload then completes with each item once, in order."""
    mission = a_mission(gcs)
    vehicle.receive(gcs.count(len(mission)), 0.0)
    vehicle.receive(mission[0], 0.0)
    again = only(vehicle.receive(mission[2], 0.05), "MISSION_REQUEST_INT")
    assert again.seq == 1 and addressed_to(again, gcs) and vehicle.protocol.dropped == 1
    for item in mission[1:]:
        replies = vehicle.receive(item, 0.1)
    assert only(replies, "MISSION_ACK").type == ACCEPTED
    assert [position(i) for i in vehicle.accepted[0]] == [position(m) for m in mission]


def test_a_repeated_item_is_ignored(vehicle, gcs):
    """An item already stored, sent again (even with other contents), gets no reply and changes
    nothing; the upload goes on from where it was."""
    mission = a_mission(gcs)
    vehicle.receive(gcs.count(len(mission)), 0.0)
    vehicle.receive(mission[0], 0.0)
    vehicle.receive(mission[1], 0.0)
    assert vehicle.receive(gcs.item(1, 5000.0, 5000.0), 0.05) == []  # a stale repeat of seq 1, moved
    assert vehicle.protocol.dropped == 1
    for item in mission[2:]:
        replies = vehicle.receive(item, 0.1)
    assert only(replies, "MISSION_ACK").type == ACCEPTED
    assert [position(i) for i in vehicle.accepted[0]] == [position(m) for m in mission]


def test_a_second_ground_station_is_denied_while_an_upload_is_in_progress(vehicle, gcs, other):
    """MISSION_COUNT from another ground station during an upload is answered DENIED (to it); its
    items, its MISSION_ACK and its MISSION_REQUEST_LIST do not disturb the first upload, which
    completes with the first ground station's items."""
    mine, theirs = a_mission(gcs), a_mission(other, north=2000.0)
    vehicle.receive(gcs.count(len(mine)), 0.0)
    vehicle.receive(mine[0], 0.0)
    denied = only(vehicle.receive(other.count(len(theirs)), 0.01), "MISSION_ACK")
    assert denied.type == mavlink.MAV_MISSION_DENIED and addressed_to(denied, other)
    assert vehicle.receive(theirs[1], 0.02) == []  # not asked for: dropped
    assert vehicle.receive(other.ack(mavlink.MAV_MISSION_OPERATION_CANCELLED), 0.03) == []
    assert only(vehicle.receive(other.request_list(), 0.04), "MISSION_COUNT").count == 0  # nothing in force yet
    for item in mine[1:]:
        replies = vehicle.receive(item, 0.05)
        if item is not mine[-1]:
            assert addressed_to(only(replies, "MISSION_REQUEST_INT"), gcs)
    ack = only(replies, "MISSION_ACK")
    assert ack.type == ACCEPTED and addressed_to(ack, gcs)
    assert [position(i) for i in vehicle.protocol.items] == [position(m) for m in mine]


def test_once_an_upload_has_timed_out_another_ground_station_may_upload(vehicle, gcs, other):
    """A ground station that went silent holds the vehicle only until its upload times out."""
    vehicle.receive(gcs.count(3), 0.0)
    assert only(vehicle.receive(other.count(2), 0.1), "MISSION_ACK").type == mavlink.MAV_MISSION_DENIED
    for k in range(1, MAX_RETRIES + 2):
        vehicle.tick(k * ITEM_TIMEOUT_S)
    assert vehicle.protocol.timeouts == 1
    assert vehicle.upload(other, a_mission(other)[:2], 5.0).type == ACCEPTED


def test_a_ground_station_cancelling_its_upload_with_mission_ack_ends_it(flying, gcs):
    """The uploader's MISSION_ACK (e.g. OPERATION_CANCELLED) ends the transfer: nothing more is
    requested and the mission in force is unchanged."""
    before = mission_in_force(flying)
    mission = a_mission(gcs)
    flying.receive(gcs.count(len(mission)), 0.0)
    flying.receive(mission[0], 0.0)
    assert flying.receive(gcs.ack(mavlink.MAV_MISSION_OPERATION_CANCELLED), 0.1) == []
    assert flying.tick(5.0) == [] and flying.receive(mission[1], 5.0) == []
    assert mission_in_force(flying) == before and flying.accepted == []


def test_an_upload_of_zero_items_clears_the_mission(flying, gcs):
    """MISSION_COUNT 0 is a clear (the spec): ACK ACCEPTED, accept([]), no mission, opaque_id 0."""
    ack = only(flying.receive(gcs.count(0), 0.0), "MISSION_ACK")
    assert ack.type == ACCEPTED and addressed_to(ack, gcs)
    assert flying.accepted == [[]] and flying.protocol.items == [] and flying.protocol.opaque_id == 0


def test_a_mission_of_more_than_max_items_is_refused_no_space(flying, gcs):
    """MISSION_COUNT above MAX_ITEMS is answered NO_SPACE, nothing is requested and the mission in
    force stays; MAX_ITEMS itself is taken."""
    before = mission_in_force(flying)
    ack = only(flying.receive(gcs.count(MAX_ITEMS + 1), 0.0), "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_NO_SPACE and addressed_to(ack, gcs)
    assert flying.tick(5.0) == [] and mission_in_force(flying) == before and flying.accepted == []
    assert only(flying.receive(gcs.count(MAX_ITEMS), 6.0), "MISSION_REQUEST_INT").seq == 0


def test_no_space_ends_the_upload_the_same_ground_station_had_in_progress(flying, gcs):
    """An error ends the operation and both ends return to idle (spec, "Errors/Completion"): after
    answering a restarted MISSION_COUNT with NO_SPACE the vehicle no longer requests items of the
    transfer it abandoned, nor later reports it cancelled by a timeout."""
    before = mission_in_force(flying)
    flying.receive(gcs.count(3), 0.0)
    flying.receive(home_item(gcs), 0.0)
    assert only(flying.receive(gcs.count(MAX_ITEMS + 1), 0.1), "MISSION_ACK").type == mavlink.MAV_MISSION_NO_SPACE
    sent = [m for k in range(1, 20) for m in flying.tick(0.1 + k * ITEM_TIMEOUT_S)]
    assert sent == [], [m.get_type() for m in sent]
    assert flying.protocol.timeouts == 0 and mission_in_force(flying) == before


BAD_ITEMS = {  # item 1 of an upload -> the MAV_MISSION_RESULT naming why it cannot be flown
    "unsupported command (NAV_LAND)": (dict(command=mavlink.MAV_CMD_NAV_LAND), mavlink.MAV_MISSION_UNSUPPORTED),
    "negative hold time": (dict(p1=-1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
    "negative acceptance radius": (dict(p2=-5.0), mavlink.MAV_MISSION_INVALID_PARAM2),
    "speed above the limit": (dict(command=CHANGE_SPEED, frame=mavlink.MAV_FRAME_MISSION, p2=25.0),
                              mavlink.MAV_MISSION_INVALID_PARAM2),
    "infinite yaw": (dict(p4=math.inf), mavlink.MAV_MISSION_INVALID_PARAM4),
    "latitude beyond 90 deg": (dict(x=910_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),
    "longitude beyond 180 deg": (dict(y=1_810_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
    "altitude not finite": (dict(z=NAN), mavlink.MAV_MISSION_INVALID_PARAM7),
    "below home": (dict(up=-10.0), mavlink.MAV_MISSION_INVALID_PARAM7),
    "beyond the distance limit": (dict(north=25_000.0), mavlink.MAV_MISSION_INVALID),
    "unsupported frame (LOCAL_ENU)": (dict(frame=mavlink.MAV_FRAME_LOCAL_ENU), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
}


@pytest.mark.parametrize("fields, result", BAD_ITEMS.values(), ids=BAD_ITEMS.keys())
def test_an_item_that_cannot_be_flown_ends_the_upload_with_the_result_naming_why(flying, gcs, fields, result):
    """The bad item is answered with MISSION_ACK carrying its MAV_MISSION_RESULT, the upload ends
    (``rejected`` counted, the next item not taken, nothing requested again), accept() is not called
    and the previous mission stays in force, nothing half-applied."""
    before = mission_in_force(flying)
    flying.receive(gcs.count(3), 0.0)
    flying.receive(home_item(gcs), 0.0)
    ack = only(flying.receive(gcs.item(1, **fields), 0.01), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (result, MISSION) and addressed_to(ack, gcs)
    assert flying.protocol.rejected == 1 and flying.said  # the operator is told why
    assert flying.receive(gcs.item(2), 0.02) == [] and flying.tick(5.0) == []
    assert flying.accepted == [] and mission_in_force(flying) == before and flying.protocol.uploads == 1


def test_without_a_home_position_an_item_with_a_position_is_refused(gcs):
    """No home yet: a waypoint cannot be placed, MAV_MISSION_ERROR. With MIS_HOME_ITEM 1 item 0
    (home) is not flown and passes; by default (2: home only if it is the home position, which is
    not known yet) item 0 is an item to fly and is refused the same way."""
    vehicle = Vehicle(home=None, rules=MissionRules(home_item=HOME_ITEM_HOME))
    vehicle.receive(gcs.count(2), 0.0)
    assert only(vehicle.receive(home_item(gcs), 0.0), "MISSION_REQUEST_INT").seq == 1
    assert only(vehicle.receive(gcs.item(1), 0.0), "MISSION_ACK").type == mavlink.MAV_MISSION_ERROR
    assert vehicle.accepted == [] and vehicle.protocol.items == []
    vehicle = Vehicle(home=None)
    vehicle.receive(gcs.count(2), 0.0)
    assert only(vehicle.receive(home_item(gcs), 0.0), "MISSION_ACK").type == mavlink.MAV_MISSION_ERROR


def test_accept_raising_rejected_leaves_the_old_mission(flying, gcs):
    """A complete, checked upload that accept() refuses (e.g. legs that cannot be planned) is answered
    with the Rejected's result and the mission in force is the old one."""
    before = mission_in_force(flying)
    flying.refuse_with = Rejected(mavlink.MAV_MISSION_INVALID, "the legs cannot be planned")
    ack = flying.upload(gcs, a_mission(gcs))
    assert ack.type == mavlink.MAV_MISSION_INVALID and addressed_to(ack, gcs)
    assert len(flying.accepted) == 1 and mission_in_force(flying) == before
    assert flying.protocol.uploads == 1 and flying.protocol.rejected == 1  # the fixture's upload only
    assert flying.tick(5.0) == []


# -- download ------------------------------------------------------------------------------------
def test_a_download_returns_exactly_the_stored_items(vehicle, gcs, other):
    """MISSION_REQUEST_LIST is answered with MISSION_COUNT of the mission in force, each
    MISSION_REQUEST_INT with that item as MISSION_ITEM_INT (same seq, frame, command, x, y, z,
    params), all addressed to the requester; ``downloads`` counts the download once complete."""
    mission = a_mission(gcs)
    vehicle.upload(gcs, mission)
    count = only(vehicle.receive(other.request_list(), 1.0), "MISSION_COUNT")
    assert (count.count, count.mission_type) == (len(mission), MISSION) and addressed_to(count, other)
    got = []
    for seq in range(count.count):
        assert vehicle.protocol.downloads == 0
        item = only(vehicle.receive(other.request_int(seq), 1.0 + seq), "MISSION_ITEM_INT")
        assert addressed_to(item, other) and item.mission_type == MISSION
        got.append(item)
    assert [position(i) for i in got] == [position(m) for m in mission]
    assert [(i.param1, i.param2, i.autocontinue) for i in got] == [(m.param1, m.param2, m.autocontinue) for m in mission]
    assert math.isnan(got[1].param4)  # "no yaw" survives the round trip
    assert vehicle.protocol.downloads == 1
    assert vehicle.receive(other.ack(ACCEPTED), 2.0) == []  # the download's end needs no answer


def test_the_deprecated_mission_request_is_answered_with_mission_item_int(vehicle, gcs):
    """MISSION_REQUEST is deprecated: the vehicle answers it as MISSION_REQUEST_INT (the spec)."""
    mission = a_mission(gcs)
    vehicle.upload(gcs, mission)
    item = only(vehicle.receive(gcs.request(1), 1.0), "MISSION_ITEM_INT")
    assert position(item) == position(mission[1])


def test_a_request_past_the_end_of_the_mission_is_an_invalid_sequence(vehicle, gcs):
    """Requesting a seq the mission does not have is answered INVALID_SEQUENCE (and is no download)."""
    ack = only(vehicle.receive(gcs.request_int(0), 0.0), "MISSION_ACK")  # an empty mission
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and addressed_to(ack, gcs)
    mission = a_mission(gcs)
    vehicle.upload(gcs, mission)
    ack = only(vehicle.receive(gcs.request_int(len(mission)), 1.0), "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE and vehicle.protocol.downloads == 0


def test_downloading_an_empty_mission_gives_a_count_of_zero(vehicle, gcs):
    count = only(vehicle.receive(gcs.request_list(), 0.0), "MISSION_COUNT")
    assert count.count == 0 and addressed_to(count, gcs)


# -- clear, set current, plan types, opaque id ---------------------------------------------------
def test_mission_clear_all_clears_the_mission_and_acknowledges(flying, gcs):
    """MISSION_CLEAR_ALL: accept([]), ACK ACCEPTED to the sender, nothing left to download."""
    ack = only(flying.receive(gcs.clear_all(), 0.0), "MISSION_ACK")
    assert ack.type == ACCEPTED and addressed_to(ack, gcs)
    assert flying.accepted == [[]] and flying.protocol.items == [] and flying.protocol.opaque_id == 0
    assert only(flying.receive(gcs.request_list(), 0.1), "MISSION_COUNT").count == 0


def test_mission_clear_all_during_its_own_upload_ends_that_upload(vehicle, gcs):
    """A ground station clearing while uploading abandons its upload: nothing more is requested."""
    vehicle.receive(gcs.count(3), 0.0)
    assert only(vehicle.receive(gcs.clear_all(), 0.1), "MISSION_ACK").type == ACCEPTED
    assert vehicle.tick(5.0) == [] and vehicle.protocol.timeouts == 0


@pytest.mark.parametrize("mission_type", [FENCE, RALLY], ids=["fence", "rally"])
@pytest.mark.parametrize("build", [lambda g, t: g.count(2, t), lambda g, t: g.request_list(t),
                                   lambda g, t: g.request_int(0, t), lambda g, t: g.clear_all(t),
                                   lambda g, t: g.item(0, mission_type=t)],
                         ids=["MISSION_COUNT", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_CLEAR_ALL",
                              "MISSION_ITEM_INT"])
def test_plan_types_other_than_mission_are_refused_unsupported(flying, gcs, build, mission_type):
    """Geofence and rally plans are not kept: any request for one is answered MISSION_ACK
    UNSUPPORTED carrying that mission_type, and the flight plan is untouched."""
    before = mission_in_force(flying)
    ack = only(flying.receive(build(gcs, mission_type), 0.0), "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, mission_type) and addressed_to(ack, gcs)
    assert flying.accepted == [] and mission_in_force(flying) == before
    assert flying.tick(5.0) == []  # no transfer started


def test_an_acknowledgement_of_another_plan_type_is_not_answered(vehicle, gcs):
    """A MISSION_ACK is never acknowledged, whatever its type (no ACK ping-pong)."""
    assert vehicle.receive(gcs.ack(ACCEPTED, FENCE), 0.0) == []


def test_opaque_id_changes_with_the_mission_and_is_zero_when_there_is_none(vehicle, gcs):
    """The plan id (spec, "Detecting Mission/Plan Changes") is 0 without a mission, changes with every
    new mission, and stays when an upload is refused."""
    assert vehicle.protocol.opaque_id == 0
    vehicle.upload(gcs, a_mission(gcs, north=300.0))
    first = vehicle.protocol.opaque_id
    vehicle.upload(gcs, a_mission(gcs, north=600.0))
    second = vehicle.protocol.opaque_id
    assert first != 0 and second != 0 and second != first
    vehicle.receive(gcs.count(2), 1.0)
    vehicle.receive(home_item(gcs), 1.0)
    vehicle.receive(gcs.item(1, command=mavlink.MAV_CMD_NAV_LAND), 1.0)  # refused
    assert vehicle.protocol.opaque_id == second
    vehicle.receive(gcs.clear_all(), 2.0)
    assert vehicle.protocol.opaque_id == 0


def test_mission_set_current_goes_to_set_current_and_a_refusal_is_reported(vehicle, gcs):
    """MISSION_SET_CURRENT calls set_current(seq); a refusal is told to the operator (the spec: a
    STATUSTEXT stating the problem), naming the reason; it is never answered with a MISSION_ACK."""
    assert vehicle.receive(gcs.set_current(2), 0.0) == [] and vehicle.current_requests == [2] and vehicle.said == []
    vehicle.set_current_error = "the mission has 4 items"
    assert vehicle.receive(gcs.set_current(7), 0.1) == [] and vehicle.current_requests == [2, 7]
    [text] = vehicle.said
    assert "the mission has 4 items" in text and "7" in text


# -- the deprecated MISSION_ITEM -----------------------------------------------------------------
def test_a_deprecated_mission_item_is_handled_like_mission_item_int(vehicle, gcs, other):
    """An upload in MISSION_ITEM (float degrees) is requested and acknowledged as one in
    MISSION_ITEM_INT, and stores the same items, to the float32 resolution of its fields (~4e-6 deg
    at this latitude); it is downloaded as MISSION_ITEM_INT in degE7."""
    int_mission = a_mission(gcs)[:3]
    float_mission = [gcs.float_item(m.seq, lat=m.x * 1e-7, lon=m.y * 1e-7, alt=m.z,
                                    frame=mavlink.MAV_FRAME_GLOBAL if m.seq == 0 else mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
                     for m in int_mission]
    request = only(vehicle.receive(gcs.count(3), 0.0), "MISSION_REQUEST_INT")
    for item in float_mission:
        assert request.seq == item.seq
        replies = vehicle.receive(item, 0.0)
        if item is not float_mission[-1]:
            request = only(replies, "MISSION_REQUEST_INT")
    assert only(replies, "MISSION_ACK").type == ACCEPTED
    [stored] = vehicle.accepted
    for got, sent in zip(stored, int_mission, strict=True):
        assert isinstance(got.x, int) and isinstance(got.y, int)
        assert abs(got.x - sent.x) <= 40 and abs(got.y - sent.y) <= 40  # 40e-7 deg: the float32 spacing
        assert (got.seq, got.command, got.z) == (sent.seq, sent.command, sent.z)
    down = only(vehicle.receive(other.request_int(1), 1.0), "MISSION_ITEM_INT")
    assert (down.x, down.y) == (stored[1].x, stored[1].y)


def test_a_deprecated_mission_item_in_a_local_frame_is_encoded_in_metres_times_1e4(vehicle, gcs):
    """MAV_FRAME_LOCAL_NED positions travel in metres as floats in MISSION_ITEM and as metres x 1e4
    in MISSION_ITEM_INT's integers (the spec, "Frames & Positional Information")."""
    mission = [home_item(gcs), gcs.float_item(1, lat=120.5, lon=-40.25, alt=-300.0, frame=mavlink.MAV_FRAME_LOCAL_NED)]
    assert vehicle.upload(gcs, mission).type == ACCEPTED
    item = vehicle.protocol.items[1]
    assert (item.x, item.y, item.z) == (1_205_000, -402_500, -300.0)


@pytest.mark.parametrize("lat, lon, result", [(NAN, 8.5, mavlink.MAV_MISSION_INVALID_PARAM5_X),
                                              (47.4, NAN, mavlink.MAV_MISSION_INVALID_PARAM6_Y)],
                         ids=["latitude", "longitude"])
def test_a_deprecated_mission_item_with_a_non_finite_position_is_refused_naming_the_field(vehicle, gcs, lat, lon,
                                                                                          result):
    """A NaN latitude or longitude cannot be encoded in degE7: the upload ends with the result naming
    that field (x: PARAM5_X, y: PARAM6_Y), nothing accepted."""
    vehicle.receive(gcs.count(2), 0.0)
    vehicle.receive(home_item(gcs), 0.0)
    ack = only(vehicle.receive(gcs.float_item(1, lat=lat, lon=lon, alt=500.0), 0.0), "MISSION_ACK")
    assert ack.type == result
    assert vehicle.accepted == [] and vehicle.protocol.items == []


# -- guided items --------------------------------------------------------------------------------
@pytest.mark.parametrize("result", [ACCEPTED, mavlink.MAV_MISSION_DENIED], ids=["accepted", "denied"])
def test_a_guided_item_outside_an_upload_goes_to_guided_and_its_result_is_acknowledged(flying, gcs, result):
    """An item with current = 2 (ArduPilot's guided "fly there now") outside an upload is given to
    guided() and answered with the MISSION_ACK of its result; the mission in force is untouched."""
    before = mission_in_force(flying)
    flying.guided_result = result
    sent = gcs.item(0, 800.0, -400.0, 600.0, current=2)
    ack = only(flying.receive(sent, 0.0), "MISSION_ACK")
    assert ack.type == result and addressed_to(ack, gcs)
    [item] = flying.guided_items
    assert (item.current, item.frame, item.command, item.x, item.y, item.z) == (2, REL_INT, WAYPOINT, sent.x, sent.y,
                                                                                sent.z)
    assert flying.accepted == [] and mission_in_force(flying) == before and flying.protocol.dropped == 0


def test_a_guided_item_from_another_ground_station_during_an_upload_does_not_disturb_it(vehicle, gcs, other):
    """The guided item goes to guided(); the upload in progress goes on as if nothing came."""
    mission = a_mission(gcs)
    vehicle.receive(gcs.count(len(mission)), 0.0)
    vehicle.receive(mission[0], 0.0)
    assert only(vehicle.receive(other.item(1, current=2), 0.01), "MISSION_ACK").type == ACCEPTED
    assert len(vehicle.guided_items) == 1
    for item in mission[1:]:
        replies = vehicle.receive(item, 0.02)
    assert only(replies, "MISSION_ACK").type == ACCEPTED
    assert [position(i) for i in vehicle.protocol.items] == [position(m) for m in mission]


def test_a_guided_item_without_a_position_is_refused_before_guided(vehicle, gcs):
    """A deprecated MISSION_ITEM with NaN latitude as a guided item: INVALID_PARAM5_X, guided() not called."""
    ack = only(vehicle.receive(gcs.float_item(0, lat=NAN, lon=8.5, alt=500.0, current=2), 0.0), "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM5_X and vehicle.guided_items == []


# -- check_item ----------------------------------------------------------------------------------
def item(seq=1, **fields) -> Item:
    """An Item as check_item receives it (:func:`item_fields`)."""
    return Item(*item_fields(seq, **fields))


def refusal(it: Item, home=HOME, rules=MissionRules(), home_slot=False) -> int | None:
    """The MAV_MISSION_RESULT check_item refuses ``it`` with, None when it can be flown."""
    try:
        check_item(it, home, rules, home_slot)
    except Rejected as exc:
        return exc.result
    return None


def test_item_zero_as_home_is_never_flown_but_well_formed():
    """Item 0 as home (ArduPilot's convention, ``home_slot``): stored and given back, never flown,
    so neither its distance nor a known home matters — but it must be what a ground station sends
    there, a NAV_WAYPOINT at a position (issue 27: x = INT32_MAX, z = NaN, command 65535 were
    stored and downloaded back). As the first item (not home) it is checked as any other."""
    def slot(it):
        return refusal(it, home=None, home_slot=True)
    assert slot(item(0, p1=-1.0, x=-338_000_000, y=1_510_000_000)) is None  # anywhere on Earth
    assert slot(item(0, command=mavlink.MAV_CMD_NAV_LAND)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert slot(item(0, command=65535)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert slot(item(0, x=2**31 - 1)) == mavlink.MAV_MISSION_INVALID_PARAM5_X
    assert slot(item(0, z=math.nan)) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert slot(item(0, z=1e38)) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert slot(item(0, frame=99)) == mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    assert refusal(item(0, x=-338_000_000, y=1_510_000_000)) == mavlink.MAV_MISSION_INVALID  # thousands of km off


def test_every_numeric_field_of_an_item_has_a_range():
    """Issue 27: altitudes of 1e38 m, a speed of 1e-45 m/s, a yaw of inf were accepted."""
    assert refusal(item(z=1e38)) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert refusal(item(z=60_000.0)) == mavlink.MAV_MISSION_INVALID_PARAM7  # past the stratopause
    assert refusal(item(frame=mavlink.MAV_FRAME_LOCAL_NED, x=0, y=0, z=-1e38)) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert refusal(item(p4=math.inf)) == mavlink.MAV_MISSION_INVALID_PARAM4
    assert refusal(item(p4=720.0)) == mavlink.MAV_MISSION_INVALID_PARAM4
    assert refusal(item(p1=1e38)) == mavlink.MAV_MISSION_INVALID_PARAM1
    assert refusal(item(p2=1e38)) == mavlink.MAV_MISSION_INVALID_PARAM2
    assert refusal(item(command=mavlink.MAV_CMD_DO_CHANGE_SPEED, p2=1e-45)) == mavlink.MAV_MISSION_INVALID_PARAM2
    assert refusal(item(command=mavlink.MAV_CMD_DO_CHANGE_SPEED, p2=0.01)) is None


def test_the_items_that_can_be_flown_pass():
    assert refusal(item(p1=30.0, p2=10.0, p4=90.0)) is None
    assert refusal(item(command=mavlink.MAV_CMD_NAV_LOITER_UNLIM)) is None
    assert refusal(item(command=mavlink.MAV_CMD_NAV_LOITER_TIME, p1=60.0)) is None
    assert refusal(item(command=mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, x=0, y=0, z=0.0), home=None) is None
    assert refusal(item(frame=mavlink.MAV_FRAME_LOCAL_NED, x=1_000_000, y=-500_000, z=-200.0)) is None


def test_change_speed_accepts_minus_one_and_speeds_up_to_the_limit():
    rules = MissionRules(max_speed_m_s=8.0)

    def speed(p2):
        return refusal(item(command=CHANGE_SPEED, frame=mavlink.MAV_FRAME_MISSION, p2=p2), rules=rules)

    assert speed(-1.0) is None and speed(8.0) is None and speed(0.5) is None
    assert speed(0.0) == speed(8.01) == speed(NAN) == speed(-3.0) == mavlink.MAV_MISSION_INVALID_PARAM2


def test_the_distance_limit_is_horizontal_distance_from_home():
    rules = MissionRules(max_distance_m=1000.0)
    assert refusal(item(north=600.0, east=700.0, up=5000.0), rules=rules) is None  # 922 m away, 5 km up
    assert refusal(item(north=600.0, east=900.0), rules=rules) == mavlink.MAV_MISSION_INVALID  # 1082 m


def test_a_relative_altitude_is_above_home_and_an_absolute_one_above_sea_level():
    """Home at 1000 m AMSL: 500 m in a relative frame is above it, 500 m AMSL (absolute frame) below."""
    high_home = Home(HOME.lat_deg, HOME.lon_deg, 1000.0)
    assert refusal(item(frame=REL_INT, z=500.0), home=high_home) is None
    assert refusal(item(frame=mavlink.MAV_FRAME_GLOBAL_INT, z=500.0), home=high_home) == mavlink.MAV_MISSION_INVALID_PARAM7
    assert refusal(item(frame=mavlink.MAV_FRAME_GLOBAL_INT, z=1500.0), home=high_home) is None
    assert refusal(item(frame=mavlink.MAV_FRAME_LOCAL_NED, x=0, y=0, z=10.0)) == mavlink.MAV_MISSION_INVALID_PARAM7


def test_item_zero_is_home_only_where_ardupilots_ground_stations_put_home():
    """MIS_HOME_ITEM 2 (the default): item 0 is home (skipped, the mission flown from item 1) when
    it is the home position itself — MAVProxy's wp file's home line, a NAV_WAYPOINT in
    MAV_FRAME_GLOBAL at home — and the first item to fly otherwise: MAVSDK's first waypoint
    (relative altitude), a waypoint in the absolute frame elsewhere. 0 and 1 force either."""
    home_line = item(0, frame=mavlink.MAV_FRAME_GLOBAL, x=int(round(HOME.lat_deg * 1e7)),
                     y=int(round(HOME.lon_deg * 1e7)), z=HOME.alt_m)
    mavsdk_first = item(0)  # relative altitude, 500 m up
    absolute_elsewhere = item(0, frame=mavlink.MAV_FRAME_GLOBAL, x=int(round(HOME.lat_deg * 1e7)) + 1000,
                              y=int(round(HOME.lon_deg * 1e7)), z=HOME.alt_m + 500.0)
    auto = MissionRules()
    assert first_flown([home_line], HOME, auto) == 1
    assert first_flown([mavsdk_first], HOME, auto) == 0
    assert first_flown([absolute_elsewhere], HOME, auto) == 0
    assert first_flown([home_line], None, auto) == 0  # home not known: nothing to compare with
    assert first_flown([home_line], HOME, MissionRules(home_item=HOME_ITEM_FLOWN)) == 0
    assert first_flown([mavsdk_first], HOME, MissionRules(home_item=HOME_ITEM_HOME)) == 1
    legs = legs_of([home_line, item(1), item(2, north=100.0)], HOME, auto)
    assert [leg.seq for leg in legs] == [1, 2]
    legs = legs_of([mavsdk_first, item(1), item(2, north=100.0)], HOME, auto)
    assert [leg.seq for leg in legs] == [0, 1, 2]  # the first item flown, MISSION_ITEM_REACHED 0 first
