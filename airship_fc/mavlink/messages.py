"""Encoding: the MAVLink messages the control service and the SITL vehicle send, built from
the product's own terms (modes, wrenches, states as NED/FRD arrays).

Field order, frames and the dialect's enums are decided here once; callers pass values in SI
units with frame and unit in the argument names. Decoding of what is received lives in
``airship_fc.mavlink.state``.
"""

from __future__ import annotations

import math
import struct

from airship_fc.core.estimator import AHRS
from airship_fc.core.kinematics import euler_to_quaternion
from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.mavlink.enums import (
    ALL_AXES_VALID,
    MAV_FRAME_BODY_FRD,
    MAV_FRAME_LOCAL_NED,
    FailsafeFlag,
    Law,
    Mode,
)
from airship_fc.mavlink.mode_codes import custom_mode
from airship_fc.mavlink.state import Home, ned_to_global

#: ODOMETRY covariance "unknown" (first element NaN, as the message definition says).
NAN_COVARIANCE = [float("nan")] + [0.0] * 20
_SYSTEM_STATUS = {Mode.TRACKING: mavlink.MAV_STATE_ACTIVE, Mode.LOITER: mavlink.MAV_STATE_ACTIVE,
                  Mode.STANDBY: mavlink.MAV_STATE_STANDBY,
                  Mode.FAILSAFE: mavlink.MAV_STATE_CRITICAL}


def _floats(a) -> list:
    return a.tolist() if hasattr(a, "tolist") else list(a)


def saturate_int(value: float, bits: int) -> int:
    """Round and saturate to a signed integer field of ``bits`` + 1 bits (never overflow a frame)."""
    limit = (1 << bits) - 1
    return max(-limit, min(limit, int(round(value))))


def time_usec(step: int, dt_s: float) -> int:
    """The microsecond time stamp of control step ``step`` (time from the step counter)."""
    return int(round(step * dt_s * 1e6))


# -- the control service ---------------------------------------------------------------------
#: HEARTBEAT.autopilot of the service: generic — it is neither PX4 nor ArduPilot, and either name
#: would bring their quirks (QGroundControl's PX4 plugin, MAVSDK's PX4 parameters; ArduPilot with an
#: airship: MAVSDK cannot set a mode at all). With it MAVSDK reads custom_mode in PX4's layout and
#: integers bytewise, QGroundControl names modes from AVAILABLE_MODES; MAVProxy 1.8.75 commands
#: modes by Blimp's names but shows the number. PX4 was measured too: MAVProxy then shows the
#: names but its `mode` command fails for a PX4 vehicle (it passes px4_map's tuple as a float).
#: docs/decisions.md §30.
AUTOPILOT = mavlink.MAV_AUTOPILOT_GENERIC
def _base_mode(flying: bool, armed: bool) -> int:
    """HEARTBEAT.base_mode of a flight-controller mode: custom mode on, guided while the law flies,
    SAFETY_ARMED when armed (the service's and the SITL's, which mirrors it)."""
    return (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | (mavlink.MAV_MODE_FLAG_GUIDED_ENABLED if flying else 0)
            | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))


