"""``airship-sitl``: the simulated airship as a MAVLink vehicle on UDP.

It sends HEARTBEAT (MAV_TYPE_AIRSHIP) at 1 Hz, AIRSHIP_STATE and ODOMETRY at the control rate,
ATTITUDE, LOCAL_POSITION_NED and GLOBAL_POSITION_INT at ``--telemetry-rate`` (10 Hz), SYS_STATUS
at 1 Hz, to every peer that has sent it a frame and to every ``--out``.

With a scenario that has ``[sensors]`` it sends what its sensors say instead of the truth: each
AHRS output as ATTITUDE and each GNSS output as LOCAL_POSITION_NED + GLOBAL_POSITION_INT, at
the unit's rate and after its latency, stamped (``time_boot_ms``) with the instant measured —
the same outputs, to the bit, that the in-process simulation's sensor model makes. The truth
(AIRSHIP_STATE) only when asked for (``--streams sensors,sys_status,airship_state``). It applies
AIRSHIP_WRENCH_SETPOINT (zero-order hold) from the configured controller system id, and routes
every frame not addressed to itself alone to its other links (as an autopilot does), so a
ground station on ``--out`` sees the control service and can command it.

Clocks:
- real time (``--speedup F``): physics advances every control period of wall time / F (periods
  the process slept through are made up at once, up to 0.5 s, so simulated time keeps the wall
  clock's); a setpoint older than ``--setpoint-timeout`` (0.5 s of simulated time) is dropped
  to zero wrench.
- lockstep (``--lockstep``): the vehicle sends the state of step k (AIRSHIP_STATE.step = k,
  ODOMETRY.time_usec = k·dt) — with sensors, the outputs delivered at step k and then
  AIRSHIP_SIM_STEP (step k, how many outputs) — and advances one control period only when the
  setpoint with ``step == k`` arrives. Until then it re-sends them every 0.2 s (lost datagrams).
A setpoint with a NaN/inf component, from another system, or for another target is
ignored and counted. It never imports the control service.

With a scenario whose ``[actuators]`` are enabled the airship flies on its propellers and fins
(``airship_fc.sim.actuators``: lag, rate and magnitude limits, fin effectiveness from the
airspeed, the scenario's faults). It takes AIRSHIP_ACTUATOR_SETPOINT (the commands, as the
service allocates them) or AIRSHIP_WRENCH_SETPOINT, which it allocates itself as an
autopilot's control allocation does (the same allocator). Every period it reports the
actuators' positions (ACTUATOR_OUTPUT_STATUS, SI units in the set's order), and its air data
(AIRSHIP_AIR_DATA: the air-data unit's outputs with sensors, the truth at the telemetry rate
without).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import math
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.core.actuation import Actuation
from airship_fc.core.kinematics import rot_zeta
from airship_fc.errors import AirshipFcError
from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import (
    COMP_ID_AUTOPILOT,
    COMP_ID_ONBOARD_COMPUTER,
    MAV_FRAME_BODY_FRD,
    MAV_MODE_FLAG_SAFETY_ARMED,
)
from airship_fc.mavlink.link import MavlinkEndpoint
from airship_fc.mavlink.signing import load_key, signing_counters
from airship_fc.mavlink.state import Home
from airship_fc.runtime.clock import FixedRateClock
from airship_fc.runtime.realtime import check_priority, prepare_loop
from airship_fc.scenario import build_actuated_plant, build_plant, load_scenario
from airship_fc.telemetry import payloads
from airship_fc.telemetry.schema import json_schema

log = logging.getLogger(__name__)
#: a real-time SITL that was not scheduled makes up at most this much simulated time at once
#: (a longer stall slows the simulation down instead of jumping it)
MAX_CATCH_UP_S = 0.5
STREAMS = ("airship_state", "odometry", "attitude", "local_position", "global_position", "sys_status")
#: with [sensors]: the sensors' outputs replace the truth streams; the truth only when asked
SENSOR_STREAMS = ("sensors", "sys_status", "airship_state")


class SimVehicle:
    """The SITL airship: a :class:`sitl.plant.Plant` behind a MAVLink endpoint."""

    def __init__(self, scenario, listen: str, outputs=(), lockstep: bool = False, speedup: float = 1.0,
                 system_id: int = 1, controller_system_id: int | None = None, telemetry_rate_hz: float = 10.0,
                 setpoint_timeout_s: float = 0.5, home: Home = Home(47.397742, 8.545594, 0.0),
                 streams=None, noise_std=None, seed: int = 0, duration_s: float | None = None,
                 truth_log: str | None = None, realtime_priority: int | None = None,
                 signing_key: bytes | None = None, truth_rate_hz: float = 10.0):
        check_priority(realtime_priority, "--realtime-priority")
        self.realtime_priority = realtime_priority
        self.scheduling = None
        self.scenario = scenario
        self.dt = scenario.control_dt
        self.substeps = scenario.substeps
        self.plant = build_plant(scenario)
        self.vehicle = build_actuated_plant(scenario, self.plant)  # None: the airship takes a wrench
        self.onboard = None if self.vehicle is None else Actuation(scenario.actuators, self.dt)
        self.commands = None if self.vehicle is None else np.zeros(self.vehicle.actuators.n_commands)
        self.command_source = "wrench"  # or "actuators": what the last setpoint was
        self.lockstep = lockstep
        self.speedup = float(speedup)
        self.system_id = system_id
        self.controller_system_id = controller_system_id
        self.controller_mode: int | None = None  # the flight controller's, from its HEARTBEAT
        self.controller_armed = False
        self.telemetry_every = max(1, round(1.0 / (telemetry_rate_hz * self.dt)))
        self.heartbeat_every = max(1, round(1.0 / self.dt))
        self.setpoint_timeout_steps = max(1, round(setpoint_timeout_s / self.dt))
        self.home = home
        self.suite = None if scenario.sensors is None else scenario.sensors.suite(self.dt)
        allowed = STREAMS if self.suite is None else SENSOR_STREAMS
        self.streams = set(streams if streams is not None else
                           (STREAMS if self.suite is None else ("sensors", "sys_status")))
        unknown = self.streams - set(allowed)
        if unknown:
            why = " with the scenario's [sensors] (they replace the truth streams)" if self.suite is not None else ""
            raise AirshipFcError(f"unknown stream {sorted(unknown)[0]!r}{why} (expected some of: {', '.join(allowed)})")
        if noise_std is not None and self.suite is not None:
            raise AirshipFcError("--noise adds noise to the truth streams; the scenario has [sensors], which "
                                 "model the noise already: use one of them")
        self.noise_std = None if noise_std is None else np.asarray(noise_std, float)
        self._outputs: list = []  # the sensor outputs delivered at step _outputs_step
        self._outputs_step = None
        self._air = None  # the air-data output delivered at _outputs_step, as a message
        self.rng = np.random.default_rng(seed)
        self.n_steps = None if duration_s is None else int(math.floor(duration_s / self.dt + 1e-9))
        # with a key: sends signed, accepts setpoints and commands only with a good signature
        self.endpoint = MavlinkEndpoint(listen, system_id, COMP_ID_AUTOPILOT, on_message=self._on_message,
                                        outputs=tuple(outputs), signing_key=signing_key)
        self.step = 0
        self.wrench = np.zeros(6)
        self.wrench_step = None  # step at which the held setpoint was received
        self.ignored: Counter = Counter()
        self.setpoints = 0
        self._waiter = None  # lockstep: the future the setpoint for the current step completes
        self._resend_handle = None
        # the ground truth: a .npz of every step written at exit, or an MCAP log written as it
        # flies (channel airship/<sysid>/truth at truth_rate_hz; rotation, crash safety and
        # integer step times as the service's log)
        self.truth_mcap = None
        if truth_log is not None and truth_log.endswith(".mcap"):
            from airship_fc.telemetry.mcap_log import LogWriter

            self.truth_mcap = LogWriter(truth_log, round(self.dt * 1e9), str(system_id), metadata={
                "writer": "airship-sitl", "scenario": scenario.name, "lockstep": str(bool(lockstep))})
            truth_log = None
        self.truth_every = max(1, round(1.0 / (truth_rate_hz * self.dt)))
        self._truth_seq = 0
        self.truth_log = truth_log
        self._truth = {"t": [], "q": [], "wrench": [], "disturbance": []}
        self._stop = asyncio.Event()

    # -- receiving ---------------------------------------------------------------------
    def _on_message(self, msg, addr) -> None:
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if not (target_sys == self.system_id and target_comp == COMP_ID_AUTOPILOT):
            # not for this vehicle alone: route it to the other links (a GCS reaches the
            # companion controller through the vehicle, and sees it, as with ArduPilot)
            self.endpoint.forward(bytes(msg.get_msgbuf()), exclude=addr)
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == COMP_ID_ONBOARD_COMPUTER \
                and msg.get_srcSystem() in (self.system_id, self.controller_system_id):
            self.controller_mode = msg.custom_mode  # shown in this vehicle's own heartbeat
            self.controller_armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            return
        if kind == "AIRSHIP_ACTUATOR_SETPOINT":
            self._on_actuator_setpoint(msg)
            return
        if kind != "AIRSHIP_WRENCH_SETPOINT":
            return
        sysid = msg.get_srcSystem()
        if self.controller_system_id is not None and sysid != self.controller_system_id:
            self.ignored["wrong_sender"] += 1
            return
        if msg.target_system not in (0, self.system_id):
            self.ignored["wrong_target"] += 1
            return
        if msg.frame != MAV_FRAME_BODY_FRD:
            self.ignored["wrong_frame"] += 1
            return
        values = list(msg.force) + list(msg.torque)
        if not all(math.isfinite(v) for v in values):
            self.ignored["non_finite"] += 1
            return
        mask = msg.valid_mask
        wrench = np.array([v if mask & (1 << i) else 0.0 for i, v in enumerate(values)])
        self.command_source = "wrench"
        if self.lockstep:
            if msg.step != self.step:
                self.ignored["wrong_step"] += 1
                return
            self.setpoints += 1
            self._lockstep_setpoint(wrench)
            return
        else:
            self.wrench = wrench
            self.wrench_step = self.step
        self.setpoints += 1

    def _on_actuator_setpoint(self, msg) -> None:
        if self.vehicle is None:
            self.ignored["actuators_without_actuators"] += 1
            return
        if self.controller_system_id is not None and msg.get_srcSystem() != self.controller_system_id:
            self.ignored["wrong_sender"] += 1
            return
        if msg.target_system not in (0, self.system_id):
            self.ignored["wrong_target"] += 1
            return
        n = self.vehicle.actuators.n_commands
        values = list(msg.commands)[:n]
        if msg.count != n:
            self.ignored["wrong_actuator_count"] += 1
            return
        if not all(math.isfinite(v) for v in values):
            self.ignored["non_finite"] += 1
            return
        if self.lockstep and msg.step != self.step:
            self.ignored["wrong_step"] += 1
            return
        self.commands = np.array(values)  # clamped to their limits by the actuators themselves
        self.command_source = "actuators"
        self.setpoints += 1
        if self.lockstep:
            self._advance()
            self._after_lockstep_advance()
        else:
            self.wrench_step = self.step

    # -- sending -----------------------------------------------------------------------
    def _actuator_messages(self, k: int) -> list:
        """ACTUATOR_OUTPUT_STATUS every period; AIRSHIP_AIR_DATA without sensors at the
        telemetry rate (the truth; with sensors the air-data unit's outputs go with them)."""
        if self.vehicle is None:
            return []
        out = [messages.actuator_output_status(k, self.dt, self.vehicle.positions)]
        if self.suite is None and k % self.telemetry_every == 0:
            out.append(messages.air_data(int(round(k * self.dt * 1e3)), self.vehicle.air_frd()))
        return out

    def _send_state(self) -> None:
        if self.suite is not None:
            self._send_outputs()
            return
        q = self.plant.q
        k = self.step
        y, x = q[:6], q[6:]
        if self.noise_std is not None:
            y = y + self.rng.normal(size=6) * self.noise_std[:6]
            x = x + self.rng.normal(size=6) * self.noise_std[6:]
        ep = self.endpoint
        batch = self._housekeeping(k)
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

    def _housekeeping(self, k: int) -> list:
        """HEARTBEAT, HOME_POSITION (the origin of its NED frame: where a mission's positions
        are placed) and SYS_STATUS, once a second."""
        if k % self.heartbeat_every != 0:
            return []
        return [messages.vehicle_heartbeat(self.controller_mode, self.controller_armed),
                messages.home_position(self.home)] + ([messages.vehicle_sys_status()] if "sys_status" in self.streams
                                                      else [])

    def _send_outputs(self) -> None:
        """With sensors: the outputs delivered at this step (sampled once, re-sent as they were),
        then the truth if asked for, then (lockstep) AIRSHIP_SIM_STEP."""
        k = self.step
        if self._outputs_step != k:
            self._outputs = self.suite.sample(k, self.plant.q)
            self._air = None
            if self.vehicle is not None:
                air = self.suite.air_data(k, self.vehicle.air_frd())
                if self.suite.air_delivered_step == k:  # a new output: sent once, re-sent with the step
                    self._air = messages.air_data(self.suite.air_delivered_time_ms, air)
            self._outputs_step = k
        ep = self.endpoint
        batch = self._housekeeping(k)
        if "sensors" in self.streams:
            for m in self._outputs:
                batch += messages.sensor_output(m, self.home)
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

    # -- the clock ---------------------------------------------------------------------
    def _advance(self) -> None:
        k = self.step
        logged = self.truth_mcap is not None and k % self.truth_every == 0
        if logged:
            q0, d0 = self.plant.q.copy(), self.scenario.disturbance.wrench(k * self.dt)
            act0 = None if self.vehicle is None else (
                self.vehicle.positions.copy(), self.vehicle.airspeed_m_s,
                self.vehicle.actuators.electric_power_w(self.vehicle.positions))
        if self.truth_log:
            self._truth["t"].append(k * self.dt)
            self._truth["q"].append(self.plant.q.copy())
            self._truth["disturbance"].append(self.scenario.disturbance.wrench(k * self.dt))
        if self.vehicle is None:
            if self.truth_log:
                self._truth["wrench"].append(self.wrench.copy())
            self.plant.advance(self.wrench, self.substeps)
        else:
            veh = self.vehicle
            if self.command_source == "wrench":  # the vehicle's own control allocation
                self.onboard.apply(self.wrench, veh.airspeed_m_s)
                self.commands = self.onboard.commands
            if self.truth_log:
                t = self._truth
                for key, v in (("positions", veh.positions.copy()), ("commands", np.array(self.commands, float)),
                               ("airspeed", veh.airspeed_m_s), ("power_w", veh.actuators.electric_power_w(veh.positions))):
                    t.setdefault(key, []).append(v)
            veh.advance(self.commands, self.substeps)
            if self.truth_log:
                self._truth["wrench"].append(veh.wrench.copy())
        if logged:
            applied = self.wrench if self.vehicle is None else self.vehicle.wrench
            fields = payloads.truth(q0, d0, applied, act0)
            p = payloads.envelope("truth", str(self.system_id), self._truth_seq, k, k * self.dt, time.time(), fields)
            self._truth_seq += 1
            self.truth_mcap.write(f"airship/{self.system_id}/truth", self.truth_mcap.time_ns(k),
                                  json.dumps(p, separators=(",", ":")).encode(), time.time_ns(),
                                  schema=json_schema("truth"))
        self.step += 1

    async def run(self) -> None:
        await self.endpoint.open()
        host, port = self.endpoint.local_address
        log.info("listening on %s:%s (%s)", host, port, "lockstep" if self.lockstep else "real time")
        self.scheduling = prepare_loop(self.realtime_priority, "airship-sitl")
        try:
            if self.lockstep:
                await self._run_lockstep()
            else:
                await self._run_realtime()
        finally:
            self.endpoint.close()
            self.write_truth_log()
            if self.truth_mcap is not None:
                self.truth_mcap.close()

    def stop(self) -> None:
        self._stop.set()
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    def _done(self) -> bool:
        return self._stop.is_set() or (self.n_steps is not None and self.step >= self.n_steps)

    async def _run_lockstep(self) -> None:
        """Event-driven: the setpoint's datagram callback applies it, advances the physics and
        sends the next state at once (no coroutine wake-up in the per-step path)."""
        loop = asyncio.get_running_loop()
        while not self.endpoint.peers and not self._stop.is_set():  # wait for a controller to say hello
            await asyncio.sleep(0.05)
        if self._done():
            return
        self._waiter = loop.create_future()
        self._send_state()
        self._arm_resend()
        try:
            await self._waiter
        finally:
            if self._resend_handle is not None:
                self._resend_handle.cancel()

    def _arm_resend(self) -> None:
        if self._resend_handle is not None:
            self._resend_handle.cancel()
        self._resend_handle = asyncio.get_running_loop().call_later(0.2, self._resend)

    def _resend(self) -> None:
        """The state or the setpoint was lost: ask again, every 0.2 s."""
        if self._waiter is not None and not self._waiter.done():
            self._send_state()
            self._arm_resend()

    def _lockstep_setpoint(self, wrench: np.ndarray) -> None:
        self.wrench = wrench
        self._advance()
        self._after_lockstep_advance()

    def _after_lockstep_advance(self) -> None:
        if self._done():
            if self._waiter is not None and not self._waiter.done():
                self._waiter.set_result(None)
            return
        self._send_state()
        self._arm_resend()

    def _realtime_period(self) -> None:
        if self.wrench_step is not None and self.step - self.wrench_step > self.setpoint_timeout_steps:
            self.wrench = np.zeros(6)  # setpoints stopped: no command is safer than an old one
            if self.commands is not None:
                self.commands = np.zeros_like(self.commands)
            self.wrench_step = None
        self._send_state()
        self._advance()

    async def _run_realtime(self) -> None:
        """One control period of physics per period of wall time / speedup, on the fixed-rate
        clock (a timerfd where available). Periods the process slept through (a CPU stall) are
        made up at once, up to MAX_CATCH_UP_S: the simulated airship keeps the wall clock's
        time, as a real one does, instead of falling behind the controller's mission clock."""
        period = self.dt / self.speedup
        clock = FixedRateClock(period)
        catch_up = max(1, round(MAX_CATCH_UP_S / period))

        def on_tick(due: int) -> None:
            for _ in range(min(due, catch_up)):
                if self._done():
                    break
                self._realtime_period()
            if self._done():
                self._stop.set()

        await clock.run(time.monotonic() + period, on_tick, self._stop)

    def write_truth_log(self) -> None:
        if not self.truth_log or not self._truth["t"]:
            return
        extra = {k: np.asarray(self._truth[k]) for k in ("positions", "commands", "airspeed", "power_w")
                 if k in self._truth}
        meta = {"scenario": self.scenario.name, "control_rate_hz": self.scenario.control_rate_hz,
                "physics_rate_hz": self.scenario.physics_rate_hz, "lockstep": self.lockstep}
        if self.vehicle is not None:
            meta["actuators"] = {"commands": list(self.vehicle.actuators.command_names),
                                 "faults": [[round(t, 6), text] for t, text in self.vehicle.fault_log]}
        np.savez(self.truth_log, t=np.asarray(self._truth["t"]), q=np.asarray(self._truth["q"]),
                 wrench=np.asarray(self._truth["wrench"]), disturbance=np.asarray(self._truth["disturbance"]),
                 meta=json.dumps(meta), **extra)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="airship-sitl", description="The simulated airship as a MAVLink vehicle.")
    add_verbosity_arguments(p)
    p.add_argument("--listen", default="udpin:127.0.0.1:14560", help="where the controller connects (udpin:HOST:PORT)")
    p.add_argument("--out", action="append", default=[], help="extra output for a GCS, e.g. udp:127.0.0.1:14550")
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (default: the paper's)")
    p.add_argument("--lockstep", action="store_true", help="advance only when the setpoint for the step arrives")
    p.add_argument("--speedup", type=float, default=1.0, help="real-time clock speed-up factor")
    p.add_argument("--rate", type=float, default=None,
                   help="control rate in Hz (default: the scenario's); physics keeps its multiple")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--sysid", type=int, default=1, help="vehicle system id (default 1)")
    p.add_argument("--controller-sysid", type=int, default=None, help="accept setpoints only from this system id")
    p.add_argument("--telemetry-rate", type=float, default=10.0, help="ATTITUDE/LOCAL/GLOBAL_POSITION rate (Hz)")
    p.add_argument("--setpoint-timeout", type=float, default=0.5, help="zero wrench after this long without one (s)")
    p.add_argument("--home", default="47.397742,8.545594,0", help="lat,lon,alt of the local NED origin")
    p.add_argument("--streams", default=None,
                   help=f"comma-separated subset of: {', '.join(STREAMS)} (default: all); with the scenario's "
                        f"[sensors], of: {', '.join(SENSOR_STREAMS)} (default: sensors,sys_status)")
    p.add_argument("--noise", default=None,
                   help="sensor noise std: 12 comma-separated values (pos m, att rad, vel m/s, rates rad/s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--truth-log", default=None,
                   help="the ground truth: FILE.mcap written as it flies at --truth-rate (rotated, crash-safe), "
                        "or FILE.npz of every step written at exit")
    p.add_argument("--truth-rate", type=float, default=10.0, help="Hz of the .mcap truth log (default 10)")
    p.add_argument("--realtime-priority", type=int, default=None, metavar="N",
                   help="run the simulation loop at SCHED_FIFO priority N (1-99; needs CAP_SYS_NICE)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file: setpoints must then be signed with it")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    setup_logging("airship-sitl", args.verbose, args.quiet)
    try:
        scenario = load_scenario(args.scenario)
        if args.rate is not None:
            if not args.rate > 0:
                raise AirshipFcError(f"--rate must be > 0 Hz, got {args.rate}")
            scenario = scenario.with_overrides(control_rate_hz=args.rate, physics_rate_hz=args.rate * scenario.substeps)
        if args.speedup <= 0:
            raise AirshipFcError(f"--speedup must be > 0, got {args.speedup}")
        if not args.truth_rate > 0:
            raise AirshipFcError(f"--truth-rate must be > 0 Hz, got {args.truth_rate}")
        try:
            home = Home(*(float(v) for v in args.home.split(",")))
        except (TypeError, ValueError):
            raise AirshipFcError(f"--home must be lat,lon,alt, got {args.home!r}") from None
        noise = None
        if args.noise:
            noise = [float(v) for v in args.noise.split(",")]
            if len(noise) != 12:
                raise AirshipFcError(f"--noise needs 12 values, got {len(noise)}")
        vehicle = SimVehicle(scenario, args.listen, args.out, lockstep=args.lockstep, speedup=args.speedup,
                             system_id=args.sysid, controller_system_id=args.controller_sysid,
                             telemetry_rate_hz=args.telemetry_rate, setpoint_timeout_s=args.setpoint_timeout,
                             home=home, streams=None if args.streams is None else
                             [s for s in args.streams.split(",") if s], noise_std=noise,
                             seed=args.seed, duration_s=args.duration, truth_log=args.truth_log,
                             truth_rate_hz=args.truth_rate,
                             realtime_priority=args.realtime_priority,
                             signing_key=load_key(args.signing_key) if args.signing_key else None)
        return asyncio.run(_serve(vehicle))
    except AirshipFcError as exc:  # PlantError too: the vehicle left the model's domain
        return fail("airship-sitl", exc)


async def _serve(vehicle: SimVehicle) -> int:
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, vehicle.stop)
    t0 = time.monotonic()
    await vehicle.run()
    log.info("%d steps (%.2f s simulated) in %.2f s; setpoints applied %d, ignored %s, rejected frames %s, "
             "signing %s", vehicle.step, vehicle.step * vehicle.dt, time.monotonic() - t0, vehicle.setpoints,
             dict(vehicle.ignored), dict(vehicle.endpoint.rejected), signing_counters(vehicle.endpoint.mav))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
