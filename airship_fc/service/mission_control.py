"""What a mission does to the flight: the uploads the mission microservice accepts become legs
(:class:`~airship_fc.service.mission_flight.MissionFlight`), checked against the actuators off
the event loop; the current item, DO_REPOSITION and guided items move what is flown; the
reference a (re)start flies is chosen here; the items reached are told (MISSION_ITEM_REACHED,
MISSION_CURRENT, STATUSTEXT, events). docs/mavlink.md, "Missions".
"""

from __future__ import annotations

import functools
import logging
import math
from typing import Callable

from airship_fc.core.kinematics import frd_to_ned
from airship_fc.core.mission import MotionLimits, authority_limits, planned
from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import MAV_RESULT_ACCEPTED as ACCEPTED
from airship_fc.mavlink.enums import MAV_RESULT_DENIED as DENIED
from airship_fc.mavlink.enums import MAV_RESULT_FAILED as FAILED
from airship_fc.mavlink.enums import MESSAGE_IDS as mavlink_ids
from airship_fc.mavlink.enums import SEVERITY as mav_severity
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.state import VehicleState, ned_to_global
from airship_fc.service.background import run_off_loop
from airship_fc.service.mission_flight import MissionFlight
from airship_fc.service.mission_items import (
    Item,
    MissionRules,
    Rejected,
    check_item,
    first_flown,
    item_position,
    legs_of,
)
from airship_fc.service.modes import Event, ModeMachine
from airship_fc.service.settings import Settings
from airship_fc.service.vehicle_state import VehicleStateIntake

log = logging.getLogger(__name__)
#: the reference's accelerations are capped at this share of what the actuators give the
#: airship (the rest is for the wind and the law's corrections)
AUTHORITY_SHARE = 0.3


def mission_rules(settings: Settings) -> MissionRules:
    c = settings.current
    return MissionRules(max_distance_m=c.mission_max_distance_m, default_radius_m=c.mission_radius_m,
                        home_item=c.mission_home_item)


