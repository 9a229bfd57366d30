"""The mission microservice (mavlink.io/en/services/mission.html) and the mission it holds.

Upload (MISSION_COUNT, then MISSION_REQUEST_INT / MISSION_ITEM_INT item by item, MISSION_ACK),
download (MISSION_REQUEST_LIST, MISSION_COUNT, the ground station requesting each item),
MISSION_CLEAR_ALL, MISSION_SET_CURRENT, as the spec sequences them: items in order (an
out-of-order one is dropped and the expected one requested again, a repeated one ignored),
the request resent after 250 ms without an item, the upload cancelled after 5 resends; an item
that cannot be flown ends the upload with the MAV_MISSION_RESULT that names why, and the
mission in force stays as it was (nothing half-applied). The deprecated MISSION_ITEM and
MISSION_REQUEST are handled the same way (answered with MISSION_ITEM_INT).

Item 0 is home, as in ArduPilot (MAVProxy's and QGroundControl's waypoint files start with
it): stored and given back on download, never flown. What can be flown (docs/mavlink.md,
"Missions"): NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
DO_CHANGE_SPEED, in the global frames (with or without _INT, relative or absolute altitude:
positions in 1e-7 degrees, as ArduPilot and MAVProxy encode them whatever the frame's suffix)
and MAV_FRAME_LOCAL_NED (metres from home ×1e4 in the integer fields).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from typing import Callable, NamedTuple

from airship_fc.core.mission import Leg, MissionRunner, MissionTrajectory, MotionLimits
from airship_fc.mavlink.link import mavlink
from airship_fc.mavlink.state import Home, global_to_ned

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
#: the spec's timeouts and retries ("Timeouts and Retries")
ITEM_TIMEOUT_S = 0.25
MAX_RETRIES = 5
MAX_ITEMS = 500
GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_ALT_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
NAV_WITH_POSITION = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                               mavlink.MAV_CMD_NAV_LOITER_TIME})
SUPPORTED = NAV_WITH_POSITION | {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_CHANGE_SPEED}
MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                      "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                      "MISSION_SET_CURRENT"})


class Item(NamedTuple):
    """A mission item as MISSION_ITEM_INT carries it (``x``, ``y`` integers)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


def item_of(msg) -> Item | None:
    """The item of a MISSION_ITEM_INT, or of a (deprecated, float) MISSION_ITEM converted to
    the integer encoding; None when its x or y cannot be encoded (non-finite)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        x, y = int(round(x * scale)), int(round(y * scale))
    return Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
                msg.param4, int(x), int(y), msg.z)


class Rejected(Exception):
    """An item that cannot be flown: ``result`` the MAV_MISSION_RESULT, the message why."""

    def __init__(self, result: int, message: str):
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class MissionRules:
    """What a mission may ask: ``max_distance_m`` from home horizontally, ``max_speed_m_s``
    for DO_CHANGE_SPEED, ``default_radius_m`` when an item's acceptance radius is 0."""

    max_distance_m: float = 20_000.0
    max_speed_m_s: float = 20.0
    default_radius_m: float = 5.0


def item_position(item: Item, home: Home) -> tuple[float, float, float]:
    """NED metres from home of an item's position; raises :class:`Rejected` naming the field."""
    if item.frame in GLOBAL_FRAMES:
        lat, lon = item.x * 1e-7, item.y * 1e-7
        if not -90.0 <= lat <= 90.0:
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude {lat:g} deg")
        if not -180.0 <= lon <= 180.0:
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {lon:g} deg")
        if not math.isfinite(item.z):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z}")
        alt = item.z + (home.alt_m if item.frame in RELATIVE_ALT_FRAMES else 0.0)
        return global_to_ned(lat, lon, alt, home)
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        if not math.isfinite(item.z):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"down {item.z}")
        return item.x * 1e-4, item.y * 1e-4, float(item.z)
    raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} ({_frame_name(item.frame)})")


def _frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else "unknown"


