"""The state estimator's filter: delayed, multi-rate, noisy measurements -> one state per step.

:class:`ModelEkf` is an extended Kalman filter on the controller's own 12-state
``q = [η; ν]`` (NED position m, roll/pitch/yaw rad; body FRD velocity m/s, rates rad/s), and
optionally three or six more, the unmodelled body acceleration ``b`` (linear m/s², then angular
rad/s²; a random walk; ``ν̇ += b``: the force and moment the model lacks, estimated from the
measurements rather than the observer's δ̂):

- **prediction** with the nominal model of eq. (16) (one Heun step per control period) under
  the wrench the service applied over that period — the filter knows what it commanded, so
  the model carries the state between measurements; process noise is the unmodelled
  acceleration (wind, model mismatch): ``accel_std``;
- **covariance** propagated with ``F = I + A·dt``, ``A = ∂f/∂q`` by forward differences of the
  same model, re-linearized every ``relinearize_steps`` periods (the airship changes slowly);
- **the air mass**: with a wind estimate (the controller's, from air data) the model is
  evaluated in that air, as the controller's own model is (docs/estimation.md "The air");
- **updates**: AHRS ``z = [η; ω]`` (linear; yaw innovation wrapped), GNSS
  ``z = [p; R_ζ(η) ν]`` (eq. 11; the velocity row's Jacobian in η by central differences);
- **latency compensation**: each measurement is fused at the control step it *measured* (its
  time stamp), not when it arrived: the filter keeps the last ``window_s`` of priors,
  covariances, wrenches and measurements, goes back to the oldest new measurement and runs
  forward again (re-fusing what it already had). The estimate handed to the controller is
  therefore the state at the control instant, predicted through the latency with the wrenches
  actually applied.

:class:`RawEstimator` (``raw``) is the "no estimator" baseline: the latest measurement of each
unit as it is, no filtering, no latency compensation.

Both keep their history in the fixed-size rings of an :class:`EkfRecord` (``record``); the one
composition of each operation is a module function — :func:`ekf_add`, :func:`ekf_applied`,
:func:`ekf_estimate` — which the classes call and the compiled flight loop too. A ring too small
for what arrived (a burst of outputs) is grown by the class and the operation is done again;
nothing is changed before that is known. Pure math: no I/O, no clock.
"""

from __future__ import annotations

import numpy as np

from airship_fc.core.ekf_equations import (
    ekf_covariance,
    ekf_fuse_ahrs,
    ekf_fuse_gnss,
    ekf_predict,
    ekf_transition,
    initial_state,
)
from airship_fc.core.ekf_rings import (
    KIND_AHRS,
    KIND_GNSS,
    KINDS,
    NO_STEP,
    EkfRecord,
    ekf_params,
    ekf_record,
    grown,
)
from airship_fc.core.estimator import AHRS, GNSS, EstimatorSpec
from airship_fc.core.model import AirshipModel
from airship_fc.errors import ConfigError

OVERFLOW = -1  #: what ekf_estimate returns when a ring is too small


# -- the one composition of each operation ----------------------------------------------------
def ekf_add(e: EkfRecord, kind: int, time_ms: int, values) -> bool:
    """A measurement arrived (any order; fused at its own step at the next estimate); False
    when the queue is full (nothing queued then)."""
    step = int(round(time_ms * 1e-3 / e.p.dt))
    if not e.has[0]:  # no estimate yet: the newest of each kind is the one the filter starts from
        e.first_step[kind], e.first_ok[kind] = step, True
        e.first_values[kind, :] = values
    n = e.n_new[0]
    if n >= e.new_step.shape[0]:
        return False
    e.new_step[n], e.new_kind[n], e.new_time[n] = step, kind, time_ms
    e.new_values[n, :] = values
    e.n_new[0] = n + 1
    return True


def ekf_applied(e: EkfRecord, k: int, wrench, delta_hat, with_delta_hat: bool, has_air: bool, wind_ned) -> None:
    """The wrench (6,) applied over [k, k+1), the observer's δ̂ of that step (added to the
    prediction's wrench when ``with_delta_hat`` and the spec says so), the wind estimate then
    (NED m/s; ``has_air`` False: no air data, the model flies in still air)."""
    slot = k % e.in_step.shape[0]
    e.in_step[slot] = k
    add = with_delta_hat and e.p.use_dist
    first = e.q.shape[0] - 12  # with the bias states δ̂'s force (and moment) is theirs to carry
    for i in range(6):
        e.in_w[slot, i] = wrench[i] + delta_hat[i] if add and i >= first else wrench[i]
    e.in_has_air[slot] = has_air
    e.in_wind[slot, 0], e.in_wind[slot, 1], e.in_wind[slot, 2] = wind_ned[0], wind_ned[1], wind_ned[2]


