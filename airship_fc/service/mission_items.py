"""Mission items: what MISSION_ITEM_INT carries, whether an item can be flown, and the legs a
checked mission flies (the items of mavlink.io/en/services/mission.html as this vehicle reads them).

Item 0 is the mission's first item, as the mission protocol, PX4, MAVSDK and QGroundControl have
it, or home, as in ArduPilot (MAVProxy's waypoint files start with it): stored and given back on
download, never flown. Which, says ``home_item`` (MIS_HOME_ITEM): 0 first item, 1 home, 2 (the
default) home when it is the home position itself (:func:`first_flown`). What can be flown (docs/mavlink.md,
"Missions"): NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
NAV_DELAY (MAVSDK's loiter time: a hold where the previous item is), DO_CHANGE_SPEED, in the global frames (with or without _INT, relative or absolute altitude:
positions in 1e-7 degrees, as ArduPilot and MAVProxy encode them whatever the frame's suffix)
and MAV_FRAME_LOCAL_NED (metres from home ×1e4 in the integer fields).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from airship_fc.core.mission import Leg
from airship_fc.mavlink.link import mavlink
from airship_fc.mavlink.state import Home, global_to_ned

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_ALT_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
NAV_WITH_POSITION = frozenset({mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
                               mavlink.MAV_CMD_NAV_LOITER_TIME})
SUPPORTED = NAV_WITH_POSITION | {mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                  mavlink.MAV_CMD_NAV_DELAY}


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


def item_of(msg) -> Item:
    """The item of a MISSION_ITEM_INT, or of a (deprecated, float) MISSION_ITEM converted to
    the integer encoding; raises :class:`Rejected` (INVALID_PARAM5_X / PARAM6_Y: the field
    named) when its x or y cannot be encoded (non-finite)."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
        if not math.isfinite(x):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"x (latitude) {x} not finite")
        if not math.isfinite(y):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"y (longitude) {y} not finite")
        x, y = int(round(x * scale)), int(round(y * scale))
    return Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
                msg.param4, int(x), int(y), msg.z)


class Rejected(Exception):
    """An item that cannot be flown: ``result`` the MAV_MISSION_RESULT, the message why."""

    def __init__(self, result: int, message: str):
        super().__init__(message)
        self.result = result


#: MIS_HOME_ITEM's values
HOME_ITEM_FLOWN, HOME_ITEM_HOME, HOME_ITEM_AUTO = 0, 1, 2


@dataclass(frozen=True)
class MissionRules:
    """What a mission may ask: ``max_distance_m`` from home horizontally, ``max_height_m``
    above it, ``min_speed_m_s`` … ``max_speed_m_s`` for DO_CHANGE_SPEED, ``default_radius_m``
    when an item's acceptance radius is 0 (docs/mavlink.md, "Missions": every field's range)."""

    max_distance_m: float = 20_000.0
    max_speed_m_s: float = 20.0
    default_radius_m: float = 5.0
    min_speed_m_s: float = 0.01  # MIS_SPEED's floor
    #: 50 km above home: the stratopause; a stratospheric airship floats at 18-25 km
    max_height_m: float = 50_000.0
    #: item 0: 0 the first item; 1 home, never flown (ArduPilot's convention); 2 home when it is
    #: the home position itself
    home_item: int = HOME_ITEM_AUTO


#: how near home (m, horizontally and vertically) an item 0 is home itself, under HOME_ITEM_AUTO
HOME_SLOT_M = 1.0
ABSOLUTE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})


