"""``check-bounds --batch N``: the probability that a bound schedule holds in the real sky,
predicted by flying it — a seeded batch of the compiled flight with the scenario's turbulence,
sensors, estimator and actuators (docs/decisions.md §27).

The batch is a small campaign: with ``--campaign FILE`` the first N draws of that campaign's
distributions (its seed, its first sweep cell), so that the prediction is a sub-sample of what
the campaign will fly; without, N flights of the scenario that differ only in their seeds
(turbulence, sensor noise). The schedule *holds* in a flight when the truth never leaves the
bound (``schedule_violations == 0``, the campaign's own criterion). The prediction is the held
fraction with its Wilson 95 % interval, and a verdict against the ``target`` probability:

- **accepted**: the held fraction is at least the target;
- **marginal**: below it, but the target is inside the interval (more flights would tell);
- **rejected**: the interval's upper end is below the target.

Not accepted, a schedule is **proposed**: each axis's final and initial bound widened by the
target quantile of the batch's per-axis peak |e|/bound over (1 − margin) (at least 1: an axis
that holds keeps its bound) and its decay rate slowed as much, then flown as a batch again;
every axis some flight left is widened by at least ``GROW``; while not accepted, widened again
from that batch's peaks (a tight axis moves the errors into the others: the law's authority is
shared), at most ``TRIES`` times.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airship_fc.campaign.execute import fly_batches
from airship_fc.campaign.spec import CampaignSpec, Run, load_spec, resolve_files
from airship_fc.campaign.stats import wilson_interval
from airship_fc.core.bounds import PrescribedBound
from airship_fc.errors import AirshipFcError
from airship_fc.files import read_toml

TRIES = 4
GROW = 1.25


@dataclass(frozen=True)
class Prediction:
    """One schedule's batch: flights ``n`` (finished ones; ``lost`` failed or crashed), ``held``,
    the interval, the verdict, each flight's per-axis peak |e|/bound (n, 6)."""

    bound: PrescribedBound
    n: int
    held: int
    lost: int
    interval: tuple
    verdict: str
    peaks: np.ndarray

    @property
    def probability(self) -> float:
        return self.held / self.n if self.n else 0.0

    def describe(self) -> str:
        b, (lo, hi) = self.bound, self.interval
        return (f"{self.verdict.upper()}: final {[round(v, 4) for v in b.final]} -> held in {self.held} of "
                f"{self.n} flights, P(hold) = {self.probability:.3f} (95 % interval {lo:.3f}-{hi:.3f})"
                + (f"; {self.lost} flights did not finish" if self.lost else ""))


def verdict(held: int, n: int, target: float) -> str:
    hi = wilson_interval(held, n)[1]
    if n and held / n >= target:
        return "accepted"
    return "marginal" if hi >= target else "rejected"


def with_bound(doc: dict, bound: PrescribedBound) -> dict:
    out = dict(doc)
    out["bounds"] = {"initial": list(bound.initial), "final": list(bound.final),
                     "decay_rate_per_s": list(bound.decay_rate_per_s)}
    return out


def batch_spec(scenario_path, campaign_path, runs: int, seed: int | None, duration_s: float | None):
    """The campaign spec the batch draws from: ``campaign_path``'s (its distributions, first
    ``runs`` draws), or the scenario at ``scenario_path`` alone (the draws differ in their seeds)."""
    if campaign_path is not None:
        spec = load_spec(campaign_path, runs=runs)
    else:
        path = Path(scenario_path)
        doc = resolve_files(read_toml(path, AirshipFcError, "scenario"), path.parent)
        name = (doc.get("scenario") or {}).get("name", path.stem)
        spec = CampaignSpec(f"check-bounds/{name}", str(path), doc, ("ftss",), runs, 2026, None, (), ())
    if seed is not None:
        spec = dataclasses.replace(spec, seed=seed)
    if duration_s is not None:
        spec = dataclasses.replace(spec, duration_s=duration_s)
    return spec