# (The helpers take the record's arrays they use, not the record: compiled, a record kept
# alive across a branch costs two reference counts per array in it, per call; docs/performance.md.)
def _entry(hist_step, hist_n, s: int) -> int:
    """The history slot of step ``s`` (a slot holding another step is taken over, emptied)."""
    slot = s % hist_step.shape[0]
    if hist_step[slot] != s:
        hist_step[slot] = s
        hist_n[slot] = 0
    return slot


def _in_history(hist_step, hist_min: int, s: int) -> bool:
    return hist_step[s % hist_step.shape[0]] == s and s >= hist_min


def _propagate(e: EkfRecord, q, P, j: int):
    """The posterior at step j to the prior at j + 1, under the wrench applied over [j, j+1)."""
    p, in_step, in_w, in_has_air, in_wind, F, f_age, f_ok = e.p, e.in_step, e.in_w, e.in_has_air, e.in_wind, e.F, \
        e.f_age, e.f_ok
    consts, minv, air_consts, dt, Q = p.consts, p.minv, p.air_consts, p.dt, p.Q
    slot = j % in_step.shape[0]
    if in_step[slot] == j and j >= e.in_min[0]:
        w, has_air = in_w[slot], in_has_air[slot]
        wind = (in_wind[slot, 0], in_wind[slot, 1], in_wind[slot, 2])
    else:  # no wrench recorded for the step: nothing applied, still air
        w, has_air, wind = np.zeros(6), False, (0.0, 0.0, 0.0)
    if not f_ok[0] or f_age[0] >= p.relin:
        F[:, :] = ekf_transition(consts, minv, air_consts, q, w, has_air, wind, dt)
        f_age[0], f_ok[0] = 0, True
    f_age[0] += 1
    return ekf_predict(consts, minv, air_consts, q, w, has_air, wind, dt), ekf_covariance(F, P, Q)


def _initialize(e: EkfRecord) -> bool:
    """The first estimate's start: the newest GNSS and AHRS output before it, the prior at the
    GNSS output's step (False while one of them is missing)."""
    if not (e.first_ok[KIND_GNSS] and e.first_ok[KIND_AHRS]):
        return False
    k0 = e.first_step[KIND_GNSS]
    e.q[:] = initial_state(e.first_values[KIND_GNSS], e.first_values[KIND_AHRS], e.q.shape[0])
    e.P[:, :] = e.p.P0
    e.k[0], e.has[0], e.replay_from[0] = k0 - 1, True, k0  # no posterior yet: replayed from the prior at k0
    e.hist_step[:] = -1
    e.hist_min[0] = NO_STEP
    kept = 0
    for n in range(e.n_new[0]):  # the initializing GNSS output is used; later outputs (and the AHRS at k0) fused
        s, kind = e.new_step[n], e.new_kind[n]
        if s > k0 or (kind == KIND_AHRS and s == k0):
            e.new_step[kept], e.new_kind[kept], e.new_time[kept] = s, kind, e.new_time[n]
            e.new_values[kept, :] = e.new_values[n, :]
            kept += 1
    e.n_new[0] = kept
    slot = _entry(e.hist_step, e.hist_n, k0)
    e.hist_q[slot, :] = e.q
    e.hist_P[slot, :, :] = e.P
    return True


def _fits(e: EkfRecord, k: int) -> bool:
    """Whether every queued measurement the estimate at ``k`` files into the history fits its
    slot (checked before anything changes)."""
    hist_step, hist_n, new_step, hist_min, k_est = e.hist_step, e.hist_n, e.new_step, e.hist_min[0], e.k[0]
    oldest, m, n_new = k - e.p.window, e.hist_kind.shape[1], e.n_new[0]
    C = hist_step.shape[0]
    for n in range(n_new):
        s = new_step[n]
        if s > k or s < oldest or (not _in_history(hist_step, hist_min, s) and s <= k_est):
            continue
        count = hist_n[s % C] if hist_step[s % C] == s else 0
        for j in range(n):
            sj = new_step[j]
            if sj == s and not (sj > k or sj < oldest or (not _in_history(hist_step, hist_min, sj) and sj <= k_est)):
                count += 1
        if count >= m:
            return False
    return True