def first_flown(items: list, home: Home | None, rules: MissionRules) -> int:
    """The seq of the first item flown: 1 when item 0 is home, else 0. Under HOME_ITEM_AUTO item 0
    is home when it is the home position itself — a NAV_WAYPOINT in an absolute-altitude frame
    within :data:`HOME_SLOT_M` of home, what ArduPilot's ground stations put there (MAVProxy's wp
    files: the home line); a first waypoint of MAVSDK or QGroundControl is somewhere to fly."""
    if not items or rules.home_item == HOME_ITEM_FLOWN:
        return 0
    if rules.home_item == HOME_ITEM_HOME:
        return 1
    item = items[0]
    if home is None or item.command != mavlink.MAV_CMD_NAV_WAYPOINT or item.frame not in ABSOLUTE_FRAMES:
        return 0
    try:
        n, e, d = item_position(item, home)
    except Rejected:
        return 0
    return 1 if math.hypot(n, e) <= HOME_SLOT_M and abs(d) <= HOME_SLOT_M else 0


#: the largest |altitude| (m) an item may give in any frame, before it is turned into metres
#: from home (1e38 m is a float, not an altitude)
MAX_ABS_ALTITUDE_M = 100_000.0
#: the longest hold or loiter time (s): 1e7 s, four months aloft
MAX_HOLD_S = 1e7
#: the largest acceptance radius (m): MIS_RADIUS's ceiling
MAX_RADIUS_M = 1_000.0


def check_yaw(yaw_deg: float) -> bool:
    """A yaw field: NaN (as it comes) or a finite heading within ±360°."""
    return math.isnan(yaw_deg) or (math.isfinite(yaw_deg) and -360.0 <= yaw_deg <= 360.0)


def item_position(item: Item, home: Home) -> tuple[float, float, float]:
    """NED metres from home of an item's position; raises :class:`Rejected` naming the field."""
    if item.frame in GLOBAL_FRAMES:
        lat, lon = item.x * 1e-7, item.y * 1e-7
        if not -90.0 <= lat <= 90.0:
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude {lat:g} deg")
        if not -180.0 <= lon <= 180.0:
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {lon:g} deg")
        if not (math.isfinite(item.z) and abs(item.z) <= MAX_ABS_ALTITUDE_M):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z:g} m")
        alt = item.z + (home.alt_m if item.frame in RELATIVE_ALT_FRAMES else 0.0)
        return global_to_ned(lat, lon, alt, home)
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        if not (math.isfinite(item.z) and abs(item.z) <= MAX_ABS_ALTITUDE_M):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"down {item.z:g} m")
        return item.x * 1e-4, item.y * 1e-4, float(item.z)
    raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} ({_frame_name(item.frame)})")


def _frame_name(frame: int) -> str:
    entry = mavlink.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else "unknown"


def check_home_item(item: Item) -> None:
    """Item 0, home: never flown, given back on download as it came, so it must be what a
    ground station sends there — a NAV_WAYPOINT at a position in a frame this vehicle reads
    (:class:`Rejected` naming the field)."""
    if item.command != mavlink.MAV_CMD_NAV_WAYPOINT:
        raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED, f"item 0 (home): command {item.command}, expected 16 "
                       f"(NAV_WAYPOINT)")
    try:
        item_position(item, Home(0.0, 0.0, 0.0))  # (its frame, and the ranges of its position)
    except Rejected as exc:
        raise Rejected(exc.result, f"item 0 (home): {exc}") from None


