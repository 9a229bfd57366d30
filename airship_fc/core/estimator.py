"""State estimation: delayed, multi-rate, noisy measurements -> one state at each control step.

:class:`ModelEkf` is an extended Kalman filter on the controller's own 12-state
``q = [η; ν]`` (NED position m, roll/pitch/yaw rad; body FRD velocity m/s, rates rad/s):

- **prediction** with the nominal model of eq. (16) (``AirshipModel.derivative_list``, one
  Heun step per control period) under the wrench the service applied over that period — the
  filter knows what it commanded, so the model carries the state between measurements;
  process noise is the unmodelled acceleration (wind, model mismatch): ``accel_std``;
- **covariance** propagated with ``F = I + A·dt``, ``A = ∂f/∂q`` by forward differences of the
  same model, re-linearized every ``relinearize_steps`` periods (the airship changes slowly);
- **the air mass**: with a wind estimate (the controller's, from air data) the model is
  evaluated in that air, as the controller's own model is (docs/estimation.md "The air");
- **updates**: AHRS ``z = [η; ω]`` (linear; yaw innovation wrapped), GNSS
  ``z = [p; R_ζ(η) ν]`` (eq. 11; the velocity row's Jacobian in η by central differences);
- **latency compensation**: each measurement is fused at the control step it *measured*
  (its time stamp), not when it arrived: the filter keeps the last ``window_s`` of priors,
  covariances, wrenches and measurements, goes back to the oldest new measurement and runs
  forward again (re-fusing what it already had). The estimate handed to the controller is
  therefore the state at the control instant, predicted through the latency with the
  wrenches actually applied.

:class:`RawEstimator` is the "no estimator" baseline: the latest measurement of each unit
as it is, no filtering, no latency compensation (what a controller reading ATTITUDE +
LOCAL_POSITION_NED directly gets).

Both take :class:`~airship_fc.sim.sensors.Measurement`-shaped tuples ``(kind, time_ms,
values)``; time ``time_ms`` maps to control step ``round(time_ms / (1000 dt))``. Pure math:
no I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from airship_fc.core.kinematics import frd_to_ned, ned_to_frd, rot_zeta, wrap_angle
from airship_fc.core.linalg import solve
from airship_fc.core.model import AirshipModel, air_derivative, still_air_derivative
from airship_fc.errors import ConfigError
from airship_fc.validate import Flag, Number, Numbers, Text, check, check_fields

GNSS, AHRS = "gnss", "ahrs"


class Measurement(NamedTuple):
    """One sensor output: ``kind`` GNSS or AHRS; ``time_ms`` the instant it measures (the
    vehicle's clock, whole ms); ``values`` 6 floats: GNSS = north, east, down m, v_north,
    v_east, v_down m/s; AHRS = roll, pitch, yaw rad (yaw in [-π, π)), p, q, r rad/s body FRD.
    Made by the simulated sensors (``sim.sensors``) or decoded from MAVLink
    (``mavlink.state.sensor_output``): the same numbers either way."""

    kind: str
    time_ms: int
    values: tuple


ESTIMATORS = ("ekf", "raw")
_AHRS_IDX = np.array([3, 4, 5, 9, 10, 11])
_NO_INPUT = ([0.0] * 6, None)  # no wrench recorded for a step: nothing applied, still air


@dataclass(frozen=True)
class EstimatorSpec:
    """[estimator]: ``kind`` ekf | raw; process noise (1-σ unmodelled accelerations, per
    √s: body linear m/s², angular rad/s²); measurement 1-σ (default: the sensors' total error,
    white and bias together); the history window s; re-linearization period (control steps);
    whether the prediction adds the observer's δ̂ to the applied wrench (docs/decisions.md §16)."""

    kind: str = check("ekf", Text(choices=ESTIMATORS))
    accel_std_m_s2: tuple = check((0.05, 0.05, 0.05), Numbers(3, gt=0))
    angular_accel_std_rad_s2: tuple = check((1e-4, 1e-4, 1e-4), Numbers(3, gt=0))
    gnss_position_std_m: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    gnss_velocity_std_m_s: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    ahrs_attitude_std_rad: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    ahrs_rate_std_rad_s: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    window_s: float = check(0.5, Number(gt=0))
    relinearize_steps: int = check(10, Number(ge=1))
    use_disturbance_estimate: bool = check(True, Flag())

    def __post_init__(self):
        check_fields(self, "estimator.", ConfigError)
        object.__setattr__(self, "relinearize_steps", int(self.relinearize_steps))

    def with_sensor_noise(self, sensors) -> "EstimatorSpec":
        """Fill the measurement σ not given from a sensor spec (its white and bias errors together)."""
        def total(*parts):
            return tuple(math.sqrt(sum(p[i] ** 2 for p in parts)) or 1e-9 for i in range(3))

        g, a = sensors.gnss, sensors.ahrs
        return EstimatorSpec(
            kind=self.kind, accel_std_m_s2=self.accel_std_m_s2, angular_accel_std_rad_s2=self.angular_accel_std_rad_s2,
            gnss_position_std_m=self.gnss_position_std_m or total(g.position_white_std_m, g.position_bias_std_m),
            gnss_velocity_std_m_s=self.gnss_velocity_std_m_s or total(g.velocity_std_m_s),
            ahrs_attitude_std_rad=self.ahrs_attitude_std_rad or total(a.attitude_white_std_rad,
                                                                      a.attitude_bias_std_rad),
            ahrs_rate_std_rad_s=self.ahrs_rate_std_rad_s or total(a.rate_white_std_rad_s, a.rate_bias_std_rad_s),
            window_s=self.window_s, relinearize_steps=self.relinearize_steps,
            use_disturbance_estimate=self.use_disturbance_estimate)


def make_estimator(spec: EstimatorSpec, model: AirshipModel, dt: float):
    return ModelEkf(spec, model, dt) if spec.kind == "ekf" else RawEstimator(dt)


def _initial_state(gnss_values, ahrs_values) -> np.ndarray:
    """q from one GNSS and one AHRS output: body velocity = R_ζ(η)ᵀ v_ned."""
    return initial_state(np.asarray(gnss_values, dtype=float), np.asarray(ahrs_values, dtype=float))


def initial_state(gnss, ahrs) -> np.ndarray:
    """:func:`_initial_state` on two (6,) arrays (the compiled loop calls this)."""
    nu = rot_zeta(ahrs[0], ahrs[1], ahrs[2]).T @ gnss[3:6].copy()
    return np.array([gnss[0], gnss[1], gnss[2], ahrs[0], ahrs[1], ahrs[2], nu[0], nu[1], nu[2], ahrs[3], ahrs[4],
                     ahrs[5]])


def model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned):
    """The nominal model's ``[ẏ; ẋ]`` for the EKF: in still air, or in an air mass moving at
    ``wind_ned`` (NED m/s, no acceleration) when ``has_air``."""
    if has_air:
        return air_derivative(consts, minv, air_consts, q, wrench, wind_ned, (0.0, 0.0, 0.0))
    return still_air_derivative(consts, minv, q, wrench)


