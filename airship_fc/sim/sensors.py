"""Sensors: what the controller is told about the truth, when, and how wrong.

Two units, each sampled at its own rate and delivered after its own latency:

- **GNSS** (default: a u-blox NEO-M8N class receiver): NED position and velocity. Position
  error = a first-order Gauss–Markov bias (the slowly wandering multipath / ionosphere part
  that no filter can average away) + white noise; velocity error white.
- **AHRS / INS** (default: a Moog Crossbow NAV440 class GPS-aided AHRS): roll, pitch, yaw and
  body rates. Attitude error = Gauss–Markov bias + white noise; rate error = a slowly drifting
  gyro bias (Gauss–Markov, the data sheet's in-run bias stability) + white noise.

A third unit, **air data** (a 3-axis ultrasonic anemometer on a boom, Gill WindMaster class),
measures the air-relative velocity in body axes: the fins' effectiveness and the nominal
model's aerodynamic terms need it; it feeds the controller's wind estimate, not the state
estimator. Defaults and their sources: docs/model.md "Sensors". Sampling happens at control instants
(``k·dt``): a sensor with rate f samples every ``round(1/(f·dt))`` control steps and its
measurement is delivered ``round(latency/dt)`` steps later (both must be whole numbers of
steps within 1 %, or the scenario is refused). Values are rounded to single precision and
times to whole milliseconds — what MAVLink's ATTITUDE and LOCAL_POSITION_NED carry — so the
in-process simulation and the SITL's MAVLink streams hand the estimator the very same numbers.
Every unit has its own random stream from the scenario's seed (changing one unit's rate does
not change the other's noise).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from airship_fc.core.estimator import AHRS, GNSS, Measurement
from airship_fc.core.kinematics import rot_zeta_entries
from airship_fc.errors import ScenarioError
from airship_fc.validate import Integer, Number, Numbers, check, check_fields, from_table, known_keys

_DEG = math.pi / 180.0
AIR_DATA = "air_data"
__all__ = ["AHRS", "GNSS", "Measurement", "GnssSpec", "AhrsSpec", "SensorSpec", "SensorSuite", "make_sensors"]


@dataclass(frozen=True)
class GnssSpec:
    """GNSS receiver: rate Hz, latency s, 1-σ errors per axis (m, m/s), bias correlation time s."""

    rate_hz: float = check(5.0, Number(gt=0))
    latency_s: float = check(0.12, Number(ge=0))
    position_white_std_m: tuple = check((0.3, 0.3, 0.5), Numbers(3, ge=0))  # north, east, down
    position_bias_std_m: tuple = check((1.5, 1.5, 2.5), Numbers(3, ge=0))
    position_bias_time_s: float = check(300.0, Number(gt=0))
    velocity_std_m_s: tuple = check((0.05, 0.05, 0.08), Numbers(3, ge=0))

    def __post_init__(self):
        check_fields(self, "sensors.gnss.", ScenarioError)


@dataclass(frozen=True)
class AhrsSpec:
    """Attitude and heading reference: rate Hz, latency s, 1-σ errors per axis."""

    rate_hz: float = check(50.0, Number(gt=0))
    latency_s: float = check(0.02, Number(ge=0))
    attitude_white_std_rad: tuple = check((0.1 * _DEG, 0.1 * _DEG, 0.2 * _DEG), Numbers(3, ge=0))
    attitude_bias_std_rad: tuple = check((0.3 * _DEG, 0.3 * _DEG, 0.6 * _DEG), Numbers(3, ge=0))
    attitude_bias_time_s: float = check(100.0, Number(gt=0))
    rate_white_std_rad_s: tuple = check((0.05 * _DEG,) * 3, Numbers(3, ge=0))
    rate_bias_std_rad_s: tuple = check((10.0 * _DEG / 3600.0,) * 3, Numbers(3, ge=0))  # 10°/h in-run
    rate_bias_time_s: float = check(600.0, Number(gt=0))

    def __post_init__(self):
        check_fields(self, "sensors.ahrs.", ScenarioError)


@dataclass(frozen=True)
class AirDataSpec:
    """Air-relative velocity sensor (body FRD): rate Hz, latency s, 1-σ white error per axis m/s."""

    rate_hz: float = check(10.0, Number(gt=0))
    latency_s: float = check(0.1, Number(ge=0))
    velocity_std_m_s: tuple = check((0.2, 0.2, 0.2), Numbers(3, ge=0))

    def __post_init__(self):
        check_fields(self, "sensors.air_data.", ScenarioError)


@dataclass(frozen=True)
class SensorSpec:
    """The sensor suite of a scenario ([sensors]); ``seed`` feeds every unit's random stream."""

    gnss: GnssSpec = field(default_factory=GnssSpec)
    ahrs: AhrsSpec = field(default_factory=AhrsSpec)
    air_data: AirDataSpec = field(default_factory=AirDataSpec)
    seed: int = check(0, Integer(ge=0))

    def __post_init__(self):
        check_fields(self, "sensors.", ScenarioError)

    def suite(self, dt: float) -> "SensorSuite":
        return SensorSuite(self, dt)

    def schedule(self, dt: float) -> dict:
        """Per unit: (sample every n control steps, delivered after m steps), checked."""
        return {GNSS: _schedule(self.gnss.rate_hz, self.gnss.latency_s, dt, "sensors.gnss"),
                AHRS: _schedule(self.ahrs.rate_hz, self.ahrs.latency_s, dt, "sensors.ahrs"),
                AIR_DATA: _schedule(self.air_data.rate_hz, self.air_data.latency_s, dt, "sensors.air_data")}


