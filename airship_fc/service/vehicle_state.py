"""The vehicle's state as the service knows it: intake, staleness and home in one room.

States come decoded from the link (AIRSHIP_STATE, ODOMETRY, LOCAL/GLOBAL_POSITION + ATTITUDE,
through :class:`~airship_fc.mavlink.state.StateAssembler`) or, with a scenario's ``[sensors]``,
as the estimate made from the vehicle's sensor outputs (:class:`~airship_fc.service.sensor_intake.
EstimatedState`). This room keeps the newest, says how old it may be and still count as fresh
(:attr:`VehicleStateIntake.stale_after_s`), knows home (the origin of the NED frame a mission is
placed in), and holds what the vehicle reports besides its state (air data, actuator positions)
until the period that uses it. It decides nothing about modes; it never sends.
"""

from __future__ import annotations

import asyncio
from collections import deque

from airship_fc.mavlink.state import Home, StateAssembler, VehicleState
from airship_fc.service.sensor_intake import EstimatedState
from airship_fc.service.settings import Settings
from airship_fc.service.state_filter import StateFilter

#: a state is stale after this many of the vehicle's own state intervals (when that is longer
#: than failsafe_periods), but never later than MAX_STALE_S (a slower stream cannot be flown)
STALE_INTERVALS = 3.0
MAX_STALE_S = 2.0


