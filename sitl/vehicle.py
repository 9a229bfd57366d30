"""``airship-sitl``: the simulated airship as a MAVLink vehicle on UDP.

By default it is the airframe under the flight controller (the control service, component 1):
component 158 (a peripheral), HEARTBEAT MAV_TYPE_AIRSHIP with no autopilot and no mode of its own
at 1 Hz, AIRSHIP_STATE and ODOMETRY at the control rate, ATTITUDE and LOCAL_POSITION_NED at
``--telemetry-rate`` (10 Hz), to every peer that has sent it a frame and to every ``--out``; the
vehicle's SYS_STATUS and GLOBAL_POSITION_INT are the flight controller's (docs/decisions.md §30).
With ``--component 1`` it plays a vehicle with its own autopilot (the service then its companion,
component 191): a generic autopilot's HEARTBEAT showing the companion's mode, GLOBAL_POSITION_INT
and SYS_STATUS too.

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
ignored and counted (``sitl.setpoints``). It never imports the control service. The command
line is ``sitl.cli`` (``airship-sitl``, ``python -m sitl``).

With a scenario whose ``[actuators]`` are enabled the airship flies on its propellers and fins
(``airship_fc.sim.actuated_plant``: lag, rate and magnitude limits, fin effectiveness from the
airspeed, the scenario's faults). It takes AIRSHIP_ACTUATOR_SETPOINT (the commands, as the
service allocates them) or AIRSHIP_WRENCH_SETPOINT, which it allocates itself as an
autopilot's control allocation does (the same allocator). Every period it reports the
actuators' positions (ACTUATOR_OUTPUT_STATUS, SI units in the set's order), and its air data
(AIRSHIP_AIR_DATA: the air-data unit's outputs with sensors, the truth at the telemetry rate
without).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time

import numpy as np

from airship_fc.build import build_actuated_plant, build_plant
from airship_fc.core.actuation import Actuation
from airship_fc.errors import AirshipFcError
from airship_fc.mavlink.enums import (
    COMP_ID_AUTOPILOT,
    COMP_ID_ONBOARD_COMPUTER,
    COMP_ID_PERIPHERAL,
    MAV_MODE_FLAG_SAFETY_ARMED,
)
from airship_fc.mavlink.link import MavlinkEndpoint
from airship_fc.mavlink.state import Home
from airship_fc.runtime.fixed_rate import FixedRateClock
from airship_fc.runtime.realtime import check_priority, prepare_loop
from sitl.setpoints import SetpointIntake
from sitl.streams import VehicleStreams, chosen_streams
from sitl.truth_log import TruthLog

log = logging.getLogger(__name__)
#: a real-time SITL that was not scheduled makes up at most this much simulated time at once
#: (a longer stall slows the simulation down instead of jumping it)
MAX_CATCH_UP_S = 0.5
LOCKSTEP_RESEND_S = 0.2  # a lockstep step's messages are sent again after this long unanswered


class SimVehicle:
    """The SITL airship: a :class:`airship_fc.sim.plant.Plant` (with its actuators) behind a
    MAVLink endpoint; what it sends is :class:`~sitl.streams.VehicleStreams`', what it takes
    :class:`~sitl.setpoints.SetpointIntake`'s, its truth :class:`~sitl.truth_log.TruthLog`'s."""

    def __init__(self, scenario, listen: str, outputs=(), lockstep: bool = False, speedup: float = 1.0,
                 system_id: int = 1, controller_system_id: int | None = None, telemetry_rate_hz: float = 10.0,
                 setpoint_timeout_s: float = 0.5, home: Home = Home(47.397742, 8.545594, 0.0),
                 streams=None, noise_std=None, seed: int = 0, duration_s: float | None = None,
                 truth_log: str | None = None, realtime_priority: int | None = None,
                 signing_key: bytes | None = None, truth_rate_hz: float = 10.0,
                 component_id: int = COMP_ID_PERIPHERAL):
        check_priority(realtime_priority, "--realtime-priority")
        self.realtime_priority = realtime_priority
        self.scheduling = None
        self.scenario = scenario
        self.dt = scenario.control_dt
        self.substeps = scenario.substeps
        self.plant = build_plant(scenario)
        self.vehicle = build_actuated_plant(scenario, self.plant)  # None: the airship takes a wrench
        self.onboard = None if self.vehicle is None else Actuation(scenario.actuators, self.dt,
                                                                  smoothing=scenario.allocation_smoothing,
                                                                  tilt_time_constant_s=scenario.tilt_time_constant_s)
        self.commands = None if self.vehicle is None else np.zeros(self.vehicle.actuators.n_commands)
        self.command_source = "wrench"  # or "actuators": what the last setpoint was
        self.lockstep = lockstep
        self.speedup = float(speedup)
        self.system_id = system_id
        self.controller_system_id = controller_system_id
        self.controller_mode: int | None = None  # the flight controller's, from its HEARTBEAT
        self.controller_armed = False
        self.setpoint_timeout_steps = max(1, round(setpoint_timeout_s / self.dt))
        suite = None if scenario.sensors is None else scenario.sensors.suite(self.dt)
        #: the airframe under the flight controller (component 158, the default), or a vehicle with
        #: its own autopilot on component 1 (the control service its companion: an ArduPilot stand-in)
        self.component_id = component_id
        self.airframe = component_id != COMP_ID_AUTOPILOT
        chosen = chosen_streams(streams, suite is not None, self.airframe)
        if noise_std is not None and suite is not None:
            raise AirshipFcError("--noise adds noise to the truth streams; the scenario has [sensors], which "
                                 "model the noise already: use one of them")
        self.n_steps = None if duration_s is None else int(math.floor(duration_s / self.dt + 1e-9))
        # with a key: sends signed, accepts setpoints and commands only with a good signature
        self.endpoint = MavlinkEndpoint(listen, system_id, component_id, on_message=self._on_message,
                                        outputs=tuple(outputs), signing_key=signing_key)
        self.streams = VehicleStreams(self.endpoint, self.dt, home, chosen, self.plant, self.vehicle, suite, lockstep,
                                      telemetry_rate_hz, None if noise_std is None else np.asarray(noise_std, float),
                                      np.random.default_rng(seed), self.airframe)
        self.setpoints = SetpointIntake(system_id, controller_system_id, lockstep,
                                        None if self.vehicle is None else self.vehicle.actuators.n_commands)
        self.truth = TruthLog(truth_log, scenario, system_id, lockstep, truth_rate_hz)
        self.step = 0
        self.wrench = np.zeros(6)
        self.wrench_step = None  # step at which the held setpoint was received
        self._waiter = None  # lockstep: the future the setpoint for the current step completes
        self._resend_handle = None
        self._stop = asyncio.Event()

    # -- receiving ---------------------------------------------------------------------
    def _on_message(self, msg, addr) -> None:
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if not (target_sys == self.system_id and target_comp == self.component_id):
            # not for this vehicle alone: route it to the other links (a GCS reaches the flight
            # controller through the vehicle, and sees it, as with ArduPilot)
            self.endpoint.forward(bytes(msg.get_msgbuf()), exclude=addr)
        kind = msg.get_type()
        if kind == "HEARTBEAT" and not self.airframe and msg.get_srcComponent() == COMP_ID_ONBOARD_COMPUTER \
                and msg.get_srcSystem() in (self.system_id, self.controller_system_id):
            self.controller_mode = msg.custom_mode  # shown in this vehicle's own heartbeat
            self.controller_armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "AIRSHIP_WRENCH_SETPOINT":
            wrench = self.setpoints.wrench(msg, self.step)
            if wrench is not None:
                self.wrench, self.command_source = wrench, "wrench"
                self._applied()
        elif kind == "AIRSHIP_ACTUATOR_SETPOINT":
            commands = self.setpoints.commands(msg, self.step)
            if commands is not None:
                self.commands, self.command_source = commands, "actuators"
                self._applied()

    def _applied(self) -> None:
        """A setpoint was taken: in lockstep the step it answers is flown now."""
        if self.lockstep:
            self._advance()
            self._after_lockstep_advance()
        else:
            self.wrench_step = self.step

    # -- the physics -------------------------------------------------------------------
    def _advance(self) -> None:
        """One control period of the truth under the setpoint held, its truth logged."""
        k, veh = self.step, self.vehicle
        if veh is not None and self.command_source == "wrench":  # the vehicle's own control allocation
            self.onboard.apply(self.wrench, veh.airspeed_m_s)
            self.commands = self.onboard.commands
        self.truth.start(k, self.plant, veh, self.commands)
        if veh is None:
            self.plant.advance(self.wrench, self.substeps)
        else:
            veh.advance(self.commands, self.substeps)
        self.truth.end(k, self.wrench if veh is None else veh.wrench)
        self.step += 1

    def _send_state(self) -> None:
        self.streams.send(self.step, self.controller_mode, self.controller_armed)

    # -- the clock ---------------------------------------------------------------------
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
            self.truth.close(self.vehicle)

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
        self._resend_handle = asyncio.get_running_loop().call_later(LOCKSTEP_RESEND_S, self._resend)

    def _resend(self) -> None:
        """The state or the setpoint was lost: ask again."""
        if self._waiter is not None and not self._waiter.done():
            self._send_state()
            self._arm_resend()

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
