"""The paper's fixed-time synchronized backstepping law, its equations (eq. 33-47): Table 1's
gains, step 1 (the ETF and the virtual control) and step 2 (the acceleration), as functions on
six floats each that the law (:class:`~airship_fc.core.laws.FTSSLaw`) and the control step,
readable and compiled alike, call. The one home of the paper's equations (the product's
anti-windup option of step 2, docs/decisions.md, is in :func:`~airship_fc.core.laws.law_acceleration`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from airship_fc.core.bounds import MAX_NORMALIZED_ERROR
from airship_fc.core.gains import EXPONENT_ABOVE_ONE, EXPONENT_BELOW_ONE, NNS_EPSILON, RATE_GAIN, lemma3_exponents
from airship_fc.core.nns import sig_pair_gain, sig_pair_gains
from airship_fc.validate import Number, Numbers, check, check_fields

_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class FTSSGains:
    """Table 1 (FTSS). ``p < 1 < g`` (Lemma 3); ``nns_epsilon`` regularises ``‖ξ‖^(p-1)``
    (airship_fc.core.nns). ``anti_windup_rate`` k_χ (1/s, ours; 0 = off, the paper's law): the
    auxiliary system of :class:`FTSSLaw` that takes up what the actuators could not deliver."""

    alpha1: float = check(0.3, RATE_GAIN)
    alpha2: float = check(0.6, RATE_GAIN)
    beta1: float = check(0.3, RATE_GAIN)
    beta2: float = check(0.6, RATE_GAIN)
    p1: float = check(0.65, EXPONENT_BELOW_ONE)
    p2: float = check(0.65, EXPONENT_BELOW_ONE)
    g1: float = check(1.1, EXPONENT_ABOVE_ONE)
    g2: float = check(1.1, EXPONENT_ABOVE_ONE)
    nns_epsilon: float = check(1e-4, NNS_EPSILON)
    anti_windup_rate: float = check(0.0, Number(ge=0, le=1000, why="0: off; as a rate gain"))
    axis_rate: tuple = check((1.0,) * 6, Numbers(6, gt=0, le=1, why="a share of the rate gains per axis; 1: the "
                                                                  "paper's law"))
    velocity_scale: tuple = check((1.0,) * 6, Numbers(6, gt=0, le=1000, why="m/s, rad/s: the norm of step 2 per "
                                                                          "axis; 1: the paper's"))

    def __post_init__(self) -> None:
        check_fields(self, "gains.ftss.")
        lemma3_exponents(self, "gains.ftss", ("p1", "g1"), ("p2", "g2"))


class FTSSParams(NamedTuple):
    """:class:`FTSSGains` as the step takes them."""

    alpha1: float
    alpha2: float
    beta1: float
    beta2: float
    p1: float
    p2: float
    g1: float
    g2: float
    nns_epsilon: float
    anti_windup_rate: float
    axis_rate: tuple
    velocity_scale: tuple


#: every axis at the paper's rate, step 2's norm the paper's
PAPER_AXES = (1.0,) * 6


def ftss_virtual_control(e1, e2, w, wd, wdd, alpha1, p1, beta1, g1, nns_epsilon, rate=PAPER_AXES):
    """Step 1 of the FTSS backstepping (eq. 33-47): :meth:`FTSSLaw.virtual_control` on six floats
    each (lists or arrays; ``e1`` is clamped in place: pass a copy) and the step-1 gains. The one
    home of these equations: the law calls it, and so does the compiled loop (airship_fc.compiled).
    ``rate`` (6 floats, ours): axis i's ψ1 is ``rate_i`` times the paper's (and its rate); all 1
    is the paper's law, bit for bit."""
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
        ps = -(k * rate[i]) * xi1[i]  # eq. (36): ψ1
        es = e1[i] * wr + ps / om  # eq. (35): virtual control e2*
        xd = om * (e2[i] - e1[i] * wr)  # eq. (37): ξ̇1
        u_dot = _HALF_PI * (e2[i] * wi - e1[i] * wdi) / (wi * wi)  # eq. (43): ϱ
        omega_dot[i] = (-_HALF_PI * wdi / (wi * wi)) * sec2[i] + (math.pi / wi) * sec2[i] * tan[i] * u_dot  # (42)
        omega[i], psi1[i], e2s[i], xi1_dot[i] = om, ps, es, xd
        xi2[i] = e2[i] - es  # eq. (34)
        dot += xi1[i] * xd
    psi1_dot, e2s_dot = [0.0] * 6, [0.0] * 6
    for i in range(6):
        pd = rate[i] * (-rho1 * dot * xi1[i] - k * xi1_dot[i])  # eq. (45), (47): ψ̇1
        wi, wdi, om = w[i], wd[i], omega[i]
        psi1_dot[i] = pd
        e2s_dot[i] = (((e2[i] * wdi + e1[i] * wdd[i]) * wi - e1[i] * wdi * wdi) / (wi * wi)
                      + (pd * om - psi1[i] * omega_dot[i]) / (om * om))
    return e2s, e2s_dot, xi1, xi2, omega, omega_dot, psi1, psi1_dot, violated


def step2_gain(z, nns_epsilon, alpha2, p2, beta2, g2, scale):
    """eq. (44)'s ψ2 = c2 z as the scalar c2, of the norm of z_i / ``scale``_i (ours; all 1: the
    paper's norm, bit for bit)."""
    m2 = nns_epsilon * nns_epsilon
    for i in range(6):
        v = z[i] / scale[i]
        m2 += v * v
    return -sig_pair_gain(m2, alpha2, p2, beta2, g2)


def ftss_acceleration(e2s_dot, xi2, F, alpha2, p2, beta2, g2, nns_epsilon, rate=PAPER_AXES, scale=PAPER_AXES):
    """Step 2 (eq. 41, 44): the acceleration ``ė2* + ψ2(ξ2) - F`` (six floats) the wrench
    ``τ = M R⁻¹ acc - δ̂`` produces; ``rate`` and ``scale`` as :func:`ftss_virtual_control`'s and
    :func:`step2_gain`'s."""
    c2 = step2_gain(xi2, nns_epsilon, alpha2, p2, beta2, g2, scale)  # eq. (44): ψ2 = c2 ξ2
    return [e2s_dot[i] + (c2 * rate[i]) * xi2[i] - F[i] for i in range(6)]
