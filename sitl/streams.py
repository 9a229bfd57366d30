"""What the SITL airship sends, and when: HEARTBEAT (MAV_TYPE_AIRSHIP: as an airframe under the
flight controller, no autopilot; as a vehicle with its own, a generic autopilot), HOME_POSITION and
(a vehicle) SYS_STATUS once a second; AIRSHIP_STATE and ODOMETRY every control period; ATTITUDE,
LOCAL_POSITION_NED and GLOBAL_POSITION_INT at the telemetry rate — or, with a scenario's
``[sensors]``, what its sensors say instead of the truth (each output after its latency,
stamped with the instant measured; the truth only when asked for), and in lockstep
AIRSHIP_SIM_STEP after a step's outputs; with actuators ACTUATOR_OUTPUT_STATUS every period
and the air data (AIRSHIP_AIR_DATA)."""

from __future__ import annotations

from airship_fc.core.kinematics import rot_zeta
from airship_fc.errors import AirshipFcError
from airship_fc.mavlink import messages

STREAMS = ("airship_state", "odometry", "attitude", "local_position", "global_position", "sys_status")
#: with [sensors]: the sensors' outputs replace the truth streams; the truth only when asked
SENSOR_STREAMS = ("sensors", "sys_status", "airship_state")


#: what an airframe under the flight controller sends by default: what the controller reads (the
#: vehicle's SYS_STATUS and GLOBAL_POSITION_INT are the flight controller's, one per system)
AIRFRAME_STREAMS = ("airship_state", "odometry", "attitude", "local_position")


def chosen_streams(streams, sensors: bool, airframe: bool = False) -> set:
    """The streams asked for (None: the defaults — an ``airframe``'s leave SYS_STATUS and
    GLOBAL_POSITION_INT to its flight controller), checked against what the scenario allows."""
    allowed = SENSOR_STREAMS if sensors else STREAMS
    defaults = (("sensors",) if airframe else ("sensors", "sys_status")) if sensors else \
        (AIRFRAME_STREAMS if airframe else STREAMS)
    chosen = set(streams if streams is not None else defaults)
    unknown = chosen - set(allowed)
    if unknown:
        why = " with the scenario's [sensors] (they replace the truth streams)" if sensors else ""
        raise AirshipFcError(f"unknown stream {sorted(unknown)[0]!r}{why} (expected some of: {', '.join(allowed)})")
    return chosen


class VehicleStreams:
    """The messages of step ``k`` for the ``endpoint``: ``plant`` the truth, ``vehicle`` its
    actuators (None: a wrench airship), ``suite`` its sensors (None: it sends the truth),
    ``noise_std`` (12,) white noise added to the truth streams (None: none)."""

    def __init__(self, endpoint, dt: float, home, streams: set, plant, vehicle, suite, lockstep: bool,
                 telemetry_rate_hz: float, noise_std=None, rng=None, airframe: bool = False):
        self.endpoint, self.dt, self.home, self.streams = endpoint, dt, home, streams
        self.airframe = airframe
        self.plant, self.vehicle, self.suite, self.lockstep = plant, vehicle, suite, lockstep
        self.noise_std, self.rng = noise_std, rng
        self.telemetry_every = max(1, round(1.0 / (telemetry_rate_hz * dt)))
        self.heartbeat_every = max(1, round(1.0 / dt))
        self._outputs: list = []  # the sensor outputs delivered at step _outputs_step
        self._outputs_step = None
        self._air = None  # the air-data output delivered at _outputs_step, as a message

    def send(self, k: int, controller_mode: int | None, controller_armed: bool) -> None:
        if self.suite is not None:
            self._send_outputs(k, controller_mode, controller_armed)
            return
        q = self.plant.q
        y, x = q[:6], q[6:]
        if self.noise_std is not None:
            y = y + self.rng.normal(size=6) * self.noise_std[:6]
            x = x + self.rng.normal(size=6) * self.noise_std[6:]
        ep = self.endpoint
        batch = self._housekeeping(k, controller_mode, controller_armed)
        yl, xl, t_us = y.tolist(), x.tolist(), messages.time_usec(k, self.dt)
        if "airship_state" in self.streams:
            # alone and first: in lockstep the controller answers this one, so nothing else is
            # packed, sent or parsed before it
            ep.send(messages.airship_state(t_us, k, yl, xl))
        if "odometry" in self.streams:
            batch.append(messages.odometry(t_us, yl, xl))
        batch += self._actuator_messages(k)
        if k % self.telemetry_every == 0:
            t_ms = int(round(k * self.dt * 1e3)) & 0xFFFFFFFF
            v_ned = rot_zeta(*y[3:]) @ x[:3]
            if "attitude" in self.streams:
                batch.append(messages.attitude(t_ms, yl, xl))
            if "local_position" in self.streams:
                batch.append(messages.local_position_ned(t_ms, yl, v_ned))
            if "global_position" in self.streams:
                batch.append(messages.global_position_int(t_ms, yl, v_ned, self.home))
        if batch:
            ep.send_batch(batch)

    def _actuator_messages(self, k: int) -> list:
        """ACTUATOR_OUTPUT_STATUS every period; AIRSHIP_AIR_DATA without sensors at the
        telemetry rate (the truth; with sensors the air-data unit's outputs go with them)."""
        if self.vehicle is None:
            return []
        out = [messages.actuator_output_status(k, self.dt, self.vehicle.positions)]
        if self.suite is None and k % self.telemetry_every == 0:
            out.append(messages.air_data(int(round(k * self.dt * 1e3)), self.vehicle.air_frd()))
        return out

    def _housekeeping(self, k: int, controller_mode, controller_armed) -> list:
        """HEARTBEAT, HOME_POSITION (the origin of its NED frame: where a mission's positions
        are placed) and SYS_STATUS, once a second."""
        if k % self.heartbeat_every != 0:
            return []
        beat = messages.airframe_heartbeat() if self.airframe else messages.vehicle_heartbeat(controller_mode,
                                                                                              controller_armed)
        return [beat,
                messages.home_position(self.home)] + ([messages.vehicle_sys_status()] if "sys_status" in self.streams
                                                      else [])

    def _send_outputs(self, k: int, controller_mode, controller_armed) -> None:
        """With sensors: the outputs delivered at this step (sampled once, re-sent as they were),
        then the truth if asked for, then (lockstep) AIRSHIP_SIM_STEP."""
        if self._outputs_step != k:
            self._outputs = self.suite.sample(k, self.plant.q)
            self._air = None
            if self.vehicle is not None:
                air = self.suite.air_data(k, self.vehicle.air_frd())
                if self.suite.air_delivered_step == k:  # a new output: sent once, re-sent with the step
                    self._air = messages.air_data(self.suite.air_delivered_time_ms, air)
            self._outputs_step = k
        ep = self.endpoint
        batch = self._housekeeping(k, controller_mode, controller_armed)
        if "sensors" in self.streams:
            for m in self._outputs:
                out = messages.sensor_output(m, self.home)
                batch += [o for o in out if o.get_type() != "GLOBAL_POSITION_INT"] if self.airframe else out
            if self._air is not None:
                batch.append(self._air)
        batch += self._actuator_messages(k)
        t_us = messages.time_usec(k, self.dt)
        if "airship_state" in self.streams:
            q = self.plant.q
            batch.append(messages.airship_state(t_us, k, q[:6].tolist(), q[6:].tolist()))
        if self.lockstep:
            batch.append(messages.sim_step(t_us, k, len(self._outputs) if "sensors" in self.streams else 0))
        if batch:
            ep.send_batch(batch)
