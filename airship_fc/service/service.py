"""``airship-fc run``: the control service, wired together and driven on the asyncio loop.

It reads the vehicle's state over MAVLink (``vehicle_link``), runs observer and law
(``airship_fc.core``) once per control period, sends AIRSHIP_WRENCH_SETPOINT, and publishes
telemetry (``airship_fc.telemetry``). What it does in each mode and when it changes mode is
decided by the pure :class:`~airship_fc.service.modes.ModeMachine`; this module only carries
it out; when a period is served is the clock's business (``service.clocks``: real time or
lockstep). A setpoint with NaN or inf is never sent.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
import signal
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np

from airship_fc.core.estimator import AHRS, GNSS, WindEstimator
from airship_fc.core.kinematics import frd_to_ned, wrap_angle
from airship_fc.core.laws import LAWS, gains_from_dict
from airship_fc.core.limits import WrenchLimiter
from airship_fc.core.mission import MotionLimits, authority_limits, planned
from airship_fc.core.observers import FLIGHT_DEFAULT_OBSERVER, OBSERVERS
from airship_fc.errors import ConfigError, InvalidStateError, LinkError
from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import ALL_AXES_VALID, MAV_TYPE_AIRSHIP, PERIODIC_STREAMS, Law, Mode, mav_type_name
from airship_fc.mavlink.enums import MAV_RESULT_ACCEPTED as ACCEPTED
from airship_fc.mavlink.enums import MAV_RESULT_DENIED as DENIED
from airship_fc.mavlink.enums import MAV_RESULT_FAILED as FAILED
from airship_fc.mavlink.enums import MESSAGE_IDS as mavlink_ids
from airship_fc.mavlink.enums import SEVERITY as mav_severity
from airship_fc.mavlink.link import parse_url
from airship_fc.mavlink.messages import axes_mask
from airship_fc.mavlink.signing import signing_counters
from airship_fc.mavlink.state import Home, VehicleState, ned_to_global
from airship_fc.runtime.realtime import GcMonitor, prepare_loop
from airship_fc.runtime.stats import DurationStats
from airship_fc.scenario import build_controller, build_estimator, load_scenario
from airship_fc.service.cli import config_from_args
from airship_fc.service.clocks import LockstepClock, RealtimeClock
from airship_fc.service.config import ServiceConfig
from airship_fc.service.estimation import EstimatedState
from airship_fc.service.missions import (
    Item,
    MissionFlight,
    MissionProtocol,
    MissionRules,
    Rejected,
    check_item,
    item_position,
    legs_of,
)
from airship_fc.service.modes import Event, ModeMachine, StepOutcome
from airship_fc.service.parameters import (
    BODY_AXES,
    BOUND_FIELDS,
    LAW_PREFIXES,
    LIMIT_FIELDS,
    MISSION_FIELDS,
    OBSERVER_PREFIXES,
    SERVICE_FIELDS,
    TELEMETRY_FIELDS,
    Group,
    ParameterTable,
    ParamRefused,
    TelemetryRates,
    gains_fields,
    load_parm,
    save_parm,
)
from airship_fc.service.record import FlightRecord
from airship_fc.service.telemetry_out import TelemetryOut
from airship_fc.service.vehicle_link import VehicleLink
from airship_fc.telemetry import payloads
from airship_fc.telemetry.zenoh_bus import TelemetryPublisher

log = logging.getLogger(__name__)
#: a state is stale after this many of the vehicle's own state intervals (when that is longer
#: than failsafe_periods), but never later than MAX_STALE_S (a slower stream cannot be flown)
STALE_INTERVALS = 3.0
#: arming is refused while the vehicle is farther from the reference than this many initial
#: bounds Ω_0 on a position axis: the bound would restart that wide around it, and the law's
#: demand with it (the paper's rose seen from a vehicle at home: 2.8 km, 19 km). Closer, as after
#: a restart mid-flight, tracking starts with Ω_0 widened to contain the error.
ARM_MAX_BOUNDS = 4.0
MAX_STALE_S = 2.0
_ZERO = (0.0,) * 6


#: events a ground station is told as STATUSTEXT: (prefix, MAV_SEVERITY)
STATUSTEXT_EVENTS = {"failsafe_enter": ("Failsafe: ", mav_severity.CRITICAL),
                     "failsafe_exit": ("Failsafe cleared: ", mav_severity.INFO),
                     "bound_rearmed": ("Bound re-armed: ", mav_severity.WARNING)}


def _prearm_text(failing: list[str]) -> str:
    """The STATUSTEXT of failed arming checks, as ArduPilot words it: the first reason."""
    return ("PreArm: " + failing[0])[:50]


class ControlService:
    """The service's state and its reactions; :meth:`run` drives it on the event loop."""

    def __init__(self, config: ServiceConfig, scenario):
        if config.rate_hz is not None and config.rate_hz != scenario.control_rate_hz:
            scenario = scenario.with_overrides(control_rate_hz=float(config.rate_hz),
                                               physics_rate_hz=float(config.rate_hz) * scenario.substeps)
        self.config = config
        self.scenario = scenario
        self.law = config.law or scenario.law
        # The paper's FTSDO differentiates the measured velocity over one period: with real-time
        # (asynchronous) sampling it diverges (measured: the wrench reached 2.8e10 N within 9 s),
        # and with noisy states it chatters (docs/decisions.md §16): not the default anywhere.
        self.observer = config.observer or FLIGHT_DEFAULT_OBSERVER
        if self.observer == "paper" and not config.lockstep:
            log.warning("the 'paper' observer differentiates velocity and is unstable with real-time sampling; "
                        "use it in lockstep, or --observer accel-free")
        self.controller = build_controller(scenario, self.law, self.observer)
        self.dt = scenario.control_dt
        self.modes = ModeMachine({"tracking": Mode.TRACKING, "loiter": Mode.LOITER}.get(config.mode, Mode.STANDBY),
                                 lockstep=config.lockstep, failsafe_periods=config.failsafe_periods,
                                 bound_recovery_periods=config.bound_recovery_periods, armed=False)
        #: arm_at_start: arm at the first period whose arming checks pass (a vehicle far from the
        #: reference, or without a fix, stays disarmed and is told why)
        self._auto_arm = config.arm_at_start
        self._prearm_said = (None, -1e9)  # (text, monotonic time): PreArm repeated every 5 s
        self.arming_log: list = []  # [step, "armed" | "disarmed" | "PreArm: ..."] for the summary
        # with [sensors] the vehicle streams sensor outputs and the service estimates its state
        self.estimation = None
        if scenario.sensors is not None:
            self.estimation = EstimatedState(lambda: build_estimator(scenario), self.dt,
                                             {GNSS: scenario.sensors.gnss.latency_s,
                                              AHRS: scenario.sensors.ahrs.latency_s}, scenario.estimator.kind,
                                             {GNSS: 1.0 / scenario.sensors.gnss.rate_hz,
                                              AHRS: 1.0 / scenario.sensors.ahrs.rate_hz})
        # with actuators: the allocation runs here; air data feed the wind estimate the model
        # and the fins need; the actuators' reported positions feed the fault monitor
        self.actuation = self.controller.actuation
        self.send_actuators = self.actuation is not None and config.setpoint == "actuators"
        self.wind = WindEstimator()
        self._air_pending = None
        self.actuator_positions = None
        self.link = VehicleLink(config, self._on_state, self._on_state_rejected, self._on_set_mode,
                                on_output=None if self.estimation is None else self._on_output,
                                on_sim_step=None if self.estimation is None else self._on_sim_step,
                                on_air_data=None if self.actuation is None else self._on_air_data,
                                on_actuator_status=None if self.actuation is None else self._on_actuator_status,
                                on_vehicle_type=self._on_vehicle_type)
        self.clock = LockstepClock(self) if config.lockstep else RealtimeClock(self, self.dt)
        # missions: the microservice (transfers) and what is flown (docs/mavlink.md, "Missions")
        self._scenario_reference = self.controller.reference
        self.mission_flight = MissionFlight(self._motion_limits)
        self.mission = MissionProtocol(config.system_id, config.component_id, self.link.endpoint.send, self.home,
                                       self._mission_rules(), self._accept_mission, self._set_mission_current,
                                       lambda text: self.link.send_statustext(text[:50]), self._guided_item)
        self.link.on_reposition = self._on_reposition
        self.link.mission, self.link.home, self.link.mission_current = self.mission, self.home, self._mission_current
        self._param_values: dict[str, float] = {}  # what was set over MAVLink (persisted)
        self.parameters = self._parameter_table()
        self.link.parameters, self.link.on_param_set = self.parameters, self._on_param_set
        self.link.on_arm = self._on_arm
        self._load_parameters()
        self.state: VehicleState | None = None
        self.jitter, self.latency, self.compute = DurationStats(), DurationStats(), DurationStats()
        self.record = FlightRecord() if config.record else None
        self.telemetry: TelemetryOut | None = None  # opened in run()
        # what is streamed every so many periods, each changeable by SET_MESSAGE_INTERVAL:
        # message id -> [interval s (None: off), default s]
        self.link.streams = {mavlink_ids.AIRSHIP_CONTROL_STATUS: [1.0 / config.status_rate_hz] * 2,
                             mavlink_ids.MISSION_CURRENT: [1.0, 1.0], mavlink_ids.SYS_STATUS: [1.0, 1.0],
                             mavlink_ids.CURRENT_MODE: [2.0, 2.0]}  # 0.5 Hz, and on every change
        self.link.current_mode = lambda: messages.current_mode(self.modes.mode, self.modes.requested)
        self._mode_sent = None
        self.link.config_period_s = self.dt
        self.n_steps = None if config.duration_s is None else int(math.floor(config.duration_s / self.dt + 1e-9))
        self.steps_done = 0
        self.log_period: int | None = None  # the flight log's clock, set by the clock (clocks.py)
        self.scheduling = None
        self.gc = GcMonitor()
        #: the reference step of the period being served, the stamp of events (None before the
        #: first period: an event then, e.g. the first state refused, has no step or t_s)
        self._step: int | None = None
        self.param_refused = 0  # PARAM_SETs refused (the summary counts them)
        self.internal_errors: dict[str, int] = {}  # exceptions on the control path, by kind
        self._event_said: dict[str, float] = {}  # event name -> monotonic time of its last STATUSTEXT
        self.mission_check: dict | None = None  # the last uploaded mission's feasibility check
        self._unchecked_legs = None  # an accepted mission not yet checked: no state when it came
        self._fit_cache: dict = {}  # failed actuators -> the scenario reference's WrenchCheck (pre-arm)
        # made now, before the loop runs: ~0.3 s in the first period stalled a lockstep vehicle
        # past its resend timeout (it sent the step's outputs again)
        self._reference_fit()
        self._state_intervals: deque = deque(maxlen=32)  # s between valid states received
        #: the vehicle's own state interval: the median of those (robust to a lost frame or a
        #: burst), None before two states
        self.state_interval_s: float | None = None
        self.last_setpoint = None  # (step, wrench, valid_mask)
        self._stepped = False  # the law ran in this period
        self._stop = asyncio.Event()
        self._first_outputs = asyncio.Event()  # with sensors: a GNSS and an AHRS output arrived

    # -- what the vehicle link reports -------------------------------------------------------
    def _on_state(self, state: VehicleState) -> None:
        self.modes.state_accepted()
        if self.state is not None:
            iv = self._state_intervals
            iv.append(state.received_s - self.state.received_s)
            ordered = sorted(iv)  # the median of 32: once per state, read every period
            n = len(ordered)
            self.state_interval_s = ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])
        self.state = state
        self.clock.on_state(state)

    @property
    def stale_after_s(self) -> float:
        """How old the newest state may be and still count as fresh (real time, direct state):
        ``failsafe_periods`` periods, or :data:`STALE_INTERVALS` of the vehicle's own interval
        when it streams slower than that (ArduPilot's 4 Hz: 0.75 s), at most :data:`MAX_STALE_S`."""
        base = self.config.failsafe_periods * self.dt
        iv = self.state_interval_s
        if iv is None:
            return base
        return max(base, min(STALE_INTERVALS * iv, MAX_STALE_S))

    def _on_output(self, m, now_s: float) -> None:
        self.modes.state_accepted()
        self.estimation.add(m, now_s)
        if self.estimation.can_estimate:
            self._first_outputs.set()

    def _on_sim_step(self, step: int, outputs: int, now_s: float) -> None:
        """Lockstep with sensors: every output of the vehicle's step ``step`` has been sent."""
        if not self.config.lockstep or not self.estimation.step_complete(outputs):
            return  # real time: the timer serves; incomplete: the vehicle re-sends the step
        state = self.estimation.state_at(step)
        if state is not None:
            self.state = state
        self.clock.on_step(step, state)

    def period_state(self, now_s: float) -> VehicleState | None:
        """The state for a real-time period at monotonic ``now_s``: the newest received, or with
        sensors the estimate at the vehicle's step now."""
        est = self.estimation
        if est is not None:
            k = est.vehicle_step_now(now_s)
            state = None if k is None else est.state_at(k)
            if state is not None:
                self.state = state
        return self.state

    def _on_air_data(self, time_ms: int, velocity_frd) -> None:
        """An air-data output: used in the next period the law runs, with that period's state
        (as simulate() does: the same wind estimate, to the bit, in lockstep)."""
        self._air_pending = (time_ms, velocity_frd)

    def _on_actuator_status(self, positions) -> None:
        self.actuator_positions = positions
        if not self.modes.mode.flying or self.actuation.last is None:
            return
        for name in self.actuation.report(self._step, positions):
            detail = self.actuation.events[-1][1]
            log.warning("%s", detail)
            self.link.send_statustext(f"airship_fc: actuator {name} {self.actuation.failed[name]}"[:50])
            check = self.controller.recheck(self._step, self.wind.wind_ned)
            events = [Event("actuator_failed", detail)]
            if check is not None and not check.feasible:
                events.append(Event("bounds_infeasible", "with the actuators left: " + check.describe()))
                self.link.send_statustext("airship_fc: bounds NOT achievable, best effort")
                log.warning("bound schedule not achievable after the failure: %s", check.describe())
            else:
                self.link.send_statustext("airship_fc: bounds still achievable")
            self._publish_events(events)

    def _on_vehicle_type(self, mav_type: int) -> None:
        """The vehicle's first HEARTBEAT: one that is not an airship is not controlled (no
        setpoint, TRACKING refused) unless ``allow_non_airship``."""
        if mav_type == MAV_TYPE_AIRSHIP or self.config.allow_non_airship:
            return
        why = (f"system {self.link.vehicle_system_id} is MAV_TYPE {mav_type} ({mav_type_name(mav_type)}), "
               "not an airship: not controlled (allow_non_airship to fly it)")
        log.error("vehicle refused: %s", why)
        self.link.send_statustext(f"airship_fc: not an airship (type {mav_type}): no control")
        self._publish_events(self.modes.refuse_vehicle(why))

    # -- missions ---------------------------------------------------------------------------
    def home(self) -> Home | None:
        """The home position: the origin of the NED frame the state is in, where a mission's
        positions are placed. States from global positions are NED about the assembler's home
        (configured, or the vehicle's first fix); local ones (AIRSHIP_STATE, ODOMETRY,
        LOCAL_POSITION_NED) about the vehicle's own origin: configured, or its HOME_POSITION.
        None while unknown — never the first fix for a local state: that is where the airship
        was, not the origin of its frame (a mission uploaded then would be placed about the
        wrong point; it is refused "no home position yet" instead)."""
        st, assembled = self.state, self.link.assembler.home
        if st is not None and st.source.startswith("GLOBAL_POSITION_INT") and assembled is not None:
            return assembled
        if self.config.home is not None:
            return Home(*self.config.home)
        return self.link.vehicle_home

    def _mission_rules(self) -> MissionRules:
        c = self.config
        return MissionRules(c.mission_max_distance_m, 20.0, c.mission_radius_m)

    def _motion_limits(self) -> MotionLimits:
        """The reference's limits: as configured, the accelerations capped at 30 % of what the
        actuators give the airship (the rest is for the wind and the law's corrections)."""
        c = self.config
        limits = MotionLimits(c.mission_speed_m_s, c.mission_accel_m_s2, math.radians(c.mission_yaw_rate_deg_s),
                              math.radians(c.mission_yaw_accel_deg_s2))
        act = self.actuation
        authority = None if act is None else act.actuators.authority(self.config.mission_speed_m_s)
        return authority_limits(limits, self.controller.model.M, authority, 0.3)

    def _accept_mission(self, items) -> None:
        """A complete, checked upload (or none: cleared): its legs replace the mission (raises
        Rejected if they cannot be made); flown from its first item when tracking (re)starts, at
        once if tracking; cleared while flown, the airship holds station where it is."""
        down = float(self.state.y[2]) if self.state is not None else 0.0
        legs = legs_of(items, self.home(), self.mission.rules, rtl_down_m=down) if items else []
        self.mission_flight.load(legs, len(items))
        detail = f"{len(items)} items ({len(legs)} legs)" if items else "cleared"
        log.info("mission %s", "accepted: " + detail if items else detail)
        self._publish_events([Event("mission_uploaded", detail)])
        self.mission_check = None
        self._unchecked_legs = legs if legs and self.actuation is not None else None
        self._check_pending_mission()
        self.link.endpoint.send(self._mission_current())

    def _check_pending_mission(self) -> None:
        """The check of an accepted mission starts from the airship's position: at once, or in
        the first period with a state (an upload before any state is checked then, not never)."""
        if self._unchecked_legs is not None and self.state is not None:
            legs, self._unchecked_legs = self._unchecked_legs, None
            self._check_mission(legs, self.state.y.tolist())

    def _check_mission(self, legs, y: list) -> None:
        """Inverse dynamics along the mission as planned from the airship's position at rest, in
        the estimated wind (which the planned heading faces), with δ̂ expected, allocated to
        the actuators (the failed ones held):
        in a worker thread (a long mission takes seconds, the control loop must not wait), its
        verdict told as STATUSTEXT and event ``mission_check`` — a mission that needs more than
        the actuators give is flown best effort, and the operator knows before it is."""
        limits, wind = self._motion_limits(), self._planning_wind()

        def work():
            traj, times = planned(legs, y[:3], y[5], limits, wind_ned_m_s=wind)
            return self.controller.check_reference(traj, times, wind), times[-1]

        def done(future) -> None:
            try:
                check, duration = future.result()
            except Exception as exc:  # a bug in the check must not pass silently, nor stop the flight
                log.error("mission check failed", exc_info=exc)
                self.internal_errors["mission_check:" + type(exc).__name__] = 1
                return
            self.mission_check = {"feasible": check.feasible, "duration_s": duration, "detail": check.describe()}
            text = "Mission fits the actuators" if check.feasible else "Mission needs more than actuators give"
            (log.info if check.feasible else log.warning)("mission check (%.0f s planned): %s", duration,
                                                          check.describe())
            self.link.send_statustext(text, mav_severity.INFO if check.feasible else mav_severity.WARNING)
            self._publish_events([Event("mission_check", check.describe())])

        # an asyncio future: its callback runs on the event loop, as every other handler here
        asyncio.get_running_loop().run_in_executor(None, work).add_done_callback(done)

    def _set_mission_current(self, seq: int) -> str | None:
        why = self.mission_flight.set_current(seq)
        if why is None:
            self._publish_events([Event("mission_current", f"item {seq} (command)")])
            self.link.endpoint.send(self._mission_current())
        return why

    def _on_reposition(self, lat: float, lon: float, alt: float, frame: int, yaw: float | None,
                       change_mode: bool) -> tuple[int, str | None]:
        """DO_REPOSITION: LOITER's hold point moved to (lat, lon, alt in ``frame``), checked as
        a mission item is; NaN latitude/longitude: where the airship is, NaN altitude: its own."""
        if self.modes.refused is not None:
            return FAILED, "airship_fc: refused: not an airship"
        if self.modes.mode != Mode.LOITER and not change_mode:
            return DENIED, "Reposition: not in LOITER (or set CHANGE_MODE)"
        home, st = self.home(), self.state
        if home is None or st is None:
            return FAILED, "Reposition: no home or no state yet"
        here = ned_to_global(*st.y[:3].tolist(), home)
        lat, lon = (here[0], here[1]) if math.isnan(lat) or math.isnan(lon) else (lat, lon)
        if math.isnan(alt):
            alt, frame = here[2], mavlink_ids.FRAME_GLOBAL
        if not all(map(math.isfinite, (lat, lon, alt))):
            return DENIED, "Reposition refused: position not finite"
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return DENIED, f"Reposition refused: lat {lat:g} lon {lon:g}"
        item = Item(1, frame, mavlink_ids.NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, math.nan, int(round(lat * 1e7)),
                    int(round(lon * 1e7)), float(alt))
        try:
            check_item(item, home, self.mission.rules)
        except Rejected as exc:
            return DENIED, f"Reposition refused: {exc}"
        target = item_position(item, home)
        if self.modes.mode != Mode.LOITER:
            self._on_set_mode(Mode.LOITER)
        self.mission_flight.reposition(target, yaw)
        self._publish_events([Event("reposition", "to NED " + " ".join(f"{v:.1f}" for v in target) + " m")])
        return ACCEPTED, "Reposition to {:.0f} {:.0f} {:.0f} m NED".format(*target)

    def _guided_item(self, item) -> int:
        """A mission item with current = 2 (ArduPilot's guided waypoint, MAVProxy's ``guided``):
        a reposition that switches to LOITER; the MAV_MISSION_RESULT of its check."""
        lat, lon = item.x * 1e-7, item.y * 1e-7
        result, text = self._on_reposition(lat, lon, item.z, item.frame, None, True)
        if text:
            self.link.send_statustext(text[:50])
        return mavlink_ids.MISSION_ACCEPTED if result == ACCEPTED else mavlink_ids.MISSION_DENIED

    def _mission_current(self):
        mf = self.mission_flight
        return messages.mission_current(mf.seq, mf.total, mf.state(), self.modes.mode == Mode.TRACKING)

    def _planning_wind(self):
        """The wind a reference is planned for (a mission's heading faces it): the estimate once
        settled, else — early in a flight — the forecast the scenario's reference was made for
        (``heading_into_wind_ned_m_s``), else the estimate as it is. Planned for still air, or for
        the first noisy air-data sample, a mission started then turns broadside to the real
        wind and is blown away (seen: the stratosphere mission test, upload before the first state)."""
        est, forecast = self.wind.wind_ned, getattr(self._scenario_reference, "wind", None)
        return est if forecast is None or self.wind.settled else forecast

    def _choose_reference(self, k_ref: int, state: VehicleState) -> None:
        """At a tracking (re)start or a mission change: the mission from the vehicle's state,
        a station-keeping hold (LOITER), or the scenario's reference."""
        y = state.y.tolist()
        v_ned = frd_to_ned(y[3], y[4], y[5], state.x[:3].tolist())
        traj = self.mission_flight.reference(self.modes.mode == Mode.LOITER, k_ref * self.dt, y[:3], v_ned, y[5],
                                             self._planning_wind() if self.actuation is not None else None)
        self.controller.reference = self._scenario_reference if traj is None else traj

    def _mission_events(self, events) -> None:
        for kind, seq in events:
            if kind == "reached":
                self.link.endpoint.send(messages.mission_item_reached(seq))
                self.link.send_statustext(f"Reached waypoint #{seq}")
                self._publish_events([Event("mission_item_reached", f"item {seq}")])
            elif kind == "current":
                self.link.endpoint.send(self._mission_current())
            elif kind == "done":
                self.link.send_statustext("Mission complete: holding station")
                self._publish_events([Event("mission_complete", f"last item {seq}")])

    # -- parameters (docs/parameters.md) ----------------------------------------------------
    def _parameter_table(self) -> ParameterTable:
        """The gains of every law and observer (the flying ones retuned live), the bound
        schedule (not while tracking), the failsafe settings."""
        ctrl, groups = self.controller, []
        # (group key, name prefix, law/observer name, its gains, the flying object or None);
        # [gains.observer] is the flying observer's, another one starts from its defaults
        # (in the prefix tables' order: it fixes the parameters' indices)
        sets = [(f"gains.{name}", prefix, name,
                 ctrl.law.gains if name == self.law else gains_from_dict(LAWS[name][1], self.scenario.gains.get(name),
                                                                          f"gains.{name}"),
                 ctrl.law if name == self.law else None) for name, prefix in LAW_PREFIXES.items()]
        sets += [(f"gains.observer.{name}", prefix, name,
                  ctrl.observer.gains if name == self.observer else OBSERVERS[name][1](),
                  ctrl.observer if name == self.observer else None) for name, prefix in OBSERVER_PREFIXES.items()]
        gains = {key: g for key, _, _, g, _ in sets}

        def setter(key, live):
            def apply(new):
                gains[key] = new
                if live is not None:
                    live.retune(new)
            return apply

        for key, prefix, name, g, live in sets:
            groups.append(Group(key, prefix, lambda k=key: gains[k], setter(key, live), gains_fields(name, g)))

        def set_bound(new):
            ctrl.base_bound = ctrl.bound = new

        groups.append(Group("bounds", "BND", lambda: ctrl.base_bound, set_bound, BOUND_FIELDS, in_flight=False))

        def set_service(new):
            self.config = new
            self.modes.failsafe_periods = new.failsafe_periods
            self.modes.bound_recovery_periods = new.bound_recovery_periods
            self.mission.rules = self._mission_rules()

        groups.append(Group("service", "FS", lambda: self.config, set_service, SERVICE_FIELDS))
        groups.append(Group("mission", "MIS", lambda: self.config, set_service, MISSION_FIELDS))

        def set_rates(new: TelemetryRates):
            self.config = dataclasses.replace(self.config, telemetry=dataclasses.replace(
                self.config.telemetry, rates_hz=new.as_dict()))
            if self.telemetry is not None:
                self.telemetry.set_rates(new.as_dict())

        groups.append(Group("telemetry", "TEL", lambda: TelemetryRates.of(self.config.telemetry.rates_hz), set_rates,
                            TELEMETRY_FIELDS))
        if ctrl.limiter is not None:  # a scenario with [limits]: its wrench limits (not while tracking)
            def set_limits(new):
                ctrl.limiter = WrenchLimiter(new, self.dt)

            groups.append(Group("limits", "LIM", lambda: ctrl.limiter.limits, set_limits, LIMIT_FIELDS,
                                in_flight=False, axes=BODY_AXES))
        return ParameterTable(groups)

    def _load_parameters(self) -> None:
        """The values set over MAVLink in earlier runs (``params_file``), applied at start."""
        path = self.config.params_file
        if path is None:
            return
        values = load_parm(path)
        for name, value in values.items():
            try:
                self.parameters.set(name, value)
            except ParamRefused as exc:
                raise ConfigError(f"{path}: {exc}", key="service.params_file") from None  # names the parameter
        self._param_values = dict(values)
        if values:
            log.info("%d parameters loaded from %s", len(values), path)

    def _on_param_set(self, name: str, value: float) -> str:
        """A ground station's PARAM_SET: applied at this period boundary, persisted, an event;
        refused with the reason as event. Returns the STATUSTEXT the link sends after its
        PARAM_VALUE answer (the value in force)."""
        old = self.parameters.value(name)
        try:
            new = self.parameters.set(name, value, tracking=self.modes.mode.flying)
        except ParamRefused as exc:
            log.warning("PARAM_SET refused: %s", exc)
            self.param_refused += 1
            self._publish_events([Event("param_refused", str(exc))])
            return f"{name}: {exc.message}"
        if new != old:
            self._param_values[name] = new
            if self.config.params_file is not None:
                save_parm(self.config.params_file, self._param_values)
        log.info("parameter %s: %g -> %g", name, old, new)
        self._publish_events([Event("param_set", f"{name} {old:g} -> {new:g}")])
        return f"{name} = {new:g}"

    # -- arming ----------------------------------------------------------------------------
    def arming_checks(self, state: VehicleState | None = None) -> list[str]:
        """Why the service may not arm now (empty: it may): what ArduPilot calls pre-arm checks.
        ``state``: this period's (fresh by construction), else the newest received."""
        why = []
        if self.modes.refused is not None:
            why.append("not an airship")
        if not self.link.heard.is_set():
            why.append("no vehicle heard")
        st = state or self.state
        if st is None:
            why.append("no valid state (position fix)")
        elif not self.config.lockstep and self.estimation is None and self.state_interval_s is None:
            # its rate sets when a state is stale: not known from one state (a 2 Hz vehicle
            # would otherwise trip the 0.5 s default before its second state)
            why.append("state rate not known yet (one state)")
        elif state is None and not self.config.lockstep and time.monotonic() - st.received_s > self.stale_after_s:
            why.append(f"state stale ({time.monotonic() - st.received_s:.1f} s old)")
        elif not self.mission_flight.legs:  # a mission starts from the vehicle: no distance to check
            # the scenario's reference where it is now: tracking would start from there
            e1 = st.y - self.controller.reference.evaluate((self._step or 0) * self.dt)[0]
            w0 = np.asarray(self.controller.base_bound.initial)
            far = np.abs(e1[:3]) > ARM_MAX_BOUNDS * w0[:3]
            if far.any():
                why.append(f"vehicle {', '.join(f'{abs(v):.0f} m' for v in e1[:3][far])} from the reference "
                           f"(> {ARM_MAX_BOUNDS:g} x its initial bound)")
            fit = self._reference_fit()
            if fit is not None and not fit.feasible:
                why.append("reference needs more than the actuators give")
        return why

    def _reference_fit(self):
        """Whether the scenario's reference from now on fits the actuators (inverse dynamics,
        the wind estimate, δ̂; core.feasibility) — the necessary condition for its bound schedule
        that can be checked at arming (the full one, flying the schedule, is `airship-fc
        check-bounds`). Computed once per set of failed actuators (~0.3 s for the stratosphere
        scenario's 1000 s), not every period; None without actuators."""
        act = self.actuation
        if act is None:
            return None
        key = tuple(sorted(act.failed))
        if key not in self._fit_cache:
            # the wind estimate, else the forecast the reference was made for (a spline flown
            # into a forecast wind crabs, and does not fit, in still air)
            self._fit_cache[key] = self.controller.recheck(self._step or 0, self._planning_wind(),
                                                           reference=self._scenario_reference)
            log.info("pre-arm: %s", self._fit_cache[key].describe())
        return self._fit_cache[key]

    def _try_auto_arm(self, state: VehicleState | None) -> None:
        failing = self.arming_checks(state)
        if not failing:
            self._auto_arm = False
            self._armed_events(self.modes.arm())
            return
        text = _prearm_text(failing)
        said, when = self._prearm_said
        now = time.monotonic()
        if text != said or now - when >= 5.0:
            self._prearm_said = (text, now)
            log.warning("not arming: %s", "; ".join(failing))
            self.link.send_statustext(text)
            self.arming_log.append([self._step, "PreArm: " + "; ".join(failing)])

    def _armed_events(self, events) -> None:
        for e in events:
            self.arming_log.append([self._step, e.name])
        self._publish_events(events)

    def _on_arm(self, arm: bool, force: bool) -> tuple[int, str | None]:
        """MAV_CMD_COMPONENT_ARM_DISARM: (MAV_RESULT, STATUSTEXT or None). Disarming always
        succeeds; arming only when :meth:`arming_checks` pass, or forced (param2 = 21196, as
        ArduPilot) — never for a refused vehicle."""
        if not arm:
            self._auto_arm = False  # the operator's word stands
            self._armed_events(self.modes.disarm())
            return ACCEPTED, "airship_fc: disarmed"
        failing = self.arming_checks()
        if failing and (not force or self.modes.refused is not None):
            log.warning("arming refused: %s", "; ".join(failing))
            return FAILED, _prearm_text(failing)
        self._auto_arm = False
        self._armed_events(self.modes.arm())
        return ACCEPTED, "airship_fc: armed" + (" (forced)" if failing else "")

    def _on_state_rejected(self) -> None:
        self._publish_events(self.modes.state_rejected())

    def _on_set_mode(self, mode: Mode) -> None:
        if mode == Mode.LOITER and self.modes.mode != Mode.LOITER:
            self.mission_flight.hold_target = None  # LOITER holds where the airship is when it begins
        self._publish_events(self.modes.command(mode))
        if mode == Mode.STANDBY and self.controller.limiter is not None:
            self.controller.limiter.reset()  # no setpoints in standby: the vehicle goes to zero

    def _publish_events(self, events: list[Event]) -> None:
        """Events to the telemetry; failsafes and bound re-arms also to the ground station as
        STATUSTEXT (as ArduPilot's "Failsafe: ..."), at most one per kind a second."""
        if self.telemetry is not None and events:
            self.telemetry.events(self._step, events)
        for e in events:
            said = STATUSTEXT_EVENTS.get(e.name)
            if said is None:
                continue
            now = time.monotonic()
            if now - self._event_said.get(e.name, -1e9) >= 1.0:
                self._event_said[e.name] = now
                self.link.send_statustext(f"{said[0]}{e.detail}"[:50], said[1])

    # -- one control period ----------------------------------------------------------------
    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def serve(self, k_ref: int, state: VehicleState | None, events: list[Event], send: bool = True) -> None:
        """The control period of reference step ``k_ref`` (the clock decided it is due), with
        ``state`` (None: no fresh one) and the mode machine's ``events`` of this period; the
        current mode's setpoint is sent unless ``send`` is false (standby in real time) or the
        service is disarmed in real time (in lockstep a disarmed period answers valid_mask 0)."""
        # the clock stamped the machine with the period's step before its decision; the real-time
        # one may have moved the mission offset since (a restart): the step served is this
        self._step = self.modes.period_step = k_ref
        if self.telemetry is not None:  # what this period publishes and logs carries its log time
            self.telemetry.publisher.period_now = self.log_period
        self._publish_events(events)
        self.mission.tick(time.monotonic())
        if self._unchecked_legs is not None:
            self._check_pending_mission()
        if not self.modes.armed and self._auto_arm:
            self._try_auto_arm(state)  # None: the checks say why not (no state, stale)
        if send and (self.modes.sends or self.config.lockstep):
            c0 = time.perf_counter()
            try:
                tau, mask = self._output(k_ref, state)
            except Exception as exc:  # a bug on the control path: the safe setpoint, failsafe, said loudly
                tau, mask = self._internal_error(exc)
            self.send_setpoint(k_ref, tau, mask)
            if state is not None and self.estimation is None:  # with sensors the state is made per period
                self.latency.add(time.monotonic() - state.received_s)
            if self._stepped:  # the step's consequences, once its setpoint is on its way
                try:
                    self._stepped_bookkeeping(k_ref, state, tau)
                except Exception as exc:  # a bug: as on the control path (failsafe from the next period)
                    self._internal_error(exc)
            if self.estimation is not None and state is not None:
                # what the vehicle applies from the state's step on (and δ̂ if the law ran)
                self.estimation.applied(state.step, tau, self.controller.delta_hat if self._stepped else None,
                                        self.wind.wind_ned)
            self.compute.add(time.perf_counter() - c0)
        self._after_step(k_ref)

    def _internal_error(self, exc: Exception) -> tuple[np.ndarray, int]:
        """The control path raised: counted by kind (the summary's ``internal_errors``), logged
        with its traceback and told the operator once per kind, FAILSAFE (COMMAND_FAULT); what is
        sent is the failsafe's setpoint — zero, at the slew rate — so a lockstep vehicle is
        answered and the airship is not left holding the last wrench."""
        key = type(exc).__name__
        if key not in self.internal_errors:
            log.error("internal error on the control path (failsafe; counted as %s)", key, exc_info=exc)
            self.link.send_statustext(f"airship_fc: internal error {key}: failsafe"[:50])
        self.internal_errors[key] = self.internal_errors.get(key, 0) + 1
        self._stepped = False
        self._publish_events(self.modes.internal_fault(f"internal error {key}: {exc}"[:200]))
        lim = self.controller.limiter
        return (np.zeros(6) if lim is None else np.array(lim.apply(_ZERO))), ALL_AXES_VALID

    def _output(self, k_ref: int, state: VehicleState | None) -> tuple[np.ndarray, int]:
        """What the current mode sends for reference step ``k_ref``: (wrench, valid mask)."""
        mode = self.modes.mode
        if not self.modes.armed:
            return np.zeros(6), 0  # disarmed: nothing commanded (in lockstep valid_mask 0 keeps the clock going)
        if mode == Mode.FAILSAFE:
            lim = self.controller.limiter  # down to zero, no faster than the actuators' slew rate
            return (np.zeros(6) if lim is None else np.array(lim.apply(_ZERO))), ALL_AXES_VALID
        if mode == Mode.STANDBY or state is None:
            return np.zeros(6), 0
        return self._track(k_ref, state)

    def _track(self, k_ref: int, state: VehicleState) -> tuple[np.ndarray, int]:
        ctrl = self.controller
        if self.modes.restart:
            self._choose_reference(k_ref, state)
            ctrl.start_tracking(k_ref, state.y)
            self.modes.tracking_started()
        elif (self.mission_flight.changed and self.modes.mode == Mode.TRACKING) or \
                (self.mission_flight.replan_hold and self.modes.mode == Mode.LOITER):  # new mission, item, hold point
            self._choose_reference(k_ref, state)
            e1 = state.y - ctrl.reference.evaluate(k_ref * self.dt)[0]
            e1[3:] = wrap_angle(e1[3:])
            ctrl.rearm_bound(k_ref, e1)
        try:
            air = None
            if self.actuation is not None:
                if self._air_pending is not None:
                    self.wind.add(self._air_pending[0], state.y, state.x, self._air_pending[1])
                    self._air_pending = None
                air = self.wind.air_frd(state.y, state.x)
            tau = ctrl.step(k_ref, state.y, state.x, air)
        except InvalidStateError:
            self._publish_events(self.modes.controller_refused_state())
            return np.zeros(6), ALL_AXES_VALID
        self._stepped = True
        return tau, ALL_AXES_VALID

    def _stepped_bookkeeping(self, k_ref: int, state: VehicleState, tau: np.ndarray) -> None:
        """After a period's setpoint is sent: the mission's progress, the mode machine's verdict
        on the step (a violation, saturation, a command fault: in force from the next period),
        the flight record. Nothing here changes the setpoint just sent, so the vehicle does not
        wait for it."""
        ctrl = self.controller
        ctx = ctrl.ctx
        self._mission_events(self.mission_flight.update(ctx.t, state.y[:3].tolist()))
        events, rearm = self.modes.step(StepOutcome(ctx.t, ctx.violation, ctx.normalized_error, ctx.saturated,
                                                    ctx.command_fault))
        if rearm:
            ctrl.rearm_bound(k_ref + 1, ctx.e1)
        self._publish_events(events)
        if self.record is not None:
            self.record.add(step=k_ref, t=ctx.t, y=state.y.copy(), x=state.x.copy(), y_ref=ctx.ref[0].copy(),
                            y_ref_dot=ctx.ref[1].copy(), e1=ctx.e1.copy(), e2=ctx.e2.copy(), varpi=ctx.varpi.copy(),
                            wrench=tau.copy(), delta_hat=ctrl.delta_hat.copy(), violation=ctx.violation,
                            mode=int(self.modes.mode),
                            **({} if self.actuation is None else {
                                "commands": self.actuation.commands.copy(), "demand": ctx.demand.copy(),
                                "unmet": bool(self.actuation.unmet)}))

    def send_setpoint(self, step: int, tau: np.ndarray, mask: int) -> None:
        if not all(math.isfinite(v) for v in tau):  # never: the controller guarantees it; still, never send it
            tau, mask = np.zeros(6), ALL_AXES_VALID
            self.modes.command_fault()
        self.last_setpoint = (step, tau, mask)
        act = self.actuation
        if act is None:
            self.link.send_setpoint(step, self.dt, tau, mask)
        elif self.send_actuators:  # tracking: the allocation's commands; otherwise neutral (no thrust)
            commands = act.commands if self._stepped else np.zeros(act.actuators.n_commands)
            self.link.send_actuator_setpoint(step, self.dt, commands, axes_mask(act.unmet) if self._stepped else 0)
        else:  # the vehicle allocates: it gets the law's wrench
            self.link.send_setpoint(step, self.dt, self.controller.ctx.demand if self._stepped else tau, mask)

    def _after_step(self, step: int) -> None:
        self.steps_done += 1
        if self.modes.mode != self._mode_sent:
            self._mode_sent = self.modes.mode
            self.link.endpoint.send(self.link.current_mode())
        for mid, (interval, _) in self.link.streams.items():
            if interval is not None and self.steps_done % max(1, round(interval / self.dt)) == 0:
                self._send_stream(mid, step)
        if self.telemetry is not None:
            ctrl, sp = self.controller, self.last_setpoint
            act = None
            if self.actuation is not None and self._stepped:
                act = (ctrl.ctx.demand, self.actuation.commands, self.actuator_positions)
            self.telemetry.period(step, self.steps_done, self.state, ctrl.ctx if self._stepped else None,
                                  ctrl.delta_hat, None if sp is None else (sp[1], sp[2], ctrl.ctx.saturated, act),
                                  self._status)
        self._stepped = False
        if self.n_steps is not None and self.steps_done >= self.n_steps:
            self._stop.set()

    # -- what it reports -------------------------------------------------------------------
    def _send_stream(self, mid: int, step: int) -> None:
        if mid == mavlink_ids.AIRSHIP_CONTROL_STATUS:
            self._send_status(step)
        elif mid == mavlink_ids.MISSION_CURRENT:
            self.link.endpoint.send(self._mission_current())
        elif mid == mavlink_ids.CURRENT_MODE:
            self.link.endpoint.send(self.link.current_mode())
        else:  # SYS_STATUS: arming readiness (QGroundControl's), the state estimate's health
            st = self.state
            fresh = st is not None and (self.config.lockstep or time.monotonic() - st.received_s <= self.stale_after_s)
            self.link.endpoint.send(messages.service_sys_status(not self.arming_checks(), fresh))

    def _send_status(self, step: int) -> None:
        ctx, ctrl = self.controller.ctx, self.controller
        have = self.modes.mode.flying and getattr(ctx, "e1", None) is not None
        age = time.monotonic() - self.state.received_s if self.state is not None else None
        self.link.send_status(step, self.dt, self.modes.mode, self.modes.flags, Law.of(self.law),
                              ctx.e1 if have else _ZERO, ctx.varpi if have else _ZERO,
                              ctx.normalized_error if have else 0.0, ctrl.delta_hat if have else _ZERO,
                              self.clock.overruns, self.link.frames_rejected, age,
                              *self._actuator_masks(have))

    def _actuator_masks(self, tracking: bool) -> tuple[int, int]:
        act = self.actuation
        if act is None:
            return 0, 0
        failed = sum(1 << i for i, n in enumerate(act.actuators.names) if n in act.failed)
        return (axes_mask(act.unmet) if tracking else 0), failed

    def _status(self) -> dict:
        st, tel = self.state, self.telemetry.publisher
        jit, comp = self.jitter.recent_percentile(99), self.compute.recent_percentile(99)
        return payloads.status(
            mode=self.modes.mode.label, failsafe_flags=self.modes.flags.labels(), law=self.law,
            observer=self.observer, lockstep=self.config.lockstep, control_rate_hz=1.0 / self.dt,
            periods=self.steps_done, overruns=self.clock.overruns,
            period_jitter_p99_ms=None if jit is None else 1e3 * jit, compute_p99_ms=None if comp is None else 1e3 * comp,
            state_source=st.source if st is not None else None,
            state_age_s=time.monotonic() - st.received_s if st is not None else None,
            frames_received=sum(self.link.endpoint.received.values()), frames_rejected=self.link.frames_rejected,
            frames_rejected_by_reason=self.link.rejected_by_reason(), saturated_periods=self.saturated_periods,
            telemetry_published=tel.published, telemetry_dropped=tel.dropped,
            **({} if self.modes.refused is None else {"note": self.modes.refused}),
            **({} if self.actuation is None else {"actuators_failed": dict(self.actuation.failed),
                                                  "allocation_unmet_periods": self.actuation.unmet_periods}))

    @property
    def saturated_periods(self) -> int:
        lim = self.controller.limiter
        return 0 if lim is None else lim.saturated_periods

    def summary(self) -> dict:
        ep = self.link.endpoint
        return {
            "law": self.law, "observer": self.observer, "scenario": self.scenario.name,
            "control_rate_hz": 1.0 / self.dt, "physics_rate_hz": self.scenario.physics_rate_hz,
            "lockstep": self.config.lockstep, "timer": self.clock.timer_kind, "scheduling": self.scheduling,
            "gc": self.gc.summary(), "steps": self.steps_done,
            "overruns": self.clock.overruns,
            "overrun_times_s": [round(k * self.dt, 3) for k in self.clock.overrun_ticks],
            "mode": self.modes.mode.label, "armed": self.modes.armed, "arming": list(self.arming_log),
            "vehicle_refused": self.modes.refused,
            "parameters": {"count": len(self.parameters), "set": dict(self._param_values),
                           "ftp_answered": self.link.ftp_answered,
                           "refused": self.param_refused, "file": self.config.params_file},
            "mission": {"items": len(self.mission.items), "legs": len(self.mission_flight.legs),
                        "check": self.mission_check,
                        "uploads": self.mission.uploads, "uploads_rejected": self.mission.rejected,
                        "upload_timeouts": self.mission.timeouts, "requests_resent": self.mission.resent,
                        "items_dropped": self.mission.dropped, "downloads": self.mission.downloads,
                        "reached": list(self.mission_flight.reached), "current": self.mission_flight.seq,
                        "state": self.mission_flight.state()},
            "frames_received_by_type": dict(sorted(self.link.endpoint.received.items())),
            "frames_rejected": self.link.frames_rejected,
            "rejected_by_reason": self.link.rejected_by_reason(),
            "unknown_messages": sum(ep.unknown.values()),  # well-formed, of ids this dialect lacks
            "signing": signing_counters(ep.mav),
            "failsafe_events": list(self.modes.history),
            "failsafe_event_steps": list(self.modes.history_steps),
            "bound_rearms": self.modes.rearms,
            "internal_errors": dict(self.internal_errors),
            "saturated_periods": self.saturated_periods,
            "period_jitter": self.jitter.summary_ms(), "state_to_setpoint_latency": self.latency.summary_ms(),
            "compute": self.compute.summary_ms(),
            "telemetry": None if self.telemetry is None else {
                "published": self.telemetry.publisher.published, "dropped": self.telemetry.publisher.dropped,
                "errors": self.telemetry.publisher.errors, "log": self.config.telemetry.log,
                **self._log_summary()},
            "state_source": self.state.source if self.state else None,
            "state_interval_ms": None if self.state_interval_s is None else round(1e3 * self.state_interval_s, 3),
            "stale_after_s": self.stale_after_s,
            "estimator": None if self.estimation is None else self.estimation.summary(),
            "vehicle_state_messages_not_used": dict(self.link.not_used),
            "actuators": None if self.actuation is None else {
                "setpoint": "actuators" if self.send_actuators else "wrench",
                "commands": list(self.actuation.actuators.command_names),
                "failed": dict(self.actuation.failed),
                "events": [[k * self.dt, text] for k, text in self.actuation.events],
                "allocation_periods": self.actuation.periods,
                "allocation_unmet_periods": self.actuation.unmet_periods,
                "bound_time_held_s": None if self.controller.governor is None else self.controller.governor.held_s,
                "bound_rearms_by_governor": None if self.controller.governor is None else self.controller.governor.rearms,
                "wind_estimate_ned_m_s": self.wind.wind_ned},
        }

    def _log_summary(self) -> dict:
        w = None if self.telemetry is None else self.telemetry.publisher.log
        if w is None:
            return {}
        return {"log_files": [str(f) for f in w.files], "log_messages": w.messages,
                "log_deleted_files": list(w.deleted_files), "log_frames_decimated": dict(w.decimated)}

    def _log_metadata(self) -> dict:
        from airship_fc import __version__

        c = self.config
        return {"writer": "airship-fc run", "version": __version__, "law": self.law, "observer": self.observer,
                "scenario": c.scenario or "paper", "lockstep": str(bool(c.lockstep)), "connection": c.connection,
                "control_rate_hz": f"{1 / self.dt:g}"}

    def _log_attachments(self) -> dict:
        out = {}
        for name, path in (("scenario.toml", self.config.scenario), ("params.txt", self.config.params_file)):
            if path and Path(path).is_file():
                out[name] = ("text/plain", Path(path).read_bytes())
        return out

    # -- lifecycle -------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    async def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            self.link.send_heartbeat(self.modes.mode, self.modes.armed)
            self.mission.tick(time.monotonic())  # transfers time out even while no period is served
            try:
                await asyncio.wait_for(self._stop.wait(), 1.0)
            except asyncio.TimeoutError:
                pass

    async def run(self) -> None:
        try:
            tel = self.config.telemetry
            if tel.enabled or tel.log:
                publisher = TelemetryPublisher(tel, period_ns=round(self.dt * 1e9), log_metadata=self._log_metadata(),
                                               log_attachments=self._log_attachments(), log_streams=PERIODIC_STREAMS)
                self.telemetry = TelemetryOut(publisher, tel.rates_hz, self.dt, self.observer)
                if publisher.log is not None:
                    self.link.endpoint.frame_sink = publisher.offer_frame
            await self._run()
        finally:
            self.gc.close()
            if self.telemetry is not None:
                self.telemetry.publisher.close()

    async def _run(self) -> None:
        endpoint = self.link.endpoint
        await endpoint.open()
        host, port = endpoint.local_address
        log.info("%s open on %s:%s, law %s, observer %s, %s", self.config.connection, host, port, self.law,
                 self.observer, "lockstep" if self.config.lockstep else f"{1 / self.dt:g} Hz real time")
        tasks = [asyncio.create_task(self._heartbeat_loop())]
        try:
            try:
                await asyncio.wait_for(self.link.heard.wait(), self.config.connect_timeout_s)
            except asyncio.TimeoutError:
                hint = " (nothing listens there: connection refused)" if "ConnectionRefusedError" in endpoint.send_errors \
                    else ""
                raise LinkError(f"no MAVLink vehicle heard on {self.config.connection} within "
                                f"{self.config.connect_timeout_s:g} s{hint}") from None
            if self.estimation is not None and not self.config.lockstep:
                # real time: the periods start with the first estimate, not in a stale failsafe
                try:
                    await asyncio.wait_for(self._first_outputs.wait(), self.config.connect_timeout_s)
                except asyncio.TimeoutError:
                    raise LinkError(f"the vehicle sent no GNSS and AHRS output (LOCAL_POSITION_NED and ATTITUDE) "
                                    f"within {self.config.connect_timeout_s:g} s") from None
            self.link.send_statustext(messages.controller_banner(self.law, self.observer))
            self.scheduling = prepare_loop(self.config.realtime_priority, "airship-fc run")
            self.gc.reset()  # count only the collections in flight, not prepare_loop's own
            tasks.append(asyncio.create_task(self.clock.run(self._stop)))
            await self._stop.wait()
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            endpoint.close()
            if self.record is not None:
                self.record.save(self.config.record, self.summary())


