"""The ``mpc`` law's plan: solve time per call, and the QP solvers compared on its problems.

``airship-bench --only mpc`` runs :func:`bench_mpc` (the law's own solver, daqp, on the plans
of a readable flight of the realistic scenario: median and p99 per call, plans per second of
flight). ``python -m tools.bench_mpc --solvers`` also solves the same problems with every
solver qpsolvers finds installed (OSQP, proxsuite, piqp, Clarabel, quadprog, daqp through
qpsolvers) and reports each one's times and how far its cost is from the best found: the
measurement behind the choice of daqp (docs/decisions.md §26).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from importlib import resources

import numpy as np

from airship_fc.core import mpc


def percentiles_us(samples_s) -> dict:
    a = np.asarray(samples_s) * 1e6
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)), "max_us": float(a.max()),
            "n": int(a.size)}


def sample_problems(duration_s: float = 120.0, every: int = 10) -> tuple[list, list]:
    """Fly the realistic scenario with ``mpc`` (readable) for ``duration_s``: the solve time of
    every plan, and every ``every``-th plan's QP (to solve again with other solvers)."""
    from airship_fc.scenario import load_scenario
    from airship_fc.simulation import simulate

    problems, times = [], []
    solve = mpc.solve_qp

    def keep(prob):
        t0 = time.perf_counter()
        u = solve(prob)
        times.append(time.perf_counter() - t0)
        if len(times) % every == 1:
            problems.append(prob)
        return u

    path = resources.files("airship_fc") / "data" / "stratosphere_wind.toml"
    sc = dataclasses.replace(load_scenario(str(path)), duration_s=float(duration_s))
    mpc.solve_qp = keep
    try:
        simulate(sc, law="mpc", engine="python")
    finally:
        mpc.solve_qp = solve
    return times, problems


def bench_mpc(duration_s: float = 120.0) -> dict:
    """The plan's solve time per call (daqp, as the law calls it) over a flight's plans."""
    times, problems = sample_problems(duration_s)
    out = percentiles_us(times)
    out["variables"] = int(problems[0].g.shape[0]) if problems else 0
    return out


def compare_solvers(problems, repeats: int = 3) -> dict:
    """Each installed qpsolvers backend on ``problems``: times per call and the cost's excess
    over the best of all solvers (relative to the cost's scale)."""
    import qpsolvers

    names = [s for s in ("daqp", "osqp", "proxqp", "piqp", "clarabel", "quadprog") if s in qpsolvers.available_solvers]
    costs = {n: [] for n in names}
    times = {n: [] for n in names}
    for prob in problems:
        for n in names:
            best_t, x = np.inf, None
            for _ in range(repeats):
                t0 = time.perf_counter()
                x = qpsolvers.solve_qp(prob.H, prob.g, lb=prob.lo, ub=prob.hi, solver=n)
                best_t = min(best_t, time.perf_counter() - t0)
            times[n].append(best_t)
            costs[n].append(np.inf if x is None else float(0.5 * x @ prob.H @ x + prob.g @ x))
    best = np.min(np.array([costs[n] for n in names]), axis=0)
    scale = np.maximum(np.abs(best), 1e-9)
    t0 = time.perf_counter()
    for prob in problems:
        mpc.solve_qp(prob)
    direct = (time.perf_counter() - t0) / max(1, len(problems))
    res = {n: {**percentiles_us(times[n]), "cost_excess_max": float(np.max((np.array(costs[n]) - best) / scale))}
           for n in names}
    res["daqp (direct, as the law calls it)"] = {"mean_us": direct * 1e6}
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench_mpc", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=120.0, help="seconds of flight whose plans are timed")
    p.add_argument("--solvers", action="store_true", help="also compare every installed qpsolvers backend")
    args = p.parse_args(argv)
    times, problems = sample_problems(args.duration)
    out = {"plan": percentiles_us(times), "variables": int(problems[0].g.shape[0])}
    if args.solvers:
        out["solvers"] = compare_solvers(problems)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
