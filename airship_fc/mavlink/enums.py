"""The protocol's numbers, each written once and used by name everywhere else.

The dialect's enums (``airship.xml``: AIRSHIP_MODE, AIRSHIP_FAILSAFE_FLAGS, AIRSHIP_LAW) as
``IntEnum`` / ``IntFlag`` whose values come from the generated module (a test checks that
every entry of the XML has a member and no member is extra), and the common.xml constants
the product relies on (frames, component and vehicle types). No module outside
``airship_fc/mavlink`` writes one of these numbers.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

from airship_fc.mavlink import airship_dialect as mavlink


class Mode(IntEnum):
    """AIRSHIP_MODE: the control service's mode (its HEARTBEAT.custom_mode)."""

    STANDBY = mavlink.AIRSHIP_MODE_STANDBY
    TRACKING = mavlink.AIRSHIP_MODE_TRACKING
    LOITER = mavlink.AIRSHIP_MODE_LOITER
    FAILSAFE = mavlink.AIRSHIP_MODE_FAILSAFE

    @property
    def label(self) -> str:
        """``"standby"``, ``"tracking"``, ``"loiter"``, ``"failsafe"`` (telemetry, summaries, config)."""
        return self.name.lower()

    @property
    def flying(self) -> bool:
        """The law runs in this mode (tracking the mission or reference, or holding station)."""
        return self in (Mode.TRACKING, Mode.LOITER)


class FailsafeFlag(IntFlag):
    """AIRSHIP_FAILSAFE_FLAGS: why the service is (or was last) in failsafe."""

    STATE_STALE = mavlink.AIRSHIP_FAILSAFE_STATE_STALE
    STATE_INVALID = mavlink.AIRSHIP_FAILSAFE_STATE_INVALID
    BOUND_VIOLATION = mavlink.AIRSHIP_FAILSAFE_BOUND_VIOLATION
    COMMAND_FAULT = mavlink.AIRSHIP_FAILSAFE_COMMAND_FAULT

    def labels(self) -> list[str]:
        """The set flags as ``["state_stale", ...]`` in bit order."""
        return [f.name.lower() for f in FailsafeFlag if f & self]


class Law(IntEnum):
    """AIRSHIP_LAW: the control law in use; member names are the laws' names upper-cased."""

    FTSS = mavlink.AIRSHIP_LAW_FTSS
    FT = mavlink.AIRSHIP_LAW_FT
    SM = mavlink.AIRSHIP_LAW_SM
    PID = mavlink.AIRSHIP_LAW_PID
    MPC = mavlink.AIRSHIP_LAW_MPC

    @classmethod
    def of(cls, name: str) -> "Law":
        """The member for a law's registry name (``"ftss"``)."""
        return cls[name.upper()]

    @property
    def law_name(self) -> str:
        return self.name.lower()


#: The dialect's enum names, for the test that binds the classes above to airship.xml.
DIALECT_ENUMS = {"AIRSHIP_MODE": Mode, "AIRSHIP_FAILSAFE_FLAGS": FailsafeFlag, "AIRSHIP_LAW": Law}

#: Wrench and body-velocity frame of every message of ours (MAVLink's FRD body frame).
MAV_FRAME_BODY_FRD = mavlink.MAV_FRAME_BODY_FRD
MAV_FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
#: ODOMETRY.child_frame_id values whose velocity is in body axes (the rest: NED).
BODY_VELOCITY_FRAMES = frozenset({mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_BODY_NED})
MAV_TYPE_AIRSHIP = mavlink.MAV_TYPE_AIRSHIP
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED


class SEVERITY:  # noqa: N801 (a namespace of protocol numbers)
    """MAV_SEVERITY of a STATUSTEXT."""

    CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
    WARNING = mavlink.MAV_SEVERITY_WARNING
    INFO = mavlink.MAV_SEVERITY_INFO


class MESSAGE_IDS:  # noqa: N801 (a namespace of protocol numbers)
    """Message ids, frames, commands and results the service names outside the adapter."""

    AIRSHIP_CONTROL_STATUS = mavlink.MAVLINK_MSG_ID_AIRSHIP_CONTROL_STATUS
    MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
    SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
    CURRENT_MODE = mavlink.MAVLINK_MSG_ID_CURRENT_MODE
    FRAME_GLOBAL = mavlink.MAV_FRAME_GLOBAL
    NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
    MISSION_ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
    MISSION_DENIED = mavlink.MAV_MISSION_DENIED


def mav_type_name(mav_type: int) -> str:
    """``MAV_TYPE_QUADROTOR`` for 2: the name the MAVLink spec gives a HEARTBEAT type."""
    entry = mavlink.enums["MAV_TYPE"].get(mav_type)
    return entry.name if entry is not None else f"unknown type {mav_type}"
#: The control service's component beside another autopilot: a companion computer.
COMP_ID_ONBOARD_COMPUTER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
#: The autopilot's component: the control service when it is the airship's flight controller
#: (docs/decisions.md §30), a vehicle's own autopilot (ArduPilot, PX4) when the service is its companion.
COMP_ID_AUTOPILOT = mavlink.MAV_COMP_ID_AUTOPILOT1
#: The SITL airframe's component (its sensors and actuators, under the flight controller): "a
#: generic autopilot peripheral", which HEARTBEATs as no autopilot (MAV_AUTOPILOT_INVALID).
COMP_ID_PERIPHERAL = mavlink.MAV_COMP_ID_PERIPHERAL
#: The system id ground stations use by convention (the default command source).
GCS_SYSTEM_ID = 255
#: HEARTBEAT types that are never "the vehicle": GCS, onboard controller, gimbal, ADS-B, camera.
NON_VEHICLE_TYPES = frozenset({mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
                               mavlink.MAV_TYPE_ADSB, mavlink.MAV_TYPE_CAMERA})
#: MAV_PARAM_ERROR (PARAM_ERROR.error), by name; TYPE_MISMATCH (7) is in today's common.xml but
#: not in the one the dialect is generated from (its enum ends at READ_ONLY, 5).
PARAM_ERRORS = {"DOES_NOT_EXIST": mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST,
                "VALUE_OUT_OF_RANGE": mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
                "PERMISSION_DENIED": mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED, "TYPE_MISMATCH": 7}
#: AIRSHIP_WRENCH_SETPOINT.valid_mask with all six components valid (0: no setpoint).
ALL_AXES_VALID = 0x3F


#: The messages sent as periodic streams (by the vehicle, the service or another stack), by
#: id: the flight log keeps them at its ``log_stream_hz`` (telemetry/mcap_log.py), every other
#: frame whole.
PERIODIC_STREAMS: dict[int, str] = {getattr(mavlink, f"MAVLINK_MSG_ID_{name}"): name for name in (
    "AIRSHIP_STATE", "AIRSHIP_WRENCH_SETPOINT", "AIRSHIP_ACTUATOR_SETPOINT", "AIRSHIP_CONTROL_STATUS",
    "AIRSHIP_SIM_STEP", "AIRSHIP_AIR_DATA", "ODOMETRY", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT", "GPS_RAW_INT", "SYS_STATUS", "HOME_POSITION", "MISSION_CURRENT", "CURRENT_MODE",
    "VFR_HUD", "HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS",
    "EXTENDED_SYS_STATE", "BATTERY_STATUS")}