def ekf_predict(consts, minv, air_consts, q, wrench, has_air, wind_ned, dt) -> np.ndarray:
    """One Heun step of the nominal model over ``dt`` under the applied wrench (yaw wrapped)."""
    k1 = model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned)
    mid = np.empty(12)
    for i in range(12):
        mid[i] = q[i] + dt * k1[i]
    k2 = model_derivative(consts, minv, air_consts, mid, wrench, has_air, wind_ned)
    out = np.empty(12)
    for i in range(12):
        out[i] = q[i] + 0.5 * dt * (k1[i] + k2[i])
    out[5] = wrap_angle(out[5])
    return out


def ekf_transition(consts, minv, air_consts, q, wrench, has_air, wind_ned, dt) -> np.ndarray:
    """``F = I + A dt``, ``A = ∂f/∂q`` by forward differences of the nominal model at ``q``."""
    f0 = np.array(model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned))
    A = np.empty((12, 12))
    for j in range(12):
        eps = 1e-6 * max(1.0, abs(q[j]))
        qj = q.copy()
        qj[j] += eps
        A[:, j] = (np.array(model_derivative(consts, minv, air_consts, qj, wrench, has_air, wind_ned)) - f0) / eps
    return np.eye(12) + A * dt


def ekf_covariance(F, P, Q) -> np.ndarray:
    """The prior covariance ``F P Fᵀ + Q``."""
    return F @ P @ F.T + Q