def batch_documents(spec: CampaignSpec, law: str, runs: int, cell: int = 0) -> list[tuple[str, dict]]:
    """The first ``runs`` draws of ``spec``'s sweep cell ``cell``, flown by ``law``: the
    documents the campaign flies for them."""
    values = spec.cells[cell]
    jobs = []
    for i in range(runs):
        seed = spec.draw_seed(i)
        run = Run(f"{cell:03d}-{i:05d}-{law}", cell, i, law, seed, {**spec.draw(i, seed), **values})
        jobs.append((run.id, spec.document(run)))
    return jobs


def fly_prediction(jobs, bound: PrescribedBound, target: float, workers: int | None = None,
                   scheduler: str | None = None) -> Prediction:
    batches = [[(rid, with_bound(doc, bound))] for rid, doc in jobs]
    rows = [row for _, result in fly_batches(batches, workers, scheduler) for row in result]
    done = [r for r in rows if "failed" not in r and "crashed" not in r]
    held = sum(1 for r in done if r.get("schedule_held"))
    peaks = np.array([r.get("schedule_axis_max_normalized_error") or [math.nan] * 6 for r in done], dtype=float)
    n = len(done)
    return Prediction(bound, n, held, len(rows) - n, wilson_interval(held, n), verdict(held, n, target),
                      peaks.reshape(n, 6))


def widened(bound: PrescribedBound, peaks: np.ndarray, target: float, margin: float) -> PrescribedBound:
    """Each axis's bounds times f = max(1, q_target(peak) / (1 − margin)), and at least ``GROW``
    on an axis some flight left (peak ≥ 1: the few failures spread over six axes may sit above
    every axis's quantile), its decay rate over f (wider and shrinking more slowly, as the
    noise-free check's proposals: a transient that left the bound gets the time as well as the
    room). The quantile is the empirical one (the smallest peak with at least ``target`` of the
    batch at or below it): had the errors not changed with the bound, that share would hold."""
    if not len(peaks):
        return scaled(bound, GROW)
    q = np.nan_to_num(np.nanquantile(peaks, target, axis=0, method="inverted_cdf"), nan=1.0)
    f = np.maximum(1.0, q / (1.0 - margin))
    left = np.nanmax(peaks, axis=0) >= 1.0
    return scaled(bound, np.where(left, np.maximum(f, GROW), f))


def scaled(bound: PrescribedBound, factor) -> PrescribedBound:
    """Every axis's initial and final bound times ``factor`` (a number or 6), its decay over it."""
    f = np.broadcast_to(np.asarray(factor, dtype=float), (6,))
    return PrescribedBound(tuple(float(w * s) for w, s in zip(bound.initial, f)),
                           tuple(float(w * s) for w, s in zip(bound.final, f)),
                           tuple(float(lam / s) for lam, s in zip(bound.decay_rate_per_s, f)))


def predict(jobs, bound: PrescribedBound, target: float = 0.95, margin: float = 0.1, workers: int | None = None,
            scheduler: str | None = None, report=print, propose: bool = True) -> list[Prediction]:
    """The schedule's prediction, then (not accepted, and ``propose``) the proposals, each
    flown: the list of predictions, the first the schedule's own, the last the proposal (or the
    schedule)."""
    out = [fly_prediction(jobs, bound, target, workers, scheduler)]
    report(f"  as given: {out[0].describe()}")
    if out[0].verdict == "accepted" or not propose:
        return out
    b = widened(bound, out[0].peaks, target, margin)
    for attempt in range(TRIES):
        p = fly_prediction(jobs, b, target, workers, scheduler)
        out.append(p)
        report(f"  proposal {attempt + 1}: {p.describe()}")
        if p.verdict == "accepted":
            break
        b = widened(b, p.peaks, target, margin)  # from this batch: a tight axis moves errors into the others
    return out
