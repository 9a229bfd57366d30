"""The state estimator's rings: the filter's constants (:class:`EkfParams`, made from the
estimator's spec by :func:`ekf_params`) and its state (:class:`EkfRecord`: fixed-size rings
indexed by step modulo their length, :func:`ekf_record`; :func:`grown` doubles the ones a burst
of measurements filled). The operations on them are ``airship_fc.core.ekf``'s.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from airship_fc.core.estimator import AHRS, GNSS, EstimatorSpec
from airship_fc.core.model import AirshipModel

NO_STEP = -(1 << 62)  #: "no step" in the integer fields
KIND_AHRS, KIND_GNSS = 0, 1  #: a measurement's kind in the rings ('ahrs' < 'gnss': the fuse order at one time)
KINDS = {AHRS: KIND_AHRS, GNSS: KIND_GNSS}
QUEUE = 16  #: measurements queued between estimates (grown when a burst needs more)
PER_STEP = 4  #: measurements stamped at one step (grown likewise)
SPARE = 64  #: history slots beyond the window


class EkfParams(NamedTuple):
    """The filter's constants: the ``window`` (control steps of history), process noise ``Q``,
    measurement noise ``R_gnss``, ``R_ahrs``, the re-linearization period ``relin``, whether the
    prediction adds the observer's δ̂ (``use_dist``), ``dt``, the nominal model's constants, the
    initial covariance ``P0``; ``raw``: the raw estimator (no filter)."""

    window: int
    Q: np.ndarray
    R_gnss: np.ndarray
    R_ahrs: np.ndarray
    relin: int
    use_dist: bool
    dt: float
    consts: tuple
    minv: tuple
    air_consts: tuple
    P0: np.ndarray
    raw: bool


class EkfRecord(NamedTuple):
    """The filter's state. Scalars are (1,) arrays; the rings are indexed by step modulo their
    length: the history (``hist_*``: the step a slot holds, its prior and covariance, its
    measurements' kinds, times, values and count), the inputs (the wrench applied over a step,
    the air mass then), the queue of measurements arrived since the last estimate."""

    p: EkfParams
    q: np.ndarray  # (n,) the estimate at step k: [η; ν] (12), then the acceleration bias b (3 or 6) if carried
    P: np.ndarray  # (n, n)
    k: np.ndarray  # the step of the estimate
    has: np.ndarray  # bool: an estimate exists
    F: np.ndarray  # (n, n) the transition in use
    f_age: np.ndarray
    f_ok: np.ndarray  # bool
    replay_from: np.ndarray  # NO_STEP or the step to replay from at the next estimate
    hist_min: np.ndarray  # history older than this step is gone
    in_min: np.ndarray  # inputs older than this step are gone
    late: np.ndarray  # measurements older than the history (or the first estimate): not used
    fused: np.ndarray  # (2,) per kind
    first_step: np.ndarray  # (2,) per kind, the newest output before the first estimate
    first_ok: np.ndarray  # (2,) bool
    first_values: np.ndarray  # (2, 6)
    new_step: np.ndarray  # (QUEUE,) the queue
    new_kind: np.ndarray
    new_time: np.ndarray
    new_values: np.ndarray  # (QUEUE, 6)
    n_new: np.ndarray
    hist_step: np.ndarray  # (C,)
    hist_q: np.ndarray  # (C, n)
    hist_P: np.ndarray  # (C, n, n)
    hist_n: np.ndarray  # (C,)
    hist_kind: np.ndarray  # (C, PER_STEP)
    hist_time: np.ndarray  # (C, PER_STEP)
    hist_values: np.ndarray  # (C, PER_STEP, 6)
    in_step: np.ndarray  # (C,)
    in_w: np.ndarray  # (C, 6)
    in_has_air: np.ndarray  # (C,) bool
    in_wind: np.ndarray  # (C, 3)


def ekf_record(p: EkfParams, queue: int = QUEUE, per_step: int = PER_STEP) -> EkfRecord:
    C = p.window + SPARE
    n = p.Q.shape[0]  # 12, or 15 / 18 with the acceleration-bias states
    i1 = lambda v: np.full(1, v, dtype=np.int64)  # noqa: E731
    return EkfRecord(p, np.zeros(n), np.zeros((n, n)), i1(NO_STEP), np.zeros(1, dtype=np.bool_),
                     np.zeros((n, n)), i1(0), np.zeros(1, dtype=np.bool_), i1(NO_STEP), i1(NO_STEP), i1(NO_STEP),
                     i1(0), np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.bool_),
                     np.zeros((2, 6)), np.zeros(queue, dtype=np.int64), np.zeros(queue, dtype=np.int64),
                     np.zeros(queue, dtype=np.int64), np.zeros((queue, 6)), i1(0), np.full(C, -1, dtype=np.int64),
                     np.zeros((C, n)), np.zeros((C, n, n)), np.zeros(C, dtype=np.int64),
                     np.zeros((C, per_step), dtype=np.int64), np.zeros((C, per_step), dtype=np.int64),
                     np.zeros((C, per_step, 6)), np.full(C, NO_STEP, dtype=np.int64), np.zeros((C, 6)),
                     np.zeros(C, dtype=np.bool_), np.zeros((C, 3)))


def grown(e: EkfRecord) -> EkfRecord:
    """``e`` with its queue and its measurements per step doubled, everything kept."""
    g = ekf_record(e.p, 2 * e.new_step.shape[0], 2 * e.hist_kind.shape[1])
    fields = {}
    for name, old in zip(e._fields, e):
        new = getattr(g, name)
        if name == "p":
            continue
        if isinstance(old, np.ndarray) and old.shape != new.shape:
            new[tuple(slice(0, n) for n in old.shape)] = old
            fields[name] = new
        else:
            fields[name] = old
    return g._replace(**fields)


def ekf_params(spec: EstimatorSpec, model: AirshipModel, dt: float, raw: bool = False) -> EkfParams:
    window = max(2, int(math.ceil(spec.window_s / dt)))
    acc = np.array(spec.accel_std_m_s2 + spec.angular_accel_std_rad_s2)
    # white acceleration noise over one period: velocity gets σ²dt, position ~σ²dt³/3
    Q = np.diag(np.concatenate([(acc**2) * dt**3 / 3.0, (acc**2) * dt]))
    nb = spec.bias_states
    if nb:  # the bias's random walk: σ_b² dt per period (what it adds to ν over one period is left out: ~σ_b² dt³/3)
        walk = np.square(np.array(spec.accel_bias_std_m_s2 + spec.angular_accel_bias_std_rad_s2)[:nb])
        Q = np.diag(np.concatenate([np.diag(Q), walk * dt]))
    if spec.gnss_position_std_m is None:
        R_gnss = R_ahrs = np.eye(6)  # the raw estimator fuses nothing
    else:
        R_gnss = np.diag(np.square(spec.gnss_position_std_m + spec.gnss_velocity_std_m_s))
        R_ahrs = np.diag(np.square(spec.ahrs_attitude_std_rad + spec.ahrs_rate_std_rad_s))
    P0 = np.diag(np.concatenate([np.diag(R_gnss)[:3], np.diag(R_ahrs)[:3], np.diag(R_gnss)[3:], np.diag(R_ahrs)[3:],
                                 np.square(np.array(spec.accel_bias_initial_std_m_s2
                                                    + spec.angular_accel_bias_initial_std_rad_s2))[:nb]]))
    m = model.record
    return EkfParams(window, Q, R_gnss, R_ahrs, int(spec.relinearize_steps), bool(spec.use_disturbance_estimate),
                     float(dt), m.consts, m.minv, m.air_consts, P0, raw)
