"""A mission as a reference trajectory: legs planned online from the vehicle's current state.

A mission is a list of :class:`Leg` (go to a NED point, hold there, change speed), produced
by the MAVLink adapter from mission items. :class:`MissionTrajectory` turns them into the
``Trajectory`` the controller follows (``evaluate(t) -> (3, 6)``: y_c, ẏ_c, ÿ_c), and
:class:`MissionRunner` decides, period by period, when a leg is reached and the next begins.

The shape (ours, docs/decisions.md §20): every leg is *rest to rest* — the airship turns on
the spot to the leg's bearing, flies the straight leg, and stops on the waypoint — each
motion a quintic polynomial in time with zero velocity and acceleration at both ends (the
first one starts from the vehicle's current velocity instead). So the reference is C² with
analytic derivatives everywhere (the law needs y_c, ẏ_c, ÿ_c), and its peak speed and
acceleration are set from :class:`MotionLimits` — the airship's speed and the acceleration
its actuators can give it — so it is dynamically feasible by construction. Roll and pitch
references are zero (an airship flies level; eq. 62's velocity-aligned pitch and heading are
undefined at the stops). A leg ends only when the vehicle is within its acceptance radius of
the waypoint: until then the reference waits there, at rest, which is smooth (all its
derivatives are zero), and only the future is ever replanned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.core.reference import heading_derivatives

#: the rest-to-rest quintic ``s(τ) = 10τ³ − 15τ⁴ + 6τ⁵``: its largest slope and curvature
PEAK_RATE = 15.0 / 8.0
PEAK_CURVATURE = 10.0 / math.sqrt(3.0)
#: a horizontal move shorter than this keeps the heading (no turn to its bearing)
MIN_TURN_DISTANCE_M = 1.0
MIN_MOTION_S = 1.0
#: below this horizontal wind (m/s) the heading is planned (turns on the spot), above it it
#: follows the relative wind
MIN_WEATHERVANE_WIND_M_S = 0.5


@dataclass(frozen=True)
class MotionLimits:
    """Peak speed (m/s), acceleration (m/s²), yaw rate (rad/s), yaw acceleration (rad/s²)
    of the reference."""

    speed_m_s: float = 3.0
    accel_m_s2: float = 0.02
    yaw_rate_rad_s: float = math.radians(1.0)
    yaw_accel_rad_s2: float = math.radians(0.05)

    def with_speed(self, speed_m_s: float) -> "MotionLimits":
        return MotionLimits(float(speed_m_s), self.accel_m_s2, self.yaw_rate_rad_s, self.yaw_accel_rad_s2)


def authority_limits(limits: MotionLimits, mass_matrix: np.ndarray, authority, fraction: float) -> MotionLimits:
    """``limits`` with the accelerations capped at ``fraction`` of what the actuators'
    ``authority`` (per axis: N ×3, N·m ×3, the largest |τ_i| each axis can have alone) gives
    the mass matrix's diagonal (added mass included): the rest is left for the wind, drag and
    the law's corrections. ``authority`` None: unlimited actuators, ``limits`` as given."""
    if authority is None:
        return limits
    a = [fraction * float(authority[i]) / float(mass_matrix[i, i]) for i in range(6)]
    return MotionLimits(limits.speed_m_s, min(limits.accel_m_s2, *a[:3]), limits.yaw_rate_rad_s,
                        min(limits.yaw_accel_rad_s2, a[5]))


@dataclass(frozen=True)
class Leg:
    """One step of a mission, as the runner flies it.

    ``kind``: ``"goto"`` (fly to ``target_ned_m``, wait until within ``radius_m``, then hold
    ``hold_s``), ``"loiter"`` (go there and hold for ever; ``hold_s`` = inf) or ``"speed"``
    (from now on, ``speed_m_s``). ``seq`` is the mission item it came from (reported when
    reached); ``yaw_rad`` a heading to hold at the target (None: keep the leg's bearing).
    """

    seq: int
    kind: str
    target_ned_m: tuple[float, float, float] | None = None
    radius_m: float = 5.0
    hold_s: float = 0.0
    speed_m_s: float | None = None
    yaw_rad: float | None = None


