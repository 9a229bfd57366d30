"""The mission the service flies, beside the transfer protocol: the accepted legs, the
:class:`~airship_fc.core.mission.MissionRunner` flying them, the item to start from, LOITER's
hold point."""

from __future__ import annotations

from typing import Callable

from airship_fc.core.mission import Leg, MissionRunner, MissionTrajectory, MotionLimits
from airship_fc.mavlink.link import mavlink


class MissionFlight:
    """The mission the service flies, beside the transfer protocol: the accepted legs, the
    :class:`~airship_fc.core.mission.MissionRunner` flying them, the item to start from.

    ``reference(mode_is_loiter, t, pos, vel_ned, yaw, wind)`` is called when tracking
    (re)starts or the mission changed (``changed``): it returns the trajectory to fly from that
    state — the mission from its current item, a station-keeping hold for LOITER, or None for
    the scenario's own reference when there is no mission; with the wind estimate the heading
    follows the relative wind (core.mission.MissionTrajectory)."""

    def __init__(self, limits: Callable[[], MotionLimits]):
        self.limits = limits
        self.legs: list[Leg] = []
        self.total = 0  # items on the vehicle to fly, home excluded (MISSION_CURRENT.total)
        self.runner: MissionRunner | None = None
        self.first_seq = 0  # the first item flown: 1 when item 0 is home (MissionRules.first_seq)
        self.start_seq = 0
        self.changed = False
        self.flying = False  # the runner is what the controller follows
        self.reached: list[int] = []  # every MISSION_ITEM_REACHED sent, in order
        #: a mission was cleared (or replaced by an empty one) while flown: hold station from
        #: then on rather than jump to the scenario's reference, until a new mission comes
        self.hold = False
        #: where LOITER holds (DO_REPOSITION, a guided item): (NED m, yaw rad or None), None:
        #: where the airship is when the mode begins; ``replan_hold`` a new one waits
        self.hold_target = None
        self.replan_hold = False

    def reposition(self, target_ned_m, yaw_rad: float | None) -> None:
        self.hold_target = (tuple(target_ned_m), yaw_rad)
        self.replan_hold = True

    def load(self, legs: list[Leg], n_items: int, first_seq: int = 0) -> None:
        if not legs and self.flying:
            self.hold = True
        elif legs:
            self.hold = False
        self.legs, self.total, self.first_seq = list(legs), max(0, n_items - first_seq), first_seq
        self.start_seq = first_seq
        self.changed = True

    def set_current(self, seq: int) -> str | None:
        if not self.legs:
            return "no mission"
        if seq < self.first_seq:
            seq = self.first_seq  # ArduPilot: item 0 (home) restarts the mission
        if not any(leg.seq == seq for leg in self.legs):
            return f"no item {seq} to fly (items {self.first_seq}-{self.first_seq + self.total - 1})"
        self.start_seq = seq
        self.changed = True
        return None

    @property
    def seq(self) -> int:
        return self.runner.seq if self.runner is not None and self.flying else self.start_seq

    def state(self) -> int:
        """MISSION_STATE of MISSION_CURRENT."""
        if not self.legs:
            return mavlink.MISSION_STATE_NO_MISSION
        if self.runner is None:
            return mavlink.MISSION_STATE_NOT_STARTED
        if self.runner.done:
            return mavlink.MISSION_STATE_COMPLETE
        return mavlink.MISSION_STATE_ACTIVE if self.flying else mavlink.MISSION_STATE_PAUSED

    def reference(self, loiter: bool, t: float, pos_ned_m, vel_ned_m_s, yaw_rad: float, wind_ned_m_s=None):
        if loiter:  # (a mission that changed meanwhile stays pending for AUTO)
            self.flying = False
            traj = MissionTrajectory(t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), wind_ned_m_s)
            if self.hold_target is not None:
                target, yaw = self.hold_target
                traj.go_to(t, target, self.limits(), yaw)
            self.replan_hold = False
            return traj
        finished = self.runner is not None and self.runner.done and not self.changed
        self.changed = False
        if finished or self.hold:  # a finished mission restarted (after a failsafe), or cleared: hold there
            self.flying = False
            return MissionTrajectory(t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), wind_ned_m_s)
        if not self.legs:
            self.flying, self.runner = False, None
            return None  # no mission: the scenario's reference
        # from the current item (kept by the runner's "current" events: a restart resumes it)
        first = next((i for i, leg in enumerate(self.legs) if leg.seq >= self.start_seq), len(self.legs))
        self.runner = MissionRunner(self.legs, t, pos_ned_m, vel_ned_m_s, yaw_rad, self.limits(), current=first,
                                    wind_ned_m_s=wind_ned_m_s)
        self.flying = True
        return self.runner.trajectory

    def update(self, t: float, pos_ned_m) -> list[tuple[str, int]]:
        if self.runner is None or not self.flying:
            return []
        events = self.runner.update(t, pos_ned_m)
        for kind, seq in events:
            if kind == "reached":
                self.reached.append(seq)
            if kind == "current":
                self.start_seq = seq
        return events
