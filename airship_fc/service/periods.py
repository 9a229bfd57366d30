"""Real-time control periods: which period a moment belongs to, and serving each one once.

Periods are [t0 + k·dt, t0 + (k+1)·dt) on the monotonic clock. A period is served as soon as
a fresh state arrives in it (so a setpoint answers the newest state within the compute time),
and at the latest by the timer at t0 + (k + TIMER_PHASE)·dt, with the last state or in
failsafe. t0 is placed so that the vehicle's states arrive early in their period
(ARRIVAL_PHASE). A period that got no setpoint at all is an overrun.
"""

from __future__ import annotations

ARRIVAL_PHASE = 0.2  # the vehicle's states are expected this far (in periods) into their period
TIMER_PHASE = 0.7  # a period not served by a state is served by the timer this far into it
MAX_OVERRUN_TICKS = 100  # the first periods that got no setpoint, kept for the summary


class Periods:
    """The period bookkeeping of one real-time run at period ``dt`` (s)."""

    def __init__(self, dt: float):
        self.dt = dt
        self.t0 = 0.0
        self.served = -1
        self.overruns = 0
        self.overrun_ticks: list[int] = []

    def start(self, now_s: float, first_state_received_s: float | None) -> float:
        """Place t0 from the first state's arrival (or now) and return the first timer deadline."""
        period = self.dt
        self.t0 = (first_state_received_s - ARRIVAL_PHASE * period) if first_state_received_s is not None else now_s
        while self.t0 + period < now_s:
            self.t0 += period
        first_deadline = self.t0 + TIMER_PHASE * period
        while first_deadline < now_s:
            first_deadline += period
        return first_deadline

    def tick(self, now_s: float) -> int:
        """The period ``now_s`` (monotonic) falls in."""
        return int((now_s - self.t0) // self.dt)

    def claim(self, tick: int) -> bool:
        """True the first time ``tick`` is claimed (serve it now), counting the periods skipped
        since the last one served as overruns; False if it was served already."""
        if tick <= self.served:
            return False
        if self.served >= 0 and tick > self.served + 1:
            self.overruns += tick - self.served - 1
            if len(self.overrun_ticks) < MAX_OVERRUN_TICKS:
                self.overrun_ticks.append(self.served + 1)
        self.served = tick
        return True