class Motion:
    """One coordinate moving from ``p0`` (velocity ``v0``, zero acceleration) to rest at
    ``p1`` over ``[t0, t0 + T]``: the quintic with those six boundary conditions."""

    __slots__ = ("t0", "T", "c")

    def __init__(self, t0: float, T: float, p0, v0, p1):
        self.t0, self.T = float(t0), float(T)
        p0, v0, p1 = (np.asarray(a, dtype=float) for a in (p0, v0, p1))
        # p(τ) = p0 + v0 τ + c3 τ³ + c4 τ⁴ + c5 τ⁵ with p(T) = p1, ṗ(T) = 0, p̈(T) = 0
        A = np.array([[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]])
        rhs = np.stack([p1 - p0 - v0 * T, -v0, np.zeros_like(p0)])
        c345 = np.linalg.solve(A, rhs)
        self.c = np.stack([p0, v0, np.zeros_like(p0), *c345])  # (6, n)

    @property
    def t1(self) -> float:
        return self.t0 + self.T

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second derivative at ``t`` (held at the ends outside the interval)."""
        c = self.c
        if t >= self.t1:
            tau = self.T
        else:
            tau = max(0.0, t - self.t0)
        p = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        if t >= self.t1:
            z = np.zeros_like(p)
            return p, z, z
        v = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        a = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        return p, v, a

    def jerk(self, t: float) -> np.ndarray:
        """Third derivative at ``t`` (zero outside the interval)."""
        c = self.c
        if not self.t0 <= t < self.t1:
            return np.zeros(c.shape[1])
        tau = t - self.t0
        return 6 * c[3] + tau * (24 * c[4] + tau * 60 * c[5])


def rest_to_rest_duration(distance: float, peak_rate: float, peak_accel: float) -> float:
    """The shortest rest-to-rest quintic move over ``distance`` within both peaks."""
    d = abs(distance)
    if d == 0.0:
        return 0.0
    return max(MIN_MOTION_S, PEAK_RATE * d / peak_rate, math.sqrt(PEAK_CURVATURE * d / peak_accel))


def capture_duration(v0, limits: MotionLimits) -> float:
    """How long the first motion takes to bring the vehicle's velocity ``v0`` (NED m/s) to
    rest within the acceleration limit (the quintic from (v0, 0) to rest peaks at
    ≈ 1.5·|v0|/T in |a|; 2·|v0|/a keeps it under)."""
    speed = math.sqrt(sum(float(a) ** 2 for a in v0))
    return max(MIN_MOTION_S, 2.0 * speed / limits.accel_m_s2)


class MissionTrajectory:
    """The reference a mission flies: position and yaw motions appended one after the other
    from ``(t0, p0, v0, yaw0)`` (the vehicle's state when the mission starts). Between and
    after motions the reference rests where the last one ended.

    With ``wind_ned_m_s`` (the wind estimate when the mission is planned, NED m/s; at least
    0.5 m/s horizontally) the heading is not planned but follows the relative wind, nose into
    it — ``ψ = atan2(ė − W_e, ṅ − W_n)``, with ψ̇, ψ̈ from the path's acceleration and jerk —
    as an airship weathervanes: at rest it points into the wind, on a leg across the wind it
    crabs. Flying a leg nose-on to its bearing across a crosswind costs side force the fins and
    propellers of a stratospheric airship do not have (docs/decisions.md §20)."""

    def __init__(self, t0: float, p0_ned_m, v0_ned_m_s, yaw0_rad: float, limits: MotionLimits, wind_ned_m_s=None):
        self.limits = limits
        w = None if wind_ned_m_s is None else [float(a) for a in wind_ned_m_s]
        self.wind = w if w is not None and math.hypot(w[0], w[1]) >= MIN_WEATHERVANE_WIND_M_S else None
        v0 = [float(a) for a in v0_ned_m_s]
        p0 = [float(a) for a in p0_ned_m]
        T = capture_duration(v0, limits) if any(v0) else 0.0
        stop = [p + 0.5 * v * T for p, v in zip(p0, v0)]  # where the capture comes to rest
        self._pos = [Motion(t0, max(T, MIN_MOTION_S), p0, v0, stop)]
        self._yaw = [Motion(t0, MIN_MOTION_S, [float(yaw0_rad)], [0.0], [float(yaw0_rad)])]
        self.end_s = float(t0) + T  # when the last planned motion ends
        self._last_psi = float(yaw0_rad)

    @property
    def rest_ned_m(self) -> list[float]:
        """Where the reference comes to rest after everything planned."""
        return self._pos[-1].at(math.inf)[0].tolist()

    @property
    def rest_yaw_rad(self) -> float:
        return float(self._yaw[-1].at(math.inf)[0][0])

    def go_to(self, t: float, target_ned_m, limits: MotionLimits, yaw_rad: float | None = None) -> float:
        """Plan a leg from the rest point to ``target_ned_m``, starting at ``t`` (not before
        what is planned ends): turn to its bearing, fly it, then turn to ``yaw_rad`` if given.
        Returns when the reference arrives at rest."""
        t = max(t, self.end_s)
        p0 = np.array(self.rest_ned_m)
        p1 = np.array([float(a) for a in target_ned_m])
        d = p1 - p0
        if self.wind is None and math.hypot(d[0], d[1]) >= MIN_TURN_DISTANCE_M:
            t = self._turn(t, math.atan2(d[1], d[0]), limits)
        dist = float(np.linalg.norm(d))
        if dist > 0.0:
            T = rest_to_rest_duration(dist, limits.speed_m_s, limits.accel_m_s2)
            self._pos.append(Motion(t, T, p0, np.zeros(3), p1))
            self._yaw.append(Motion(t, T, [self.rest_yaw_rad], [0.0], [self.rest_yaw_rad]))
            t += T
        if yaw_rad is not None and self.wind is None:  # in wind the heading is the wind's
            t = self._turn(t, yaw_rad, limits)
        self.end_s = t
        return t

    def _turn(self, t: float, heading_rad: float, limits: MotionLimits) -> float:
        """On the spot, to ``heading_rad`` the short way round; returns when done."""
        y0 = self.rest_yaw_rad
        dy = math.remainder(heading_rad - y0, 2.0 * math.pi)
        T = rest_to_rest_duration(dy, limits.yaw_rate_rad_s, limits.yaw_accel_rad_s2)
        if T == 0.0:
            return t
        p = self.rest_ned_m
        self._yaw.append(Motion(t, T, [y0], [0.0], [y0 + dy]))
        self._pos.append(Motion(t, T, p, [0.0, 0.0, 0.0], p))
        return t + T

    @staticmethod
    def _current(motions: list, t: float) -> Motion:
        for m in reversed(motions):  # few motions, the newest usually the one
            if t >= m.t0:
                return m
        return motions[0]

    def evaluate(self, t: float) -> np.ndarray:
        motion = self._current(self._pos, t)
        p, v, a = motion.at(t)
        if self.wind is not None:
            j = motion.jerk(t)
            hx, hy = v[0] - self.wind[0], v[1] - self.wind[1]
            hh = hx * hx + hy * hy
            if hh < 0.01:  # the reference moving with the wind at its speed: hold the last heading
                return np.array([[p[0], p[1], p[2], 0.0, 0.0, self._last_psi], [v[0], v[1], v[2], 0.0, 0.0, 0.0],
                                 [a[0], a[1], a[2], 0.0, 0.0, 0.0]])
            psi, psi_dot, psi_ddot = heading_derivatives(hx, hy, a[0], a[1], j[0], j[1], hh)
            # nose into the relative wind: the air comes from ahead, so the heading is that of
            # the air-relative velocity (v - W)
            self._last_psi = psi
            return np.array([[p[0], p[1], p[2], 0.0, 0.0, psi], [v[0], v[1], v[2], 0.0, 0.0, psi_dot],
                             [a[0], a[1], a[2], 0.0, 0.0, psi_ddot]])
        y, yd, ydd = self._current(self._yaw, t).at(t)
        return np.array([[p[0], p[1], p[2], 0.0, 0.0, y[0]], [v[0], v[1], v[2], 0.0, 0.0, yd[0]],
                         [a[0], a[1], a[2], 0.0, 0.0, ydd[0]]])


class MissionRunner:
    """Flies a list of :class:`Leg` from ``current`` on: plans each leg when the previous one
    is done, and reports progress. ``update(t, pos_ned_m)`` once a control period returns the
    events of that period: ``("reached", seq)`` when a goto or loiter leg's target is reached
    (the vehicle within the leg's radius once the reference arrived), ``("current", seq)``
    when the current item changes, ``("done", seq)`` when the last leg is finished (the
    reference then holds where it ended: station keeping)."""

    def __init__(self, legs: list[Leg], t0: float, p0_ned_m, v0_ned_m_s, yaw0_rad: float, limits: MotionLimits,
                 current: int = 0, wind_ned_m_s=None):
        self.legs = list(legs)
        for leg in self.legs[:current]:  # the speed set by items before the one started from
            if leg.kind == "speed":
                limits = limits.with_speed(leg.speed_m_s)
        self.limits = limits
        self.trajectory = MissionTrajectory(t0, p0_ned_m, v0_ned_m_s, yaw0_rad, limits, wind_ned_m_s)
        self.index = current  # the leg being flown
        self.arrive_s: float | None = None  # when the reference arrives at this leg's target
        self.reached_s: float | None = None  # when the vehicle reached it
        self.done = False
        self.reached: list[int] = []
        self._pending = [("current", self.seq)] if self.legs else []
        self._start_leg(t0)

    @property
    def seq(self) -> int:
        """The mission item being flown (the last one when done)."""
        if not self.legs:
            return 0
        return self.legs[min(self.index, len(self.legs) - 1)].seq

    def _start_leg(self, t: float) -> None:
        while self.index < len(self.legs) and self.legs[self.index].kind == "speed":
            self.limits = self.limits.with_speed(self.legs[self.index].speed_m_s)
            self.index += 1
            self._pending.append(("current", self.seq))
        if self.index >= len(self.legs):
            self.done = True
            self.arrive_s = None
            if self.legs:
                self._pending.append(("done", self.legs[-1].seq))
            return
        leg = self.legs[self.index]
        self.arrive_s = self.trajectory.go_to(t, leg.target_ned_m, self.limits, leg.yaw_rad)
        self.reached_s = None

    def update(self, t: float, pos_ned_m) -> list[tuple[str, int]]:
        events, self._pending = self._pending, []
        if self.done or self.arrive_s is None or t < self.arrive_s:
            return events
        leg = self.legs[self.index]
        if self.reached_s is None:
            target = leg.target_ned_m
            if math.dist([float(a) for a in pos_ned_m], target) > leg.radius_m:
                return events  # the reference waits on the waypoint for the vehicle
            self.reached_s = t
            self.reached.append(leg.seq)
            events.append(("reached", leg.seq))
        if t - self.reached_s >= leg.hold_s:  # inf for a loiter: held for ever
            self.index += 1
            if self.index < len(self.legs):
                events.append(("current", self.seq))
            self._start_leg(t)
            events += self._pending
            self._pending = []
        return events


def planned(legs: list[Leg], start_ned_m, yaw_rad: float, limits: MotionLimits, max_s: float = 36_000.0,
            sample_s: float = 1.0, wind_ned_m_s=None) -> tuple[MissionTrajectory, list[float]]:
    """The reference a mission would fly from rest at ``start_ned_m`` with an ideal vehicle
    (every item reached as the reference arrives), and its sample times every ``sample_s``
    until the last leg is done or a loiter for ever begins (at most ``max_s``): what a
    feasibility check walks along before the mission is flown."""
    runner = MissionRunner(legs, 0.0, start_ned_m, [0.0, 0.0, 0.0], yaw_rad, limits, wind_ned_m_s=wind_ned_m_s)
    times, t = [], 0.0
    while t <= max_s:
        ref = runner.trajectory.evaluate(t)
        times.append(t)
        runner.update(t, ref[0, :3])
        leg = None if runner.done else runner.legs[runner.index]
        if runner.done or (leg.kind == "loiter" and runner.arrive_s is not None and t >= runner.arrive_s):
            break
        t += sample_s
    return runner.trajectory, times