def service_heartbeat(mode: Mode, armed: bool = True, returning: bool = False):
    """HEARTBEAT of the service, the airship's flight controller (component 1, the autopilot; 191
    as a companion): MAV_TYPE_AIRSHIP, autopilot :data:`AUTOPILOT`, custom mode in PX4's layout
    (mavlink/mode_codes.py: what MAVSDK decodes; QGroundControl names it from AVAILABLE_MODES). It was
    MAV_TYPE_ONBOARD_CONTROLLER, which pymavlink and MAVProxy skip as "not a vehicle"."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_AIRSHIP, AUTOPILOT,
                                             _base_mode(mode.flying, armed), custom_mode(mode, returning),
                                             _SYSTEM_STATUS[mode], 3)


def wrench_setpoint(step: int, dt_s: float, target_system: int, target_component: int, wrench_body,
                    valid_mask: int = ALL_AXES_VALID):
    """AIRSHIP_WRENCH_SETPOINT answering control step ``step``: ``wrench_body`` 6 floats
    [Fx, Fy, Fz (N); Mx, My, Mz (N·m)] in body FRD; ``valid_mask`` 0 = no setpoint."""
    w = _floats(wrench_body)
    return mavlink.MAVLink_airship_wrench_setpoint_message(
        time_usec(step, dt_s), step & 0xFFFFFFFF, target_system, target_component, MAV_FRAME_BODY_FRD, valid_mask,
        w[:3], w[3:])


def control_status(step: int, dt_s: float, mode: Mode, flags: FailsafeFlag, law: Law, error, bound,
                   normalized_error_max: float, disturbance_estimate, overruns: int, frames_rejected: int,
                   state_age_s: float, allocation_unmet: int = 0, actuators_failed: int = 0):
    """AIRSHIP_CONTROL_STATUS: ``error`` = e1 and ``bound`` = ϖ (m ×3, rad ×3),
    ``disturbance_estimate`` = δ̂ (N ×3, N·m ×3, body FRD); ``allocation_unmet`` the axes
    the allocation missed (bit i), ``actuators_failed`` the failed actuators (bit j);
    ``state_age_s`` None before any state (sent as NaN: unknown, not a number of seconds)."""
    return mavlink.MAVLink_airship_control_status_message(
        time_usec(step, dt_s), step & 0xFFFFFFFF, int(mode), int(flags), int(law), _floats(error), _floats(bound),
        float(normalized_error_max), _floats(disturbance_estimate), overruns & 0xFFFFFFFF, frames_rejected & 0xFFFFFFFF,
        math.nan if state_age_s is None else float(state_age_s), allocation_unmet & 0xFF, actuators_failed & 0xFFFF)


AXIS_BITS = {"fx": 1, "fy": 2, "fz": 4, "mx": 8, "my": 16, "mz": 32}


def axes_mask(axes) -> int:
    """The bitmask of wrench axes named as in :data:`airship_fc.core.actuator_set.AXES`."""
    return sum(AXIS_BITS[a] for a in axes)


def actuator_setpoint(step: int, dt_s: float, target_system: int, target_component: int, commands, unmet: int = 0):
    """AIRSHIP_ACTUATOR_SETPOINT: the actuator commands (N, rad, the set's order; at most 16)."""
    c = [float(v) for v in commands]
    if len(c) > 16:
        raise ValueError(f"AIRSHIP_ACTUATOR_SETPOINT carries at most 16 commands, got {len(c)}")
    return mavlink.MAVLink_airship_actuator_setpoint_message(time_usec(step, dt_s), step & 0xFFFFFFFF, target_system,
                                                             target_component, len(c), c + [0.0] * (16 - len(c)),
                                                             unmet & 0xFF)


def actuator_output_status(step: int, dt_s: float, positions):
    """ACTUATOR_OUTPUT_STATUS (standard): the actuators' positions in SI units (N, rad) in the
    set's order, ``active`` = one bit per used channel."""
    p = [float(v) for v in positions]
    return mavlink.MAVLink_actuator_output_status_message(time_usec(step, dt_s), (1 << len(p)) - 1,
                                                          p + [0.0] * (32 - len(p)))


def air_data(time_ms: int, velocity_frd):
    """AIRSHIP_AIR_DATA: an air-data output (air-relative velocity, body FRD, m/s)."""
    return mavlink.MAVLink_airship_air_data_message(time_ms & 0xFFFFFFFF, _floats(velocity_frd))


def statustext(text: str, severity: int = mavlink.MAV_SEVERITY_INFO):
    """STATUSTEXT (what a ground station shows in its message log): at most 50 characters."""
    if len(text) > 50:
        raise ValueError(f"STATUSTEXT holds 50 characters, got {len(text)}: {text!r}")
    return mavlink.MAVLink_statustext_message(severity, text.encode())


def controller_banner(law: str, observer: str) -> str:
    """The STATUSTEXT the service sends when it starts; the offline rerun reads it back."""
    return f"airship_fc: law {law}, observer {observer}"


#: how an integer of each MAV_PARAM_TYPE sits in param_value's four bytes, encoded bytewise
#: (mavlink.io/en/services/parameter.html, "Parameter encoding": the integer's bytes, little-endian
#: from the first, as memcpy puts them)
_BYTEWISE = {mavlink.MAV_PARAM_TYPE_UINT8: "<B3x", mavlink.MAV_PARAM_TYPE_INT8: "<b3x",
             mavlink.MAV_PARAM_TYPE_UINT16: "<H2x", mavlink.MAV_PARAM_TYPE_INT16: "<h2x",
             mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i"}


def bytewise_float(value: int, param_type: int = mavlink.MAV_PARAM_TYPE_INT32) -> float:
    """The param_value float whose bytes are the integer ``value`` of ``param_type`` (bytewise)."""
    return struct.unpack("<f", struct.pack(_BYTEWISE[param_type], int(value)))[0]


def param_number(param_value: float, param_type: int) -> float:
    """A PARAM_SET's value: REAL32 as it is; an integer type decoded bytewise (its bytes are the
    integer's)."""
    fmt = _BYTEWISE.get(param_type)
    return float(param_value) if fmt is None else float(struct.unpack(fmt, struct.pack("<f", param_value))[0])


def param_value(name: str, value: float, integer: bool, count: int, index: int):
    """PARAM_VALUE: ``name`` (≤ 16 characters), ``value`` (an integer parameter
    MAV_PARAM_TYPE_INT32, encoded bytewise: :data:`SERVICE_CAPABILITIES`), ``count``, ``index``."""
    if integer:
        return mavlink.MAVLink_param_value_message(name.encode(), bytewise_float(int(value)),
                                                   mavlink.MAV_PARAM_TYPE_INT32, count, index)
    return mavlink.MAVLink_param_value_message(name.encode(), float(value), mavlink.MAV_PARAM_TYPE_REAL32, count, index)


def param_error(target_system: int, target_component: int, name: str, index: int, error: int):
    """PARAM_ERROR to the requester: ``name`` and ``index`` as its request named the parameter
    (``index`` -1 when by name), ``error`` a MAV_PARAM_ERROR."""
    return mavlink.MAVLink_param_error_message(target_system, target_component, name.encode()[:16], index, error)


def denial(request):
    """The answer to a ground-station request refused for who sent it (an unlisted command
    source): COMMAND_ACK DENIED for a command, PARAM_ERROR PERMISSION_DENIED for a parameter
    request, MISSION_ACK DENIED for a mission transfer; None for anything else (FTP). Addressed to
    the sender."""
    src, name = (request.get_srcSystem(), request.get_srcComponent()), request.get_type()
    if name in ("COMMAND_LONG", "COMMAND_INT"):
        return command_ack(request.command, mavlink.MAV_RESULT_DENIED, *src)
    if name.startswith("PARAM_"):
        pid = getattr(request, "param_id", "")
        return param_error(*src, pid if isinstance(pid, str) else "", getattr(request, "param_index", -1),
                           mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED)
    if name.startswith("MISSION_"):
        return mavlink.MAVLink_mission_ack_message(*src, mavlink.MAV_MISSION_DENIED,
                                                   getattr(request, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))
    return None


def ftp_reply(target_system: int, target_component: int, payload: bytes):
    """FILE_TRANSFER_PROTOCOL carrying ``payload`` (an FTP header and data, padded to 251 bytes)."""
    return mavlink.MAVLink_file_transfer_protocol_message(0, target_system, target_component,
                                                          list(payload.ljust(251, b"\0")))


def command_ack(command: int, result: int, target_system: int, target_component: int):
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, target_system, target_component)


# -- the vehicle (SITL) ------------------------------------------------------------------------
def vehicle_heartbeat(controller_mode: int | None = None, armed: bool = False):
    """HEARTBEAT of the SITL playing a vehicle with its own autopilot (``--component 1``): an
    airship, a generic autopilot, guided by its companion. Its custom mode is the companion's
    (the service's HEARTBEAT.custom_mode), standby (MANUAL) before one is heard — a ground
    station takes the mode it shows from the vehicle's heartbeat, not from a companion's."""
    custom = custom_mode(Mode.STANDBY) if controller_mode is None else int(controller_mode)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_AIRSHIP, mavlink.MAV_AUTOPILOT_GENERIC,
                                             _base_mode(custom not in (custom_mode(Mode.STANDBY),
                                                                       custom_mode(Mode.FAILSAFE)), armed),
                                             custom, mavlink.MAV_STATE_ACTIVE, 3)


