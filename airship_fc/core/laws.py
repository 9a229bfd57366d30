"""Control laws behind one interface: ``command(ctx, delta_hat) -> τ`` (body wrench, (6,)).

- :class:`FTSSLaw`: the paper's fixed-time synchronized backstepping law (eq. 33-47).
- :class:`FTLaw`: finite-time baseline (eq. 65-66, form chosen in docs/decisions.md).
- :class:`SMLaw`: sliding-mode baseline (eq. 67-68).
- :class:`PIDLaw`: the cascaded PID practitioners fly (ours, after ArduPilot Blimp's Loiter).

``ctx`` is the :class:`~airship_fc.core.controller.StepContext` of the current step: errors
``e1, e2``, bounds, the known dynamics ``F(e1, e2)`` and the matrices ``M R⁻¹``. No law
returns NaN or inf for finite input, even with the error at or past its bound (the
controller reports that as ``ctx.violation``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from airship_fc.core.bounds import MAX_NORMALIZED_ERROR
from airship_fc.core.nns import sig_elementwise, sig_pair_gain, sig_pair_gains
from airship_fc.errors import ConfigError
from airship_fc.validate import Number, Numbers, check, check_fields, from_table, one_of

_HALF_PI = 0.5 * math.pi
POSITIVE = Number(gt=0)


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


def gains_from_dict(cls, values: dict | None, section: str):
    """Build a gains dataclass from its defaults overridden by ``values``; unknown keys and
    bad values raise naming ``section.key``."""
    return from_table(cls, values, section, what="gain")


def lemma3_exponents(gains, section: str, *pairs) -> None:
    """Lemma 3 needs ``0 < p < 1 < g`` for each (p, g) pair of field names."""
    for p, g in pairs:
        if not (0 < getattr(gains, p) < 1 < getattr(gains, g)):
            raise ConfigError(f"Lemma 3 needs 0 < {p} < 1 < {g}, got {getattr(gains, p)}, {getattr(gains, g)}",
                              key=f"{section}.{p}")


@dataclass(frozen=True)
class FTSSGains:
    """Table 1 (FTSS). ``p < 1 < g`` (Lemma 3); ``nns_epsilon`` regularises ``‖ξ‖^(p-1)``
    (airship_fc.core.nns). ``anti_windup_rate`` k_χ (1/s, ours; 0 = off, the paper's law): the
    auxiliary system of :class:`FTSSLaw` that takes up what the actuators could not deliver."""

    alpha1: float = check(0.3, POSITIVE)
    alpha2: float = check(0.6, POSITIVE)
    beta1: float = check(0.3, POSITIVE)
    beta2: float = check(0.6, POSITIVE)
    p1: float = check(0.65, Number())
    p2: float = check(0.65, Number())
    g1: float = check(1.1, Number())
    g2: float = check(1.1, Number())
    nns_epsilon: float = check(1e-4, Number(ge=0))
    anti_windup_rate: float = check(0.0, Number(ge=0))

    def __post_init__(self) -> None:
        check_fields(self, "gains.ftss.")
        lemma3_exponents(self, "gains.ftss", ("p1", "g1"), ("p2", "g2"))


def ftss_virtual_control(e1, e2, w, wd, wdd, alpha1, p1, beta1, g1, nns_epsilon):
    """Step 1 of the FTSS backstepping (eq. 33-47): :meth:`FTSSLaw.virtual_control` on six floats
    each (lists or arrays; ``e1`` is clamped in place: pass a copy) and the step-1 gains. The one
    home of these equations: the law calls it, and so does the compiled loop (airship_fc.compiled)."""
    tan, sec2, xi1 = [0.0] * 6, [0.0] * 6, [0.0] * 6
    violated = False
    n2 = nns_epsilon * nns_epsilon
    for i in range(6):
        r = e1[i] / w[i]
        if r >= MAX_NORMALIZED_ERROR or r <= -MAX_NORMALIZED_ERROR:
            violated = True
            r = MAX_NORMALIZED_ERROR if r > 0 else -MAX_NORMALIZED_ERROR
            e1[i] = r * w[i]
        t = math.tan(_HALF_PI * r)
        tan[i] = t
        sec2[i] = 1.0 + t * t
        xi1[i] = t  # eq. (33)-(34)
        n2 += t * t
    k, rho1 = sig_pair_gains(n2, alpha1, p1, beta1, g1)  # ψ1 = -k ξ1 (36); ρ1 of eq. (46)
    omega, omega_dot, psi1, xi1_dot = [0.0] * 6, [0.0] * 6, [0.0] * 6, [0.0] * 6
    e2s, xi2 = [0.0] * 6, [0.0] * 6
    dot = 0.0
    for i in range(6):
        wi, wdi = w[i], wd[i]
        wr = wdi / wi
        om = (_HALF_PI / wi) * sec2[i]  # eq. (37): Ω
        ps = -k * xi1[i]  # eq. (36): ψ1
        es = e1[i] * wr + ps / om  # eq. (35): virtual control e2*
        xd = om * (e2[i] - e1[i] * wr)  # eq. (37): ξ̇1
        u_dot = _HALF_PI * (e2[i] * wi - e1[i] * wdi) / (wi * wi)  # eq. (43): ϱ
        omega_dot[i] = (-_HALF_PI * wdi / (wi * wi)) * sec2[i] + (math.pi / wi) * sec2[i] * tan[i] * u_dot  # (42)
        omega[i], psi1[i], e2s[i], xi1_dot[i] = om, ps, es, xd
        xi2[i] = e2[i] - es  # eq. (34)
        dot += xi1[i] * xd
    psi1_dot, e2s_dot = [0.0] * 6, [0.0] * 6
    for i in range(6):
        pd = -rho1 * dot * xi1[i] - k * xi1_dot[i]  # eq. (45), (47): ψ̇1
        wi, wdi, om = w[i], wd[i], omega[i]
        psi1_dot[i] = pd
        e2s_dot[i] = (((e2[i] * wdi + e1[i] * wdd[i]) * wi - e1[i] * wdi * wdi) / (wi * wi)
                      + (pd * om - psi1[i] * omega_dot[i]) / (om * om))
    return e2s, e2s_dot, xi1, xi2, omega, omega_dot, psi1, psi1_dot, violated


def ftss_acceleration(e2s_dot, xi2, F, alpha2, p2, beta2, g2, nns_epsilon):
    """Step 2 (eq. 41, 44): the acceleration ``ė2* + ψ2(ξ2) - F`` (six floats) the wrench
    ``τ = M R⁻¹ acc - δ̂`` produces."""
    m2 = nns_epsilon * nns_epsilon
    for v in xi2:
        m2 += v * v
    c2 = -sig_pair_gain(m2, alpha2, p2, beta2, g2)  # eq. (44): ψ2 = c2 ξ2
    return [e2s_dot[i] + c2 * xi2[i] - F[i] for i in range(6)]


class FTSSLaw:
    """eq. (33)-(47): ETF + NNS backstepping.

    Step 1: ``ξ1 = tan(π e1/(2ϖ))``, ``ψ1 = -α1 sig^p1(ξ1) - β1 sig^g1(ξ1)``,
    ``e2* = e1 ϖ̇/ϖ + ψ1/Ω`` with ``Ω = (π/(2ϖ)) sec²(π e1/(2ϖ))``; ``ξ2 = e2 - e2*``.
    Step 2: ``τ = M R⁻¹ (-F(e1, e2) + ė2* + ψ2) - δ̂``, ``ψ2 = -α2 sig^p2(ξ2) - β2 sig^g2(ξ2)``.
    Closed loop: ``ξ̇1 = Ω ξ2 + ψ1``, ``ξ̇2 = ψ2 + R M⁻¹ δ̃``.
    After each call, ``xi1`` and ``xi2`` hold the step's transformed errors.

    Anti-windup (ours, docs/decisions.md §17; on when ``anti_windup_rate`` k_χ > 0): with the
    wrench deficit Δτ = τ_achieved − τ_demand of the last period (``ctx.deficit``, R M⁻¹ Δτ in
    acceleration units), the auxiliary state ``χ̇ = −k_χ χ + R M⁻¹ Δτ`` carries the part of ξ2
    the actuators could not act on, and step 2 works on ``z = ξ2 − χ``:
    ``τ = M R⁻¹ (−F + ė2* + ψ2(z) − k_χ χ) − δ̂``, so that ``ż = ψ2(z) + R M⁻¹ δ̃`` — the paper's
    ξ2 dynamics — whatever the saturation; χ decays once the actuators deliver again, and
    then z = ξ2 (the paper's law exactly when nothing saturates).
    """

    name = "ftss"

    def __init__(self, gains: FTSSGains | None = None):
        self.gains = gains or FTSSGains()
        self.xi1 = [0.0] * 6
        self.xi2 = [0.0] * 6
        self.chi = [0.0] * 6
        self._t = None

    def retune(self, gains) -> None:
        self.gains = gains

    def reset(self) -> None:
        self.xi1 = [0.0] * 6
        self.xi2 = [0.0] * 6
        self.chi = [0.0] * 6
        self._t = None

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
        return ftss_virtual_control(e1, e2, w, wd, wdd, G.alpha1, G.p1, G.beta1, G.g1, G.nns_epsilon)

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        G = self.gains
        e1, w, wd, wdd = ctx.floats
        _, e2s_dot, xi1, xi2, *_ = self.virtual_control(e1, ctx.e2, w, wd, wdd)
        self.xi1 = xi1
        self.xi2 = xi2
        F = ctx.F.tolist()
        k_chi = G.anti_windup_rate
        if k_chi > 0.0:
            return self._command_anti_windup(ctx, delta_hat, e2s_dot, xi2, F, k_chi)
        acc = ftss_acceleration(e2s_dot, xi2, F, G.alpha2, G.p2, G.beta2, G.g2, G.nns_epsilon)
        return ctx.MRinv @ acc - delta_hat  # eq. (41)

    def _command_anti_windup(self, ctx, delta_hat, e2s_dot, xi2, F, k_chi):
        G = self.gains
        dt = 0.0 if self._t is None else ctx.t - self._t
        self._t = ctx.t
        deficit = ctx.deficit
        chi = [c + dt * (-k_chi * c + d) for c, d in zip(self.chi, deficit)]  # χ̇ = −k_χ χ + R M⁻¹ Δτ
        self.chi = chi
        z = [xi2[i] - chi[i] for i in range(6)]
        m2 = G.nns_epsilon * G.nns_epsilon
        for v in z:
            m2 += v * v
        c2 = -sig_pair_gain(m2, G.alpha2, G.p2, G.beta2, G.g2)
        acc = [e2s_dot[i] + c2 * z[i] - k_chi * chi[i] - F[i] for i in range(6)]
        return ctx.MRinv @ acc - delta_hat


@dataclass(frozen=True)
class FTGains:
    """Table 1 (FT): ``FT1 = k_a``, ``FT1' = a``, ``FT2 = k_b``, ``FT2' = b``; ``k_c`` and
    ``c`` of the sliding variable are not recoverable from the text (docs/decisions.md):
    ``c = 1/(2 - a)`` makes the closed loop homogeneous of negative degree (finite-time)."""

    k_a: float = check(0.8, POSITIVE)
    a: float = check(0.5, Number(gt=0, lt=1))
    k_b: float = check(0.8, POSITIVE)
    b: float = check(0.5, Number(gt=0, lt=1))
    k_c: float = check(0.8, POSITIVE)

    def __post_init__(self) -> None:
        check_fields(self, "gains.ft.")

    @property
    def c(self) -> float:
        return 1.0 / (2.0 - self.a)


def ft_acceleration(e1, e2, F, k_a, a, k_b, b, k_c, c):
    """eq. (65)-(66) on (6,) arrays: ``-(k_a sig^a(e2) + k_b sig^b(ε)) - F``, ``ε = e2 + k_c sig^c(e1)``."""
    eps = e2 + k_c * sig_elementwise(e1, c)  # eq. (66)
    v = k_a * sig_elementwise(e2, a) + k_b * sig_elementwise(eps, b)
    return -v - F


class FTLaw:
    """eq. (65)-(66), element-wise:
    ``ε = e2 + k_c sig^c(e1)``, ``τ = -M R⁻¹ (k_a sig^a(e2) + k_b sig^b(ε) + F(e1, e2)) - δ̂``."""

    name = "ft"

    def __init__(self, gains: FTGains | None = None):
        self.retune(gains or FTGains())

    def retune(self, gains: FTGains) -> None:
        self.gains = gains
        self._c = gains.c

    def reset(self) -> None:
        pass

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        G = self.gains
        acc = ft_acceleration(ctx.e1, ctx.e2, ctx.F, G.k_a, G.a, G.k_b, G.b, G.k_c, self._c)
        return ctx.MRinv @ acc - delta_hat  # eq. (65)


@dataclass(frozen=True)
class SMGains:
    """Table 1 (SM): ``c``, ``ρ``, ``k``, exponent ``ð``."""

    c: float = check(0.8, POSITIVE)
    rho: float = check(0.4, POSITIVE)
    k: float = check(2.0, POSITIVE)
    eth: float = check(2.0, POSITIVE)

    def __post_init__(self) -> None:
        check_fields(self, "gains.sm.")


def sm_acceleration(e1, e2, F, c, rho, k, eth):
    """eq. (67)-(68) on (6,) arrays: ``-(c e2 + ρ S + k sig^ð(S)) - F``, ``S = e2 + c e1``."""
    s = e2 + c * e1  # eq. (68)
    v = c * e2 + rho * s + k * sig_elementwise(s, eth)
    return -v - F


class SMLaw:
    """eq. (67)-(68), element-wise: ``S = ė1 + c e1``,
    ``τ = -M R⁻¹ (F(e1, e2) + c ė1 + ρ S + k |S|^ð sign(S)) - δ̂``."""

    name = "sm"

    def __init__(self, gains: SMGains | None = None):
        self.gains = gains or SMGains()

    def retune(self, gains) -> None:
        self.gains = gains

    def reset(self) -> None:
        pass

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        G = self.gains
        return ctx.MRinv @ sm_acceleration(ctx.e1, ctx.e2, ctx.F, G.c, G.rho, G.k, G.eth) - delta_hat  # eq. (67)


@dataclass(frozen=True)
class PIDGains:
    """Cascaded PID per generalized coordinate [north, east, down (m); roll, pitch, yaw (rad)].

    ``pos_p`` 1/s: position error -> velocity correction, limited to ``vel_max`` (m/s, rad/s);
    ``vel_p`` 1/s and ``vel_i`` 1/s²: velocity error -> acceleration, the integral term limited
    to ``vel_imax`` (m/s², rad/s²); ``ff`` the share of the reference's acceleration fed
    forward. Defaults: the tuning of docs/decisions.md §18 for the 19 km airship (a damped
    second-order loop of bandwidth ω, ``vel_p = 2ζω``, ``pos_p = ω/(2ζ)``, ``vel_i = vel_p ω/8``,
    ζ = 0.9, with ω = 0.4 rad/s on translation and 0.7 rad/s on attitude).
    """

    pos_p: tuple = check((0.2222,) * 3 + (0.3889,) * 3, Numbers(6, ge=0))
    vel_p: tuple = check((0.72,) * 3 + (1.26,) * 3, Numbers(6, ge=0))
    vel_i: tuple = check((0.036,) * 3 + (0.11025,) * 3, Numbers(6, ge=0))
    vel_imax: tuple = check((0.02,) * 3 + (0.002,) * 3, Numbers(6, ge=0))
    vel_max: tuple = check((2.0,) * 3 + (0.05,) * 3, Numbers(6, gt=0))
    ff: float = check(1.0, Number(ge=0, le=1))

    def __post_init__(self) -> None:
        check_fields(self, "gains.pid.")


def pid_acceleration(e1, e2, ydd, integral, dt, hold, pos_p, vel_p, vel_i, vel_imax, vel_max, ff):
    """The cascade of :class:`PIDLaw` on six floats each: the acceleration; ``integral`` (6) is
    advanced in place (held while ``hold``)."""
    acc = [0.0] * 6
    for i in range(6):
        vm = vel_max[i]
        vc = min(max(-pos_p[i] * e1[i], -vm), vm)
        ev = e2[i] - vc
        ki = vel_i[i]
        if ki > 0.0:
            if not hold:
                lim = vel_imax[i] / ki
                integral[i] = min(max(integral[i] + ev * dt, -lim), lim)
            i_term = ki * integral[i]
        else:
            i_term = 0.0
        acc[i] = ff * ydd[i] - vel_p[i] * ev - i_term
    return acc


class PIDLaw:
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

    def __init__(self, gains: PIDGains | None = None):
        self.gains = gains or PIDGains()
        self.reset()

    def retune(self, gains) -> None:
        self.gains = gains

    def reset(self) -> None:
        self.integral = [0.0] * 6
        self._t = None

    def command(self, ctx, delta_hat: np.ndarray) -> np.ndarray:
        G = self.gains
        e1 = ctx.floats[0]
        e2 = ctx.e2.tolist()
        ydd = ctx.ref[2].tolist()
        dt = 0.0 if self._t is None else ctx.t - self._t
        self._t = ctx.t
        acc = pid_acceleration(e1, e2, ydd, self.integral, dt, bool(ctx.saturated), G.pos_p, G.vel_p, G.vel_i,
                               G.vel_imax, G.vel_max, G.ff)
        return ctx.MRinv @ acc


#: name -> (law class, gains class). A new law is one new class and one line here.
LAWS = {
    "ftss": (FTSSLaw, FTSSGains),
    "ft": (FTLaw, FTGains),
    "sm": (SMLaw, SMGains),
    "pid": (PIDLaw, PIDGains),
}


def make_law(name: str, gains: dict | None = None) -> ControlLaw:
    """Build a law by name with Table 1 gains, overridden by ``gains``."""
    law_cls, gains_cls = LAWS[one_of(name, "controller.law", LAWS, what="control law")]
    return law_cls(gains_from_dict(gains_cls, gains, f"gains.{name}"))