def ekf_fuse_ahrs(q, P, z, R_ahrs) -> tuple[np.ndarray, np.ndarray]:
    """An AHRS output ``z = [η; ω]`` fused (linear; the yaw innovation wrapped)."""
    innov = np.array([z[0] - q[3], z[1] - q[4], z[2] - q[5], z[3] - q[9], z[4] - q[10], z[5] - q[11]])
    innov[2] = wrap_angle(innov[2])
    PHt = np.ascontiguousarray(P[:, _AHRS_IDX])  # one layout in both forms (core/linalg.py)
    S = np.ascontiguousarray(PHt[_AHRS_IDX]) + R_ahrs
    K = np.ascontiguousarray(solve(S, PHt.T.copy()).T)
    q = q + K @ innov
    q[5] = wrap_angle(q[5])
    P = P - K @ PHt.T
    return q, 0.5 * (P + P.T)


def ekf_fuse_gnss(q, P, z, R_gnss) -> tuple[np.ndarray, np.ndarray]:
    """A GNSS output ``z = [p; v_ned]`` fused: ``h(q) = [p; R_ζ(η) ν]`` (eq. 11), its Jacobian
    in η by central differences."""
    nu = q[6:9].copy()
    R = rot_zeta(q[3], q[4], q[5])
    H = np.zeros((6, 12))
    for i in range(3):
        H[i, i] = 1.0
        for j in range(3):
            H[3 + i, 6 + j] = R[i, j]
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-6
        H[3:6, 3 + j] = (rot_zeta(q[3] + d[0], q[4] + d[1], q[5] + d[2]) @ nu
                         - rot_zeta(q[3] - d[0], q[4] - d[1], q[5] - d[2]) @ nu) / 2e-6
    v = R @ nu
    innov = np.array([z[0] - q[0], z[1] - q[1], z[2] - q[2], z[3] - v[0], z[4] - v[1], z[5] - v[2]])
    S = H @ P @ H.T + R_gnss
    PHt = P @ H.T
    K = np.ascontiguousarray(solve(S, PHt.T.copy()).T)
    q = q + K @ innov
    q[5] = wrap_angle(q[5])
    P = P - K @ (H @ P)
    return q, 0.5 * (P + P.T)