def airframe_heartbeat():
    """HEARTBEAT of the SITL airframe (component 158, under the flight controller): an airship,
    no autopilot (MAV_AUTOPILOT_INVALID: MAVSDK, QGroundControl and pymavlink do not take it for
    the vehicle), no mode of its own (base_mode 0, custom_mode 0: the flight controller's
    HEARTBEAT is the vehicle's mode)."""
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_AIRSHIP, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                             mavlink.MAV_STATE_ACTIVE, 3)


#: what the SITL airship carries (SYS_STATUS onboard_control_sensors_*): IMU, magnetometer,
#: GNSS, static and differential pressure (air data), its AHRS, and motor outputs
SITL_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mavlink.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
                | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)


def vehicle_sys_status():
    """SYS_STATUS of the SITL: its sensors present, enabled and healthy (a simulation's are);
    the geofence bit set in health only, as ArduPilot does for a vehicle without a fence (a
    fence that is not there is not breached: all zeros made MAVProxy announce a fence breach);
    battery unknown (-1), no load or link errors measured."""
    return mavlink.MAVLink_sys_status_message(SITL_SENSORS, SITL_SENSORS, SITL_SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE,
                                              0, 0, -1, -1, 0, 0, 0, 0, 0, 0)


def airship_state(t_usec: int, step: int, y: list, x: list):
    """AIRSHIP_STATE of step ``step`` at ``t_usec`` (:func:`time_usec`): ``y`` [NED m; roll,
    pitch, yaw rad], ``x`` [FRD m/s; rad/s] as lists of 6 floats, sent as doubles."""
    return mavlink.MAVLink_airship_state_message(t_usec, step, y[:3], y[3:], x[:3], x[3:])