class VehicleStateIntake:
    """The newest valid state (``state``, None before one), its stream's interval, home, and
    the air data and actuator positions of the vehicle. ``estimation`` (None: the vehicle sends
    its state) makes the state from sensor outputs."""

    def __init__(self, settings: Settings, dt: float, assembler: StateAssembler,
                 estimation: EstimatedState | None = None, state_filter: StateFilter | None = None):
        self.settings = settings
        self.dt = dt
        self.assembler = assembler
        self.estimation = estimation
        #: without sensors: the filter of the vehicle's state stream (None: ``state_filter`` off)
        self.state_filter = state_filter
        self.state: VehicleState | None = None
        self._intervals: deque = deque(maxlen=32)  # s between valid states received
        #: the vehicle's own state interval: the median of those (robust to a lost frame or a
        #: burst), None before two states
        self.state_interval_s: float | None = None
        #: the vehicle's own HOME_POSITION (the origin of the NED state it sends), or None
        self.vehicle_home: Home | None = None
        self._air_pending = None  # (time_ms, velocity FRD) of the newest air-data output not yet used
        self.actuator_positions = None  # the vehicle's reported actuator positions (the set's order)
        self.first_outputs = asyncio.Event()  # with sensors: a GNSS and an AHRS output arrived
        self.states_missed = 0  # the vehicle's steps whose state never arrived (accept)

    @property
    def lockstep(self) -> bool:
        return self.settings.current.lockstep

    # -- what arrives ---------------------------------------------------------------------
    def accept(self, state: VehicleState) -> VehicleState:
        """A valid decoded state (direct states only) -> the state to fly (the filter's estimate
        once it is engaged, else the sample). A jump in the vehicle's step counter
        (AIRSHIP_STATE.step) counts the states that never arrived (``states_missed``: lost on the
        way, or dropped by a full socket buffer while the loop was busy)."""
        if self.state_filter is not None:
            state = self.state_filter.filtered(state)
            if state is self.state:
                return state  # a re-sent sample: the newest estimate again, nothing new arrived
        prev = None if self.state is None else self.state.step
        if prev is not None and state.step is not None and state.step > prev + 1:
            self.states_missed += state.step - prev - 1
        if self.state is not None:
            iv = self._intervals
            iv.append(state.received_s - self.state.received_s)
            ordered = sorted(iv)  # the median of 32: once per state, read every period
            n = len(ordered)
            self.state_interval_s = ordered[n // 2] if n % 2 else 0.5 * (ordered[n // 2 - 1] + ordered[n // 2])
        self.state = state
        return state

    def applied(self, state: VehicleState, now_s: float, wrench, delta_hat=None, wind_ned=None) -> None:
        """What the period sent for ``state`` (the law's δ̂ when it ran, the wind estimate): the
        estimator's or the state filter's prediction carries it to the next output."""
        if self.estimation is not None:
            self.estimation.applied(state.step, wrench, delta_hat, wind_ned)
        elif self.state_filter is not None:
            self.state_filter.applied(now_s, self.lockstep, wrench, delta_hat, wind_ned)

    def accept_output(self, m, now_s: float) -> None:
        """A sensor output (with [sensors])."""
        self.estimation.add(m, now_s)
        if self.estimation.can_estimate:
            self.first_outputs.set()

    def step_state(self, step: int, outputs: int) -> tuple[bool, VehicleState | None]:
        """Lockstep with sensors, at AIRSHIP_SIM_STEP: (every announced output of ``step``
        arrived, the estimate at that step or None)."""
        if not self.estimation.step_complete(outputs):
            return False, None  # the vehicle re-sends the step
        state = self.estimation.state_at(step)
        if state is not None:
            self.state = state
        return True, state

    def air_data(self, time_ms: int, velocity_frd) -> None:
        """An air-data output: used in the next period the law runs, with that period's state
        (as simulate() does: the same wind estimate, to the bit, in lockstep)."""
        self._air_pending = (time_ms, velocity_frd)

    def take_air_data(self):
        """The air-data output not used yet ((time_ms, velocity FRD) or None), taken."""
        air, self._air_pending = self._air_pending, None
        return air

    # -- what a period reads ----------------------------------------------------------------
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

    @property
    def stale_after_s(self) -> float:
        """How old the newest state may be and still count as fresh (real time, direct state):
        ``failsafe_periods`` periods, or :data:`STALE_INTERVALS` of the vehicle's own interval
        when it streams slower than that (ArduPilot's 4 Hz: 0.75 s), at most :data:`MAX_STALE_S`."""
        base = self.settings.current.failsafe_periods * self.dt
        iv = self.state_interval_s
        if iv is None:
            return base
        return max(base, min(STALE_INTERVALS * iv, MAX_STALE_S))

    def age_s(self, now_s: float) -> float | None:
        return None if self.state is None else now_s - self.state.received_s

    def fresh(self, now_s: float, state: VehicleState | None = None) -> bool:
        """Whether ``state`` (default the newest) is fresh at ``now_s``: always in lockstep (the
        vehicle's clock waits for us)."""
        st = self.state if state is None else state
        return st is not None and (self.lockstep or now_s - st.received_s <= self.stale_after_s)

    def home(self) -> Home | None:
        """The home position: the origin of the NED frame the state is in, where a mission's
        positions are placed. States from global positions are NED about the assembler's home
        (configured, or the vehicle's first fix); local ones (AIRSHIP_STATE, ODOMETRY,
        LOCAL_POSITION_NED) about the vehicle's own origin: configured, or its HOME_POSITION.
        None while unknown — never the first fix for a local state: that is where the airship
        was, not the origin of its frame (a mission uploaded then would be placed about the
        wrong point; it is refused "no home position yet" instead)."""
        st, assembled = self.state, self.assembler.home
        if st is not None and st.source.startswith("GLOBAL_POSITION_INT") and assembled is not None:
            return assembled
        configured = self.settings.current.home
        if configured is not None:
            return Home(*configured)
        return self.vehicle_home

    def report(self) -> dict:
        est = self.estimation
        return {"state_source": self.state.source if self.state else None,
                "state_interval_ms": None if self.state_interval_s is None else round(1e3 * self.state_interval_s, 3),
                "stale_after_s": self.stale_after_s, "states_missed": self.states_missed,
                "estimator": None if est is None else est.summary(),
                "state_filter": None if self.state_filter is None else self.state_filter.summary()}