def check_item(item: Item, home: Home | None, rules: MissionRules) -> None:
    """Raises :class:`Rejected` for an item that cannot be flown (item 0, home, is never flown
    and only needs to be well-formed)."""
    if item.seq == 0:
        return
    if item.command not in SUPPORTED:
        entry = mavlink.enums["MAV_CMD"].get(item.command)
        raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED,
                       f"command {item.command} ({entry.name if entry else 'unknown'}) not supported")
    p1, p2, p4 = item.param1, item.param2, item.param4
    if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        if not (p2 == -1.0 or (math.isfinite(p2) and 0.0 < p2 <= rules.max_speed_m_s)):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM2,
                           f"speed {p2} m/s (0 < speed <= {rules.max_speed_m_s:g}, or -1: unchanged)")
        return
    if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return
    if item.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME):
        if not (math.isfinite(p1) and p1 >= 0.0):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM1, f"{'hold' if item.command == 16 else 'loiter'} "
                           f"time {p1} s")
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT and not (math.isfinite(p2) and p2 >= 0.0):
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM2, f"acceptance radius {p2} m")
    if not (math.isnan(p4) or math.isfinite(p4)):
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM4, f"yaw {p4} deg")
    if home is None:
        raise Rejected(mavlink.MAV_MISSION_ERROR, "no home position yet")
    n, e, d = item_position(item, home)
    dist = math.hypot(n, e)
    if dist > rules.max_distance_m:
        raise Rejected(mavlink.MAV_MISSION_INVALID, f"{dist / 1e3:.1f} km from home (max {rules.max_distance_m / 1e3:g} km)")
    if d > 0.0:
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"{d:.0f} m below home")


def legs_of(items: list[Item], home: Home | None, rules: MissionRules, rtl_down_m: float = 0.0) -> list[Leg]:
    """The legs a mission flies (item 0, home, skipped). Each item is checked first
    (:class:`Rejected`). NAV_RETURN_TO_LAUNCH flies to above home at the altitude it is
    reached at (``rtl_down_m`` for the first leg; a stratospheric airship does not descend
    to land) and loiters there; items after it are never reached."""
    legs: list[Leg] = []
    down = rtl_down_m
    for item in items[1:]:
        check_item(item, home, rules)
        c = item.command
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if item.param2 != -1.0:
                legs.append(Leg(item.seq, "speed", speed_m_s=float(item.param2)))
            continue
        if c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            legs.append(Leg(item.seq, "loiter", (0.0, 0.0, down), rules.default_radius_m, math.inf))
            continue
        target = item_position(item, home)
        down = target[2]
        yaw = None if math.isnan(item.param4) else math.radians(item.param4)
        if c == mavlink.MAV_CMD_NAV_WAYPOINT:
            legs.append(Leg(item.seq, "goto", target, item.param2 or rules.default_radius_m, float(item.param1), None,
                            yaw))
        elif c == mavlink.MAV_CMD_NAV_LOITER_TIME:
            legs.append(Leg(item.seq, "goto", target, rules.default_radius_m, float(item.param1), None, yaw))
        else:
            legs.append(Leg(item.seq, "loiter", target, rules.default_radius_m, math.inf, None, yaw))
    return legs