class MissionControl:
    """The mission flown, between the microservice and the controller. ``send`` sends a
    message, ``say(text, severity)`` a STATUSTEXT, ``publish(events)`` tells events;
    ``set_mode(mode)`` is the operator's mode request (a reposition outside LOITER asks it);
    ``wind`` the controller's wind estimate; ``failed_job(exc)`` counts a check that raised."""

    def __init__(self, settings: Settings, controller, intake: VehicleStateIntake, modes: ModeMachine, wind,
                 send: Callable, say: Callable, publish: Callable, set_mode: Callable[[Mode], None],
                 failed_job: Callable[[BaseException], None]):
        self.settings, self.controller, self.intake, self.modes, self.wind = settings, controller, intake, modes, wind
        self.send, self.say, self.publish, self.set_mode, self.failed_job = send, say, publish, set_mode, failed_job
        self.dt = controller.dt
        self.scenario_reference = controller.reference
        self.flight = MissionFlight(self.motion_limits)
        self.check: dict | None = None  # the last uploaded mission's feasibility check
        self._unchecked = None  # an accepted mission not yet checked: no state when it came

    @property
    def rules(self) -> MissionRules:
        return mission_rules(self.settings)

    def motion_limits(self) -> MotionLimits:
        """The reference's limits: as configured, the accelerations capped at
        :data:`AUTHORITY_SHARE` of what the actuators give the airship."""
        c = self.settings.current
        limits = MotionLimits(c.mission_speed_m_s, c.mission_accel_m_s2, math.radians(c.mission_yaw_rate_deg_s),
                              math.radians(c.mission_yaw_accel_deg_s2))
        act = self.controller.actuation
        authority = None if act is None else act.actuators.authority(c.mission_speed_m_s)
        return authority_limits(limits, self.controller.model.M, authority, AUTHORITY_SHARE)

    def planning_wind(self):
        """The wind a reference is planned for (a mission's heading faces it): the estimate once
        settled, else — early in a flight — the forecast the scenario's reference was made for
        (``heading_into_wind_ned_m_s``), else the estimate as it is. Planned for still air, or for
        the first noisy air-data sample, a mission started then turns broadside to the real
        wind and is blown away (seen: the stratosphere mission test, upload before the first state)."""
        est, forecast = self.wind.wind_ned, getattr(self.scenario_reference, "wind", None)
        return est if forecast is None or self.wind.settled else forecast

    # -- what the microservice hands on -----------------------------------------------------
    def accept(self, items) -> None:
        """A complete, checked upload (or none: cleared): its legs replace the mission (raises
        Rejected if they cannot be made); flown from its first item when tracking (re)starts, at
        once if tracking; cleared while flown, the airship holds station where it is."""
        st = self.intake.state
        down = float(st.y[2]) if st is not None else 0.0
        legs = legs_of(items, self.intake.home(), self.rules, rtl_down_m=down) if items else []
        self.flight.load(legs, len(items), first_flown(items, self.intake.home(), self.rules))
        detail = f"{len(items)} items ({len(legs)} legs)" if items else "cleared"
        log.info("mission %s", "accepted: " + detail if items else detail)
        self.publish([Event("mission_uploaded", detail)])
        self.check = None
        self._unchecked = legs if legs and self.controller.actuation is not None else None
        self.period()
        self.send(self.current_message())

    def set_current(self, seq: int) -> str | None:
        why = self.flight.set_current(seq)
        if why is None:
            self.publish([Event("mission_current", f"item {seq} (command)")])
            self.send(self.current_message())
        return why

    def guided(self, item: Item) -> int:
        """A mission item with current = 2 (ArduPilot's guided waypoint, MAVProxy's ``guided``):
        a reposition that switches to LOITER; the MAV_MISSION_RESULT of its check."""
        result, text = self.reposition(item.x * 1e-7, item.y * 1e-7, item.z, item.frame, None, True)
        if text:
            self.say(text[:50])
        return mavlink_ids.MISSION_ACCEPTED if result == ACCEPTED else mavlink_ids.MISSION_DENIED

    def reposition(self, lat: float, lon: float, alt: float, frame: int, yaw: float | None,
                   change_mode: bool) -> tuple[int, str | None]:
        """DO_REPOSITION: LOITER's hold point moved to (lat, lon, alt in ``frame``), checked as
        a mission item is; NaN latitude/longitude: where the airship is, NaN altitude: its own."""
        if self.modes.refused is not None:
            return FAILED, "airship_fc: refused: not an airship"
        if self.modes.mode != Mode.LOITER and not change_mode:
            return DENIED, "Reposition: not in LOITER (or set CHANGE_MODE)"
        home, st = self.intake.home(), self.intake.state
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
            check_item(item, home, self.rules)
        except Rejected as exc:
            return DENIED, f"Reposition refused: {exc}"
        target = item_position(item, home)
        if self.modes.mode != Mode.LOITER:
            self.set_mode(Mode.LOITER)
        self.modes.returning = False  # a hold point of its own (return_home marks its own)
        self.flight.reposition(target, yaw)
        self.publish([Event("reposition", "to NED " + " ".join(f"{v:.1f}" for v in target) + " m")])
        return ACCEPTED, "Reposition to {:.0f} {:.0f} {:.0f} m NED".format(*target)

    def return_home(self) -> tuple[int, str | None]:
        """Return to launch (MAVSDK's ``return_to_launch``, PX4's AUTO.RTL, Blimp's RTL,
        MAV_CMD_NAV_RETURN_TO_LAUNCH): a reposition over home at the altitude the airship has (an
        airship holds station there: nothing to land on at 19 km), the mode shown as Return until
        another mode or hold point is asked for."""
        home = self.intake.home()
        if home is None:
            return FAILED, "Return: no home position yet"
        result, text = self.reposition(home.lat_deg, home.lon_deg, math.nan, mavlink_ids.FRAME_GLOBAL, None, True)
        if result == ACCEPTED:
            self.modes.returning = True
            text = "Return to home: " + (text or "")
        return result, text

    def current_message(self):
        mf = self.flight
        return messages.mission_current(mf.seq, mf.total, mf.state(), self.modes.mode == Mode.TRACKING)

    # -- what the flight modes ask ------------------------------------------------------------
    def replan_due(self) -> bool:
        """A new mission, item or hold point waits for the mode flying now."""
        mode = self.modes.mode
        return (self.flight.changed and mode == Mode.TRACKING) or (self.flight.replan_hold and mode == Mode.LOITER)

    def choose_reference(self, k_ref: int, state: VehicleState) -> None:
        """At a tracking (re)start or a mission change: the mission from the vehicle's state,
        a station-keeping hold (LOITER), or the scenario's reference."""
        y = state.y.tolist()
        v_ned = frd_to_ned(y[3], y[4], y[5], state.x[:3].tolist())
        wind = self.planning_wind() if self.controller.actuation is not None else None
        traj = self.flight.reference(self.modes.mode == Mode.LOITER, k_ref * self.dt, y[:3], v_ned, y[5], wind)
        self.controller.reference = self.scenario_reference if traj is None else traj

    def stepped(self, t_s: float, state: VehicleState) -> None:
        """After a period the law ran: the mission's progress told."""
        for kind, seq in self.flight.update(t_s, state.y[:3].tolist()):
            if kind == "reached":
                self.send(messages.mission_item_reached(seq))
                self.say(f"Reached waypoint #{seq}")
                self.publish([Event("mission_item_reached", f"item {seq}")])
            elif kind == "current":
                self.send(self.current_message())
            elif kind == "done":
                self.say("Mission complete: holding station")
                self.send(self.current_message())  # MISSION_STATE_COMPLETE at once (MAVSDK's is_mission_finished)
                self.publish([Event("mission_complete", f"last item {seq}")])

    def period(self) -> None:
        """The check of an accepted mission starts from the airship's position: at once, or in
        the first period with a state (an upload before any state is checked then, not never)."""
        st = self.intake.state
        if self._unchecked is not None and st is not None:
            legs, self._unchecked = self._unchecked, None
            self._check(legs, st.y.tolist())

    def _check(self, legs, y: list) -> None:
        """Inverse dynamics along the mission as planned from the airship's position at rest, in
        the estimated wind (which the planned heading faces), with δ̂ expected, allocated to
        the actuators (the failed ones held), off the event loop (a long mission takes seconds):
        its verdict told as STATUSTEXT and event ``mission_check`` — a mission that needs more
        than the actuators give is flown best effort, and the operator knows before it is."""
        limits, wind = self.motion_limits(), self.planning_wind()
        job = functools.partial(_plan_and_check, self.controller.reference_checker(wind), legs, list(y[:3]), y[5],
                                limits, wind)

        def done(result) -> None:
            check, duration = result
            self.check = {"feasible": check.feasible, "duration_s": duration, "detail": check.describe()}
            text = "Mission fits the actuators" if check.feasible else "Mission needs more than actuators give"
            (log.info if check.feasible else log.warning)("mission check (%.0f s planned): %s", duration,
                                                          check.describe())
            self.say(text, mav_severity.INFO if check.feasible else mav_severity.WARNING)
            self.publish([Event("mission_check", check.describe())])

        run_off_loop(job, done, self.failed_job)

    def report(self, protocol) -> dict:
        mf = self.flight
        return {"items": len(protocol.items), "legs": len(mf.legs), "check": self.check,
                "uploads": protocol.uploads, "uploads_rejected": protocol.rejected,
                "upload_timeouts": protocol.timeouts, "requests_resent": protocol.resent,
                "items_dropped": protocol.dropped, "downloads": protocol.downloads,
                "reached": list(mf.reached), "current": mf.seq, "state": mf.state()}


def _plan_and_check(checker, legs, position, yaw: float, limits, wind):
    """The mission check's work, a function of its arguments (they pickle: it runs in another
    process): the mission planned from ``position``, ``yaw``, checked; (the check, its duration s)."""
    traj, times = planned(legs, position, yaw, limits, wind_ned_m_s=wind)
    return checker(traj, times), times[-1]
