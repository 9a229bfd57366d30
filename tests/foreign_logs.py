"""Test helpers: tlogs of a vehicle that is not ours, built frame by frame the way ArduPilot
streams them (HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT), for defects a real log showed."""

import math

from airship_fc.mavlink.state import EARTH_RADIUS_M
from airship_fc.mavlink.tlog import TlogWriter
from tests.mavlink_peer import mavlink

HOME = (47.397742, 8.545594, 488.0)  # deg, deg, m AMSL: where the first fix puts the vehicle
T0_UNIX = 1.7e9


def no_fix_then_fix(path, fix_at_s=10.0, dropout=(20.0, 25.0), duration_s=40.0, rate_hz=4.0, speed_north=2.0):
    """ArduCopter-like tlog: no position fix (lat = lon = 0) before ``fix_at_s``, then a fix
    at :data:`HOME` moving north at ``speed_north`` m/s; nothing at all during ``dropout``.
    Returns the times (s from the first frame) of the frames with and without a fix."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    w = TlogWriter(path)
    fixed, unfixed = [], []
    for k in range(int(duration_s * rate_hz)):
        t = k / rate_hz
        if dropout is not None and dropout[0] <= t < dropout[1]:
            continue
        ms = int(t * 1000) + 1000
        if k % int(rate_hz) == 0:
            hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                                   0, 0, 4, 3)
            w.write(hb.pack(mav), T0_UNIX + t)
        att = mavlink.MAVLink_attitude_message(ms, 0.01, -0.02, 0.5 + 0.01 * t, 0.0, 0.0, 0.01)
        w.write(att.pack(mav), T0_UNIX + t + 0.001)
        if t < fix_at_s:
            lat = lon = 0
            unfixed.append(t + 0.002)
        else:
            north = speed_north * (t - fix_at_s)
            lat = round((HOME[0] + math.degrees(north / EARTH_RADIUS_M)) * 1e7)
            lon = round(HOME[1] * 1e7)
            fixed.append(t + 0.002)
        gpi = mavlink.MAVLink_global_position_int_message(ms, lat, lon, int(HOME[2] * 1000), 0,
                                                          int(speed_north * 100) if lat else 0, 0, 0, 0)
        w.write(gpi.pack(mav), T0_UNIX + t + 0.002)
    w.close()
    return fixed, unfixed
