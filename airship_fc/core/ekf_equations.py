"""The state estimator's equations: the first state from one GNSS and one AHRS output, the
prediction with the nominal model of eq. (16) (one Heun step under the applied wrench, in still
air or the estimated air mass), the linearised transition, the covariance, and the two updates
(AHRS: linear, the yaw innovation wrapped; GNSS: ``h(q) = [p; R_ζ(η) ν]``, eq. 11). Each takes
the 12-state ``q`` or one whose last three (or six) are the unmodelled body acceleration ``b``,
linear then angular (``ν̇ += b``, ``ḃ = 0``: a random walk through the process noise). The filter
(:mod:`airship_fc.core.ekf`) composes them; readable and compiled alike call these."""

from __future__ import annotations

import numpy as np

from airship_fc.core.kinematics import rot_zeta, wrap_angle
from airship_fc.core.linalg import solve
from airship_fc.core.model import air_derivative, still_air_derivative

_AHRS_IDX = np.array([3, 4, 5, 9, 10, 11])


def initial_state(gnss, ahrs, n: int = 12) -> np.ndarray:
    """q from one GNSS and one AHRS output (two (6,) arrays): body velocity = R_ζ(η)ᵀ v_ned;
    ``n`` > 12: the acceleration-bias states after them, from zero."""
    nu = rot_zeta(ahrs[0], ahrs[1], ahrs[2]).T @ gnss[3:6].copy()
    q = np.zeros(n)
    q[0], q[1], q[2], q[3], q[4], q[5] = gnss[0], gnss[1], gnss[2], ahrs[0], ahrs[1], ahrs[2]
    q[6], q[7], q[8], q[9], q[10], q[11] = nu[0], nu[1], nu[2], ahrs[3], ahrs[4], ahrs[5]
    return q


def model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned):
    """The nominal model's ``[ẏ; ẋ]`` for the EKF: in still air, or in an air mass moving at
    ``wind_ned`` (NED m/s, no acceleration) when ``has_air``. With the acceleration-bias states
    (``q`` longer than 12: b, body FRD m/s² then rad/s², a random walk) ``ν̇ += b`` and ``ḃ = 0``."""
    n = q.shape[0]
    s = q[:12]
    if has_air:
        base = air_derivative(consts, minv, air_consts, s, wrench, wind_ned, (0.0, 0.0, 0.0))
    else:
        base = still_air_derivative(consts, minv, s, wrench)
    out = np.zeros(n)
    for i in range(12):
        out[i] = base[i]
    for i in range(n - 12):
        out[6 + i] += q[12 + i]
    return out


def ekf_predict(consts, minv, air_consts, q, wrench, has_air, wind_ned, dt) -> np.ndarray:
    """One Heun step of the nominal model over ``dt`` under the applied wrench (yaw wrapped)."""
    n = q.shape[0]
    k1 = model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned)
    mid = np.empty(n)
    for i in range(n):
        mid[i] = q[i] + dt * k1[i]
    k2 = model_derivative(consts, minv, air_consts, mid, wrench, has_air, wind_ned)
    out = np.empty(n)
    for i in range(n):
        out[i] = q[i] + 0.5 * dt * (k1[i] + k2[i])
    out[5] = wrap_angle(out[5])
    return out


def ekf_transition(consts, minv, air_consts, q, wrench, has_air, wind_ned, dt) -> np.ndarray:
    """``F = I + A dt``, ``A = ∂f/∂q`` by forward differences of the nominal model at ``q``."""
    n = q.shape[0]
    f0 = model_derivative(consts, minv, air_consts, q, wrench, has_air, wind_ned)
    A = np.empty((n, n))
    for j in range(n):
        eps = 1e-6 * max(1.0, abs(q[j]))
        qj = q.copy()
        qj[j] += eps
        A[:, j] = (model_derivative(consts, minv, air_consts, qj, wrench, has_air, wind_ned) - f0) / eps
    return np.eye(n) + A * dt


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
    H = np.zeros((6, q.shape[0]))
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
