"""Vehicle state from MAVLink telemetry, in the controller's terms (NED m, Euler rad, FRD).

Sources, best first (the best one heard within ``source_timeout_s`` wins):
1. ``AIRSHIP_STATE`` (this dialect): full precision, exact in lockstep;
2. ``ODOMETRY`` (frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD; q = w, x, y, z
   rotating body FRD into NED);
3. ``LOCAL_POSITION_NED`` + ``ATTITUDE`` (velocity rotated from NED into body axes);
4. ``GLOBAL_POSITION_INT`` + ``ATTITUDE`` (what ArduPilot streams): position converted to
   local NED about a home point (configured, or the first fix), velocity into body axes.
A decoded state that is not finite is rejected and counted, never handed to the controller.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np

from airship_fc.core.estimator import AHRS, GNSS, Measurement
from airship_fc.core.kinematics import MAX_PITCH_RAD, euler_to_quaternion, quaternion_to_euler, rot_zeta
from airship_fc.mavlink.enums import BODY_VELOCITY_FRAMES

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius (local tangent-plane approximation)
__all__ = ["Home", "VehicleState", "StateAssembler", "SOURCES", "airship_state_vectors", "global_to_ned",
           "ned_to_global", "is_null_fix", "euler_to_quaternion", "quaternion_to_euler", "sensor_output"]
SOURCES = ("AIRSHIP_STATE", "ODOMETRY", "LOCAL_POSITION_NED+ATTITUDE", "GLOBAL_POSITION_INT+ATTITUDE")
#: the source of a state the service's estimator made from sensor outputs
ESTIMATOR_SOURCE = "estimator"

#: Physical plausibility of a decoded state (docs/reliability.md): beyond these it is a bad frame.
MAX_POSITION_M = 1.0e7  # |north|, |east|, |down| about the local origin
MAX_SPEED_M_S = 300.0  # per body axis (an airship: < 50 m/s; margin for wind and other vehicles)
MAX_RATE_RAD_S = 20.0
JUMP_MARGIN_M = 100.0  # position may move at most MAX_SPEED_M_S·Δt + this between two states
QUATERNION_NORM_TOLERANCE = 0.01
#: after this many consecutive states rejected for time going backwards or a position jump,
#: the new timeline or position is taken as real (a vehicle restart, a position reset)
RESYNC_AFTER = 5
#: the vehicle's clock may run at most this much faster than ours between two states (a
#: lockstep SITL runs ~30x real time), plus TIME_JUMP_MARGIN_S
MAX_CLOCK_RATIO = 1000.0
TIME_JUMP_MARGIN_S = 1.0


@dataclass(frozen=True)
class Home:
    """Origin of the local NED frame for GLOBAL_POSITION_INT: degrees and metres (AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass
class VehicleState:
    """``y`` = [north, east, down m; roll, pitch, yaw rad], ``x`` = [u, v, w m/s; p, q, r rad/s]
    body FRD; ``step`` the vehicle's step counter when it sends one (lockstep), else None;
    ``time_s`` the vehicle's timestamp; ``source`` one of :data:`SOURCES`; ``received_s`` the
    receiver's monotonic clock."""

    y: np.ndarray
    x: np.ndarray
    source: str
    time_s: float
    received_s: float
    step: int | None = None


def airship_state_vectors(msg) -> tuple[list[float], list[float]]:
    """AIRSHIP_STATE -> (``y`` = [NED position m; roll, pitch, yaw rad], ``x`` = [body FRD
    velocity m/s; rates rad/s]) as lists of 6 floats, exactly as sent (doubles)."""
    return list(msg.position_ned) + list(msg.attitude), list(msg.velocity_frd) + list(msg.rates_frd)


def sensor_output(msg) -> Measurement | None:
    """ATTITUDE -> an AHRS output, LOCAL_POSITION_NED -> a GNSS output, stamped with the
    message's ``time_boot_ms`` (the instant measured); None for any other message. Values
    exactly as sent (single precision). A non-finite or implausible output raises ValueError
    naming it (the caller counts it)."""
    name = msg.get_type()
    if name == "ATTITUDE":
        kind, values = AHRS, (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    elif name == "LOCAL_POSITION_NED":
        kind, values = GNSS, (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    else:
        return None
    if not all(map(math.isfinite, values)):
        raise ValueError(f"non_finite:{name}")
    if kind == AHRS and (abs(values[1]) >= MAX_PITCH_RAD or max(map(abs, values[3:])) > MAX_RATE_RAD_S):
        raise ValueError(f"out_of_range:{name}")
    if kind == GNSS and (max(map(abs, values[:3])) > MAX_POSITION_M or max(map(abs, values[3:])) > MAX_SPEED_M_S):
        raise ValueError(f"out_of_range:{name}")
    return Measurement(kind, int(msg.time_boot_ms), tuple(values))


def is_null_fix(msg) -> bool:
    """A GLOBAL_POSITION_INT at lat = lon = 0: no position estimate (what ArduPilot sends
    before its EKF has an origin), not a place in the Gulf of Guinea."""
    return msg.lat == 0 and msg.lon == 0


def global_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> tuple[float, float, float]:
    """Local tangent-plane NED about ``home`` (equirectangular; error < 1e-6 relative over the
    few km of a mission)."""
    d_lat = math.radians(lat_deg - home.lat_deg)
    d_lon = math.radians(lon_deg - home.lon_deg)
    return (d_lat * EARTH_RADIUS_M, d_lon * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg)),
            -(alt_m - home.alt_m))


def ned_to_global(north: float, east: float, down: float, home: Home) -> tuple[float, float, float]:
    """Inverse of :func:`global_to_ned`: (lat deg, lon deg, alt m AMSL)."""
    lat = home.lat_deg + math.degrees(north / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))))
    return lat, lon, home.alt_m - down


