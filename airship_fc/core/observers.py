"""Disturbance observers behind one interface (FTSDO, eq. 25-31, two variants).

    estimate(ctx) -> δ̂      body-frame disturbance wrench estimate (6,), N and N·m
    advance(ctx, τ_applied)  propagate the observer over the coming control period under
                             the wrench actually applied (zero-order hold)

- :class:`PaperFTSDO` ("paper"): the paper's structure. Auxiliary filter (27), ``s1 = e2 - ê2``,
  observer (29) on ``ŝ1`` with ``ṡ1`` from a backward difference of ``s1`` over one control
  period (the paper's ``ṡ2/k2``; ``k2`` cancels out and has no effect). Noise-free it is
  nearly exact; its error grows like sensor noise / dt.
- :class:`AccelFreeFTSDO` ("accel-free"): a fixed-time synchronized extended-state observer
  of the velocity-error dynamics that needs no differentiated measurement.

Decisions and their reasons: docs/decisions.md ("Observer").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from airship_fc.core.laws import POSITIVE, gains_from_dict, lemma3_exponents
from airship_fc.core.nns import sig_pair_gain
from airship_fc.errors import ConfigError
from airship_fc.validate import Number, check, check_fields, one_of


class DisturbanceObserver(Protocol):
    name: str

    def estimate(self, ctx) -> np.ndarray:
        ...

    def advance(self, ctx, wrench_applied: np.ndarray) -> None:
        ...

    def reset(self) -> None:
        ...

    def retune(self, gains) -> None:
        """New gains (validated) from the next step on; the estimate's state is kept."""
        ...


@dataclass(frozen=True)
class PaperFTSDOGains:
    """Table 1 (FTSDO): α, β, p, g, k1, k2."""

    alpha: float = check(2.0, POSITIVE)
    beta: float = check(2.0, POSITIVE)
    p: float = check(0.65, Number())
    g: float = check(1.1, Number())
    k1: float = check(0.05, POSITIVE)
    k2: float = check(3.0, POSITIVE)
    nns_epsilon: float = check(1e-6, Number(ge=0))

    def __post_init__(self) -> None:
        check_fields(self, "gains.observer.")
        lemma3_exponents(self, "gains.observer", ("p", "g"))


def paper_ftsdo_update(e2, F, drive_now, e2_prev, f_prev, drive_prev, e2_hat_prev, s1_hat_prev, s1_prev,
                       decay, gain, dt, k1, alpha, p, beta, g, nns_epsilon):
    """One step of :class:`PaperFTSDO` after the first (six floats each): from this step's
    ``e2``, ``F`` and filter drive ``R M⁻¹ τ_prev``, the previous step's (``*_prev``) and the
    filter's state, returns ``(ê2, ŝ1, s1, lumped)`` with ``δ̂ = M R⁻¹ lumped``. ``gain`` is
    half the filter's ZOH gain (trapezoid). The one home of eq. (27)-(29) (the observer and the
    compiled loop, airship_fc.compiled, call it)."""
    # eq. (27): ê̇2 = -k1 ê2 + R M⁻¹ τ over the last period, τ held, R M⁻¹ trapezoidal
    e2_hat = [decay * e2_hat_prev[i] + gain * (drive_prev[i] + drive_now[i]) for i in range(6)]
    s1 = [e2[i] - e2_hat[i] for i in range(6)]  # eq. (28)
    s1_dot = [(s1[i] - s1_prev[i]) / dt for i in range(6)]  # the paper's ṡ2/k2, at the period's midpoint
    tilde_prev = [s1_prev[i] - s1_hat_prev[i] for i in range(6)]
    q = nns_epsilon * nns_epsilon
    for v in tilde_prev:
        q += v * v
    c = sig_pair_gain(q, alpha, p, beta, g)  # α sig^p + β sig^g = c s̃
    s1_hat = [s1_hat_prev[i] + dt * (s1_dot[i] + c * tilde_prev[i]) for i in range(6)]  # eq. (29), line 1
    h = 0.5 * k1
    # eq. (29), lines 2-3: δ̄̂ = k1 ŝ1 + ṡ1 and δ̂ = M R⁻¹ (δ̄̂ - k1 e2 - F), all at the midpoint
    lumped = [h * (s1_hat_prev[i] + s1_hat[i]) + s1_dot[i] - h * (e2_prev[i] + e2[i]) - 0.5 * (f_prev[i] + F[i])
              for i in range(6)]
    return e2_hat, s1_hat, s1, lumped