def odometry(t_usec: int, y: list, x: list):
    """ODOMETRY: position local NED, attitude quaternion [w, x, y, z] (body FRD -> NED),
    velocity and rates in body FRD; covariances unknown."""
    return mavlink.MAVLink_odometry_message(
        t_usec, MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, y[0], y[1], y[2], euler_to_quaternion(*y[3:]),
        x[0], x[1], x[2], x[3], x[4], x[5], NAN_COVARIANCE, NAN_COVARIANCE, 0, 0, 100)


def attitude(time_ms: int, y, x):
    return mavlink.MAVLink_attitude_message(time_ms, y[3], y[4], y[5], x[3], x[4], x[5])


def local_position_ned(time_ms: int, y, velocity_ned_m_s):
    return mavlink.MAVLink_local_position_ned_message(time_ms, y[0], y[1], y[2], *velocity_ned_m_s)


def sim_step(t_usec: int, step: int, outputs: int):
    """AIRSHIP_SIM_STEP: every sensor output of lockstep step ``step`` has been sent (``outputs``
    of them); answer with the setpoint of this step."""
    return mavlink.MAVLink_airship_sim_step_message(t_usec, step & 0xFFFFFFFF, min(outputs, 255))


def sensor_output(m, home: Home) -> list:
    """The MAVLink messages of one sensor output (``core.estimator.Measurement``), stamped with
    the instant it measured: an AHRS output is ATTITUDE; a GNSS output is LOCAL_POSITION_NED
    (what the service's estimator reads: single precision, as the output is) and
    GLOBAL_POSITION_INT (for ground stations)."""
    v = m.values
    if m.kind == AHRS:
        return [mavlink.MAVLink_attitude_message(m.time_ms, *v)]
    return [mavlink.MAVLink_local_position_ned_message(m.time_ms, *v),
            global_position_int(m.time_ms, [v[0], v[1], v[2], 0.0, 0.0, 0.0], v[3:], home)]