def _schedule(rate_hz: float, latency_s: float, dt: float, section: str) -> tuple[int, int]:
    every = 1.0 / (rate_hz * dt)
    if every < 1.0 - 1e-9 or abs(every - round(every)) > 0.01 * every:
        raise ScenarioError(f"a sensor must sample every whole number of control periods ({dt * 1e3:g} ms); "
                            f"{rate_hz:g} Hz is every {every:.3g}", key=f"{section}.rate_hz")
    lag = latency_s / dt
    if abs(lag - round(lag)) > 0.01 * max(lag, 1.0):
        raise ScenarioError(f"a latency must be a whole number of control periods ({dt * 1e3:g} ms); "
                            f"{latency_s:g} s is {lag:.3g}", key=f"{section}.latency_s")
    return int(round(every)), int(round(lag))


def make_sensors(table: dict | None) -> SensorSpec | None:
    """From a scenario's ``[sensors]`` table (``gnss``, ``ahrs`` subtables, ``seed``); None
    when there is none (the controller then sees the truth, as in the paper)."""
    if table is None:
        return None
    if not isinstance(table, dict):
        raise ScenarioError(f"expected a table, got {table!r}", key="sensors")
    known_keys(table, ("gnss", "ahrs", "air_data", "seed"), "sensors", error=ScenarioError)
    gnss = from_table(GnssSpec, table.get("gnss"), "sensors.gnss", error=ScenarioError)
    ahrs = from_table(AhrsSpec, table.get("ahrs"), "sensors.ahrs", error=ScenarioError)
    air = from_table(AirDataSpec, table.get("air_data"), "sensors.air_data", error=ScenarioError)
    return from_table(SensorSpec, {k: v for k, v in table.items() if k == "seed"}, "sensors", error=ScenarioError,
                      gnss=gnss, ahrs=ahrs, air_data=air)


def single(values) -> np.ndarray:
    """Rounded to IEEE single precision (as MAVLink's float fields carry them), as float64."""
    out = np.empty(len(values))
    for i in range(len(values)):
        out[i] = np.float32(values[i])
    return out


def gauss_markov_step(value, a, gain, noise) -> np.ndarray:
    """One sample of first-order Gauss–Markov processes: b ← a b + σ√(1 − a²) n (``gain``)."""
    return a * value + gain * noise


def gnss_output(q, n, white, bias) -> np.ndarray:
    """A GNSS output of the true state ``q`` (12,): NED position + the bias (3) + white noise,
    NED velocity R_ζ(η) ν + white noise; ``n`` its 6 white normals, ``white`` their 1-σ."""
    phi, theta, psi, u, v, w = q[3], q[4], q[5], q[6], q[7], q[8]
    # v_ned = R_ζ(η) ν (eq. 11, the kinematics' one definition of its entries)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rot_zeta_entries(
        math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta), math.sin(psi), math.cos(psi))
    true = np.array([q[0], q[1], q[2], r00 * u + r01 * v + r02 * w, r10 * u + r11 * v + r12 * w,
                     r20 * u + r21 * v + r22 * w])
    err = white * n[:6]
    err[:3] += bias
    return single(true + err)


def ahrs_output(q, n, white, attitude_bias, rate_bias) -> np.ndarray:
    """An AHRS output of the true state: roll, pitch, yaw (wrapped to [-π, π)) and the body
    rates, each + its bias + white noise (``n`` the 6 white normals)."""
    err = white * n[:6]
    err[:3] += attitude_bias
    err[3:] += rate_bias
    z = np.array([q[3], q[4], q[5], q[9], q[10], q[11]]) + err
    z[2] = (z[2] + math.pi) % (2.0 * math.pi) - math.pi
    return single(z)


def air_data_output(air_velocity_frd_m_s, std, n) -> np.ndarray:
    """An air-data output: the true air-relative velocity (body FRD) + white noise."""
    return single(np.array([air_velocity_frd_m_s[0] + std[0] * n[0], air_velocity_frd_m_s[1] + std[1] * n[1],
                            air_velocity_frd_m_s[2] + std[2] * n[2]]))


