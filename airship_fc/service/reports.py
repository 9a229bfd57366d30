"""What the service says of its flight, made from each part's own state: the status it streams
(AIRSHIP_CONTROL_STATUS, SYS_STATUS, the telemetry's ``status`` topic) and the controller's
part of the summary. The summary itself is assembled by the service from each part's
``report()``; nothing here changes what is flown.
"""

from __future__ import annotations

import time

from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import Law
from airship_fc.mavlink.messages import axes_mask
from airship_fc.telemetry import payloads

_ZERO = (0.0,) * 6


def saturated_periods(controller) -> int:
    lim = controller.limiter
    return 0 if lim is None else lim.saturated_periods


class StatusReport:
    """The status of the running service, read from its parts when a message is due."""

    def __init__(self, law: str, observer: str, dt: float, lockstep: bool, controller, modes, events, pacing, link,
                 intake, arming, stats):
        self.law, self.observer, self.dt, self.lockstep = law, observer, dt, lockstep
        self.controller, self.modes, self.events, self.pacing = controller, modes, events, pacing
        self.link, self.intake, self.arming, self.stats = link, intake, arming, stats

    def _actuator_masks(self, tracking: bool) -> tuple[int, int]:
        act = self.controller.actuation
        if act is None:
            return 0, 0
        failed = sum(1 << i for i, n in enumerate(act.actuators.names) if n in act.failed)
        return (axes_mask(act.unmet) if tracking else 0), failed

    def control_status(self):
        """AIRSHIP_CONTROL_STATUS of the period being served."""
        ctrl, modes = self.controller, self.modes
        ctx = ctrl.ctx
        have = modes.mode.flying and getattr(ctx, "e1", None) is not None
        return messages.control_status(self.events.step, self.dt, modes.mode, modes.flags, Law.of(self.law),
                                       ctx.e1 if have else _ZERO, ctx.varpi if have else _ZERO,
                                       ctx.normalized_error if have else 0.0, ctrl.delta_hat if have else _ZERO,
                                       self.pacing.overruns, self.link.frames_rejected,
                                       self.intake.age_s(time.monotonic()), *self._actuator_masks(have))

    def sys_status(self):
        """SYS_STATUS, as the vehicle's autopilot: arming readiness (QGroundControl's), the state
        estimate's health, the airframe's sensors it flies on — the system's one SYS_STATUS. A
        companion sends none (the vehicle's autopilot's is the system's: MAVSDK reads health from
        any component's, two would contradict each other)."""
        if self.link.role != "autopilot":
            return None
        return messages.service_sys_status(not self.arming.failures(), self.intake.fresh(time.monotonic()), True)

    def telemetry_status(self, publisher) -> dict:
        """The ``status`` topic's sample (``publisher`` the telemetry's)."""
        st, stats, modes, link = self.intake.state, self.stats, self.modes, self.link
        jit, comp = stats.jitter.recent_percentile(99), stats.compute.recent_percentile(99)
        act = self.controller.actuation
        return payloads.status(
            mode=modes.mode.label, failsafe_flags=modes.flags.labels(), law=self.law,
            observer=self.observer, lockstep=self.lockstep, control_rate_hz=1.0 / self.dt,
            periods=stats.periods, overruns=self.pacing.overruns,
            period_jitter_p99_ms=None if jit is None else 1e3 * jit, compute_p99_ms=None if comp is None else 1e3 * comp,
            state_source=st.source if st is not None else None,
            state_age_s=self.intake.age_s(time.monotonic()),
            frames_received=sum(link.endpoint.received.values()), frames_rejected=link.frames_rejected,
            frames_rejected_by_reason=link.rejected_by_reason(), saturated_periods=saturated_periods(self.controller),
            telemetry_published=publisher.published, telemetry_dropped=publisher.dropped,
            **({} if modes.refused is None else {"note": modes.refused}),
            **({} if act is None else {"actuators_failed": dict(act.failed),
                                       "allocation_unmet_periods": act.unmet_periods}))


def controller_report(controller, send_actuators: bool, wind, monitor: dict) -> dict:
    """The controller's part of the summary: saturation, the mpc law's plans (their solve
    times), and with actuators the allocation,
    the failures and the re-checks after them (``monitor``), the governor and the wind
    estimate."""
    act, gov = controller.actuation, controller.governor
    planner = getattr(controller.law, "planner", None)
    return {
        "saturated_periods": saturated_periods(controller),
        **({} if planner is None else {"mpc": planner.summary()}),
        "actuators": None if act is None else {
            "setpoint": "actuators" if send_actuators else "wrench",
            "commands": list(act.actuators.command_names),
            "failed": dict(act.failed),
            "events": [[k * controller.dt, text] for k, text in act.events],
            **monitor,
            "allocation_periods": act.periods,
            "allocation_unmet_periods": act.unmet_periods,
            "bound_time_held_s": None if gov is None else gov.held_s,
            "bound_rearms_by_governor": None if gov is None else gov.rearms,
            "wind_estimate_ned_m_s": wind.wind_ned}}