class RawEstimator:
    """The latest GNSS and AHRS outputs, as they are (no filter, no latency compensation)."""

    def __init__(self, dt: float):
        self.dt = dt
        self._gnss = self._ahrs = None
        self.late = 0  # never: the latest output is used, however old
        self.k = None

    def add(self, m) -> None:
        if m[0] == GNSS:
            self._gnss = m[2]
        else:
            self._ahrs = m[2]

    def applied(self, k: int, wrench, delta_hat=None, wind_ned=None) -> None:
        pass

    @property
    def ready(self) -> bool:
        return self._gnss is not None and self._ahrs is not None

    def estimate(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.ready:
            return None
        q = _initial_state(self._gnss, self._ahrs)
        self.k = k
        return q[:6], q[6:]


class ModelEkf:
    """The model-based EKF with latency compensation (module docstring)."""

    def __init__(self, spec: EstimatorSpec, model: AirshipModel, dt: float):
        if spec.gnss_position_std_m is None:
            raise ConfigError("the EKF needs its measurement noise (EstimatorSpec.with_sensor_noise)",
                              key="estimator")
        self.spec = spec
        self.model = model
        self.dt = float(dt)
        self.window = max(2, int(math.ceil(spec.window_s / self.dt)))
        acc = np.array(spec.accel_std_m_s2 + spec.angular_accel_std_rad_s2)
        # white acceleration noise over one period: velocity gets σ²dt, position ~σ²dt³/3
        self.Q = np.diag(np.concatenate([(acc**2) * self.dt**3 / 3.0, (acc**2) * self.dt]))
        self.R_gnss = np.diag(np.square(spec.gnss_position_std_m + spec.gnss_velocity_std_m_s))
        self.R_ahrs = np.diag(np.square(spec.ahrs_attitude_std_rad + spec.ahrs_rate_std_rad_s))
        self.k = None  # the step the current estimate is at
        self.q = None
        self.P = None
        self._F = None
        self._F_age = 0
        # history by step: step -> [q_prior, P_prior, measurements fused there]
        self._hist: dict[int, list] = {}
        # step -> (wrench applied over [step, step+1), the air mass then: (wind, 0) NED or None)
        self._input: dict[int, tuple] = {}
        self._new: list = []  # (step, measurement) arrived since the last estimate
        self._first = {GNSS: None, AHRS: None}
        self._replay_from = None
        self.late = 0  # measurements older than the window (or than the first estimate): dropped
        self.fused = {GNSS: 0, AHRS: 0}

    @property
    def ready(self) -> bool:
        return self.q is not None

    def step_of(self, time_ms: int) -> int:
        return int(round(time_ms * 1e-3 / self.dt))

    def add(self, m) -> None:
        """A measurement arrived (any order; fused at its own step at the next :meth:`estimate`)."""
        step = self.step_of(m[1])
        if self.q is None:
            self._first[m[0]] = (step, m)
        self._new.append((step, m))

    def applied(self, k: int, wrench, delta_hat=None, wind_ned=None) -> None:
        """The wrench (6,) applied over [k, k+1), the observer's disturbance estimate of that
        step (None: the controller did not run) and the wind estimate then (NED m/s; None: no
        air data, the model flies in still air). The prediction adds δ̂ when the spec says so
        (``use_disturbance_estimate``, docs/decisions.md §16)."""
        if delta_hat is not None and self.spec.use_disturbance_estimate:
            wrench = np.asarray(wrench) + delta_hat
        air = None if wind_ned is None else (tuple(wind_ned), (0.0, 0.0, 0.0))
        self._input[k] = (list(wrench), air)

    # -- the model ---------------------------------------------------------------------
    def _predict(self, q: np.ndarray, wrench, air) -> np.ndarray:
        m = self.model
        return ekf_predict(m.consts, m.minv_flat, m.air_consts, q, wrench, air is not None,
                           (0.0, 0.0, 0.0) if air is None else air[0], self.dt)

    def _transition(self, q: np.ndarray, wrench, air) -> np.ndarray:
        if self._F is None or self._F_age >= self.spec.relinearize_steps:
            m = self.model
            self._F = ekf_transition(m.consts, m.minv_flat, m.air_consts, q, wrench, air is not None,
                                     (0.0, 0.0, 0.0) if air is None else air[0], self.dt)
            self._F_age = 0
        self._F_age += 1
        return self._F

    # -- updates -----------------------------------------------------------------------
    def _fuse(self, q: np.ndarray, P: np.ndarray, m) -> tuple[np.ndarray, np.ndarray]:
        z = np.array(m[2], dtype=float)
        if m[0] == AHRS:
            q, P = ekf_fuse_ahrs(q, P, z, self.R_ahrs)
        else:
            q, P = ekf_fuse_gnss(q, P, z, self.R_gnss)
        self.fused[m[0]] += 1
        return q, P

    def _initialize(self) -> bool:
        g, a = self._first[GNSS], self._first[AHRS]
        if g is None or a is None:
            return False
        k0 = g[0]
        self.q = _initial_state(g[1][2], a[1][2])
        self.P = np.diag(np.concatenate([np.diag(self.R_gnss)[:3], np.diag(self.R_ahrs)[:3],
                                         np.diag(self.R_gnss)[3:], np.diag(self.R_ahrs)[3:]]))
        self.k = k0 - 1  # no posterior yet: the first estimate replays from the prior at k0
        self._replay_from = k0
        # the initializing GNSS output is used; later outputs (and the AHRS at k0) are fused
        self._new = [(s, m) for s, m in self._new if s > k0 or (m[0] == AHRS and s == k0)]
        self._hist = {k0: [self.q, self.P, []]}
        return True

    # -- the estimate ------------------------------------------------------------------
    def estimate(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The state at control step ``k`` (``y``, ``x``), or None before a GNSS and an AHRS
        output have both arrived."""
        if self.q is None and not self._initialize():
            return None
        hist = self._hist
        oldest = k - self.window
        start = self._replay_from
        keep = []
        for s, m in self._new:
            if s > k:  # stamped ahead of our clock: kept until we get there
                keep.append((s, m))
            elif s < oldest or s not in hist and s <= self.k:
                self.late += 1  # older than the history (or than the first estimate)
            else:
                hist.setdefault(s, [None, None, []])[2].append(m)
                start = s if start is None else min(start, s)
        self._new = keep
        self._replay_from = None
        if start is not None and start <= self.k:
            j0 = start  # go back to the prior there and run forward again
            q, P = hist[start][0], hist[start][1]
        elif k == self.k:
            return self.q[:6].copy(), self.q[6:].copy()  # asked again for the same step
        else:
            j0 = self.k + 1
            q, P = self._propagate(self.q, self.P, self.k)
        for j in range(j0, k + 1):
            if j > j0:
                q, P = self._propagate(q, P, j - 1)
            entry = hist.setdefault(j, [None, None, []])
            entry[0], entry[1] = q, P
            if entry[2]:
                for m in sorted(entry[2], key=lambda m: (m[1], m[0])):  # by time, then kind
                    q, P = self._fuse(q, P, m)
        self.q, self.P, self.k = q, P, k
        for s in [s for s in hist if s < oldest]:
            del hist[s]
        for s in [s for s in self._input if s < oldest]:
            del self._input[s]
        return q[:6].copy(), q[6:].copy()

    def _propagate(self, q: np.ndarray, P: np.ndarray, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Posterior at step j -> prior at j + 1, under the wrench applied over [j, j+1)."""
        w, air = self._input.get(j, _NO_INPUT)
        F = self._transition(q, w, air)
        return self._predict(q, w, air), ekf_covariance(F, P, self.Q)


class WindEstimator:
    """The air mass's velocity from air-data outputs: ``W = R_ζ (v − v_r)`` in NED, low-passed
    with time constant ``time_constant_s`` (the wind changes slowly where the airship is; the
    anemometer's noise does not); the controller's air-relative velocity is then
    ``v − R_ζᵀ Ŵ`` in body axes, from the current state estimate."""

    def __init__(self, time_constant_s: float = 10.0):
        self.time_constant_s = float(time_constant_s)
        self.wind_ned: list | None = None
        self._last_ms: int | None = None
        self.span_s = 0.0  # the time the estimate has been filtered over

    @property
    def settled(self) -> bool:
        """Filtered over one time constant at least: before that the estimate is one noisy
        sample or little more (at the first output, the velocity estimate's error in full)."""
        return self.wind_ned is not None and self.span_s >= self.time_constant_s * (1.0 - 1e-9)  # a sum of dt

    def add(self, time_ms: int, y, x, air_frd) -> None:
        """One air-data output (measured at ``time_ms``, vehicle clock) with the state estimate
        of the period it is used in; the filter steps by the time between outputs."""
        dt = 0.0 if self._last_ms is None else max(0, time_ms - self._last_ms) * 1e-3
        self._last_ms = time_ms
        self.update(y, x, air_frd, dt)

    def update(self, y, x, air_frd, dt: float) -> None:
        w = list(frd_to_ned(y[3], y[4], y[5], (x[0] - air_frd[0], x[1] - air_frd[1], x[2] - air_frd[2])))
        if self.wind_ned is None:
            self.wind_ned = w
        else:
            self.span_s += dt
            a = 1.0 - math.exp(-dt / self.time_constant_s)
            self.wind_ned = [p + a * (v - p) for p, v in zip(self.wind_ned, w)]

    def air_frd(self, y, x) -> tuple | None:
        """v − R_ζᵀ Ŵ (body FRD, m/s), or None before the first air-data output."""
        if self.wind_ned is None:
            return None
        cu, cv, cw = ned_to_frd(y[3], y[4], y[5], self.wind_ned)
        return x[0] - cu, x[1] - cv, x[2] - cw