def global_position_int(time_ms: int, y, velocity_ned_m_s, home: Home):
    """GLOBAL_POSITION_INT about ``home`` (local tangent plane): degE7, mm, cm/s, cdeg."""
    lat, lon, alt = ned_to_global(y[0], y[1], y[2], home)
    return mavlink.MAVLink_global_position_int_message(
        time_ms, saturate_int(lat * 1e7, 31), saturate_int(lon * 1e7, 31), saturate_int(alt * 1e3, 31),
        saturate_int(-y[2] * 1e3, 31), *(saturate_int(c * 100, 15) for c in velocity_ned_m_s),
        int(round(math.degrees(y[5]) % 360 * 100)) % 36000)


# -- missions, home ----------------------------------------------------------------------------
def mission_current(seq: int, total: int, state: int, in_mission_mode: bool):
    """MISSION_CURRENT: the item flown, the number of items (home excluded), MISSION_STATE."""
    return mavlink.MAVLink_mission_current_message(seq, total, state, 1 if in_mission_mode else 0)


def mission_item_reached(seq: int):
    return mavlink.MAVLink_mission_item_reached_message(seq)


def home_position(home: Home):
    """HOME_POSITION: home in lat/lon (1e-7 deg) and altitude (mm AMSL); the local NED origin is
    home itself, so x = y = z = 0; attitude unknown (q[0] NaN); approach vector unused."""
    return mavlink.MAVLink_home_position_message(int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)),
                                                 int(round(home.alt_m * 1e3)), 0.0, 0.0, 0.0,
                                                 [float("nan"), 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


# -- what the service says of itself ---------------------------------------------------------
#: AUTOPILOT_VERSION.capabilities of the service: what it really does — missions as MISSION_ITEM
#: and MISSION_ITEM_INT, COMMAND_INT, integer parameters encoded bytewise (as PX4, and as MAVSDK and
#: QGroundControl decode them for any autopilot but ArduPilot), MAVLink 2. Not FTP (answered "no
#: such file" only), not fence or rally, no attitude or position targets.
SERVICE_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


def autopilot_version(version: str):
    """AUTOPILOT_VERSION: the capabilities above; ``version`` "major.minor.patch" packed as
    ArduPilot and PX4 pack flight_sw_version (major << 24 | minor << 16 | patch << 8 | type,
    type FIRMWARE_VERSION_TYPE_DEV); no board, vendor, product or uid."""
    major, minor, patch = (int(v) for v in version.split(".")[:3])
    sw = major << 24 | minor << 16 | patch << 8 | mavlink.FIRMWARE_VERSION_TYPE_DEV
    return mavlink.MAVLink_autopilot_version_message(SERVICE_CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                     0, 0, 0)


def service_sys_status(prearm_ok: bool, state_ok: bool, autopilot: bool = False):
    """SYS_STATUS of the service: its pre-arm checks (QGroundControl reads arming readiness from
    the MAV_SYS_STATUS_PREARM_CHECK health bit) and its state estimate (AHRS: a fresh valid
    state) present and enabled, healthy when they are; as the vehicle's ``autopilot`` the
    airframe's sensors too (:data:`SITL_SENSORS`: the one SYS_STATUS of the system, MAVSDK's
    health from it), healthy while the state they make is; the geofence healthy (none to
    breach), as the SITL's; no battery, load or link measures."""
    sensors = SITL_SENSORS if autopilot else 0
    present = mavlink.MAV_SYS_STATUS_PREARM_CHECK | mavlink.MAV_SYS_STATUS_AHRS | sensors
    health = mavlink.MAV_SYS_STATUS_GEOFENCE | (mavlink.MAV_SYS_STATUS_PREARM_CHECK if prearm_ok else 0) \
        | ((mavlink.MAV_SYS_STATUS_AHRS | sensors) if state_ok else 0)
    return mavlink.MAVLink_sys_status_message(present, present, health, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)


def message_interval(message_id: int, interval_us: int):
    return mavlink.MAVLink_message_interval_message(message_id, interval_us)
