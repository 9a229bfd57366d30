"""The constrained model-predictive law (``mpc``): the ceiling of what the actuators can do.

The plan (docs/decisions.md §26). In the error coordinates of eq. (24),
``ė1 = e2``, ``ė2 = F + R M⁻¹ (τ + δ)``: with δ̂ for δ (the observer's, held over the horizon,
as the DOB-based MPC of Wen et al., Aeronautical Journal 2018) and F frozen at the plan's
state, each axis is a double integrator driven by ``v = F + R M⁻¹ (δ̂ + B u)``, where ``u``
are the actuators' virtual inputs (:mod:`~airship_fc.core.actuator_set`) in their box and
``B`` the effectiveness at the present airspeed — the allocation's own limits are the
constraints, so the plan never asks for a wrench the actuators cannot give. Over a horizon of
:data:`BLOCKS` (piecewise-constant inputs, short blocks first), the plan minimises

    Σ_j h_j Σ_i [ q_e (e1_ij/ϖ_ij)² + q_v (e2_ij/ϖ_ij)² ] + r Σ_j h_j ‖u_j/s‖² + q_du Σ_j ‖(u_j − u_{j−1})/s‖²

(ϖ the bound at the block's end: the errors counted as shares of the bound they are judged
against; ``s`` each virtual input's range; ``u_{−1}`` where the actuators are now), a convex
QP in ``u`` with box constraints only, solved with daqp (the solver chosen by measurement,
docs/decisions.md §26).

Between plans (``period_s``, 10 Hz by default, over the 100 Hz loop) the law holds the plan's
first error acceleration ``v₀`` and turns it into a wrench each period with that period's F
and δ̂ (:func:`mpc_acceleration`): ``τ = M R⁻¹ (v₀ − F) − δ̂``, the fast disturbance
compensation of the other laws, the slow optimisation of the plan. The plan is solved in
Python (:func:`plan`), at a period's end, from what that period's step computed; the compiled
flight loop stops for it (``sim/flight.py`` PLAN) and goes on.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from airship_fc.core.actuator_set import effectiveness_matrix, virtual_inputs
from airship_fc.core.bounds import bound_lists
from airship_fc.core.kinematics import frame_matrices, frame_terms
from airship_fc.core.model import forces_trig
from airship_fc.validate import Number, Numbers, Text, check, check_fields

#: without actuators or limits: a box no plan reaches (N, N·m)
UNLIMITED = 1e12


@dataclass(frozen=True)
class MPCGains:
    """The plan's settings (``[gains.mpc]``): ``period_s`` between plans; the six blocks of
    the horizon ``blocks_s`` (s each; default 0.5, 0.5, 1, 2, 4, 8: 16 s, a few of the airship's
    pitch and surge time constants); the weights ``position_weight`` q_e, ``velocity_weight``
    q_v (s²), ``input_weight`` r, ``rate_weight`` q_du; the soft constraint |e1| ≤ ``bound_share``
    ϖ at ``bound_weight`` (0: none); what is held between plans, ``hold`` ("wrench": B u₀, or
    "acceleration": v₀); ``jacobian_period_s`` how often the prediction's ∂F/∂(e1, e2) is
    refreshed (0: F frozen). The defaults and the options measured worse: docs/decisions.md §26."""

    period_s: float = check(0.1, Number(ge=0.001, le=10, why="at least one control period a plan; "
                                        "at most 10 s (the plan is open loop between)"))
    blocks_s: tuple = check((0.5, 0.5, 1.0, 2.0, 4.0, 8.0), Numbers(6, ge=0.01, le=60, why="s per block, "
                                                                  "0.01-60"))
    position_weight: float = check(10.0, Number(gt=0, le=1e6))
    velocity_weight: float = check(20.0, Number(ge=0, le=1e6))
    input_weight: float = check(1e-3, Number(gt=0, le=1e6, why="positive: it keeps the QP strictly convex"))
    rate_weight: float = check(1.0, Number(ge=0, le=1e6))
    bound_share: float = check(0.7, Number(gt=0, le=1, why="the share of the bound past which the soft "
                                                         "constraint's cost starts, (0, 1]"))
    bound_weight: float = check(0.0, Number(ge=0, le=1e9, why="≥ 0 (0: no soft constraint)"))
    hold: str = check("wrench", Text(choices=("wrench", "acceleration")))
    jacobian_period_s: float = check(0.0, Number(ge=0, le=60, why="≥ 0 s (0: F frozen over the horizon)"))

    def __post_init__(self) -> None:
        check_fields(self, "gains.mpc.")

    @property
    def hold_wrench(self) -> bool:
        return self.hold == "wrench"


class MPCParams(NamedTuple):
    """What the control step needs of the plan's settings: the time between plans, and what
    is held between them (the wrench, or the error acceleration)."""

    period_s: float
    hold_wrench: float  # 1.0: hold the wrench (a float: the step's records hold numbers)


def mpc_acceleration(plan, F, RMinv, hold_wrench: bool, acc) -> bool:
    """The held plan as the step's acceleration ``acc``; returns whether δ̂ is subtracted.
    ``hold_wrench``: the plan is the wrench τ₀ = B u₀ and ``acc = R M⁻¹ τ₀`` (the step's
    ``τ = M R⁻¹ acc`` is τ₀: what the actuators can give, by the plan's constraints); else the
    plan is the error acceleration v₀ and ``acc = v₀ − F`` (``τ = M R⁻¹ acc − δ̂`` makes
    ė2 = v₀ with this period's F and δ̂, which may leave the actuators' box between plans)."""
    if hold_wrench:
        for i in range(6):
            a = 0.0
            for j in range(6):
                a += RMinv[i, j] * plan[j]
            acc[i] = a
        return False
    for i in range(6):
        acc[i] = plan[i] - F[i]
    return True


def plan_due(period_s: float, t_now: float, t_plan: float, planned: bool) -> bool:
    """A plan is due: none yet, or ``period_s`` has passed since the last (at ``t_plan``)."""
    return (not planned) or t_now - t_plan >= period_s - 1e-9


def block_ends(blocks_s) -> np.ndarray:
    """The times (s) of the blocks' ends, from the plan's start."""
    return np.cumsum(np.asarray(blocks_s, dtype=float))


def prediction(J, blocks_s) -> tuple[np.ndarray, np.ndarray]:
    """The linearised error dynamics over the blocks: with ``z = (e1, e2)`` (12,),
    ``ż = [[0, I], [J₁, J₂]] z + [0; I] w`` (``J`` = ∂F/∂(e1, e2), (6, 12)) and ``w`` held over
    each block, (Ψ, Θ) with ``z(t_j) = Ψ_j z₀ + Σ_{l≤j} Θ_{j,l} w_l`` — the exact
    discretisation (the matrix exponential of each block's augmented system)."""
    from scipy.linalg import expm

    h = np.asarray(blocks_s, dtype=float)
    n = h.shape[0]
    aug = np.zeros((18, 18))
    aug[:6, 6:12] = np.eye(6)
    aug[6:12, :12] = J
    aug[6:12, 12:] = np.eye(6)
    steps = {}
    for hj in set(h.tolist()):
        E = expm(aug * hj)
        steps[hj] = (E[:12, :12], E[:12, 12:])
    Psi = np.zeros((n, 12, 12))
    Theta = np.zeros((n, n, 12, 6))
    P, T = np.eye(12), np.zeros((0, 12, 6))
    for j in range(n):
        Phi, Gam = steps[float(h[j])]
        P = Phi @ P
        T = np.concatenate([np.einsum("ab,lbc->lac", Phi, T), Gam[None]]) if j else Gam[None]
        Psi[j] = P
        Theta[j, :j + 1] = T
    return Psi, Theta


#: an unbounded side of a constraint (daqp's DAQP_INF)
INF = 1e30


class Problem(NamedTuple):
    """One plan's QP in ``x = (Ũ, S)``: min ½ xᵀ H x + gᵀ x, ``lo ≤ x ≤ hi``,
    ``c_lo ≤ C x ≤ c_hi`` (Ũ the blocks' inputs over their ranges, block-major (n, m): the
    inputs U = D Ũ; S the soft constraint's slacks as shares of the bound (n, 6), none when its
    weight is 0), and what turns its solution into the plan: ``A`` (6, m) = R M⁻¹ B,
    ``c`` (6,) = F + R M⁻¹ δ̂."""

    H: np.ndarray
    g: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    C: np.ndarray
    c_lo: np.ndarray
    c_hi: np.ndarray
    A: np.ndarray
    c: np.ndarray
    D: np.ndarray  # (n m,): U = D Ũ (the solution's inputs are over their ranges)
    B: np.ndarray  # (6, m): the effectiveness (τ = B u)


#: a vectored propeller's reachable force (a disc of its largest thrust) as the octagon inside
#: it: |cos θ a + sin θ b| ≤ T cos(π/8) for θ = π/8, 3π/8, 5π/8, 7π/8 (its box alone has
#: corners √2 T out, which the propeller cannot give)
OCTAGON = np.array([[math.cos(a), math.sin(a)] for a in (math.pi / 8, 3 * math.pi / 8, 5 * math.pi / 8,
                                                         7 * math.pi / 8)])


def disc_rows(discs, m: int, n: int, D) -> tuple[np.ndarray, np.ndarray]:
    """The octagon rows (:data:`OCTAGON`) of each vectored propeller ``(i_a, i_b, T)`` (its two
    virtual inputs, its largest thrust) in every block, on Ũ (U = D Ũ): (rows, bound)."""
    rows, caps = [], []
    for j in range(n):
        for ia, ib, T in discs:
            for ca, cb in OCTAGON:
                r = np.zeros(n * m)
                r[j * m + ia], r[j * m + ib] = ca * D[j * m + ia], cb * D[j * m + ib]
                rows.append(r)
                caps.append(T * math.cos(math.pi / 8))
    if not rows:
        return np.zeros((0, n * m)), np.zeros(0)
    return np.array(rows), np.array(caps)


def build_problem(G: MPCGains, e1, e2, F, J, RMinv, delta_hat, varpi_rows, B, lo_u, hi_u, u_now,
                  pred=None, discs=()) -> Problem:
    """The QP of the plan from the errors ``e1``, ``e2``, the known dynamics ``F`` and its
    Jacobian ``J`` = ∂F/∂(e1, e2) (6, 12), R M⁻¹, δ̂ (6,), the bound at each block's end
    ``varpi_rows`` (n_blocks, 6), the effectiveness ``B`` (6, m) and the inputs' box ``lo_u``,
    ``hi_u`` (m,), where they are now ``u_now`` (m,); ``pred`` :func:`prediction` of ``J``
    when the caller has it; ``discs`` the vectored propellers (:func:`disc_rows`).

    The prediction: ``ė2 = F + J (z − z₀) + R M⁻¹ (δ̂ + B u)``, i.e. :func:`prediction`'s
    system driven by ``w_l = a + A u_l``, ``a = F − J z₀ + R M⁻¹ δ̂``, ``A = R M⁻¹ B``."""
    h = np.asarray(G.blocks_s, dtype=float)
    n = h.shape[0]
    z0 = np.concatenate([np.asarray(e1, dtype=float), np.asarray(e2, dtype=float)])
    J = np.asarray(J, dtype=float)
    Psi, Theta = prediction(J, h) if pred is None else pred
    A = RMinv @ B  # (6, m)
    c = np.asarray(F, dtype=float) + RMinv @ np.asarray(delta_hat, dtype=float)
    a = c - J @ z0
    m = A.shape[1]
    # z_j = free_j + Σ_l Gz[j, l] u_l
    free = np.einsum("jab,b->ja", Psi, z0) + np.einsum("jlab,b->ja", Theta, a)  # (n, 12)
    Gz = np.einsum("jlab,bc->jalc", Theta, A).reshape(n * 12, n * m)
    inv_w2 = 1.0 / np.square(varpi_rows)  # (n, 6)
    q = np.concatenate([G.position_weight * inv_w2, G.velocity_weight * inv_w2], axis=1) * h[:, None]  # (n, 12)
    q = q.reshape(n * 12)
    # the cost Σ q z² as ½ uᵀ H u + gᵀ u (+ const) is half of it: H = Gzᵀ Q Gz, g = Gzᵀ Q free
    H = Gz.T @ (q[:, None] * Gz)
    g = Gz.T @ (q * free.reshape(n * 12))
    s = np.maximum(np.maximum(np.abs(lo_u), np.abs(hi_u)), 1e-9)
    inv_s2 = 1.0 / (s * s)
    diag = np.zeros((n, m))
    diag += G.input_weight * h[:, None] * inv_s2[None, :]
    qd = G.rate_weight * inv_s2
    if G.rate_weight > 0:  # Σ_j ‖(u_j − u_{j−1})/s‖², u_{−1} = u_now
        diag += 2.0 * qd[None, :]
        diag[-1] -= qd
        for j in range(n - 1):
            r0, r1 = j * m, (j + 1) * m
            H[r0:r0 + m, r1:r1 + m] -= np.diag(qd)
            H[r1:r1 + m, r0:r0 + m] -= np.diag(qd)
        g[:m] -= qd * np.asarray(u_now, dtype=float)
    H[np.diag_indices(n * m)] += diag.reshape(n * m)
    # solved in the inputs over their ranges (U = D Ũ, Ũ in [-1, 1]-sized boxes) and the
    # slacks over the bound: every entry O(1) whatever the units (newtons and radians together
    # leave the active set cycling)
    D = np.tile(s, n)
    H = H * D[:, None] * D[None, :]
    g = g * D
    lo, hi = np.tile(lo_u, n) / D, np.tile(hi_u, n) / D
    P, cap_p = disc_rows(discs, m, n, D)
    if G.bound_weight == 0:
        return Problem(H, g, lo, hi, P, -cap_p, cap_p, A, c, D, B)
    # the soft constraint |e1_ij| ≤ (ρ + S_ij) ϖ_ij, S ≥ 0 at cost Σ_j h_j Σ_i w_s S_ij²,
    # two rows each over ϖ_ij: e1/ϖ − S ≤ ρ, e1/ϖ + S ≥ −ρ
    k = n * 6
    w = varpi_rows.reshape(k)
    rows = (np.arange(n)[:, None] * 12 + np.arange(6)[None, :]).reshape(k)  # e1's rows of z
    d = free.reshape(n * 12)[rows] / w
    E = Gz[rows] * D[None, :] / w[:, None]
    eye = np.eye(k)
    C = np.block([[E, -eye], [E, eye], [P, np.zeros((P.shape[0], k))]])
    rho = G.bound_share
    c_lo = np.concatenate([np.full(k, -INF), -rho - d, -cap_p])
    c_hi = np.concatenate([rho - d, np.full(k, INF), cap_p])
    Hx = np.zeros((n * m + k, n * m + k))
    Hx[:n * m, :n * m] = H
    Hx[np.arange(n * m, n * m + k), np.arange(n * m, n * m + k)] = np.repeat(G.bound_weight * h, 6)
    return Problem(Hx, np.concatenate([g, np.zeros(k)]), np.concatenate([lo, np.zeros(k)]),
                   np.concatenate([hi, np.full(k, INF)]), C, c_lo, c_hi, A, c, D, B)


def known_dynamics(consts, Minv, y, y_dot, air_ned) -> np.ndarray:
    """F + ÿ_c of eq. (24) at the state (``y`` NED m, rad; ``y_dot`` its rate) in the air
    moving at ``air_ned`` (NED m/s): ``R M⁻¹ (f − n) + Ṙ x`` with ``x = R⁻¹ ẏ`` — the step's
    own terms (frame_terms, forces_trig), for the plan's Jacobian."""
    R, Ri = frame_matrices()
    yd, rx = np.zeros(6), np.zeros(6)
    frame_terms(y[3], y[4], y[5], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, R, Ri, yd, rx)
    x = Ri @ y_dot
    sf, cf, st, ct = frame_terms(y[3], y[4], y[5], x[0], x[1], x[2], x[3], x[4], x[5], R, Ri, yd, rx)
    cu, cv, cw = (Ri[:3, :3] @ air_ned).tolist()
    f, nn = forces_trig(consts, sf, cf, st, ct, x[0], x[1], x[2], x[3], x[4], x[5], cu, cv, cw)
    return R @ (Minv @ (np.array(f) - np.array(nn))) + rx


#: finite-difference steps of the Jacobian: m, rad (e1); m/s, rad/s (e2)
FD_STEPS = np.array([1e-2] * 3 + [1e-4] * 3 + [1e-3] * 3 + [1e-5] * 3)


def dynamics_jacobian(consts, Minv, y, y_dot, air_ned) -> np.ndarray:
    """∂F/∂(e1, e2) (6, 12) at the state, by central differences of :func:`known_dynamics`
    (the reference's terms do not depend on the errors)."""
    J = np.zeros((6, 12))
    for k in range(12):
        d = np.zeros(12)
        d[k] = FD_STEPS[k]
        hi = known_dynamics(consts, Minv, y + d[:6], y_dot + d[6:], air_ned)
        lo = known_dynamics(consts, Minv, y - d[:6], y_dot - d[6:], air_ned)
        J[:, k] = (hi - lo) / (2.0 * FD_STEPS[k])
    return J


#: the solve times a planner keeps (the last ones: 1.8 h of plans at 10 Hz, 0.5 MB), so that a
#: flight of weeks does not grow with them
TIMES_KEPT = 1 << 16


class Planner:
    """The plans of one controller: :meth:`plan` builds the QP from the controller's last step
    and solves it, and leaves the plan (B u₀, or v₀) in the law's state; it counts the plans and
    those the solver failed (the last plan is held then) and keeps the last
    :data:`TIMES_KEPT` solve times (s)."""

    def __init__(self, gains: MPCGains):
        # the solver and scipy.linalg loaded now, with the law, not in the first plan's period
        # (a real-time loop would stall on the import: scipy.linalg takes 0.18 s here)
        import daqp  # noqa: F401
        import scipy.linalg  # noqa: F401

        self.gains = gains
        self._times = np.zeros(TIMES_KEPT)
        self.failed = 0
        self.plans = 0
        self._J, self._J_t, self._pred = None, -np.inf, None

    def reset(self) -> None:
        self._J, self._J_t, self._pred = None, -np.inf, None

    @property
    def solve_times(self) -> np.ndarray:
        """The last solve times (s), oldest first (at most :data:`TIMES_KEPT`)."""
        n = min(self.plans, TIMES_KEPT)
        i = self.plans % TIMES_KEPT
        return np.concatenate([self._times[i:], self._times[:i]])[-n:] if n else np.zeros(0)

    def summary(self) -> dict:
        """The plans made, the solver's failures (the last plan held) and the solve time per
        plan over the last :data:`TIMES_KEPT` (median, p99, max; ms of this machine's clock)."""
        t = self.solve_times * 1e3
        out = {"plans": self.plans, "solver_failures": self.failed, "period_s": self.gains.period_s}
        if t.size:
            out.update(solve_ms_median=round(float(np.median(t)), 4), solve_ms_p99=round(float(np.percentile(t, 99)), 4),
                       solve_ms_max=round(float(t.max()), 4))
        return out

    def plan(self, controller) -> None:
        st = controller.law.state
        prob = self.problem(controller)
        t0 = time.perf_counter()
        U = solve_qp(prob)
        self._times[self.plans % TIMES_KEPT] = time.perf_counter() - t0
        self.plans += 1
        t_now = st.t_prev[0]
        if U is None:
            self.failed += 1
        else:
            m = prob.A.shape[1]
            u0 = prob.D[:m] * U[:m]
            st.plan[:] = prob.B @ u0 if self.gains.hold_wrench else prob.c + prob.A @ u0
        st.t_plan[0], st.planned[0] = t_now, True

    def problem(self, controller) -> Problem:
        """The QP of the controller's state after its last step."""
        C = controller.record
        W, B, G, fl, act = C.work, C.bound, C.governor, C.flags, C.actuation
        t_b = G.s[0] if G.on else (controller.law.state.t_prev[0] / C.dt - B.origin[0]) * C.dt
        varpi = np.array([bound_lists(B.rows, t_b + te)[0] for te in block_ends(self.gains.blocks_s)])
        t_now = controller.law.state.t_prev[0]
        every = self.gains.jacobian_period_s
        if self._J is None or (every > 0 and t_now - self._J_t >= every - 1e-9):
            y, y_dot = W.ref[0] + W.e1, W.ref[1] + W.e2
            self._J = np.zeros((6, 12)) if every == 0 else \
                dynamics_jacobian(C.model.consts, C.model.Minv, y, y_dot, W.R[:3, :3] @ W.air)
            self._J_t, self._pred = t_now, prediction(self._J, self.gains.blocks_s)
        J = self._J
        if act.on:
            a = act.allocator
            Bm = effectiveness_matrix(a.props, a.fins, a.q_half * fl.airspeed[0] ** 2)
            lo_u, hi_u = a.lo, a.hi
            u_now = _virtual_now(controller)
            discs = [(int(a.prop_vi[i]), int(a.prop_vi[i]) + 1, max(abs(a.thrust_lo[i]), abs(a.thrust_hi[i])))
                     for i in range(len(a.layout[0])) if a.layout[0][i]]
        elif C.limiter.on:
            Bm, hi_u = np.eye(6), np.asarray(C.limiter.magnitude, dtype=float)
            lo_u, u_now, discs = -hi_u, W.tau.copy(), ()
        else:
            Bm, hi_u = np.eye(6), np.full(6, UNLIMITED)
            lo_u, u_now, discs = -hi_u, W.tau.copy(), ()
        return build_problem(self.gains, W.e1, W.e2, W.F, J, W.RMinv, W.delta_hat, varpi, Bm, lo_u, hi_u, u_now,
                             self._pred, discs)


def _virtual_now(controller) -> np.ndarray:
    """The virtual inputs of the actuators where the controller predicts them now."""
    act = controller.actuation
    return virtual_inputs(act.record.predicted.positions, act.record.allocator.layout[0])


def solve_qp(prob: Problem):
    """The plan's QP solved by daqp (dense dual active set; docs/decisions.md §26 measures it
    against OSQP, proxsuite, piqp, Clarabel, quadprog): x = (U, S), or None when it fails."""
    import daqp

    bupper = np.ascontiguousarray(np.concatenate([prob.hi, prob.c_hi]))
    blower = np.ascontiguousarray(np.concatenate([prob.lo, prob.c_lo]))
    sense = np.zeros(bupper.shape[0], dtype=np.int32)
    x, _, exitflag, _ = daqp.solve(np.ascontiguousarray(prob.H), np.ascontiguousarray(prob.g),
                                   np.ascontiguousarray(prob.C), bupper, blower, sense)
    if exitflag < 1 or not math.isfinite(float(np.sum(x))):
        return None
    return np.asarray(x)
