"""The service's modes and failsafes as a pure state machine: what happened in, mode, flags
and events out. No clock, no I/O, no controller: the service calls one method per thing that
happened and carries out what the machine decided (docs/mavlink.md, "Modes and failsafe").

Modes (AIRSHIP_MODE): STANDBY (no setpoints), TRACKING (observer and law every period, flying
the mission or the scenario's reference), LOITER (observer and law holding station where the
airship was), FAILSAFE (zero wrench, ramped at the slew rate). The operator *requests* STANDBY,
TRACKING or LOITER;
FAILSAFE is entered on its own and left on its own, back to the requested mode. The failsafes
— what trips each, the flag it raises, its action — are the table of
:mod:`airship_fc.service.failsafes`; this machine consults it:

- a failsafe tripped -> FAILSAFE (its flag set);
- fresh valid state again (real time) or a new lockstep step -> back to the requested mode,
  flags cleared, observer and law restarted from that state (``restart``);
- bound: the error at or past its bound sets BOUND_VIOLATION while it is (not latched); after
  ``bound_recovery_periods`` such periods in a row, in a period with authority to spare (no
  axis saturated), the bound is re-armed around the error (docs/decisions.md §13);
- command fault: a non-finite command was replaced by zero -> COMMAND_FAULT, the mode kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from airship_fc.mavlink.enums import FailsafeFlag, Mode
from airship_fc.service.failsafes import FAILSAFES, Inputs, tripped

#: the modes an operator may ask for (FAILSAFE is entered and left on its own)
REQUESTABLE = (Mode.STANDBY, Mode.TRACKING, Mode.LOITER)
#: the failsafe history entries the summary keeps (the last ones; older ones are counted)
HISTORY = 200


@dataclass(frozen=True)
class Event:
    """A transition worth telling the operator: ``name`` is a telemetry event
    (``telemetry.schema.FIELDS["events"]``), ``detail`` says why."""

    name: str
    detail: str


class StepOutcome(NamedTuple):
    """What one control step of the law reported (from its ``StepContext``); a named tuple:
    one is made every control period."""

    t_s: float
    violation: bool
    normalized_error: float
    saturated_axes: tuple[str, ...] = ()
    command_fault: bool = False


class ModeMachine:
    """Mode, failsafe flags and the bound re-arm policy.

    ``mode`` is what the service does now, ``requested`` what the operator asked for,
    ``flags`` the active failsafe reasons, ``restart`` true when the next tracking step must
    (re)start observer and law from the state it gets. Every input method returns the list of
    :class:`Event` it caused (possibly empty); :meth:`step` also says whether to re-arm.
    """

    def __init__(self, requested: Mode = Mode.TRACKING, *, lockstep: bool = False, failsafe_periods: int = 50,
                 bound_recovery_periods: int = 100, armed: bool = True, plausible_accel: float = 1e4):
        if requested not in REQUESTABLE:
            raise ValueError(f"the operator requests standby, tracking or loiter, not {requested!r}")
        self.lockstep = lockstep
        self.failsafe_periods = failsafe_periods
        self.bound_recovery_periods = bound_recovery_periods
        self.requested = requested
        self.mode = requested
        #: a LOITER flying to and holding over home (the Return mode ground stations see)
        self.returning = False
        self.flags = FailsafeFlag(0)
        self.restart = True
        self.invalid_streak = 0  # states rejected since the last valid one
        self.violation_streak = 0
        self.violating = False
        self.saturated = False
        self.rearms = 0
        #: FS_ACC_MAX: the largest |M⁻¹τ| (m/s², rad/s²) a law may ask (failsafes.implausible)
        self.plausible_accel = plausible_accel
        #: in FAILSAFE for an implausible wrench: left when a probe of the law is plausible again
        #: (not on a fresh state alone, which would enter and leave every period)
        self.probing = False
        self.history: list[str] = []  # "enter: <why>" / "exit", for the summary (the last HISTORY kept)
        self.history_dropped = 0  # entries older than those kept
        #: the step of each history entry (``period_step``, which the service sets every period; None
        #: before the first)
        self.history_steps: list[int | None] = []
        self.period_step: int | None = None
        #: armed: setpoints may be sent; disarmed, none is, whatever the mode (MAV_CMD_COMPONENT_ARM_DISARM)
        self.armed = armed
        #: why the vehicle is not controlled at all (not an airship), or None
        self.refused: str | None = None

    def settings(self, config) -> None:
        """The settings the machine keeps, from a ServiceConfig (at start, and when a parameter
        changes them): FS_PERIODS, FS_RECOV_PER, FS_ACC_MAX."""
        self.failsafe_periods = config.failsafe_periods
        self.bound_recovery_periods = config.bound_recovery_periods
        self.plausible_accel = config.plausible_accel_m_s2

    # -- the vehicle -----------------------------------------------------------------------
    def refuse_vehicle(self, why: str) -> list[Event]:
        """The vehicle is not one this service may control: STANDBY (no setpoints) for good,
        whatever was requested, and disarmed; :meth:`command` refuses TRACKING from now on."""
        if self.refused is not None:
            return []
        self.refused = why
        self.armed = False
        self.requested = self.mode = Mode.STANDBY
        self.flags = FailsafeFlag(0)
        self._log(f"vehicle refused: {why}")
        return [Event("vehicle_refused", why)]

    # -- arming ----------------------------------------------------------------------------
    @property
    def sends(self) -> bool:
        """Whether this period sends a setpoint: armed and not in standby."""
        return self.armed and self.mode != Mode.STANDBY

    def arm(self) -> list[Event]:
        """Armed (the service checked it may be): tracking restarts observer and law."""
        if self.armed:
            return []
        self.armed = True
        self.restart = True
        return [Event("armed", f"mode {self.mode.label}")]

    def disarm(self) -> list[Event]:
        if not self.armed:
            return []
        self.armed = False
        return [Event("disarmed", f"mode {self.mode.label}")]

    # -- the operator ----------------------------------------------------------------------
    def command(self, mode: Mode) -> list[Event]:
        """MAV_CMD_DO_SET_MODE to STANDBY, TRACKING or LOITER. In failsafe it only changes where
        the service returns to; a change between modes that fly (or from standby to one)
        restarts observer and law on the new reference. Flying a refused vehicle raises
        :class:`PermissionError` naming why."""
        if mode not in REQUESTABLE:
            raise ValueError(f"the operator requests standby, tracking or loiter, not {mode!r}")
        if mode.flying and self.refused is not None:
            raise PermissionError(self.refused)
        events = []
        if mode != self.requested:
            events.append(Event("mode_change", f"{self.requested.label} -> {mode.label} (command)"))
        self.returning = False  # a mode asked for ends a return (return_home sets it after)
        self.requested = mode
        if self.mode != Mode.FAILSAFE:
            if mode.flying and self.mode != mode:
                self.restart = True
            self.mode = mode
        return events

    # -- states arriving -------------------------------------------------------------------
    def state_rejected(self) -> list[Event]:
        """A decoded state failed validation. In real time only counted (failsafe is decided
        by time without a valid state, so a flood of bad frames cannot trip it while good
        states arrive); in lockstep, which has no clock of its own, ``failsafe_periods`` in a
        row trip it."""
        self.invalid_streak += 1
        return self._check(None)

    def state_accepted(self) -> list[Event]:
        self.invalid_streak = 0
        return []

    def lockstep_step(self) -> list[Event]:
        """A valid state of a new lockstep step: failsafe (if any) is over (an implausible
        wrench's only once a probe is plausible)."""
        return self._leave() if self.mode == Mode.FAILSAFE and not self.probing else []

    def period(self, fresh: bool) -> list[Event]:
        """A real-time control period begins; ``fresh``: a valid state arrived within the
        failsafe time."""
        events = self._check(fresh)
        if fresh and self.mode == Mode.FAILSAFE and not self.probing:
            return self._leave()
        return events

    def wrench_implausible(self, why: str) -> list[Event]:
        """The law asked a wrench past plausibility (:func:`~airship_fc.service.failsafes.
        implausible`): FAILSAFE until :meth:`wrench_plausible`."""
        self.probing = True
        fs = FAILSAFES["wrench_implausible"]
        return self._enter(fs.flag, f"{fs.why}: {why}")

    def wrench_plausible(self) -> list[Event]:
        """A probe of the restarted law asked a plausible wrench: back to the requested mode."""
        if not self.probing:
            return []
        self.probing = False
        return self._leave() if self.mode == Mode.FAILSAFE else []

    def controller_refused_state(self) -> list[Event]:
        """The controller raised InvalidStateError for the state it was given."""
        fs = FAILSAFES["controller_refused"]
        return self._enter(fs.flag, fs.why)

    def tracking_started(self) -> None:
        """The service (re)started observer and law."""
        self.restart = False

    # -- a control step --------------------------------------------------------------------
    def step(self, outcome: StepOutcome) -> tuple[list[Event], bool]:
        """The law ran (it runs in TRACKING and LOITER only); returns (events, re-arm the bound now)."""
        if not self.mode.flying:
            raise RuntimeError(f"a control step reported in {self.mode.label}: the law runs only in tracking or loiter")
        events = []
        if outcome.command_fault:
            self.flags |= FailsafeFlag.COMMAND_FAULT
        if outcome.violation:
            self.flags |= FailsafeFlag.BOUND_VIOLATION
        else:
            self.flags &= ~FailsafeFlag.BOUND_VIOLATION  # a flag while outside the bound, not a latch
        saturated = bool(outcome.saturated_axes)
        if saturated != self.saturated:
            self.saturated = saturated
            events.append(Event("saturation_start" if saturated else "saturation_end",
                                f"axes {' '.join(outcome.saturated_axes) or '-'} at t = {outcome.t_s:.2f} s"))
        rearm = False
        if outcome.violation:
            self.violation_streak += 1
            if self.violation_streak >= self.bound_recovery_periods and not saturated:
                rearm = True
                self.violation_streak = 0
                self.rearms += 1
                events.append(Event("bound_rearmed", f"outside the bound for {self.bound_recovery_periods} periods "
                                    f"with authority to spare: bound restarted around |e1| at t = {outcome.t_s:.2f} s"))
        else:
            self.violation_streak = 0
        if outcome.violation != self.violating:
            self.violating = outcome.violation
            events.append(Event("bound_violation" if outcome.violation else "bound_recovered",
                                f"max |e|/bound = {outcome.normalized_error:.4f} at t = {outcome.t_s:.2f} s"))
        return events, rearm

    def internal_fault(self, why: str) -> list[Event]:
        """The control path raised (a bug): FAILSAFE with COMMAND_FAULT; the next period (a new
        lockstep step, or a fresh state) restarts observer and law as after any failsafe."""
        return self._enter(FAILSAFES["internal_error"].flag, why)

    def command_fault(self) -> list[Event]:
        """A non-finite setpoint was about to be sent (zero was sent instead)."""
        self.flags |= FAILSAFES["command_fault"].flag
        return []

    # -- transitions ------------------------------------------------------------------------
    def _check(self, fresh: bool | None) -> list[Event]:
        """The periodic failsafes of the table, at a period (``fresh``) or a rejected state (None)."""
        fs = tripped(Inputs(self.lockstep, self.armed, self.mode == Mode.STANDBY, fresh, self.invalid_streak,
                            self.failsafe_periods))
        return [] if fs is None else self._enter(fs.flag, fs.why)

    def _log(self, entry: str) -> None:
        self.history.append(entry)
        self.history_steps.append(self.period_step)
        if len(self.history) > 2 * HISTORY:  # bounded (issue 27: 1,002 entries in 5 s), trimmed now and then
            cut = len(self.history) - HISTORY
            del self.history[:cut], self.history_steps[:cut]
            self.history_dropped += cut

    def _enter(self, flag: FailsafeFlag, why: str) -> list[Event]:
        self.flags |= flag
        if self.mode == Mode.FAILSAFE:
            return []
        self.mode = Mode.FAILSAFE
        self._log(f"enter: {why}")
        return [Event("failsafe_enter", why)]

    def _leave(self) -> list[Event]:
        self.probing = False
        self.flags = FailsafeFlag(0)
        self.mode = self.requested
        self.restart = True
        self._log("exit")
        return [Event("failsafe_exit", f"valid state; back to {self.mode.label}")]  # (fits STATUSTEXT)

    def report(self) -> dict:
        return {"mode": self.mode.label, "vehicle_refused": self.refused, "failsafe_events": self.history[-HISTORY:],
                "failsafe_event_steps": self.history_steps[-HISTORY:],
                "failsafe_events_dropped": self.history_dropped + max(0, len(self.history) - HISTORY),
                "bound_rearms": self.rearms}
