"""One control step: state in, body wrench out. Composes reference, bounds, observer and law.

:class:`Controller` holds the parts (the reference, the law, the observer, the limiter or the
actuation, the bound and its governor) and runs each period through
:func:`~airship_fc.core.step.control_step` on their records (the compiled flight loop runs the
same function); :class:`StepContext` is the readable view of what a step computed. It never
imports I/O; it raises :class:`~airship_fc.errors.InvalidStateError` for a non-finite or
mis-shaped state.
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np

from airship_fc.core.actuation import Actuation, actuation_off
from airship_fc.core.actuator_set import AXES
from airship_fc.core.bounds import PrescribedBound
from airship_fc.core.feasibility import check_fit
from airship_fc.core.kinematics import wrap_angle
from airship_fc.core.laws import ControlLaw
from airship_fc.core.limits import WrenchLimiter, limiter_record
from airship_fc.core.model import AirshipModel
from airship_fc.core.observers import DisturbanceObserver
from airship_fc.core.reference import Trajectory
from airship_fc.core.step import (
    ControllerRecord,
    bound_record,
    control_step,
    governed_bound,
    governor_record,
    restart_bound,
    step_flags,
    step_work,
)
from airship_fc.core.trim import Trim, trim_record, trim_reset
from airship_fc.core.weathervane import Weathervane, vane_record, vane_reset
from airship_fc.errors import InvalidStateError


class StepContext:
    """What observer and law may read during one step, and what it computed (arrays (6,) unless
    noted; views of the controller's record, overwritten by the next step).

    ``t`` s; ``y``, ``x`` the state (NED m, rad; body FRD m/s, rad/s); ``ref`` (3, 6) =
    y_c, ẏ_c, ÿ_c; ``e1 = y - y_c`` (angles wrapped), ``e2 = R x - ẏ_c``; ``varpi``,
    ``varpi_dot``, ``varpi_ddot`` the bound; ``F`` the known part of ``ė2`` (eq. 24):
    ``R M⁻¹ (F - N) + Ṙ x - ÿ_c``; ``RMinv`` = R M⁻¹ and ``MRinv`` = M R⁻¹ (6, 6);
    ``normalized_error`` = max_i |e1_i|/ϖ_i; ``violation`` when it is at or past
    :data:`~airship_fc.core.bounds.MAX_NORMALIZED_ERROR` (where the ETF is clamped);
    ``command_fault`` when the law produced a non-finite wrench (zero was returned instead);
    ``saturated`` the axes the actuator limits cut this step (empty without limits; with
    actuators, the axes the allocation could not meet); ``demand`` the law's wrench before
    limits and allocation; ``airspeed`` m/s the allocation used (None without actuators);
    ``deficit`` R M⁻¹ (τ_applied − τ_demand) of the last step; ``floats`` = (e1, ϖ, ϖ̇, ϖ̈) as
    lists of 6 floats, the same values.
    """

    def __init__(self, work, flags, actuated: bool):
        self._w, self._f, self._actuated = work, flags, actuated
        self.t = 0.0
        self.y = self.x = None

    ref = property(lambda self: self._w.ref)
    e1 = property(lambda self: self._w.e1)
    e2 = property(lambda self: self._w.e2)
    varpi = property(lambda self: self._w.varpi)
    varpi_dot = property(lambda self: self._w.varpi_dot)
    varpi_ddot = property(lambda self: self._w.varpi_ddot)
    F = property(lambda self: self._w.F)
    RMinv = property(lambda self: self._w.RMinv)
    MRinv = property(lambda self: self._w.MRinv)
    demand = property(lambda self: self._w.demand)
    deficit = property(lambda self: self._w.deficit)
    normalized_error = property(lambda self: float(self._f.normalized_error[0]))
    violation = property(lambda self: bool(self._f.violation[0]))
    command_fault = property(lambda self: bool(self._f.command_fault[0]))

    @property
    def airspeed(self) -> float | None:
        return float(self._f.airspeed[0]) if self._actuated else None

    @property
    def saturated(self) -> tuple:
        f = self._f
        return tuple(a for a, c in zip(AXES, f.axes.tolist()) if c) if f.saturated[0] else ()

    @saturated.setter
    def saturated(self, axes) -> None:
        self._f.axes[:] = [a in axes for a in AXES]
        self._f.saturated[0] = bool(axes)

    @property
    def floats(self) -> tuple:
        w = self._w
        return w.e1.tolist(), w.varpi.tolist(), w.varpi_dot.tolist(), w.varpi_ddot.tolist()


class BoundGovernor:
    """Slows the prescribed bound's clock while the actuators cannot deliver (ours, not the
    paper's: docs/decisions.md §17).

    The bound is evaluated at its own time s instead of t: ``ṡ = σ``, with σ relaxing (time
    constant ``time_constant_s``) toward 0 while the last allocation left an axis unmet *and*
    the normalized error is above ``threshold``, toward 1 otherwise. Its derivatives follow
    the chain rule, ``ϖ̇ = σ ϖ'(s)``, ``ϖ̈ = σ² ϖ''(s) + σ̇ ϖ'(s)``, so the law's ETF sees a
    consistent bound. With σ = 1 throughout it is the paper's bound exactly (s = t).

    When the normalized error nevertheless reaches ``rearm_at`` (the funnel is lost: the ETF
    would clamp and the law's demand explode against actuators that cannot follow), the
    controller restarts the bound around the current error (:meth:`Controller.rearm_bound`,
    what the service does after a breach); ``rearms`` counts it. Its state is its
    :class:`~airship_fc.core.step.GovernorRecord` (``record``).
    """

    def __init__(self, time_constant_s: float = 2.0, threshold: float = 0.5, rearm_at: float = 0.95):
        self.record = governor_record(True, time_constant_s, threshold, rearm_at)

    time_constant_s = property(lambda self: self.record.time_constant_s)
    threshold = property(lambda self: self.record.threshold)
    rearm_at = property(lambda self: self.record.rearm_at)
    s = property(lambda self: float(self.record.s[0]))
    sigma = property(lambda self: float(self.record.sigma[0]))
    held_s = property(lambda self: float(self.record.held_s[0]))  # how much bound time has been held back in all
    rearms = property(lambda self: int(self.record.rearms[0]))

    def reset(self) -> None:
        r = self.record
        r.s[0], r.sigma[0], r.held_s[0] = 0.0, 1.0, 0.0

    def evaluate(self, bound: PrescribedBound, dt: float, starving: bool) -> tuple[list, list, list]:
        r = self.record
        w, wd, wdd, r.s[0], held, r.sigma[0] = governed_bound(np.array(bound.rows), r.s[0], r.sigma[0],
                                                              r.time_constant_s, starving, dt)
        r.held_s[0] += held
        return w, wd, wdd


class Controller:
    """Reference + observer + law at a fixed control period ``dt`` (s).

    :meth:`step` takes the step counter ``k`` (time ``k·dt``) and the state, and returns the
    body-frame wrench ``τ`` (6,) in N, N·m — after the actuator ``limiter`` when there is one;
    the observer is advanced with that applied wrench. After a step, ``ctx`` and ``delta_hat``
    describe it. ``bound`` is the prescribed bound in force: ``base_bound`` (the scenario's) as
    the paper starts it at k = 0, or restarted by :meth:`start_tracking` / :meth:`rearm_bound`.

    With ``actuation`` (:class:`~airship_fc.core.actuation.Actuation`) the law's wrench is
    allocated to the actuators, the step returns the wrench they are predicted to achieve, and
    the observer is fed that; ``governor`` (:class:`BoundGovernor`) then slows the bound while
    the actuators cannot deliver. The actuator commands are ``actuation.commands``.
    """

    def __init__(self, model: AirshipModel, reference: Trajectory, bound: PrescribedBound,
                 law: ControlLaw, observer: DisturbanceObserver, dt: float,
                 limiter: WrenchLimiter | None = None, actuation: Actuation | None = None,
                 governor: BoundGovernor | None = None, weathervane: Weathervane | None = None,
                 trim: Trim | None = None):
        self.model = model
        self.reference = reference
        self.law = law
        self.observer = observer
        self.dt = float(dt)
        self.limiter = limiter
        self.actuation = actuation
        self.governor = governor
        self.weathervane = weathervane
        self._vane = vane_record() if weathervane is None else weathervane.record()
        p = model.params
        self._trim = trim_record() if trim is None else trim.record(p.weight_n, p.cg_offset_frd_m[2])
        self._work, self._flags, self._bound = step_work(), step_flags(), bound_record()
        self.base_bound = bound
        self.bound = bound
        self._no_limiter, self._no_actuation, self._no_governor = limiter_record(None, self.dt), actuation_off(), \
            governor_record()
        self.ctx = StepContext(self._work, self._flags, actuation is not None)

    # -- the bound in force and its base (the record holds both) ---------------------------
    @property
    def base_bound(self) -> PrescribedBound:
        return self._base_bound

    @base_bound.setter
    def base_bound(self, bound: PrescribedBound) -> None:
        self._base_bound = bound
        b = self._bound
        b.initial[:], b.final[:], b.rates[:] = bound.initial, bound.final, bound.decay_rate_per_s

    @property
    def bound(self) -> PrescribedBound:
        """The prescribed bound in force (restarted by the step too: from its record)."""
        b = self._bound
        return PrescribedBound(tuple(b.start_initial.tolist()), tuple(b.rows[:, 0].tolist()), tuple(b.rows[:, 2].tolist()))

    @bound.setter
    def bound(self, bound: PrescribedBound) -> None:
        self._bound.start_initial[:] = bound.initial
        self._bound.rows[:, :] = np.array(bound.rows)

    @property
    def bound_origin_k(self) -> int:
        """The bound is evaluated at (k - bound_origin_k)·dt: a service that starts tracking
        mid-flight restarts the bound there (the reference keeps its own time, k·dt)."""
        return int(self._bound.origin[0])

    @bound_origin_k.setter
    def bound_origin_k(self, k: int) -> None:
        self._bound.origin[0] = k

    @property
    def delta_hat(self) -> np.ndarray:
        """δ̂ of the last step (body wrench N, N·m)."""
        return self._work.delta_hat

    @property
    def _governor_record(self):
        return self._no_governor if self.governor is None else self.governor.record

    @property
    def record(self) -> ControllerRecord:
        """The controller as :func:`~airship_fc.core.step.control_step` takes it."""
        return ControllerRecord(self.dt, self.model.record, self._bound, self._governor_record, self.law.record,
                                self.observer.record, self._no_limiter if self.limiter is None else self.limiter.record,
                                self._no_actuation if self.actuation is None else self.actuation.record, self._work,
                                self._flags, self._vane, self._trim)

    def reset(self) -> None:
        self.law.reset()
        self.observer.reset()
        vane_reset(self._vane)
        trim_reset(self._trim)
        self._work.delta_hat[:] = 0.0
        self._work.deficit[:] = 0.0
        self._flags.saturated[0] = False
        self._flags.axes[:] = False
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
        restart_bound(self._bound, self._governor_record, k, np.asarray(e1, dtype=float))

    def recheck(self, k: int, wind_ned=None, sample_s: float = 1.0, margin: float = 0.8, reference=None):
        """After an actuator failure (or before arming): can the actuators left still fly the
        rest of the reference (``reference``, default the one flown)? Inverse dynamics along it
        from step ``k``, every ``sample_s``, to its end (or 600 s on), in the air mass
        ``wind_ned`` (the wind estimate, NED m/s; None: still air) with the observer's δ̂ as the
        expected further disturbance, allocated with the failed actuators held
        (:func:`~airship_fc.core.feasibility.check_wrenches`). Returns the
        :class:`~airship_fc.core.feasibility.WrenchCheck` (None without actuators)."""
        return self.recheck_job(k, wind_ned, sample_s, margin, reference)()

    def recheck_job(self, k: int, wind_ned=None, sample_s: float = 1.0, margin: float = 0.8, reference=None):
        """:meth:`recheck` as a function of nothing, of what the controller knows now (the
        reference, δ̂, the failed actuators and where they are held, copied): another thread or
        process (it pickles) may run it while this controller flies on."""
        reference = copy.deepcopy(self.reference if reference is None else reference)
        t0 = k * self.dt
        end = getattr(reference, "t1", t0 + 600.0)
        times = np.arange(t0, end + 1e-9, sample_s)
        return functools.partial(self.reference_checker(wind_ned, margin), reference, times)

    def check_reference(self, reference: Trajectory, times, wind_ned=None, margin: float = 0.8):
        """Whether ``reference`` sampled at ``times`` fits what the actuators (the failed ones
        held) can give, in the air mass ``wind_ned``, with δ̂ expected: a WrenchCheck, or None
        without actuators."""
        return self.reference_checker(wind_ned, margin)(reference, times)

    def reference_checker(self, wind_ned=None, margin: float = 0.8):
        """:meth:`check_reference` as a function ``(reference, times) -> WrenchCheck`` of what
        the controller knows now (δ̂, the failed actuators and where they are held, copied), for
        another thread or process to run (:func:`~airship_fc.core.feasibility.check_fit`)."""
        act = self.actuation
        if act is None:
            return _no_check
        acts = act.actuators
        held = {name: {i: float(act.predicted.positions[i]) for i in acts.command_index(name)} for name in act.failed}
        air = None if wind_ned is None else (list(wind_ned), [0.0, 0.0, 0.0])
        return functools.partial(check_fit, self.model, acts, self.delta_hat.copy(), held, air, margin)

    def step(self, k: int, y: np.ndarray, x: np.ndarray, air_velocity_frd_m_s=None) -> np.ndarray:
        """One period at step ``k`` from the state (y, x). ``air_velocity_frd_m_s``: the
        air-relative velocity in body axes (3 floats: air data through a wind estimate, or the
        truth), which the nominal model's added-mass and aerodynamic terms and the fins'
        effectiveness use; None: still air (v_r = v), as in the paper."""
        if y.shape != (6,) or x.shape != (6,):
            raise InvalidStateError(f"state must be two (6,) arrays; got shapes {y.shape} and {x.shape}")
        if not math.isfinite(float(y.sum() + x.sum())):
            raise InvalidStateError(f"state must be finite; got y={y!r}, x={x!r}")
        t = k * self.dt
        ctx = self.ctx
        ctx.t, ctx.y, ctx.x = t, y, x
        self._work.ref[:, :] = self.reference.evaluate(t)
        air = air_velocity_frd_m_s
        yl, xl = y.tolist(), x.tolist()  # plain floats: the readable step's arithmetic is Python's
        act = self.actuation
        if act is not None:
            act.before_step(k)
        if air is None:
            control_step(self.record, k, yl, xl, False, 0.0, 0.0, 0.0)
        else:
            control_step(self.record, k, yl, xl, True, float(air[0]), float(air[1]), float(air[2]))
        if act is not None:
            act.remember(k)
        self.plan_if_due()
        return self._work.tau.copy()

    def plan_if_due(self) -> None:
        """A law that plans (``mpc``) solves its plan after a step when one is due (the flight
        loop stops for it: ``sim.flight.PLAN``)."""
        if getattr(self.law, "due", None) is not None and self.law.due():
            self.law.plan(self)


def _no_check(reference, times) -> None:
    """The check of a controller without actuators: nothing to check."""
    return None
