"""The service's modes as ground stations read and set them (docs/decisions.md §30, docs/mavlink.md
"Modes"): HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE's parameters, and the standard modes
protocol (mavlink.io/en/services/standard_modes.html: AVAILABLE_MODES, CURRENT_MODE,
MAV_CMD_DO_SET_STANDARD_MODE).

custom_mode is laid out as PX4 lays it out (``px4_custom_mode.h``: the main mode in bits 16-23,
the sub mode in bits 24-31), which MAVSDK decodes for every autopilot that is not ArduPilot
(``to_flight_mode_from_px4_mode``) and sends in DO_SET_MODE (param2 main, param3 sub): standby
is MANUAL (nothing commanded), loiter AUTO.LOITER ("Hold"), tracking AUTO.MISSION ("Mission"),
a return AUTO.RTL (loiter, flying to and holding over home). The failsafe has no PX4 mode: 0,
named in AVAILABLE_MODES. DO_SET_MODE also takes ArduPilot Blimp's numbers (param2 1 MANUAL,
3 LOITER, 4 RTL, 5 AUTO, param3 0), what MAVProxy sends for a MAV_TYPE_AIRSHIP vehicle: where a
PX4 main mode and a Blimp number meet they mean the same here (1 manual; 3 PX4's position
control / Blimp's loiter: hold), and the others are no PX4 mode this vehicle has (4 with sub 0, 5
ACRO), so the two never disagree.

The AIRSHIP_MODE numbers (the dialect's, in AIRSHIP_CONTROL_STATUS and the service's own state)
are unchanged.
"""

from __future__ import annotations

from typing import NamedTuple

from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.mavlink.enums import Mode

#: PX4's main and AUTO sub modes (px4_custom_mode.h)
PX4_MAIN_MANUAL, PX4_MAIN_AUTO = 1, 4
PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL = 3, 4, 5
#: ArduPilot Blimp's custom modes (pymavlink's mode_mapping_blimp) that MAVProxy sends
BLIMP_MANUAL, BLIMP_LOITER, BLIMP_RTL, BLIMP_AUTO = 1, 3, 4, 5


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


class ModeCode(NamedTuple):
    """One mode as a ground station sees it: the service's ``mode`` (and whether it is a
    ``returning`` loiter), its MAV_STANDARD_MODE, its custom_mode, its name, and whether an
    operator may select it."""

    mode: Mode
    returning: bool
    standard: int
    custom: int
    name: str
    selectable: bool


#: every mode, in AVAILABLE_MODES' order (mode_index from 1); the names PX4 and QGroundControl give
MODES = (
    ModeCode(Mode.STANDBY, False, mavlink.MAV_STANDARD_MODE_NON_STANDARD, px4_custom_mode(PX4_MAIN_MANUAL),
             "Manual", True),
    ModeCode(Mode.LOITER, False, mavlink.MAV_STANDARD_MODE_POSITION_HOLD,
             px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER), "Hold", True),
    ModeCode(Mode.TRACKING, False, mavlink.MAV_STANDARD_MODE_MISSION, px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_MISSION),
             "Mission", True),
    ModeCode(Mode.LOITER, True, mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY, px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
             "Return", True),
    ModeCode(Mode.FAILSAFE, False, mavlink.MAV_STANDARD_MODE_NON_STANDARD, 0, "Failsafe", False),
)


def code_of(mode: Mode, returning: bool = False) -> ModeCode:
    """The :data:`MODES` entry of ``mode`` (``returning``: a loiter flying home)."""
    returning = returning and mode == Mode.LOITER
    return next(c for c in MODES if c.mode == mode and c.returning == returning)


def custom_mode(mode: Mode, returning: bool = False) -> int:
    """HEARTBEAT.custom_mode (and CURRENT_MODE's) of ``mode``."""
    return code_of(mode, returning).custom


def requested_by_custom(main: float, sub: float) -> ModeCode | None:
    """The selectable mode DO_SET_MODE asks for with param2 ``main`` and param3 ``sub`` (PX4's
    layout, or Blimp's number with sub 0), or None (not a mode an operator may ask for)."""
    main, sub = int(main), int(sub)
    if sub == 0:
        blimp = {BLIMP_MANUAL: Mode.STANDBY, BLIMP_LOITER: Mode.LOITER, BLIMP_AUTO: Mode.TRACKING}
        if main in blimp:  # (1 is PX4's MANUAL too, 3 its position control: a hold here)
            return code_of(blimp[main])
        if main == BLIMP_RTL:
            return code_of(Mode.LOITER, returning=True)
        return None
    custom = px4_custom_mode(main, sub)
    return next((c for c in MODES if c.custom == custom and c.selectable), None)


def requested_by_standard(standard: int) -> ModeCode | None:
    """The selectable mode for a MAV_STANDARD_MODE (MAV_CMD_DO_SET_STANDARD_MODE), or None."""
    return next((c for c in MODES if c.standard == standard and c.selectable
                 and standard != mavlink.MAV_STANDARD_MODE_NON_STANDARD), None)


def available_modes(index: int):
    """AVAILABLE_MODES of the ``index``-th mode (from 1) of :data:`MODES`, its name always sent."""
    c = MODES[index - 1]
    props = 0 if c.selectable else mavlink.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE
    return mavlink.MAVLink_available_modes_message(len(MODES), index, c.standard, c.custom, props, c.name.encode())


def current_mode(mode: Mode, requested: Mode, returning: bool = False):
    """CURRENT_MODE: the mode now, and the one the operator asked for (they differ in failsafe)."""
    now = code_of(mode, returning)
    return mavlink.MAVLink_current_mode_message(now.standard, now.custom,
                                                code_of(requested, returning and requested == Mode.LOITER).custom)