def ekf_estimate(e: EkfRecord, k: int) -> int:
    """The estimate at control step ``k`` into ``e.q`` (the raw estimator: the latest outputs
    as they are): 1, or 0 before a GNSS and an AHRS output have both arrived, or
    :data:`OVERFLOW` when a measurement does not fit its history slot (nothing changed: grow
    the record and ask again)."""
    if e.p.raw:
        return _raw_estimate(e, k)
    if not e.has[0] and not _initialize(e):
        return 0
    if not _fits(e, k):
        return OVERFLOW
    return _fuse_new(e, k)


def _fuse_new(e: EkfRecord, k: int) -> int:
    """:func:`ekf_estimate` once the filter has started and the queue fits: the queued
    measurements filed at their steps, the filter run forward from the oldest of them."""
    p, new_step, new_kind, new_time, new_values = e.p, e.new_step, e.new_kind, e.new_time, e.new_values
    hist_step, hist_n, hist_kind, hist_time, hist_values = e.hist_step, e.hist_n, e.hist_kind, e.hist_time, \
        e.hist_values
    hist_q, hist_P, fused, e_q, e_P, e_k = e.hist_q, e.hist_P, e.fused, e.q, e.P, e.k
    R_ahrs, R_gnss, hist_min = p.R_ahrs, p.R_gnss, e.hist_min[0]
    oldest = k - p.window
    start = e.replay_from[0]
    keep = 0
    for n in range(e.n_new[0]):
        s = new_step[n]
        if s > k:  # stamped ahead of our clock: kept until we get there
            new_step[keep], new_kind[keep], new_time[keep] = s, new_kind[n], new_time[n]
            new_values[keep, :] = new_values[n, :]
            keep += 1
        elif s < oldest or (not _in_history(hist_step, hist_min, s) and s <= e_k[0]):
            e.late[0] += 1  # older than the history (or than the first estimate)
        else:
            slot = _entry(hist_step, hist_n, s)
            m = hist_n[slot]
            hist_kind[slot, m], hist_time[slot, m] = new_kind[n], new_time[n]
            hist_values[slot, m, :] = new_values[n, :]
            hist_n[slot] = m + 1
            start = s if start == NO_STEP else min(start, s)
    e.n_new[0] = keep
    e.replay_from[0] = NO_STEP
    if start != NO_STEP and start <= e_k[0]:
        j0 = start  # go back to the prior there and run forward again
        slot = start % hist_step.shape[0]
        q, P = hist_q[slot].copy(), hist_P[slot].copy()
    elif k == e_k[0]:
        return 1  # asked again for the same step
    else:
        j0 = e_k[0] + 1
        q, P = _propagate(e, e_q, e_P, e_k[0])
    for j in range(j0, k + 1):
        if j > j0:
            q, P = _propagate(e, q, P, j - 1)
        slot = _entry(hist_step, hist_n, j)
        hist_q[slot, :] = q
        hist_P[slot, :, :] = P
        nm = hist_n[slot]
        order = np.argsort(hist_time[slot, :nm] * 2 + hist_kind[slot, :nm], kind="mergesort")  # by time, then kind
        for o in order:
            z = hist_values[slot, o].copy()
            if hist_kind[slot, o] == KIND_AHRS:
                q, P = ekf_fuse_ahrs(q, P, z, R_ahrs)
            else:
                q, P = ekf_fuse_gnss(q, P, z, R_gnss)
            fused[hist_kind[slot, o]] += 1
    e_q[:] = q
    e_P[:, :] = P
    e_k[0] = k
    e.hist_min[0] = oldest  # the history and the inputs older than the window are gone
    e.in_min[0] = oldest
    return 1