class MissionProtocol:
    """The vehicle's side of the mission microservice.

    ``send(msg)`` sends a message; ``home()`` returns the home position (or None);
    ``accept(items)`` is called with a complete, checked upload and may raise
    :class:`Rejected` (e.g. the legs cannot be planned) — only then is the mission replaced;
    ``set_current(seq)`` is called for MISSION_SET_CURRENT / MAV_CMD_DO_SET_MISSION_CURRENT
    and returns an error text or None; ``accept([])`` when the mission is cleared
    (MISSION_CLEAR_ALL, or an upload of 0 items). Counters (``uploads``, ``rejected``, ``timeouts``,
    ``resent``, ``dropped``) are what a user sees in the summary.
    """

    def __init__(self, system_id: int, component_id: int, send: Callable, home: Callable, rules: MissionRules,
                 accept: Callable, set_current: Callable, say: Callable[[str], None], guided: Callable | None = None):
        self.system_id, self.component_id = system_id, component_id
        self.send, self.home, self.rules = send, home, rules
        self.accept, self.on_set_current, self.say = accept, set_current, say
        #: ``guided(item) -> MAV_MISSION_RESULT``: an item with ``current = 2`` outside an upload,
        #: ArduPilot's "fly there now" (MAVProxy's ``guided LAT LON ALT``)
        self.on_guided = guided
        self.items: list[Item] = []
        self.opaque_id = 0
        self._upload: dict | None = None  # partner, count, items, deadline, retries
        self.uploads = self.rejected = self.timeouts = self.resent = self.dropped = self.downloads = 0

    # -- receiving -------------------------------------------------------------------------
    def handle(self, msg, now_s: float) -> None:
        name = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = getattr(msg, "mission_type", MISSION)
        if name in ("MISSION_SET_CURRENT",):
            self._set_current(int(msg.seq))
            return
        if mtype != MISSION:  # geofence, rally points: not kept by this vehicle
            if name != "MISSION_ACK":
                self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if name == "MISSION_COUNT":
            self._start_upload(partner, int(msg.count), now_s)
        elif name in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._on_item(partner, msg, now_s)
        elif name == "MISSION_REQUEST_LIST":
            self.send(mavlink.MAVLink_mission_count_message(*partner, len(self.items), MISSION))
        elif name in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._send_item(partner, int(msg.seq))
        elif name == "MISSION_CLEAR_ALL":
            if self._upload is not None and self._upload["partner"] == partner:
                self._upload = None
            self._clear()
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
        elif name == "MISSION_ACK":  # the end of a download, or the partner cancelling its upload
            if self._upload is not None and self._upload["partner"] == partner:
                self._upload = None

    def tick(self, now_s: float) -> None:
        """Resend the outstanding item request when it timed out; cancel after MAX_RETRIES."""
        up = self._upload
        if up is None or now_s < up["deadline"]:
            return
        if up["retries"] >= MAX_RETRIES:
            self.timeouts += 1
            self._upload = None
            self._ack(up["partner"], mavlink.MAV_MISSION_OPERATION_CANCELLED)
            self.say(f"Mission upload timed out at item {len(up['items'])}")
            return
        up["retries"] += 1
        self.resent += 1
        self._request(now_s)

    # -- upload ----------------------------------------------------------------------------
    def _start_upload(self, partner, count: int, now_s: float) -> None:
        up = self._upload
        if up is not None and up["partner"] != partner:
            self._ack(partner, mavlink.MAV_MISSION_DENIED)  # busy with another ground station's
            return
        if count == 0:  # an empty mission is a clear
            self._upload = None
            self._clear()
            self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)
            return
        if count > MAX_ITEMS:
            self._ack(partner, mavlink.MAV_MISSION_NO_SPACE)
            self.say(f"Mission of {count} items: at most {MAX_ITEMS}")
            return
        # a repeated MISSION_COUNT (our first request lost) restarts the same transfer
        self._upload = {"partner": partner, "count": count, "items": [], "deadline": 0.0, "retries": 0}
        self._request(now_s)

    def _request(self, now_s: float) -> None:
        up = self._upload
        up["deadline"] = now_s + ITEM_TIMEOUT_S
        self.send(mavlink.MAVLink_mission_request_int_message(*up["partner"], len(up["items"]), MISSION))

    def _on_item(self, partner, msg, now_s: float) -> None:
        up = self._upload
        if msg.current == 2 and (up is None or up["partner"] != partner) and self.on_guided is not None:
            item = item_of(msg)
            self._ack(partner, mavlink.MAV_MISSION_INVALID_PARAM5_X if item is None else self.on_guided(item))
            return
        if up is None or up["partner"] != partner:
            self.dropped += 1  # no upload from this partner: nothing asked for it
            return
        expected = len(up["items"])
        if msg.seq != expected:
            self.dropped += 1
            if msg.seq > expected:  # out of order: ask again for the one expected
                up["retries"] = 0
                self._request(now_s)
            return  # a repeat of one already stored: ignored
        item = item_of(msg)
        try:
            if item is None:
                raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM5_X, "position not finite")
            check_item(item, self.home(), self.rules)
        except Rejected as exc:
            self._reject(up["partner"], exc, msg.seq)
            return
        up["items"].append(item)
        up["retries"] = 0
        if len(up["items"]) < up["count"]:
            self._request(now_s)
            return
        self._upload = None
        try:
            self.accept(up["items"])
        except Rejected as exc:
            self._reject(partner, exc, None)
            return
        self._replace(up["items"])
        self.uploads += 1
        self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)

    def _reject(self, partner, exc: Rejected, seq: int | None) -> None:
        self._upload = None
        self.rejected += 1
        self._ack(partner, exc.result)
        self.say(f"Mission rejected: {'' if seq is None else f'item {seq}: '}{exc}")

    def _clear(self) -> None:
        self.accept([])
        self._replace([])

    def _replace(self, items: list[Item]) -> None:
        self.items = list(items)
        self.opaque_id = zlib.crc32(repr(self.items).encode()) if self.items else 0

    # -- download, current -----------------------------------------------------------------
    def _send_item(self, partner, seq: int) -> None:
        if not 0 <= seq < len(self.items):
            self._ack(partner, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = self.items[seq]
        if seq == len(self.items) - 1:
            self.downloads += 1  # its last item sent (MAVProxy sends no MISSION_ACK after a download)
        self.send(mavlink.MAVLink_mission_item_int_message(
            *partner, it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, it.x, it.y, it.z, MISSION))

    def _set_current(self, seq: int) -> None:
        why = self.on_set_current(seq)
        if why:
            self.say(f"Set current {seq} refused: {why}")

    def _ack(self, partner, result: int, mission_type: int = MISSION) -> None:
        self.send(mavlink.MAVLink_mission_ack_message(*partner, result, mission_type))


class MissionFlight:
    """The mission the service flies, beside the transfer protocol: the accepted legs, the
    :class:`~airship_fc.core.mission.MissionRunner` flying them, the item to start from.

    ``reference(mode_is_loiter, t, pos, vel_ned, yaw, wind)`` is called when tracking
    (re)starts or the mission changed (``changed``): it returns the trajectory to fly from that
    state — the mission from its current item, a station-keeping hold for LOITER, or None for
    the scenario's own reference when there is no mission; with the wind estimate the heading
    follows the relative wind (core.mission.MissionTrajectory)."""

    def __init__(self, limits: Callable[[], MotionLimits]):
        self.limits = limits
        self.legs: list[Leg] = []
        self.total = 0  # items on the vehicle, home excluded (MISSION_CURRENT.total)
        self.runner: MissionRunner | None = None
        self.start_seq = 1
        self.changed = False
        self.flying = False  # the runner is what the controller follows
        self.reached: list[int] = []  # every MISSION_ITEM_REACHED sent, in order
        #: a mission was cleared (or replaced by an empty one) while flown: hold station from
        #: then on rather than jump to the scenario's reference, until a new mission comes
        self.hold = False
        #: where LOITER holds (DO_REPOSITION, a guided item): (NED m, yaw rad or None), None:
        #: where the airship is when the mode begins; ``replan_hold`` a new one waits
        self.hold_target = None
        self.replan_hold = False

    def reposition(self, target_ned_m, yaw_rad: float | None) -> None:
        self.hold_target = (tuple(target_ned_m), yaw_rad)
        self.replan_hold = True

    def load(self, legs: list[Leg], n_items: int) -> None:
        if not legs and self.flying:
            self.hold = True
        elif legs:
            self.hold = False
        self.legs, self.total = list(legs), max(0, n_items - 1)
        self.start_seq = 1
        self.changed = True

    def set_current(self, seq: int) -> str | None:
        if not self.legs:
            return "no mission"
        if seq == 0:
            seq = 1  # ArduPilot: item 0 (home) restarts the mission
        if not any(leg.seq == seq for leg in self.legs):
            return f"no item {seq} to fly (items 1-{self.total})"
        self.start_seq = seq
        self.changed = True
        return None

    @property
    def seq(self) -> int:
        return self.runner.seq if self.runner is not None and self.flying else self.start_seq

    def state(self) -> int:
        """MISSION_STATE of MISSION_CURRENT."""
        if not self.legs:
            return mavlink.MISSION_STATE_NO_MISSION
        if self.runner is None:
            return mavlink.MISSION_STATE_NOT_STARTED
        if self.runner.done:
            return mavlink.MISSION_STATE_COMPLETE
        return mavlink.MISSION_STATE_ACTIVE if self.flying else mavlink.MISSION_STATE_PAUSED

    def reference(self, loiter: bool, t: float, pos_ned_m, vel_ned_m_s, yaw_rad: float, wind_ned_m_s=None):
        if loiter:  # (a mission that changed meanwhile stays pending for AUTO)
            self.flying = False
            traj = MissionTrajectory(t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), wind_ned_m_s)
            if self.hold_target is not None:
                target, yaw = self.hold_target
                traj.go_to(t, target, self.limits(), yaw)
            self.replan_hold = False
            return traj
        finished = self.runner is not None and self.runner.done and not self.changed
        self.changed = False
        if finished or self.hold:  # a finished mission restarted (after a failsafe), or cleared: hold there
            self.flying = False
            return MissionTrajectory(t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), wind_ned_m_s)
        if not self.legs:
            self.flying, self.runner = False, None
            return None  # no mission: the scenario's reference
        # from the current item (kept by the runner's "current" events: a restart resumes it)
        first = next((i for i, leg in enumerate(self.legs) if leg.seq >= self.start_seq), len(self.legs))
        self.runner = MissionRunner(self.legs, t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), current=first,
                                    wind_ned_m_s=wind_ned_m_s)
        self.flying = True
        return self.runner.trajectory

    def update(self, t: float, pos_ned_m) -> list[tuple[str, int]]:
        if self.runner is None or not self.flying:
            return []
        events = self.runner.update(t, pos_ned_m)
        for kind, seq in events:
            if kind == "reached":
                self.reached.append(seq)
            if kind == "current":
                self.start_seq = seq
        return events
