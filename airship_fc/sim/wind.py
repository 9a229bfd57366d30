"""Wind: the air's velocity (NED, m/s) around the truth airship, and the air mass's acceleration.

A wind field is the sum of

- a **mean wind** at a reference altitude, with a linear shear in altitude and an optional slow
  sinusoidal change in time;
- **continuous turbulence** of the Dryden form (MIL-F-8785C §3.7.2.2, MIL-HDBK-1797): a frozen
  field advected past the airship at ``airspeed_m_s``; longitudinal component along the mean
  wind, lateral horizontal across it, vertical down; intensities and scale lengths from the
  scenario (docs/model.md gives the sourced high-altitude values);
- discrete **1 − cos gusts** of the air mass (MIL-F-8785C §3.7.3 shape, in time).

The plant asks :meth:`WindField.at_step` once per physics step (the wind is held over the step,
as the control wrench is): ``(velocity_ned, acceleration_ned)``. The acceleration is that of the
air mass (∂W/∂t of the uniform parts: the mean change and the gusts); frozen turbulence has no
first-order material acceleration, so it acts through the air-relative velocity only
(docs/decisions.md §15). Everything is seeded: the same scenario gives the same wind in the
in-process simulation and in the SITL, step for step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from airship_fc.errors import ScenarioError
from airship_fc.validate import Integer, Number, Numbers, check, check_fields, from_table, known_keys

#: MIL-F-8785C: above 2000 ft the Dryden scale lengths are L_u = L_v = 2 L_w = 1750 ft.
HIGH_ALTITUDE_SCALE_LENGTH_M = 1750.0 * 0.3048
_NOISE_BLOCK = 4096  # normal deviates drawn at a time (one generator call per ~20 s of physics)


def dryden_psd(omega_rad_s, sigma_m_s: float, scale_length_m: float, airspeed_m_s: float, longitudinal: bool):
    """The Dryden spectrum in time frequency ω (rad/s) of a frozen field passed at airspeed V:
    one-sided, so that ∫₀^∞ Φ(ω) dω = σ² (MIL-F-8785C's forms with Ω = ω/V)::

        longitudinal: Φ_u(ω) = σ² (2L/(πV)) / (1 + (Lω/V)²)
        lateral, vertical: Φ(ω) = σ² (L/(πV)) (1 + 3(Lω/V)²) / (1 + (Lω/V)²)²
    """
    x = scale_length_m * np.asarray(omega_rad_s, dtype=float) / airspeed_m_s
    if longitudinal:
        return sigma_m_s**2 * 2.0 * scale_length_m / (math.pi * airspeed_m_s) / (1.0 + x * x)
    return sigma_m_s**2 * scale_length_m / (math.pi * airspeed_m_s) * (1.0 + 3.0 * x * x) / (1.0 + x * x) ** 2


def _discrete_filter(sigma: float, tau: float, dt: float, longitudinal: bool):
    """Exact discretization (at step ``dt``) of the Dryden shaping filter driven by white noise:
    x[k+1] = Φ x[k] + L n[k] with n ~ N(0, I), output y = c x; returns (Φ, L, c, S) as nested
    lists, S a Cholesky factor of the stationary covariance (for a stationary start).
    Longitudinal: H(s) = σ √(2τ) / (1 + τ s); lateral/vertical: H(s) = σ √τ (1 + √3 τ s) / (1 + τ s)²
    (τ = L/V), normalized so that the output variance is σ² (two-sided white noise of unit PSD)."""
    from scipy.linalg import expm, solve_continuous_lyapunov  # here: 0.15 s to import, only with turbulence
    if longitudinal:
        a = math.exp(-dt / tau)
        return [[a]], [[sigma * math.sqrt(1.0 - a * a)]], [1.0], [[sigma]]
    # controllable canonical form of (b1 s + b0)/(s² + a1 s + a0), with the gain applied to the noise
    k = sigma * math.sqrt(tau)
    A = np.array([[0.0, 1.0], [-1.0 / tau**2, -2.0 / tau]])
    B = np.array([[0.0], [k / tau**2]])
    c = [1.0, math.sqrt(3.0) * tau]
    # Van Loan: the discrete noise covariance Q = ∫₀^dt e^{As} B Bᵀ e^{Aᵀs} ds
    n = 2
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = expm(M * dt)
    phi = E[n:, n:].T
    q = phi @ E[:n, n:]
    q = 0.5 * (q + q.T)
    chol = np.linalg.cholesky(q + 1e-30 * np.eye(n))
    stationary = solve_continuous_lyapunov(A, -B @ B.T)  # A S + S Aᵀ + B Bᵀ = 0
    return phi.tolist(), chol.tolist(), c, np.linalg.cholesky(0.5 * (stationary + stationary.T)).tolist()


@dataclass(frozen=True)
class MeanWind:
    """``velocity_ned_m_s`` at ``reference_altitude_m``, changing by ``shear_ned_m_s_per_km`` per km
    of altitude above it, plus ``variation_ned_m_s`` · sin(2π t / ``variation_period_s``)."""

    velocity_ned_m_s: tuple = check((0.0, 0.0, 0.0), Numbers(3))
    reference_altitude_m: float = check(0.0, Number())
    shear_ned_m_s_per_km: tuple = check((0.0, 0.0, 0.0), Numbers(3))
    variation_ned_m_s: tuple = check((0.0, 0.0, 0.0), Numbers(3))
    variation_period_s: float = check(3600.0, Number(gt=0))

    def __post_init__(self) -> None:
        check_fields(self, "wind.mean.", ScenarioError)

    def at(self, t: float, altitude_m: float) -> tuple[list[float], list[float]]:
        """(velocity, ∂/∂t velocity) NED at time ``t`` and ``altitude_m``."""
        h = (altitude_m - self.reference_altitude_m) * 1e-3
        w = 2.0 * math.pi / self.variation_period_s
        s, c = math.sin(w * t), math.cos(w * t)
        v = [v0 + sh * h + a * s for v0, sh, a in zip(self.velocity_ned_m_s, self.shear_ned_m_s_per_km,
                                                        self.variation_ned_m_s)]
        return v, [a * w * c for a in self.variation_ned_m_s]


@dataclass(frozen=True)
class DrydenTurbulence:
    """Dryden turbulence: intensities σ (m/s) and scale lengths L (m) of the longitudinal, lateral
    and vertical components, the airspeed at which the frozen field passes, the seed."""

    intensity_m_s: tuple = check(rule=Numbers(3, ge=0))
    scale_length_m: tuple = check((HIGH_ALTITUDE_SCALE_LENGTH_M, HIGH_ALTITUDE_SCALE_LENGTH_M,
                                   0.5 * HIGH_ALTITUDE_SCALE_LENGTH_M), Numbers(3, gt=0))
    airspeed_m_s: float = check(10.0, Number(gt=0))
    seed: int = check(0, Integer(ge=0))

    def __post_init__(self) -> None:
        check_fields(self, "wind.turbulence.", ScenarioError)


@dataclass(frozen=True)
class Gust:
    """A 1 − cos gust of the air mass: ``amplitude_ned_m_s`` at its peak, from ``start_s`` for
    ``duration_s``: W = A (1 − cos(2π (t − t0)/d)) / 2."""

    amplitude_ned_m_s: tuple = check(rule=Numbers(3))
    start_s: float = check(rule=Number(ge=0, expected="a finite number >= 0 s"))
    duration_s: float = check(rule=Number(gt=0))

    def __post_init__(self) -> None:
        check_fields(self, "wind.gust.", ScenarioError)

    def at(self, t: float) -> tuple[list[float], list[float]]:
        a = t - self.start_s
        if a <= 0.0 or a >= self.duration_s:
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        w = 2.0 * math.pi / self.duration_s
        g, gd = 0.5 * (1.0 - math.cos(w * a)), 0.5 * w * math.sin(w * a)
        return [g * v for v in self.amplitude_ned_m_s], [gd * v for v in self.amplitude_ned_m_s]


@dataclass(frozen=True)
class WindSpec:
    """A scenario's ``[wind]``: the mean wind, the turbulence (or None), the gusts."""

    mean: MeanWind = MeanWind()
    turbulence: DrydenTurbulence | None = None
    gusts: tuple[Gust, ...] = ()

    def field(self, physics_dt: float) -> "WindField":
        return WindField(self, physics_dt)


class WindField:
    """The wind of one flight at physics step ``physics_dt``: stateful (the turbulence filters
    advance one step per call), so each plant owns its own."""

    def __init__(self, spec: WindSpec, physics_dt: float):
        self.spec = spec
        self.dt = float(physics_dt)
        self.step = 0
        t = spec.turbulence
        self._turb = None
        if t is not None and any(s > 0 for s in t.intensity_m_s):
            self._turb = [_discrete_filter(s, L / t.airspeed_m_s, self.dt, i == 0)
                          for i, (s, L) in enumerate(zip(t.intensity_m_s, t.scale_length_m))]
            self._rng = np.random.default_rng(t.seed)
            self._noise, self._used = None, _NOISE_BLOCK
            # a stationary start: the filters' states drawn from their steady distribution
            self._x = [(np.asarray(f[3]) @ self._rng.standard_normal(len(f[3]))).tolist() for f in self._turb]
        mn, me = spec.mean.velocity_ned_m_s[0], spec.mean.velocity_ned_m_s[1]
        h = math.hypot(mn, me)
        self._along = (mn / h, me / h) if h > 0 else (1.0, 0.0)  # the turbulence's longitudinal axis

    def _normals(self) -> np.ndarray:
        if self._used >= _NOISE_BLOCK:
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 5)).tolist()
            self._used = 0
        row = self._noise[self._used]
        self._used += 1
        return row

    def turbulence_components(self) -> list[float]:
        """The current turbulence (longitudinal, lateral, vertical: along the mean wind, across
        it horizontally, down) in m/s."""
        if self._turb is None:
            return [0.0, 0.0, 0.0]
        (u,), (v0, v1), (w0, w1) = self._x
        cv, cw = self._turb[1][2], self._turb[2][2]
        return [u, cv[0] * v0 + cv[1] * v1, cw[0] * w0 + cw[1] * w1]

    def _advance_turbulence(self) -> None:
        """One step of the three filters (written out: this runs at the physics rate)."""
        e0, e1, e2, e3, e4 = self._normals()
        (pu,), (lu,) = self._turb[0][0][0], self._turb[0][1][0]
        (u,), (v0, v1), (w0, w1) = self._x
        (a, b), (c, d) = self._turb[1][0]
        (la, _), (lc, ld) = self._turb[1][1]
        (aw, bw), (cw, dw) = self._turb[2][0]
        (law, _), (lcw, ldw) = self._turb[2][1]
        self._x = [[pu * u + lu * e0],
                   [a * v0 + b * v1 + la * e1, c * v0 + d * v1 + lc * e1 + ld * e2],
                   [aw * w0 + bw * w1 + law * e3, cw * w0 + dw * w1 + lcw * e3 + ldw * e4]]

    def at_step(self, t: float, altitude_m: float) -> tuple[list[float], list[float]]:
        """(air velocity, air-mass acceleration), NED, to hold over the physics step starting at
        ``t`` (one call per step: the turbulence advances here)."""
        v, a = self.spec.mean.at(t, altitude_m)
        for g in self.spec.gusts:
            gv, ga = g.at(t)
            v = [x + y for x, y in zip(v, gv)]
            a = [x + y for x, y in zip(a, ga)]
        if self._turb is not None:
            if self.step > 0:
                self._advance_turbulence()
            lo, la, ve = self.turbulence_components()
            cn, ce = self._along
            v = [v[0] + cn * lo - ce * la, v[1] + ce * lo + cn * la, v[2] + ve]
        self.step += 1
        return v, a


def make_wind(table: dict | None) -> WindSpec | None:
    """From a scenario's ``[wind]`` table (``mean``, ``turbulence``, ``gust`` = a list of
    tables); None when there is no wind."""
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ScenarioError(f"expected a table, got {table!r}", key="wind")
    known_keys(table, ("mean", "turbulence", "gust"), "wind", error=ScenarioError)
    mean = from_table(MeanWind, table.get("mean"), "wind.mean", error=ScenarioError)
    turb = None
    if "turbulence" in table:
        turb = from_table(DrydenTurbulence, table["turbulence"], "wind.turbulence", error=ScenarioError)
    gusts = table.get("gust", [])
    if isinstance(gusts, dict):
        gusts = [gusts]
    if not isinstance(gusts, list):
        raise ScenarioError(f"expected a list of gust tables ([[wind.gust]]), got {gusts!r}", key="wind.gust")
    return WindSpec(mean, turb, tuple(from_table(Gust, g, "wind.gust", error=ScenarioError) for g in gusts))
