"""The constrained model-predictive law (airship_fc/core/mpc.py): its prediction, its QP, its
solver, its plans within the actuators' authority, and its flights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from airship_fc.build import build_flight
from airship_fc.core.allocation import Allocator
from airship_fc.core.laws import make_law
from airship_fc.core.mpc import (
    MPCGains,
    block_ends,
    build_problem,
    dynamics_jacobian,
    known_dynamics,
    plan_due,
    prediction,
    solve_qp,
)
from airship_fc.errors import ConfigError
from airship_fc.scenario import default_scenario_path, load_scenario
from airship_fc.sim.flight import fly_periods
from airship_fc.simulation import fly, simulate

WIND_SCENARIO = default_scenario_path().parent / "stratosphere_wind.toml"


def _linear_flight(J, z0, blocks, w):
    """ż = [[0, I], [J₁, J₂]] z + [0; w_l] over block l, integrated by scipy (RK45, tight
    tolerances): z at each block's end (n, 12)."""
    Ac = np.zeros((12, 12))
    Ac[:6, 6:] = np.eye(6)
    Ac[6:] = J
    out, z = [], np.asarray(z0, dtype=float)
    for h, wl in zip(blocks, w):
        def f(_t, zz, wl=wl):
            d = Ac @ zz
            d[6:] += wl
            return d
        z = solve_ivp(f, (0.0, h), z, rtol=1e-11, atol=1e-12).y[:, -1]
        out.append(z)
    return np.array(out)


def _random_J(rng):
    """A Jacobian of the size the airship's has (restoring, damping, couplings ~0.01-0.4)."""
    J = np.zeros((6, 12))
    J[:, 3:6] = 0.1 * rng.normal(size=(6, 3))
    J[:, 6:] = 0.1 * rng.normal(size=(6, 6)) - 0.05 * np.hstack([np.eye(6)])
    return J


@pytest.mark.unit
def test_the_prediction_is_the_linearised_error_dynamics_over_the_blocks():
    rng = np.random.default_rng(1)
    blocks = (0.5, 0.5, 1.0, 2.0, 4.0, 8.0)
    np.testing.assert_allclose(block_ends(blocks), np.cumsum(blocks))
    for J in (np.zeros((6, 12)), _random_J(rng)):
        Psi, Theta = prediction(J, blocks)
        z0, w = rng.normal(size=12), rng.normal(size=(6, 6))
        want = _linear_flight(J, z0, blocks, w)
        got = np.einsum("jab,b->ja", Psi, z0) + np.einsum("jlab,lb->ja", Theta, w)
        np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-8)
    # J = 0: the double integrator in closed form
    Psi, Theta = prediction(np.zeros((6, 12)), (2.0,))
    np.testing.assert_allclose(Psi[0, :6, 6:], 2.0 * np.eye(6), atol=1e-12)
    np.testing.assert_allclose(Theta[0, 0, :6], 2.0 * np.eye(6), atol=1e-12)  # ½ h² = 2
    np.testing.assert_allclose(Theta[0, 0, 6:], 2.0 * np.eye(6), atol=1e-12)  # h = 2


def _random_problem(rng, m=5, G=None):
    G = G or MPCGains(rate_weight=0.05, bound_weight=0.0)
    e1, e2, F, dh = rng.normal(size=6), 0.3 * rng.normal(size=6), 0.1 * rng.normal(size=6), rng.normal(size=6)
    RMinv = np.diag(rng.uniform(0.5, 2.0, 6)) + 0.1 * rng.normal(size=(6, 6))
    varpi = rng.uniform(0.5, 3.0, size=(6, 6))
    B = rng.normal(size=(6, m))
    hi = rng.uniform(0.5, 2.0, m)
    lo = -rng.uniform(0.1, 2.0, m)
    u_now = rng.uniform(lo, hi)
    return G, (e1, e2, F, _random_J(rng), RMinv, dh, varpi, B, lo, hi, u_now)


def _errors(args, U):
    """e1, e2 at the blocks' ends (n, 6) each for inputs U (n, m), integrated: ė2 = F +
    J (z − z₀) + R M⁻¹ (δ̂ + B u)."""
    e1, e2, F, J, RMinv, dh, varpi, B, lo, hi, u_now = args
    z0 = np.concatenate([e1, e2])
    w = np.array([F - J @ z0 + RMinv @ (dh + B @ u) for u in U])
    z = _linear_flight(J, z0, MPCGains().blocks_s, w)
    return z[:, :6], z[:, 6:]


