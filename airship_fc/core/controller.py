"""One control step: state in, body wrench out. Composes reference, bounds, observer and law.

The step computes the shared terms once (kinematics, ``F(e1, e2)``, ``R M⁻¹``, ``M R⁻¹``)
into a :class:`StepContext` that observer and law read. It never imports I/O; it raises
:class:`~airship_fc.errors.InvalidStateError` for a non-finite or mis-shaped state.
"""

from __future__ import annotations

import math

import numpy as np

from airship_fc.core.bounds import MAX_NORMALIZED_ERROR, PrescribedBound
from airship_fc.core.kinematics import FrameTerms, wrap_angle
from airship_fc.core.laws import ControlLaw
from airship_fc.core.limits import WrenchLimiter
from airship_fc.core.model import AirshipModel
from airship_fc.core.observers import DisturbanceObserver
from airship_fc.core.reference import Trajectory
from airship_fc.errors import InvalidStateError


class StepContext:
    """What observer and law may read during one step (arrays are (6,) unless noted).

    ``t`` s; ``y``, ``x`` the state (NED m, rad; body FRD m/s, rad/s); ``ref`` (3, 6) =
    y_c, ẏ_c, ÿ_c; ``e1 = y - y_c`` (angles wrapped), ``e2 = R x - ẏ_c``; ``varpi``,
    ``varpi_dot``, ``varpi_ddot`` the bound; ``F`` the known part of ``ė2`` (eq. 24):
    ``R M⁻¹ (F - N) + Ṙ x - ÿ_c``; ``RMinv`` = R M⁻¹ and ``MRinv`` = M R⁻¹ (6, 6);
    ``normalized_error`` = max_i |e1_i|/ϖ_i; ``violation`` when it is at or past
    :data:`~airship_fc.core.bounds.MAX_NORMALIZED_ERROR` (where the ETF is clamped);
    ``command_fault`` when the law produced a non-finite wrench (zero was returned instead);
    ``saturated`` the axes the actuator limits cut this step (empty without limits);
    ``floats`` = (e1, ϖ, ϖ̇, ϖ̈) as lists of 6 floats, the same values, for the laws' scalar
    fast paths (read only).
    """

    __slots__ = ("t", "y", "x", "ref", "e1", "e2", "varpi", "varpi_dot", "varpi_ddot", "F", "RMinv", "MRinv",
                 "normalized_error", "violation", "command_fault", "saturated", "floats")

    def __init__(self) -> None:
        self.violation = False
        self.command_fault = False
        self.saturated = ()


class Controller:
    """Reference + observer + law at a fixed control period ``dt`` (s).

    :meth:`step` takes the step counter ``k`` (time ``k·dt``) and the state, and returns the
    body-frame wrench ``τ`` (6,) in N, N·m — after the actuator ``limiter`` when there is one;
    the observer is advanced with that applied wrench. After a step, ``ctx`` and ``delta_hat``
    describe it. ``bound`` is the prescribed bound in force: ``base_bound`` (the scenario's) as
    the paper starts it at k = 0, or restarted by :meth:`start_tracking` / :meth:`rearm_bound`.
    """

    def __init__(self, model: AirshipModel, reference: Trajectory, bound: PrescribedBound,
                 law: ControlLaw, observer: DisturbanceObserver, dt: float,
                 limiter: WrenchLimiter | None = None):
        self.model = model
        self.reference = reference
        self.bound = bound
        self.law = law
        self.observer = observer
        self.dt = float(dt)
        self.limiter = limiter
        self.base_bound = bound
        self.ctx = StepContext()
        self.frame = FrameTerms()
        self.delta_hat = np.zeros(6)
        self._M = model.M
        self._M_inv = model.M_inv
        #: the bound is evaluated at (k - bound_origin_k)·dt: a service that starts tracking
        #: mid-flight restarts the bound there (the reference keeps its own time, k·dt).
        self.bound_origin_k = 0

    def reset(self) -> None:
        self.law.reset()
        self.observer.reset()
        self.delta_hat = np.zeros(6)
        if self.limiter is not None:
            # the vehicle still holds the last applied wrench: the rate limit goes on from it
            # (a new limiter starts from zero, what a vehicle holds before any setpoint)
            self.limiter.saturated = ()

    def start_tracking(self, k: int, y: np.ndarray) -> None:
        """(Re)start observer and law at reference step ``k`` from position/attitude ``y``
        (6,): the bound restarts at k, widened where the current error would not be strictly
        inside it (eq. 33 needs |e1(0)| < ϖ(0)); it is the paper's start when the error is."""
        self.reset()
        e1 = y - self.reference.evaluate(k * self.dt)[0]
        e1[3:] = wrap_angle(e1[3:])
        self.rearm_bound(k, e1)

    def rearm_bound(self, k: int, e1: np.ndarray) -> None:
        """Restart the prescribed bound at step ``k`` around the error ``e1``; observer and law
        keep their state. After a breach the funnel then shrinks again from where the vehicle
        is, instead of holding the ETF clamped against a bound it has left (docs/decisions.md)."""
        self.bound = self.base_bound.containing(e1)
        self.bound_origin_k = k

    def step(self, k: int, y: np.ndarray, x: np.ndarray) -> np.ndarray:
        if y.shape != (6,) or x.shape != (6,):
            raise InvalidStateError(f"state must be two (6,) arrays; got shapes {y.shape} and {x.shape}")
        yl, xl = y.tolist(), x.tolist()
        if not math.isfinite(sum(yl) + sum(xl)):
            raise InvalidStateError(f"state must be finite; got y={y!r}, x={x!r}")
        t = k * self.dt
        ctx = self.ctx
        ctx.t = t
        ctx.y = y
        ctx.x = x
        ref = self.reference.evaluate(t)
        ctx.ref = ref
        fr = self.frame
        fr.update(yl[3], yl[4], yl[5], xl)
        r0 = ref[0].tolist()
        w, wd, wdd = self.bound.evaluate_lists((k - self.bound_origin_k) * self.dt)
        e1 = [yl[i] - r0[i] for i in range(6)]
        ne = 0.0
        e1[3], e1[4], e1[5] = wrap_angle(e1[3]), wrap_angle(e1[4]), wrap_angle(e1[5])
        for i in range(6):
            a = abs(e1[i]) / w[i]
            if a > ne:
                ne = a
        ctx.e1 = np.array(e1)
        ctx.e2 = fr.y_dot - ref[1]
        ctx.varpi, ctx.varpi_dot, ctx.varpi_ddot = np.array(w), np.array(wd), np.array(wdd)
        ctx.floats = (e1, w, wd, wdd)
        ctx.normalized_error = ne
        ctx.violation = ne >= MAX_NORMALIZED_ERROR
        ctx.RMinv = RMinv = fr.R @ self._M_inv
        ctx.MRinv = self._M @ fr.R_inv
        ctx.F = RMinv @ self.model.net_forces_trig(*fr.trig, xl) + fr.rdot_x - ref[2]  # eq. (24)
        delta_hat = self.observer.estimate(ctx)
        tau = self.law.command(ctx, delta_hat)
        if not math.isfinite(sum(tau.tolist())):
            # Cannot happen for finite input (docs/decisions.md); never hand on a NaN.
            ctx.command_fault = True
            tau = np.zeros(6)
        else:
            ctx.command_fault = False
        if self.limiter is not None:
            tau = np.array(self.limiter.apply(tau.tolist()))
            ctx.saturated = self.limiter.saturated
        self.observer.advance(ctx, tau)  # the applied wrench: saturation does not bias δ̂
        self.delta_hat = delta_hat
        return tau