class _GaussMarkov:
    """First-order Gauss–Markov processes sampled every ``dt_s``: b ← a b + σ √(1 − a²) n,
    a = exp(−dt/τ), started from their stationary distribution N(0, σ²)."""

    def __init__(self, sigma, tau_s: float, dt_s: float, rng: np.random.Generator):
        self.sigma = np.asarray(sigma, dtype=float)
        self.a = math.exp(-dt_s / tau_s)
        self.gain = self.sigma * math.sqrt(1.0 - self.a * self.a)
        self.value = self.sigma * rng.standard_normal(len(self.sigma))

    def advance(self, noise: np.ndarray) -> np.ndarray:
        self.value = gauss_markov_step(self.value, self.a, self.gain, noise)
        return self.value


class SensorSuite:
    """The sensors of one flight at control period ``dt``: :meth:`sample` once per control step
    with the true state; it returns the measurements delivered at that step (oldest first)."""

    def __init__(self, spec: SensorSpec, dt: float):
        self.spec = spec
        self.dt = float(dt)
        sched = spec.schedule(dt)
        (self.gnss_every, self.gnss_lag), (self.ahrs_every, self.ahrs_lag) = sched[GNSS], sched[AHRS]
        self.air_every, self.air_lag = sched[AIR_DATA]
        # spawn(3): the first two children are those spawn(2) gave before air data existed
        gnss_rng, ahrs_rng, air_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(spec.seed).spawn(3))
        self._air_rng = air_rng
        self._air_pending: deque = deque()
        self.air_velocity: tuple | None = None
        self.air_delivered_step: int | None = None  # the step the newest output was delivered at
        self.air_delivered_time_ms = 0
        self._gnss_rng, self._ahrs_rng = gnss_rng, ahrs_rng
        g, a = spec.gnss, spec.ahrs
        self._pos_bias = _GaussMarkov(g.position_bias_std_m, g.position_bias_time_s, self.gnss_every * dt, gnss_rng)
        self._att_bias = _GaussMarkov(a.attitude_bias_std_rad, a.attitude_bias_time_s, self.ahrs_every * dt, ahrs_rng)
        self._rate_bias = _GaussMarkov(a.rate_bias_std_rad_s, a.rate_bias_time_s, self.ahrs_every * dt, ahrs_rng)
        self._gnss_white = np.concatenate([g.position_white_std_m, g.velocity_std_m_s])
        self._ahrs_white = np.concatenate([a.attitude_white_std_rad, a.rate_white_std_rad_s])
        # per unit, (delivery step, Measurement) in order: one latency per unit keeps each FIFO
        self._pending = {GNSS: deque(), AHRS: deque()}
        self.produced = {GNSS: 0, AHRS: 0}

    def time_ms(self, k: int) -> int:
        return int(round(k * self.dt * 1e3))

    def _gnss(self, k: int, q: np.ndarray) -> Measurement:
        n = self._gnss_rng.standard_normal(9)
        bias = self._pos_bias.advance(n[6:])
        return Measurement(GNSS, self.time_ms(k), tuple(gnss_output(q, n, self._gnss_white, bias).tolist()))

    def _ahrs(self, k: int, q: np.ndarray) -> Measurement:
        n = self._ahrs_rng.standard_normal(12)
        z = ahrs_output(q, n, self._ahrs_white, self._att_bias.advance(n[6:9]), self._rate_bias.advance(n[9:]))
        return Measurement(AHRS, self.time_ms(k), tuple(z.tolist()))

    def air_data(self, k: int, air_velocity_frd_m_s) -> tuple | None:
        """The air-data unit, called once per control step with the true air-relative velocity
        (body FRD, 3 floats): samples it where the unit does and returns the newest output
        delivered by step ``k`` (m/s, single precision; None before the first)."""
        pending = self._air_pending
        if k % self.air_every == 0:
            n = self._air_rng.standard_normal(3)
            z = air_data_output(air_velocity_frd_m_s, self.spec.air_data.velocity_std_m_s, n)
            pending.append((k + self.air_lag, tuple(z.tolist())))
        while pending and pending[0][0] <= k:
            step, self.air_velocity = pending.popleft()
            self.air_delivered_step = k
            self.air_delivered_time_ms = self.time_ms(step - self.air_lag)  # the instant measured
        return self.air_velocity

    def sample(self, k: int, q: np.ndarray) -> list[Measurement]:
        """Measure the true state ``q`` (12,) of control step ``k`` where a unit samples, and
        return what is delivered at step ``k``."""
        gnss, ahrs = self._pending[GNSS], self._pending[AHRS]
        if k % self.ahrs_every == 0:
            ahrs.append((k + self.ahrs_lag, self._ahrs(k, q)))
            self.produced[AHRS] += 1
        if k % self.gnss_every == 0:
            gnss.append((k + self.gnss_lag, self._gnss(k, q)))
            self.produced[GNSS] += 1
        out = []
        while gnss and gnss[0][0] <= k:
            out.append(gnss.popleft()[1])
        while ahrs and ahrs[0][0] <= k:
            out.append(ahrs.popleft()[1])
        if len(out) > 1:
            out.sort(key=lambda m: m.time_ms)  # stable: at equal times GNSS first
        return out