class StateAssembler:
    """Turns a stream of MAVLink messages into :class:`VehicleState` s.

    ``feed(msg, now_s)`` returns a new state when the message completes one from the best
    source available, else None. ``rejected`` counts messages that decoded to a non-finite
    or out-of-range state, by reason. ``home`` may be None: then the first
    GLOBAL_POSITION_INT fix becomes home (and ``home`` is set). lat = lon = 0 is what ArduPilot
    sends before its EKF has an origin: it is no fix, refused (``no_fix``) and never made home —
    a home at (0, 0) put every later real fix ~1.6e7 m away, refused as out of range.
    """

    def __init__(self, home: Home | None = None, source_timeout_s: float = 1.0, pair_window_s: float = 0.25):
        self.home = home
        self.source_timeout_s = source_timeout_s
        self.pair_window_s = pair_window_s
        self.rejected: Counter = Counter()
        self.rejected_total = 0
        self.resyncs = 0
        self._seen: dict[str, float] = {}
        self._last: dict[str, tuple[float, float, float, float, float]] = {}  # source -> (time_s, n, e, d, rx_s)
        self._streak: dict[str, int] = {}
        self._attitude = None  # (received_s, roll, pitch, yaw, p, q, r, time_s)
        self._local = None
        self._global = None

    def _reject(self, reason: str) -> None:
        self.rejected[reason] += 1
        self.rejected_total += 1

    def best_source(self, now_s: float) -> str | None:
        for s in SOURCES:
            t = self._seen.get(s)
            if t is not None and now_s - t <= self.source_timeout_s:
                return s
        return None

    def _accept(self, source: str, y, x, time_s: float, now_s: float, step=None) -> VehicleState | None:
        # checked as plain floats (a numpy scalar op costs ten times a float op); arrays at the end
        y = y.tolist() if hasattr(y, "tolist") else list(y)
        x = x.tolist() if hasattr(x, "tolist") else list(x)
        if not (all(map(math.isfinite, y)) and all(map(math.isfinite, x))):
            self._reject(f"non_finite:{source}")
            return None
        if abs(y[4]) >= MAX_PITCH_RAD:
            self._reject(f"pitch_out_of_range:{source}")
            return None
        if max(abs(y[0]), abs(y[1]), abs(y[2])) > MAX_POSITION_M:
            self._reject(f"position_out_of_range:{source}")
            return None
        if max(abs(x[0]), abs(x[1]), abs(x[2])) > MAX_SPEED_M_S:
            self._reject(f"velocity_out_of_range:{source}")
            return None
        if max(abs(x[3]), abs(x[4]), abs(x[5])) > MAX_RATE_RAD_S:
            self._reject(f"rates_out_of_range:{source}")
            return None
        last = self._last.get(source)
        if last is not None:
            dt = time_s - last[0]
            why = None
            if dt < 0.0:
                why = "time_backwards"
            elif dt > MAX_CLOCK_RATIO * (now_s - last[4]) + TIME_JUMP_MARGIN_S:
                why = "time_jump"
            elif math.dist((y[0], y[1], y[2]), last[1:4]) > MAX_SPEED_M_S * dt + JUMP_MARGIN_M:
                why = "position_jump"
            if why is not None:
                streak = self._streak.get(source, 0) + 1
                if streak < RESYNC_AFTER:
                    self._streak[source] = streak
                    self._reject(f"{why}:{source}")
                    return None
                self.resyncs += 1  # consistently so: the vehicle restarted or reset its position
        self._streak[source] = 0
        self._last[source] = (time_s, float(y[0]), float(y[1]), float(y[2]), now_s)
        self._seen[source] = now_s
        best = self.best_source(now_s)
        if best != source:
            return None  # a better source is live: this one only keeps its freshness
        return VehicleState(y=np.array(y, dtype=float), x=np.array(x, dtype=float), source=source, time_s=time_s,
                            received_s=now_s, step=step)

    def feed(self, msg, now_s: float) -> VehicleState | None:
        name = msg.get_type()
        if name == "AIRSHIP_STATE":
            y, x = airship_state_vectors(msg)
            return self._accept("AIRSHIP_STATE", y, x, msg.time_usec * 1e-6, now_s, step=int(msg.step))
        if name == "ODOMETRY":
            t = self._seen.get("AIRSHIP_STATE")
            if t is not None and now_s - t <= self.source_timeout_s and msg.x == msg.x:
                self._seen["ODOMETRY"] = now_s  # the exact source is live: keep this one fresh, skip decoding
                return None
            return self._odometry(msg, now_s)
        if name == "ATTITUDE":
            att = (msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            if not math.isfinite(sum(att)):  # checked before any rotation uses it
                self._reject("non_finite:ATTITUDE")
                return None
            self._attitude = (now_s, *att, msg.time_boot_ms * 1e-3)
            return self._pair(now_s)
        if name == "LOCAL_POSITION_NED":
            pos = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            if not math.isfinite(sum(pos)):
                self._reject("non_finite:LOCAL_POSITION_NED")
                return None
            self._local = (now_s, *pos)
            return self._pair(now_s)
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or is_null_fix(msg):
                self._reject("no_fix:GLOBAL_POSITION_INT")
                return None
            if self.home is None:
                self.home = Home(lat, lon, alt)
            n, e, d = global_to_ned(lat, lon, alt, self.home)
            self._global = (now_s, n, e, d, msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01)
            return self._pair(now_s)
        return None

    def _odometry(self, msg, now_s):
        w, qx, qy, qz = msg.q
        norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
        if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:  # also catches NaN
            self._reject("non_unit_quaternion:ODOMETRY")
            return None
        roll, pitch, yaw = quaternion_to_euler(*msg.q)
        v = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        if msg.child_frame_id not in BODY_VELOCITY_FRAMES:
            v = rot_zeta(roll, pitch, yaw).T @ v  # velocity given in the NED frame
        return self._accept("ODOMETRY", [msg.x, msg.y, msg.z, roll, pitch, yaw],
                            [v[0], v[1], v[2], msg.rollspeed, msg.pitchspeed, msg.yawspeed],
                            msg.time_usec * 1e-6, now_s)

    def _pair(self, now_s):
        att = self._attitude
        if att is None:
            return None
        for source, pos in (("LOCAL_POSITION_NED+ATTITUDE", self._local),
                            ("GLOBAL_POSITION_INT+ATTITUDE", self._global)):
            if pos is None or abs(pos[0] - att[0]) > self.pair_window_s:
                continue
            roll, pitch, yaw = att[1:4]
            v_body = rot_zeta(roll, pitch, yaw).T @ np.array(pos[4:7], dtype=float)
            state = self._accept(source, [pos[1], pos[2], pos[3], roll, pitch, yaw],
                                 [v_body[0], v_body[1], v_body[2], att[4], att[5], att[6]], att[7], now_s)
            if state is not None:
                # each pair is used once: wait for the next position and attitude
                self._attitude = None
                if source.startswith("LOCAL"):
                    self._local = None
                else:
                    self._global = None
                return state
        return None
