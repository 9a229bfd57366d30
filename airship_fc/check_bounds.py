"""``airship-fc check-bounds``: is a scenario's bound schedule achievable with its actuators?

Two checks, cheapest first (docs/decisions.md §17):

1. **The reference itself** (:func:`check_reference`): inverse dynamics along the reference in
   the scenario's expected air mass (mean wind with its shear and slow variation, and the
   gusts; not the turbulence), allocated to the actuators. If this needs more than the
   actuators have, no law and no bound schedule can help: the trajectory must change.
2. **The bound schedule** (:func:`check_schedule`): the scenario flown noise-free (truth state,
   no turbulence) with its actuators. Accepted when the truth never leaves the bound, the
   largest normalized error keeps ``margin`` below 1, and the bound governor did not have to
   hold the bound back. Otherwise schedules that are wider and shrink more slowly
   (``initial × f``, ``final × f``, ``decay / f``) are tried until one passes: that one is
   proposed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from airship_fc.core.allocation import Allocator
from airship_fc.core.bounds import PrescribedBound
from airship_fc.core.feasibility import WrenchCheck, check_wrenches, reference_wrenches
from airship_fc.core.model import AirshipModel
from airship_fc.errors import ScenarioError
from airship_fc.scenario import Scenario
from airship_fc.simulation import simulate


def check_reference(scenario: Scenario, sample_s: float = 1.0, margin: float = 0.8,
                    allocator: Allocator | None = None, t0: float = 0.0) -> WrenchCheck:
    """Check 1 over [t0, duration] every ``sample_s`` s (with ``allocator``'s failed actuators)."""
    if scenario.actuators is None:
        raise ScenarioError("the scenario has no actuators to check against ([actuators] enabled = true)",
                            key="actuators.enabled")
    model = AirshipModel(scenario.nominal_params)
    alloc = allocator or Allocator(scenario.actuators)
    times = np.arange(t0, scenario.duration_s + 1e-9, sample_s)
    taus, speeds = [], []
    for _, tau, va, _ in reference_wrenches(model, scenario.trajectory, times, scenario.expected_air):
        taus.append(tau)
        speeds.append(va)
    return check_wrenches(alloc, times, taus, speeds, margin)


@dataclass(frozen=True)
class ScheduleCheck:
    """One flown schedule: ``accepted``, the bound, ``max_normalized_error`` (truth),
    ``violations`` (samples at or past the bound), ``bound_time_held_s`` (governor),
    ``unmet_fraction`` (periods the allocation left an axis unmet)."""

    accepted: bool
    bound: PrescribedBound
    max_normalized_error: float
    violations: int
    bound_time_held_s: float
    unmet_fraction: float

    def describe(self) -> str:
        b = self.bound
        return (f"{'ACCEPTED' if self.accepted else 'rejected'}: initial {list(b.initial)}, final {list(b.final)}, "
                f"decay {list(b.decay_rate_per_s)} /s -> max |e|/bound {self.max_normalized_error:.3f}, "
                f"{self.violations} samples outside, governor held {self.bound_time_held_s:.1f} s, "
                f"allocation short {self.unmet_fraction:.1%} of periods")


def nominal(scenario: Scenario) -> Scenario:
    """The scenario as the check flies it: truth state (no sensors), no turbulence, no faults."""
    wind = scenario.wind
    if wind is not None:
        wind = dataclasses.replace(wind, turbulence=None)
    return scenario.with_overrides(sensors=None, wind=wind, faults=())


def fly_schedule(scenario: Scenario, bound: PrescribedBound, law: str | None = None,
                 margin: float = 0.1) -> ScheduleCheck:
    r = simulate(nominal(scenario).with_overrides(bound=bound), law=law)
    ne = np.max(np.abs(r.e1_true) / r.varpi, axis=1)
    held = r.meta["actuators"]["bound_time_held_s"] if "actuators" in r.meta else 0.0
    worst = float(ne.max())
    unmet = float(r.unmet.mean()) if r.unmet is not None else 0.0
    ok = worst <= 1.0 - margin and held <= 1.0  # the governor may hold the bound for at most a second
    return ScheduleCheck(bool(ok), bound, worst, int(np.sum(ne >= 1.0)), float(held), unmet)


def check_schedule(scenario: Scenario, law: str | None = None, factors=(1.0, 1.5, 2.0, 3.0, 4.0),
                   margin: float = 0.1, report=print) -> list[ScheduleCheck]:
    """Check 2: the scenario's schedule, then wider and slower ones until one is accepted."""
    out = []
    b0 = scenario.bound
    for f in factors:
        b = PrescribedBound(tuple(w * f for w in b0.initial), tuple(w * f for w in b0.final),
                            tuple(lam / f for lam in b0.decay_rate_per_s))
        c = fly_schedule(scenario, b, law, margin)
        out.append(c)
        report(f"  x{f:g}: {c.describe()}")
        if c.accepted:
            break
    return out


def gains_used(scenario: Scenario, law: str) -> str:
    """Which gains ``law`` flies in ``scenario``, in words: the gain rule's (with what it derived
    them from), the scenario's own ``[gains.<law>]``, or the law's defaults."""
    if law in scenario.ruled_laws:
        return f"gains of {law}: derived by the {scenario.gain_rule.describe()}"
    if law in scenario.gains:
        return f"gains of {law}: the scenario's [gains.{law}]"
    return f"gains of {law}: the law's defaults (Table 1 for the paper's laws)"


def main_check(scenario: Scenario, law: str | None, report=print) -> int:
    """The command: 0 when the scenario's own schedule is accepted, 1 when another is
    proposed, 2 when the reference itself is infeasible (or nothing tried passes)."""
    ref = check_reference(scenario)
    report(f"reference: {ref.describe()}")
    if not ref.feasible and ref.worst_axis is not None and any(s > 0 for s in ref.shortfall):
        report("no bound schedule can be met: slow the trajectory down or add authority")
        return 2
    law = law or scenario.law
    report(gains_used(scenario, law))
    report(f"bound schedule with law {law} (noise-free, no turbulence; accepted below "
           f"{1 - 0.1:.1f} of the bound with the governor never holding it):")
    checks = check_schedule(scenario, law, report=report)
    if checks[0].accepted:
        report("the scenario's schedule is achievable")
        return 0
    if checks[-1].accepted:
        b = checks[-1].bound
        report("proposed [bounds]:\n"
               f"initial = {[round(v, 6) for v in b.initial]}\nfinal = {list(b.final)}\n"
               f"decay_rate_per_s = {[round(v, 6) for v in b.decay_rate_per_s]}")
        return 1
    report("no schedule tried was achievable")
    return 2


def main_predict(args, report=print) -> int:
    """``check-bounds --batch N``: the schedule's probability of holding, flown (campaign/
    predict.py); 0 when it is accepted, 1 when a proposal is, 2 when none is. ``--out`` writes
    every prediction as JSON."""
    import json

    from airship_fc.campaign.predict import batch_documents, batch_spec, predict
    from airship_fc.errors import AirshipFcError
    from airship_fc.scenario import scenario_from_dict

    if args.batch < 2:
        raise AirshipFcError(f"--batch must be at least 2 flights, got {args.batch}")
    if not 0 < args.target < 1:
        raise AirshipFcError(f"--target must be a probability between 0 and 1, got {args.target}")
    spec = batch_spec(args.scenario, args.campaign, args.batch, args.seed, args.duration)
    if not 0 <= args.cell < len(spec.cells):
        raise AirshipFcError(f"--cell must be 0 to {len(spec.cells) - 1} (the campaign's sweep cells), got {args.cell}")
    law = args.controller or (spec.laws[0] if args.campaign else (spec.base.get("controller") or {}).get("law", "ftss"))
    jobs = batch_documents(spec, law, args.batch, args.cell)
    first = scenario_from_dict(jobs[0][1], source=spec.source)
    if first.actuators is not None:
        ref = check_reference(first)
        report(f"reference{' (the first draw: its wind)' if args.campaign else ''}: {ref.describe()}")
    report(gains_used(first, law) + (" (the first draw's)" if args.campaign else ""))
    report(f"bound schedule with law {law}: {args.batch} flights of {spec.source} (cell {args.cell}) with its "
           f"turbulence, sensors and actuators; accepted at P(hold) >= {args.target:g}")
    preds = predict(jobs, first.bound, args.target, workers=args.workers, scheduler=args.scheduler, report=report,
                    propose=not args.no_proposal)
    own, last = preds[0], preds[-1]
    if last is not own and last.verdict == "accepted":
        b = last.bound
        report("proposed [bounds]:\n"
               f"initial = {[round(v, 6) for v in b.initial]}\nfinal = {[round(v, 6) for v in b.final]}\n"
               f"decay_rate_per_s = {list(b.decay_rate_per_s)}")
    if args.out is not None:
        rows = [{"verdict": p.verdict, "n": p.n, "held": p.held, "lost": p.lost, "probability": p.probability,
                 "interval": list(p.interval), "initial": list(p.bound.initial), "final": list(p.bound.final),
                 "decay_rate_per_s": list(p.bound.decay_rate_per_s),
                 "peak_quantiles": {q: np.nanquantile(p.peaks, q, axis=0).tolist() for q in (0.5, 0.9, 0.95)}
                 if p.n else None} for p in preds]
        args.out.write_text(json.dumps({"source": spec.source, "cell": args.cell, "law": law, "target": args.target,
                                        "seed": spec.seed, "predictions": rows}, indent=1) + "\n")
    if own.verdict == "accepted":
        return 0
    return 1 if last.verdict == "accepted" else 2