def _cost(G, args, U):
    """The plan's cost (core/mpc.py's formula) from its definition: the errors integrated,
    the inputs' and their changes' terms summed."""
    e1, e2, F, J, RMinv, dh, varpi, B, lo, hi, u_now = args
    U = U.reshape(-1, B.shape[1])
    a1, a2 = _errors(args, U)
    h = np.asarray(G.blocks_s)
    s = np.maximum(np.abs(lo), np.abs(hi))
    total = np.sum(h[:, None] * (G.position_weight * (a1 / varpi) ** 2 + G.velocity_weight * (a2 / varpi) ** 2))
    total += G.input_weight * np.sum(h[:, None] * (U / s) ** 2)
    prev = np.vstack([u_now, U[:-1]])
    total += G.rate_weight * np.sum(((U - prev) / s) ** 2)
    return total


@pytest.mark.unit
@pytest.mark.parametrize("weights", [{"rate_weight": 0.05},  # the errors' terms dominate
                                     {"position_weight": 1e-6, "velocity_weight": 0.0, "rate_weight": 1.0},
                                     {"position_weight": 1e-6, "velocity_weight": 1e-6, "input_weight": 1.0,
                                      "rate_weight": 0.0}])
def test_the_qp_is_the_plans_cost(weights):
    """½ xᵀ H x + gᵀ x (x = Ũ, the inputs over their ranges) differs from the cost written out
    (errors integrated, sums) by a constant: the prediction's assembly, the rate term's
    couplings and its start at the inputs now, the offsets F − J z₀ + R M⁻¹ δ̂, the scaling —
    any of them wrong breaks the equality at random inputs (each term made the largest in one
    case, so none hides under another's rounding)."""
    rng = np.random.default_rng(7)
    G, args = _random_problem(rng, G=MPCGains(bound_weight=0.0, **weights))
    prob = build_problem(G, *args)
    n = prob.g.shape[0]
    assert prob.C.shape[0] == 0
    q0 = _cost(G, args, np.zeros(n))
    for _ in range(3):
        x = rng.normal(size=n)
        want = _cost(G, args, prob.D * x) - q0  # the QP's objective is half the cost's change
        got = 2.0 * (0.5 * x @ prob.H @ x + prob.g @ x)
        assert got == pytest.approx(want, rel=1e-7, abs=1e-10)
    np.testing.assert_allclose(prob.H, prob.H.T, atol=1e-12 * np.abs(prob.H).max())
    assert np.linalg.eigvalsh(prob.H).min() > 0