class PaperFTSDO:
    """eq. (25)-(31) in discrete time at the control period ``dt``.

    With ``ṡ1[k] = (s1[k] - s1[k-1])/dt`` and
    ``ŝ1[k] = ŝ1[k-1] + dt (ṡ1[k] + α sig^p(s̃1[k-1]) + β sig^g(s̃1[k-1]))``, the error obeys
    ``s̃1[k] = s̃1[k-1] - dt (α sig^p + β sig^g)(s̃1[k-1])``: exactly the Euler step of
    Lemma 3's system, whatever the disturbance.

    A backward difference is the mean rate over the last period, i.e. the rate at its
    midpoint. Every other term that enters δ̂ (the filter's drive ``R M⁻¹ τ``, ``k1 e2``,
    ``F(e1, e2)``, ``ŝ1``) is therefore taken at the same midpoint (trapezoid), which makes
    the estimate second-order accurate in dt; it then estimates δ half a period ago.
    (Mixing the mean rate with end-of-period terms, the naive reading, leaves an O(dt)
    error of up to 6 % of the disturbance during the transient: docs/decisions.md.)
    Initial state ``ê2 = ŝ1 = 0`` (so ``s̃1(0) = e2(0)``); the first step has no
    difference yet and returns ``δ̂ = 0``.
    """

    name = "paper"

    def __init__(self, dt: float, gains: PaperFTSDOGains | None = None):
        self.dt = float(dt)
        self.retune(gains or PaperFTSDOGains())
        self.reset()

    def retune(self, gains: PaperFTSDOGains) -> None:
        """New gains from the next step on, the estimate's state kept."""
        self.gains = gains
        self._decay = math.exp(-gains.k1 * self.dt)
        self._gain = (1.0 - self._decay) / gains.k1

    def reset(self) -> None:
        self.e2_hat = [0.0] * 6
        self.s1_hat = [0.0] * 6
        self.s1_tilde = [0.0] * 6
        self._s1_prev = None
        self._prev = None  # (e2, F, R M⁻¹ τ at the previous step, τ) as lists

    def estimate(self, ctx) -> np.ndarray:
        G = self.gains
        e2 = ctx.e2.tolist()
        if self._prev is None:
            self._s1_prev = [e2[i] - self.e2_hat[i] for i in range(6)]  # eq. (28)
            self.s1_tilde = [self._s1_prev[i] - self.s1_hat[i] for i in range(6)]
            return np.zeros(6)
        e2_prev, f_prev, drive_prev, tau_prev = self._prev
        drive_now = (ctx.RMinv @ tau_prev).tolist()
        e2_hat, s1_hat, s1, lumped = paper_ftsdo_update(
            e2, ctx.F.tolist(), drive_now, e2_prev, f_prev, drive_prev, self.e2_hat, self.s1_hat, self._s1_prev,
            self._decay, 0.5 * self._gain, self.dt, G.k1, G.alpha, G.p, G.beta, G.g, G.nns_epsilon)
        self.e2_hat, self.s1_hat, self._s1_prev = e2_hat, s1_hat, s1
        self.s1_tilde = [s1[i] - s1_hat[i] for i in range(6)]
        return ctx.MRinv @ lumped

    def advance(self, ctx, wrench_applied: np.ndarray) -> None:
        tau = np.array(wrench_applied, dtype=float)
        self._prev = (ctx.e2.tolist(), ctx.F.tolist(), (ctx.RMinv @ tau).tolist(), tau)