async def _start_sitl(config: ServiceConfig):
    """``--sitl``: the built-in SITL airship (``airship-sitl``) as a child process listening
    where the service connects; returns it once it listens (its stderr passed through)."""
    url = parse_url(config.connection)
    cmd = [sys.executable, "-m", "sitl.vehicle", "--listen", f"udpin:{url.host}:{url.port}"]
    cmd += ["--scenario", config.scenario] if config.scenario else []
    cmd += ["--lockstep"] if config.lockstep else []
    cmd += ["--rate", repr(config.rate_hz)] if config.rate_hz is not None else []
    proc = await asyncio.create_subprocess_exec(*cmd, stderr=asyncio.subprocess.PIPE)
    seen = []
    while True:
        try:
            line = await asyncio.wait_for(proc.stderr.readline(), 30.0)
        except asyncio.TimeoutError:
            line = b""
        if not line:
            proc.kill()
            await proc.wait()
            raise LinkError(f"the SITL did not start: {b''.join(seen).decode(errors='replace').strip()}")
        seen.append(line)
        sys.stderr.write(line.decode(errors="replace"))
        if b"listening on" in line:
            break

    async def forward() -> None:
        async for out in proc.stderr:
            sys.stderr.write(out.decode(errors="replace"))

    return proc, asyncio.create_task(forward())


async def serve(config: ServiceConfig, with_sitl: bool = False) -> dict:
    """Run the service until its duration ends or SIGINT/SIGTERM; returns its summary."""
    service = ControlService(config, load_scenario(config.scenario))
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, service.stop)
    sitl = await _start_sitl(config) if with_sitl else None
    try:
        await service.run()
    finally:
        if sitl is not None:
            proc, forward = sitl
            if proc.returncode is None:
                proc.terminate()
            await proc.wait()
            await forward
    return service.summary()


def run_main(args) -> int:
    config = config_from_args(args)
    summary = asyncio.run(serve(config, with_sitl=args.sitl))
    print(json.dumps(summary, indent=2))
    return 0
