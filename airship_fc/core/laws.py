"""Control laws behind one interface: ``command(ctx, delta_hat) -> τ`` (body wrench, (6,)).

- :class:`FTSSLaw`: the paper's fixed-time synchronized backstepping law (eq. 33-47).
- :class:`FTLaw`: finite-time baseline (eq. 65-66, form chosen in docs/decisions.md).
- :class:`SMLaw`: sliding-mode baseline (eq. 67-68).
- :class:`PIDLaw`: the cascaded PID practitioners fly (ours, after ArduPilot Blimp's Loiter).
- :class:`MPCLaw`: the constrained model-predictive law (:mod:`airship_fc.core.mpc`).

``ctx`` is the :class:`~airship_fc.core.controller.StepContext` of the current step: errors
``e1, e2``, bounds, the known dynamics ``F(e1, e2)`` and the matrices ``M R⁻¹``. No law
returns NaN or inf for finite input, even with the error at or past its bound (the
controller reports that as ``ctx.violation``).

Each law keeps its gains as a record (:class:`FTSSParams`, ...) and its state in a
:class:`LawState`; :func:`law_acceleration` is the one composition of a law's step, which
``command`` calls and the control step (``core.step``, readable and compiled alike) calls on a
:class:`LawRecord`.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np

from airship_fc.core.baseline_laws import (
    FTGains,
    FTParams,
    PIDGains,
    PIDParams,
    SMGains,
    SMParams,
    ft_acceleration,
    pid_acceleration,
    sm_acceleration,
)
from airship_fc.core.ftss import FTSSGains, FTSSParams, ftss_acceleration, ftss_virtual_control, step2_gain
from airship_fc.core.gains import gains_from_dict, params_of
from airship_fc.core.mpc import MPCGains, MPCParams, Planner, mpc_acceleration, plan_due
from airship_fc.validate import one_of

#: the laws' kinds in a LawRecord (a new law: a kind, a params record, a branch of law_acceleration)
FTSS, FT, SM, PID, MPC = 0, 1, 2, 3, 4


class LawState(NamedTuple):
    """What a law carries from step to step (each law uses its part): FTSS the transformed
    errors ``xi1``, ``xi2`` of its last step and the anti-windup state ``chi``; PID its
    ``integral``; both the time of the last step (``t_prev``, valid when ``has_t``); MPC its
    ``plan`` (the error acceleration v₀ it holds), made at ``t_plan`` (valid when ``planned``)."""

    xi1: np.ndarray  # (6,)
    xi2: np.ndarray  # (6,)
    chi: np.ndarray  # (6,)
    integral: np.ndarray  # (6,)
    t_prev: np.ndarray  # (1,) s
    has_t: np.ndarray  # (1,) bool
    plan: np.ndarray  # (6,)
    t_plan: np.ndarray  # (1,) s
    planned: np.ndarray  # (1,) bool


def law_state() -> LawState:
    return LawState(np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(1), np.zeros(1, dtype=np.bool_),
                    np.zeros(6), np.zeros(1), np.zeros(1, dtype=np.bool_))


class ControlLaw(Protocol):
    name: str

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        """Body-frame wrench τ (6,) in N, N·m for the step described by ``ctx``."""
        ...

    def reset(self) -> None:
        ...

    def retune(self, gains) -> None:
        """New gains (validated, of this law's gains class) from the next step on; the law's
        state is kept (a ground station's PARAM_SET in flight)."""
        ...


class _Law:
    """What every law class shares: its gains (validated) as a params record, its state, and
    ``command`` (the protocol) through :func:`law_acceleration`."""

    def __init__(self, gains=None):
        self.state = law_state()
        self.retune(gains or LAWS[self.name][1]())

    def retune(self, gains) -> None:
        """New gains (validated, of this law's gains class) from the next step on; the law's
        state is kept (a ground station's PARAM_SET in flight)."""
        self.gains = gains
        self.params = params_of(gains, self.params_record)
        params = {name: (self.params if cls is type(self) else _default_params(name)) for name, (cls, _) in LAWS.items()}
        #: this law as the control step takes it (the other kinds' gains their defaults, unused)
        self.record = LawRecord(self.kind, params["ftss"], params["ft"], params["sm"], params["pid"], params["mpc"],
                                self.state)

    def reset(self) -> None:
        for a in self.state:
            a[:] = 0

    @property
    def integral(self) -> np.ndarray:
        return self.state.integral

    @property
    def xi1(self) -> np.ndarray:
        return self.state.xi1

    @property
    def xi2(self) -> np.ndarray:
        return self.state.xi2

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        e1, w, wd, wdd = ctx.floats
        acc = np.empty(6)
        with_dh = law_acceleration(self.record, ctx.t, ctx.e1, ctx.e2, ctx.F, ctx.ref[2], w, wd, wdd,
                                   bool(ctx.saturated), ctx.deficit, acc, ctx.RMinv)
        tau = np.empty(6)
        np.dot(ctx.MRinv, acc, tau)  # eq. (41)
        return tau - delta_hat if with_dh else tau


class FTSSLaw(_Law):
    """eq. (33)-(47): ETF + NNS backstepping.

    Step 1: ``ξ1 = tan(π e1/(2ϖ))``, ``ψ1 = -α1 sig^p1(ξ1) - β1 sig^g1(ξ1)``,
    ``e2* = e1 ϖ̇/ϖ + ψ1/Ω`` with ``Ω = (π/(2ϖ)) sec²(π e1/(2ϖ))``; ``ξ2 = e2 - e2*``.
    Step 2: ``τ = M R⁻¹ (-F(e1, e2) + ė2* + ψ2) - δ̂``, ``ψ2 = -α2 sig^p2(ξ2) - β2 sig^g2(ξ2)``.
    Closed loop: ``ξ̇1 = Ω ξ2 + ψ1``, ``ξ̇2 = ψ2 + R M⁻¹ δ̃``.
    After each step, ``state.xi1`` and ``state.xi2`` hold the step's transformed errors.

    Anti-windup (ours, docs/decisions.md §17; on when ``anti_windup_rate`` k_χ > 0): with the
    wrench deficit Δτ = τ_achieved − τ_demand of the last period (``ctx.deficit``, R M⁻¹ Δτ in
    acceleration units), the auxiliary state ``χ̇ = −k_χ χ + R M⁻¹ Δτ`` carries the part of ξ2
    the actuators could not act on, and step 2 works on ``z = ξ2 − χ``:
    ``τ = M R⁻¹ (−F + ė2* + ψ2(z) − k_χ χ) − δ̂``, so that ``ż = ψ2(z) + R M⁻¹ δ̃`` — the paper's
    ξ2 dynamics — whatever the saturation; χ decays once the actuators deliver again, and
    then z = ξ2 (the paper's law exactly when nothing saturates).
    """

    name = "ftss"
    kind = FTSS
    params_record = FTSSParams

    def virtual_control(self, e1, e2, w, wd, wdd):
        """Step 1 of the backstepping for errors ``e1``, ``e2`` and bound ``ϖ, ϖ̇, ϖ̈`` (6 each).

        Returns ``(e2*, ė2*, ξ1, ξ2, Ω, Ω̇, ψ1, ψ̇1, violated)`` as lists of 6 floats (and a
        bool: the clamped ETF was used, |e1| ≥ 0.999 ϖ in some component). Plain floats, one
        pass per component: on 6-vectors this is ~3x faster than numpy (docs/performance.md).
        """
        G = self.gains
        e1 = e1.tolist() if hasattr(e1, "tolist") else list(e1)  # a copy: clamped by ftss_virtual_control
        e2 = e2.tolist() if hasattr(e2, "tolist") else e2
        w = w.tolist() if hasattr(w, "tolist") else w
        wd = wd.tolist() if hasattr(wd, "tolist") else wd
        wdd = wdd.tolist() if hasattr(wdd, "tolist") else wdd
        return ftss_virtual_control(e1, e2, w, wd, wdd, G.alpha1, G.p1, G.beta1, G.g1, G.nns_epsilon, G.axis_rate)


class FTLaw(_Law):
    """eq. (65)-(66), element-wise:
    ``ε = e2 + k_c sig^c(e1)``, ``τ = -M R⁻¹ (k_a sig^a(e2) + k_b sig^b(ε) + F(e1, e2)) - δ̂``."""

    name = "ft"
    kind = FT
    params_record = FTParams


class SMLaw(_Law):
    """eq. (67)-(68), element-wise: ``S = ė1 + c e1``,
    ``τ = -M R⁻¹ (F(e1, e2) + c ė1 + ρ S + k |S|^ð sign(S)) - δ̂``."""

    name = "sm"
    kind = SM
    params_record = SMParams


class PIDLaw(_Law):
    """Position -> velocity -> acceleration cascade, output scaled by the inertia (in the
    spirit of ArduPilot Blimp's ``Loiter::run``: position PIDs give velocity targets within a
    speed limit, velocity PIDs give the outputs, an integrator limit and output scaling;
    docs/decisions.md §18). Element-wise on the six coordinates:

    ``v_c = clip(-K_p e1, ±v_max)``, ``e_v = e2 - v_c`` (ė1 = e2 = ẏ - ẏ_c),
    ``a = ff ÿ_c - K_v e_v - K_i ∫e_v``, ``τ = M R⁻¹ a``.

    It uses neither the model's forces F nor the observer's δ̂ (the integral does their work):
    that is what a practitioner's loiter controller has. Anti-windup: the integral holds while
    the previous period's allocation left an axis unmet (conditional integration) and is
    clamped to ``vel_imax``.
    """

    name = "pid"
    kind = PID
    params_record = PIDParams


class MPCLaw(_Law):
    """The constrained model-predictive law (:mod:`airship_fc.core.mpc`): a plan every
    ``period_s`` (:meth:`plan`, by the controller after a step, or the flight loop's caller),
    its first error acceleration v₀ held in between, ``τ = M R⁻¹ (v₀ − F) − δ̂``."""

    name = "mpc"
    kind = MPC
    params_record = MPCParams

    def retune(self, gains) -> None:
        super().retune(gains)
        if getattr(self, "planner", None) is None:
            self.planner = Planner(gains)
        self.planner.gains = gains

    def reset(self) -> None:
        super().reset()
        self.planner.reset()

    def due(self) -> bool:
        st = self.state
        return plan_due(self.params.period_s, float(st.t_prev[0]), float(st.t_plan[0]), bool(st.planned[0]))

    def plan(self, controller) -> None:
        """Solve the plan from ``controller``'s last step (this law's controller)."""
        self.planner.plan(controller)


class LawRecord(NamedTuple):
    """A law as the control step takes it: its ``kind`` (:data:`FTSS` ...), the gains of every
    kind (those of the other kinds unused), its :class:`LawState`."""

    kind: int
    ftss: FTSSParams
    ft: FTParams
    sm: SMParams
    pid: PIDParams
    mpc: MPCParams
    state: LawState


def law_acceleration(law: LawRecord, t, e1, e2, F, ydd, w, wd, wdd, saturated, deficit, acc, RMinv) -> bool:
    """One step of ``law`` (the one composition of it, readable and compiled alike): the
    acceleration ``acc`` (6,) the wrench ``τ = M R⁻¹ acc - δ̂`` produces; returns whether δ̂ is
    subtracted (the PID uses none). ``t`` s; ``e1``, ``e2``, ``F`` (6,) arrays; ``ydd`` the
    reference's acceleration; ``w, wd, wdd`` the bound (6 floats each); ``saturated`` the last
    allocation or limiter missed an axis; ``deficit`` R M⁻¹ (τ_achieved − τ_demand) of the last
    period (anti-windup); ``RMinv`` R M⁻¹ (6, 6) of the step."""
    # (everything taken out once, the record not kept: compiled, a record alive across a branch
    # costs two reference counts per array in it, per call; docs/performance.md)
    kind, st = law.kind, law.state
    xi1_a, xi2_a, chi, t_prev, has_t, integral, plan = st.xi1, st.xi2, st.chi, st.t_prev, st.has_t, st.integral, \
        st.plan
    if kind == FTSS:
        G = law.ftss
        e1c = [e1[i] for i in range(6)]  # a copy: the ETF clamps it
        rate, scale = G.axis_rate, G.velocity_scale
        _, e2s_dot, xi1, xi2, _, _, _, _, _ = ftss_virtual_control(e1c, e2, w, wd, wdd, G.alpha1, G.p1, G.beta1,
                                                                   G.g1, G.nns_epsilon, rate)
        for i in range(6):
            xi1_a[i], xi2_a[i] = xi1[i], xi2[i]
        k_chi = G.anti_windup_rate
        if k_chi > 0.0:
            dt = t - t_prev[0] if has_t[0] else 0.0
            t_prev[0], has_t[0] = t, True
            z = [0.0] * 6
            for i in range(6):
                c = chi[i] + dt * (-k_chi * chi[i] + deficit[i])  # χ̇ = −k_χ χ + R M⁻¹ Δτ
                chi[i] = c
                z[i] = xi2[i] - c
            c2 = step2_gain(z, G.nns_epsilon, G.alpha2, G.p2, G.beta2, G.g2, scale)
            for i in range(6):
                acc[i] = e2s_dot[i] + (c2 * rate[i]) * z[i] - k_chi * chi[i] - F[i]
        else:
            a = ftss_acceleration(e2s_dot, xi2, F, G.alpha2, G.p2, G.beta2, G.g2, G.nns_epsilon, rate, scale)
            for i in range(6):
                acc[i] = a[i]
        return True
    if kind == FT:
        G = law.ft
        acc[:] = ft_acceleration(e1, e2, F, G.k_a, G.a, G.k_b, G.b, G.k_c, G.c)
        return True
    if kind == SM:
        G = law.sm
        acc[:] = sm_acceleration(e1, e2, F, G.c, G.rho, G.k, G.eth)
        return True
    if kind == MPC:
        t_prev[0], has_t[0] = t, True
        return mpc_acceleration(plan, F, RMinv, law.mpc.hold_wrench, acc)
    G = law.pid
    dt = t - t_prev[0] if has_t[0] else 0.0
    t_prev[0], has_t[0] = t, True
    a = pid_acceleration(e1, e2, ydd, integral, dt, saturated, G.pos_p, G.vel_p, G.vel_i, G.vel_imax, G.vel_max,
                         G.ff)
    for i in range(6):
        acc[i] = a[i]
    return False


_DEFAULTS: dict = {}


def _default_params(name: str):
    """The params record of law ``name`` with its default gains (made once)."""
    if name not in _DEFAULTS:
        cls, gains_cls = LAWS[name]
        _DEFAULTS[name] = params_of(gains_cls(), cls.params_record)
    return _DEFAULTS[name]


#: name -> (law class, gains class). A new law: its class here and its line in LAWS, its kind and
#: params in LawRecord, its branch in law_acceleration (docs/architecture.md, "Where a later
#: feature goes").
LAWS = {
    "ftss": (FTSSLaw, FTSSGains),
    "ft": (FTLaw, FTGains),
    "sm": (SMLaw, SMGains),
    "pid": (PIDLaw, PIDGains),
    "mpc": (MPCLaw, MPCGains),
}


def make_law(name: str, gains: dict | None = None) -> ControlLaw:
    """Build a law by name with Table 1 gains, overridden by ``gains``."""
    law_cls, gains_cls = LAWS[one_of(name, "controller.law", LAWS, what="control law")]
    return law_cls(gains_from_dict(gains_cls, gains, f"gains.{name}"))