@dataclass(frozen=True)
class AccelFreeGains:
    """Gains of the extended-state FTSDO (PAPER_NOTES, variant 2). ``p, g`` as Table 1."""

    l1: float = check(2.0, POSITIVE)
    l2: float = check(2.0, POSITIVE)
    l3: float = check(1.0, POSITIVE)
    l4: float = check(1.0, POSITIVE)
    p: float = check(0.65, Number())
    g: float = check(1.1, Number())
    nns_epsilon: float = check(1e-6, Number(ge=0))

    def __post_init__(self) -> None:
        check_fields(self, "gains.observer.")
        if not 0.5 < self.p < 1 < self.g:
            raise ConfigError(f"needs 0.5 < p < 1 < g (so 2p-1 > 0), got {self.p}, {self.g}", key="gains.observer.p")


def accel_free_rates(err, F, drive, z2, l1, l2, l3, l4, p, g, nns_epsilon):
    """``(ż1, ż2)`` of :class:`AccelFreeFTSDO` ((6,) arrays) for the error ``ẽ = e2 - z1``, the
    known dynamics ``F``, the drive ``R M⁻¹ τ`` and the state ``z2``."""
    q = float(err @ err) + nns_epsilon**2
    z1_dot = F + drive + z2 + sig_pair_gain(q, l1, p, l2, g) * err
    z2_dot = sig_pair_gain(q, l3, 2.0 * p - 1.0, l4, 2.0 * g - 1.0) * err
    return z1_dot, z2_dot


class AccelFreeFTSDO:
    """Fixed-time synchronized extended-state observer, ``d = R M⁻¹ δ``:

    ``ż1 = F(e1, e2) + R M⁻¹ τ + z2 + l1 sig^p(ẽ) + l2 sig^g(ẽ)``,
    ``ż2 = l3 sig^(2p-1)(ẽ) + l4 sig^(2g-1)(ẽ)``, ``ẽ = e2 - z1``, ``δ̂ = M R⁻¹ z2``;
    Euler steps at the control period. Start: ``z1 = e2(0)``, ``z2 = 0``.
    """

    name = "accel-free"

    def __init__(self, dt: float, gains: AccelFreeGains | None = None):
        self.gains = gains or AccelFreeGains()
        self.dt = float(dt)
        self.reset()

    def retune(self, gains: AccelFreeGains) -> None:
        """New gains from the next step on, the estimate's state kept."""
        self.gains = gains

    def reset(self) -> None:
        self.z1 = None
        self.z2 = np.zeros(6)
        self._err = np.zeros(6)

    def estimate(self, ctx) -> np.ndarray:
        if self.z1 is None:
            self.z1 = ctx.e2.copy()
        self._err = ctx.e2 - self.z1
        return ctx.MRinv @ self.z2

    def advance(self, ctx, wrench_applied: np.ndarray) -> None:
        G = self.gains
        z1_dot, z2_dot = accel_free_rates(self._err, ctx.F, ctx.RMinv @ wrench_applied, self.z2, G.l1, G.l2, G.l3,
                                          G.l4, G.p, G.g, G.nns_epsilon)
        self.z1 = self.z1 + self.dt * z1_dot
        self.z2 = self.z2 + self.dt * z2_dot


#: The observer a flight over MAVLink (the service, and the offline rerun of its log) uses unless
#: told otherwise, in lockstep as in real time: the paper's FTSDO differentiates the velocity it
#: is given, which amplifies any measurement noise (docs/decisions.md §16); a service never knows
#: that its state is exact. The reproduction (simulate, reproduce, demo) names the paper's.
FLIGHT_DEFAULT_OBSERVER = "accel-free"

OBSERVERS = {
    "paper": (PaperFTSDO, PaperFTSDOGains),
    "accel-free": (AccelFreeFTSDO, AccelFreeGains),
}


def make_observer(name: str, dt: float, gains: dict | None = None) -> DisturbanceObserver:
    obs_cls, gains_cls = OBSERVERS[one_of(name, "controller.observer", OBSERVERS, what="observer")]
    return obs_cls(dt, gains_from_dict(gains_cls, gains, "gains.observer"))