def _raw_estimate(e: EkfRecord, k: int) -> int:
    """The raw estimator: the latest GNSS and AHRS outputs, as they are."""
    for n in range(e.n_new[0]):
        kind = e.new_kind[n]
        e.first_values[kind, :] = e.new_values[n, :]
        e.first_ok[kind] = True
    e.n_new[0] = 0
    if not (e.first_ok[KIND_GNSS] and e.first_ok[KIND_AHRS]):
        return 0
    e.q[:] = initial_state(e.first_values[KIND_GNSS], e.first_values[KIND_AHRS], e.q.shape[0])
    e.k[0], e.has[0] = k, True
    return 1


# -- the classes --------------------------------------------------------------------------------
class ModelEkf:
    """The model-based EKF with latency compensation (module docstring); its state is its
    :class:`EkfRecord` (``record``)."""

    raw = False

    def __init__(self, spec: EstimatorSpec, model: AirshipModel, dt: float):
        if spec.gnss_position_std_m is None and not self.raw:
            raise ConfigError("the EKF needs its measurement noise (EstimatorSpec.with_sensor_noise)",
                              key="estimator")
        self.spec = spec
        self.model = model
        self.dt = float(dt)
        self.record = ekf_record(ekf_params(spec, model, self.dt, self.raw))

    @property
    def window(self) -> int:
        return self.record.p.window

    @property
    def k(self) -> int | None:
        """The step the current estimate is at (None before the first)."""
        return int(self.record.k[0]) if self.record.has[0] else None

    @property
    def late(self) -> int:
        """Measurements older than the window (or than the first estimate): dropped."""
        return int(self.record.late[0])

    @property
    def fused(self) -> dict:
        return {GNSS: int(self.record.fused[KIND_GNSS]), AHRS: int(self.record.fused[KIND_AHRS])}

    @property
    def ready(self) -> bool:
        return bool(self.record.has[0])

    @property
    def q(self) -> np.ndarray | None:
        """The current estimate [η; ν] (12,), then the acceleration bias b (3 or 6) when the
        filter carries it; None before the first."""
        return self.record.q if self.record.has[0] else None

    @property
    def P(self) -> np.ndarray | None:
        """Its covariance (n, n), None before the first."""
        return self.record.P if self.record.has[0] else None

    @property
    def accel_bias(self) -> np.ndarray | None:
        """The estimated unmodelled acceleration b (body FRD: linear m/s², then angular rad/s²
        with six bias states; (3,) or (6,)), None without the bias states or before the first
        estimate."""
        return self.record.q[12:].copy() if self.record.has[0] and self.record.q.shape[0] > 12 else None

    def step_of(self, time_ms: int) -> int:
        """The control step a measurement stamped ``time_ms`` is fused at."""
        return int(round(time_ms * 1e-3 / self.dt))

    @property
    def queued(self) -> int:
        """Measurements arrived and not yet filed (stamped ahead of the last estimate's step)."""
        return int(self.record.n_new[0])

    def add(self, m) -> None:
        """A measurement ``(kind, time_ms, values)`` arrived."""
        while not ekf_add(self.record, KINDS[m[0]], int(m[1]), np.asarray(m[2], dtype=float)):
            self.record = grown(self.record)

    def applied(self, k: int, wrench, delta_hat=None, wind_ned=None) -> None:
        """The wrench (6,) applied over [k, k+1), the observer's disturbance estimate of that
        step (None: the controller did not run) and the wind estimate then (NED m/s; None: no
        air data, the model flies in still air). The prediction adds δ̂ when the spec says so
        (``use_disturbance_estimate``, docs/decisions.md §16)."""
        ekf_applied(self.record, k, np.asarray(wrench, dtype=float),
                    np.zeros(6) if delta_hat is None else np.asarray(delta_hat, dtype=float), delta_hat is not None,
                    wind_ned is not None, (0.0, 0.0, 0.0) if wind_ned is None else tuple(wind_ned))

    def estimate(self, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The state at control step ``k`` (``y``, ``x``), or None before a GNSS and an AHRS
        output have both arrived."""
        while (status := ekf_estimate(self.record, k)) == OVERFLOW:
            self.record = grown(self.record)
        if status == 0:
            return None
        q = self.record.q
        return q[:6].copy(), q[6:12].copy()


class RawEstimator(ModelEkf):
    """The latest GNSS and AHRS outputs, as they are (no filter, no latency compensation)."""

    raw = True


def make_estimator(spec: EstimatorSpec, model: AirshipModel, dt: float) -> ModelEkf:
    return (ModelEkf if spec.kind == "ekf" else RawEstimator)(spec, model, dt)