@pytest.mark.unit
def test_the_soft_constraint_rows_are_the_errors_over_the_bound():
    """Each soft-constraint row is e1_ij/ϖ_ij ∓ S_ij of the integrated errors, its bound
    ±ρ; the slacks cost w_s h_j each and cannot go negative."""
    rng = np.random.default_rng(11)
    G, args = _random_problem(rng, G=MPCGains(bound_weight=50.0, bound_share=0.6))
    prob = build_problem(G, *args)
    varpi, m = args[6], args[7].shape[1]
    nu = 6 * m
    k = 36
    x = np.concatenate([rng.normal(size=nu), rng.uniform(0, 1, k)])
    a1, _ = _errors(args, (prob.D * x[:nu]).reshape(6, m))
    S = x[nu:]
    upper = prob.C[:k] @ x - prob.c_hi[:k]  # = e1/ϖ − S − ρ
    lower = prob.C[k:] @ x - prob.c_lo[k:]  # = e1/ϖ + S + ρ
    np.testing.assert_allclose(upper, (a1 / varpi).reshape(k) - S - 0.6, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(lower, (a1 / varpi).reshape(k) + S + 0.6, rtol=1e-7, atol=1e-8)
    np.testing.assert_allclose(np.diag(prob.H)[nu:], np.repeat(50.0 * np.asarray(G.blocks_s), 6))
    assert np.all(prob.lo[nu:] == 0.0)


@pytest.mark.unit
def test_the_jacobian_is_the_steps_known_dynamics_differentiated():
    """known_dynamics at the step's state and air is the step's F (+ ÿ_c) — one set of
    equations — and the Jacobian matches a second, finer difference of it."""
    ctrl = build_flight(_wind(1.0), law="mpc").controller
    y = np.array([4.0, -3.0, -18998.0, 0.01, 0.02, 1.6])
    x = np.array([1.0, 0.5, 0.1, 0.001, 0.002, 0.003])
    ctrl.step(10, y, x, [1.5, -6.0, 0.2])
    W, M = ctrl.record.work, ctrl.record.model
    yy, yd, air = W.ref[0] + W.e1, W.ref[1] + W.e2, W.R[:3, :3] @ W.air
    np.testing.assert_allclose(known_dynamics(M.consts, M.Minv, yy, yd, air) - W.ref[2], W.F, rtol=0,
                               atol=1e-12 * np.abs(W.F).max())
    J = dynamics_jacobian(M.consts, M.Minv, yy, yd, air)
    for k in (3, 5, 7, 11):
        d = np.zeros(12)
        d[k] = 1e-3 * (1e-2 if k >= 6 else 1.0)
        fd = (known_dynamics(M.consts, M.Minv, yy + d[:6], yd + d[6:], air)
              - known_dynamics(M.consts, M.Minv, yy - d[:6], yd - d[6:], air)) / (2 * d[k])
        np.testing.assert_allclose(J[:, k], fd, rtol=1e-3, atol=1e-6 * np.abs(J).max())
    assert np.abs(J[:, :3]).max() < 1e-9 * np.abs(J).max() + 1e-12  # position does not enter F (uniform air)


@pytest.mark.unit
def test_the_solver_finds_the_box_qps_minimum():
    """daqp's answer: inside the box, the KKT conditions of a box QP (gradient zero on free
    inputs, pointing outward on bound ones), the cost no higher than L-BFGS-B's."""
    for seed in range(5):
        G, args = _random_problem(np.random.default_rng(seed))
        prob = build_problem(G, *args)
        U = solve_qp(prob)
        assert U is not None
        span = prob.hi - prob.lo
        assert np.all(U >= prob.lo - 1e-9 * span) and np.all(U <= prob.hi + 1e-9 * span)
        grad = prob.H @ U + prob.g
        scale = np.abs(grad).max() + np.abs(prob.g).max()
        at_lo, at_hi = U <= prob.lo + 1e-7 * span, U >= prob.hi - 1e-7 * span
        free = ~(at_lo | at_hi)
        assert np.all(np.abs(grad[free]) <= 1e-6 * scale)
        assert np.all(grad[at_lo] >= -1e-6 * scale) and np.all(grad[at_hi] <= 1e-6 * scale)
        ref = minimize(lambda z: 0.5 * z @ prob.H @ z + prob.g @ z, np.zeros_like(prob.g),
                       jac=lambda z: prob.H @ z + prob.g, bounds=list(zip(prob.lo, prob.hi)), method="L-BFGS-B",
                       options={"maxiter": 10000, "ftol": 1e-15, "gtol": 1e-12})
        cost = 0.5 * U @ prob.H @ U + prob.g @ U
        assert cost <= ref.fun + 1e-9 * abs(ref.fun)


@pytest.mark.unit
def test_the_solver_finds_the_soft_constrained_qps_minimum():
    """With the soft constraint's rows: daqp's answer satisfies every row and bound, and no
    feasible point SLSQP finds (from daqp's answer perturbed, and from zero) costs less."""
    for seed in range(3):
        G, args = _random_problem(np.random.default_rng(seed), G=MPCGains(bound_weight=50.0))
        prob = build_problem(G, *args)
        x = solve_qp(prob)
        assert x is not None
        Cx = prob.C @ x
        tol = 1e-7 * (1 + np.abs(Cx).max())
        assert np.all(Cx <= prob.c_hi + tol) and np.all(Cx >= prob.c_lo - tol)
        assert np.all(x >= prob.lo - 1e-9) and np.all(np.minimum(x, 1e20) <= prob.hi + 1e-9)
        cost = 0.5 * x @ prob.H @ x + prob.g @ x
        cons = [{"type": "ineq", "fun": lambda z: prob.c_hi[prob.c_hi < 1e29] - (prob.C @ z)[prob.c_hi < 1e29]},
                {"type": "ineq", "fun": lambda z: (prob.C @ z)[prob.c_lo > -1e29] - prob.c_lo[prob.c_lo > -1e29]}]
        bounds = [(lo, None if hi >= 1e29 else hi) for lo, hi in zip(prob.lo, prob.hi)]
        rng = np.random.default_rng(seed)
        for start in (x + 0.01 * rng.normal(size=x.shape), np.clip(np.zeros_like(x), prob.lo, None)):
            ref = minimize(lambda z: 0.5 * z @ prob.H @ z + prob.g @ z, start, jac=lambda z: prob.H @ z + prob.g,
                           bounds=bounds, constraints=cons, method="SLSQP", options={"maxiter": 2000, "ftol": 1e-14})
            if ref.success:
                assert cost <= ref.fun + 1e-7 * abs(ref.fun) + 1e-9


@pytest.mark.unit
def test_a_plan_is_due_at_its_period():
    assert plan_due(0.1, 0.0, 0.0, False)
    assert not plan_due(0.1, 0.09, 0.0, True)
    assert plan_due(0.1, 0.1, 0.0, True)  # 10 periods of 10 ms: rounding does not skip one
    assert plan_due(0.1, 10 * 0.01, 0.0, True)


@pytest.mark.unit
def test_wrong_mpc_settings_are_named():
    with pytest.raises(ConfigError, match="gains.mpc.horizon"):
        make_law("mpc", {"horizon": 3})
    with pytest.raises(ConfigError, match="gains.mpc.blocks_s"):
        make_law("mpc", {"blocks_s": [1.0, 2.0]})
    with pytest.raises(ConfigError, match="gains.mpc.input_weight"):
        make_law("mpc", {"input_weight": 0.0})


def _wind(duration_s, **over):
    return dataclasses.replace(load_scenario(WIND_SCENARIO), duration_s=duration_s, **over)


@pytest.mark.sim
def test_the_plan_asks_only_what_the_actuators_can_give():
    """Each plan's wrench (held until the next) is B u₀ with u₀ in the actuators' box and each
    swivelling propeller's force inside the octagon of its thrust: allocated at once, it is met
    — all but the plans whose reversed propeller is asked more than its reverse thrust (the
    octagon is symmetric, the propeller not: 8 % of them here, braking the hull nose into the
    wind). Flown, the allocation — which also meets the
    propellers' lag and the swivels' rate — is short far less often than under the FTSS."""
    flight = build_flight(_wind(30.0), law="mpc")
    ctrl = flight.controller
    seen = []
    plan = ctrl.law.plan
    probe = Allocator(flight.scenario.actuators)  # its own: the flight's allocator keeps its state
    acts = flight.scenario.actuators
    thrusts = [i for i, name in enumerate(acts.command_names) if name.endswith("thrust_n")]
    reverse = np.array([p.thrust_range_n[0] for p in acts.propellers])
    reversed_out = []

    def checked(controller):
        plan(controller)
        tau = controller.law.state.plan.copy()
        a = probe.allocate(tau, float(controller.record.flags.airspeed[0]))
        seen.append(a.unmet)
        if a.unmet:
            reversed_out.append(bool(np.any(a.commands[thrusts] <= reverse + 1e-9)))

    ctrl.law.plan = checked
    n = flight.scenario.n_steps
    rows = flight.rows(n)
    fly(flight, rows, n, fly_periods)
    assert len(seen) >= 290 and sum(u == () for u in seen) >= 0.9 * len(seen)  # measured 92 %
    # and (all but one, measured) a plan not met asks a propeller for more
    # than its reverse thrust
    assert sum(reversed_out) >= len(reversed_out) - 1
    f = simulate(_wind(30.0), law="ftss", engine="python")
    assert rows.unmet.mean() < 0.8 * f.unmet.mean()


@pytest.mark.sim
def test_mpc_holds_the_realistic_schedule_and_is_short_of_authority_far_less_often_than_the_ftss():
    """The shipped realistic scenario (sensors, turbulence, gust, actuators, the authority
    settings), 600 s, compiled: the plan holds the bound schedule, and the allocation falls short
    of it in under half as many periods as of the FTSS's demand (measured 18 % against 52 %; the
    FTSS, with its rates per axis, spends the less energy: 16.5 against 17.6 MJ)."""
    from airship_fc.analysis.metrics import compute_metrics

    m = compute_metrics(simulate(_wind(600.0), law="mpc"))
    f = compute_metrics(simulate(_wind(600.0), law="ftss"))
    assert m["schedule_violations"] == 0 and f["schedule_violations"] == 0
    assert m["saturation_fraction"] < 0.5 * f["saturation_fraction"]


@pytest.mark.unit
def test_a_planners_record_of_solve_times_is_bounded_and_ordered():
    """A flight of weeks plans millions of times: the planner keeps the last TIMES_KEPT solve
    times (oldest first), and its counts go on."""
    from airship_fc.core import mpc

    p = mpc.Planner(MPCGains())
    n = mpc.TIMES_KEPT + 5
    for k in range(n):  # what plan() records, without flying
        p._times[p.plans % mpc.TIMES_KEPT] = float(k)
        p.plans += 1
    t = p.solve_times
    assert t.shape == (mpc.TIMES_KEPT,) and t[0] == 5.0 and t[-1] == float(n - 1) and np.all(np.diff(t) == 1.0)
    s = p.summary()
    assert s["plans"] == n and s["solve_ms_max"] == pytest.approx(1e3 * (n - 1))