def check_item(item: Item, home: Home | None, rules: MissionRules, home_slot: bool = False) -> None:
    """Raises :class:`Rejected` for an item that cannot be flown, naming the field out of its
    range (an item 0 that is home, ``home_slot``, is never flown: :func:`check_home_item`)."""
    if item.seq == 0 and home_slot:
        check_home_item(item)
        return
    if item.command not in SUPPORTED:
        entry = mavlink.enums["MAV_CMD"].get(item.command)
        raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED,
                       f"command {item.command} ({entry.name if entry else 'unknown'}) not supported")
    p1, p2, p4 = item.param1, item.param2, item.param4
    if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        if not (p2 == -1.0 or (math.isfinite(p2) and rules.min_speed_m_s <= p2 <= rules.max_speed_m_s)):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM2, f"speed {p2:g} m/s ({rules.min_speed_m_s:g}-"
                           f"{rules.max_speed_m_s:g}, or -1: unchanged)")
        return
    if item.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return
    if item.command == mavlink.MAV_CMD_NAV_DELAY:  # param1 s (-1: at a time of day, params 2-4: not here)
        if not (math.isfinite(p1) and 0.0 <= p1 <= MAX_HOLD_S):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM1, f"delay {p1:g} s (0-{MAX_HOLD_S:g}; a time of "
                           f"day is not supported)")
        return
    if item.command in (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME):
        if not (math.isfinite(p1) and 0.0 <= p1 <= MAX_HOLD_S):
            raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM1, f"{'hold' if item.command == 16 else 'loiter'} "
                           f"time {p1:g} s (0-{MAX_HOLD_S:g})")
    if item.command == mavlink.MAV_CMD_NAV_WAYPOINT and not (math.isfinite(p2) and 0.0 <= p2 <= MAX_RADIUS_M):
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM2, f"acceptance radius {p2:g} m (0-{MAX_RADIUS_M:g})")
    if not check_yaw(p4):
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM4, f"yaw {p4:g} deg (±360, or NaN)")
    if home is None:
        raise Rejected(mavlink.MAV_MISSION_ERROR, "no home position yet")
    n, e, d = item_position(item, home)
    dist = math.hypot(n, e)
    if dist > rules.max_distance_m:
        raise Rejected(mavlink.MAV_MISSION_INVALID, f"{dist / 1e3:.1f} km from home (max {rules.max_distance_m / 1e3:g} km)")
    if d > 0.0:
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"{d:.0f} m below home")
    if -d > rules.max_height_m:
        raise Rejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"{-d / 1e3:.1f} km above home (max "
                       f"{rules.max_height_m / 1e3:g} km)")


def legs_of(items: list[Item], home: Home | None, rules: MissionRules, rtl_down_m: float = 0.0) -> list[Leg]:
    """The legs a mission flies (item 0 skipped when it is home: :func:`first_flown`). Each item is checked first
    (:class:`Rejected`). NAV_RETURN_TO_LAUNCH flies to above home at the altitude it is
    reached at (``rtl_down_m`` for the first leg; a stratospheric airship does not descend
    to land) and loiters there; items after it are never reached. NAV_DELAY holds where the
    previous item with a position is, for its param1 seconds."""
    legs: list[Leg] = []
    down = rtl_down_m
    last = None  # the last position flown to, and its yaw: where a NAV_DELAY holds
    first = first_flown(items, home, rules)
    if first:
        check_item(items[0], home, rules, home_slot=True)
    for item in items[first:]:
        check_item(item, home, rules)
        c = item.command
        if c == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if item.param2 != -1.0:
                legs.append(Leg(item.seq, "speed", speed_m_s=float(item.param2)))
            continue
        if c == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            legs.append(Leg(item.seq, "loiter", (0.0, 0.0, down), rules.default_radius_m, math.inf))
            continue
        if c == mavlink.MAV_CMD_NAV_DELAY:
            if last is None:
                raise Rejected(mavlink.MAV_MISSION_UNSUPPORTED, f"item {item.seq}: NAV_DELAY before any position")
            legs.append(Leg(item.seq, "goto", last[0], rules.default_radius_m, float(item.param1), None, last[1]))
            continue
        target = item_position(item, home)
        down = target[2]
        yaw = None if math.isnan(item.param4) else math.radians(item.param4)
        last = (target, yaw)
        if c == mavlink.MAV_CMD_NAV_WAYPOINT:
            legs.append(Leg(item.seq, "goto", target, item.param2 or rules.default_radius_m, float(item.param1), None,
                            yaw))
        elif c == mavlink.MAV_CMD_NAV_LOITER_TIME:
            legs.append(Leg(item.seq, "goto", target, rules.default_radius_m, float(item.param1), None, yaw))
        else:
            legs.append(Leg(item.seq, "loiter", target, rules.default_radius_m, math.inf, None, yaw))
    return legs
