"""A campaign's results: ``results.parquet`` (one row per run: its parameters and metrics),
``campaign.json`` (totals, per-law summary, ``aggregate_realtime_factor``), ``report.md`` and
the figures (per-law distributions; the probability of leaving the bound schedule against
each varied parameter)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from airship_fc.analysis.metrics import COMPONENTS as AXES
from airship_fc.analysis.metrics import json_safe
from airship_fc.campaign.fly import HEALTH
from airship_fc.campaign.spec import CampaignSpec
from airship_fc.campaign.split import SEP, VARIANTS, attribute
from airship_fc.campaign.stats import wilson_interval

RESULTS = "results.parquet"
FIGURES = ("distributions.png", "violation_vs_parameters.png")


def table_rows(spec: CampaignSpec, rows: list[dict]) -> list[dict]:
    """The journal's rows with their run's identity and the values it flew (``param.<key>``)."""
    runs = {r.id: r for r in spec.plan()}
    out = []
    for row in rows:
        run = runs[row["id"]]
        out.append({"id": run.id, "cell": run.cell, "sample": run.sample, "law": run.law, "seed": run.seed,
                    **{f"param.{k}": v for k, v in run.values.items()},
                    **{k: v for k, v in row.items() if k != "id"}})
    return out


def write_parquet(rows: list[dict], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    names = list(dict.fromkeys(k for r in rows for k in r))  # every column, first-seen order
    table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)


def read_parquet(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def _values(rows, key):
    return np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)


def _median(v: np.ndarray) -> float | None:
    return float(np.median(v)) if v.size else None


def _quantiles(v: np.ndarray) -> dict:
    return {q: (float(np.percentile(v, p)) if v.size else None)
            for q, p in (("min", 0), ("median", 50), ("p90", 90), ("max", 100))}


def summarize(rows: list[dict], laws) -> dict:
    """Per law: runs, failures, the fraction that held the bound schedule against the truth
    (a failed run did not), and the distributions the report shows."""
    out = {}
    for law in laws:
        mine = [r for r in rows if r["law"] == law]
        ok = [r for r in mine if "failed" not in r and "crashed" not in r]
        held = sum(bool(r.get("schedule_held")) for r in ok)
        energy = _values(ok, "electric_energy_j")
        left = [r for r in ok if r.get("violation_axis")]
        out[law] = {
            "runs": len(mine), "failed": sum("failed" in r for r in mine), "crashed": sum("crashed" in r for r in mine),
            "schedule_held_fraction": held / len(mine) if mine else None,
            "schedule_held_interval": list(wilson_interval(held, len(mine))) if mine else None,
            "schedule_max_normalized_error": _quantiles(_values(ok, "schedule_max_normalized_error")),
            "convergence_time_s": _quantiles(_values(ok, "convergence_time_s")),
            "unconverged": sum(r.get("convergence_time_s") is None for r in ok),
            "settle_spread": _quantiles(_values(ok, "settle_spread")),
            "unsettled": sum(r.get("settle_spread") is None for r in ok),
            "electric_energy_mj_median": float(np.median(energy)) / 1e6 if energy.size else None,
            "electric_energy_mj_mean": float(np.mean(energy)) / 1e6 if energy.size else None,
            # where the runs that left the schedule left it first, and whether the allocation was short then
            "first_violation_axis": {a: sum(r["violation_axis"] == a for r in left) for a in AXES
                                     if any(r["violation_axis"] == a for r in left)},
            "violation_allocation_short_median": _median(_values(left, "violation_allocation_short")),
            "saturation_fraction_median": _median(_values(ok, "saturation_fraction")),
            **{f"{k}_median": _median(_values(ok, k)) for k in HEALTH},
            "control_rms_median": (np.median(np.array([r["control_rms"] for r in ok]), axis=0).tolist()
                                   if ok else None),
        }
    return out


def split_summary(rows: list[dict], split_rows: list[dict]) -> dict | None:
    """The cause split (campaign/split.py) of the runs whose variants were flown: per run, each
    variant's max normalized truth error against the schedule and whether it held, and the
    cause attributed; per law, how often each cause was."""
    if not split_rows:
        return None
    by_run: dict = {}
    for r in split_rows:
        run_id, variant = r["id"].split(SEP)
        by_run.setdefault(run_id, {})[variant] = r
    runs = []
    for r in rows:
        if r["id"] not in by_run:
            continue
        got = by_run[r["id"]]
        held = {v: (None if v not in got or "failed" in got[v] or "crashed" in got[v] else bool(got[v].get("schedule_held")))
                for v in VARIANTS}
        runs.append({"id": r["id"], "law": r["law"], "max_normalized_error": r.get("schedule_max_normalized_error"),
                     "axis": r.get("violation_axis"),
                     "variants": {v: (None if v not in got else got[v].get("schedule_max_normalized_error"))
                                  for v in VARIANTS},
                     "held": held, "cause": attribute(held)})
    tally: dict = {}
    for run in runs:
        causes = tally.setdefault(run["law"], {})
        causes[run["cause"]] = causes.get(run["cause"], 0) + 1
    return {"runs": runs, "causes": tally}


def varied_components(spec: CampaignSpec, rows: list[dict]) -> list[tuple[str, str, int | None]]:
    """(label, column, component) of every numeric parameter component that differs between
    runs, except one that moves in lockstep with an earlier one (the components of a ``scale``
    draw: one factor, one panel)."""
    out, seen = [], []
    for key in [v.key for v in spec.vary] + [k for k, _ in spec.sweep]:
        col = f"param.{key}"
        vals = [r.get(col) for r in rows]
        if not vals or any(v is None or isinstance(v, (str, bool)) for v in vals):
            continue
        arr = np.array(vals, dtype=float)
        arr = arr[:, None] if arr.ndim == 1 else arr
        for i in range(arr.shape[1]):
            c = arr[:, i]
            if np.ptp(c) == 0 or any(abs(np.corrcoef(c, other)[0, 1]) > 1 - 1e-9 for other in seen):
                continue
            seen.append(c)
            out.append((key if arr.shape[1] == 1 else f"{key}[{i}]", col, None if arr.shape[1] == 1 else i))
    return out


def held_by_cell(spec: CampaignSpec, rows: list[dict]) -> list[dict] | None:
    """With more than one sweep cell: per cell its swept values and, per law, the held count of
    its runs with the Wilson interval (the summary above pools the cells); None with one cell."""
    if len(spec.cells) < 2:
        return None
    out = []
    for c, values in enumerate(spec.cells):
        by_law = {}
        for law in spec.laws:
            mine = [r for r in rows if r["law"] == law and r.get("cell") == c]
            held = sum(bool(r.get("schedule_held")) for r in mine if "failed" not in r and "crashed" not in r)
            by_law[law] = {"runs": len(mine), "held": held,
                           "interval": list(wilson_interval(held, len(mine))) if mine else None}
        out.append({"cell": c, "values": values, "laws": by_law})
    return out


def worst(rows: list[dict], n: int = 10) -> list[dict]:
    """The ``n`` worst runs: failed and crashed first, then by the largest normalized truth
    error against the schedule."""
    def badness(r):
        if "failed" in r or "crashed" in r:
            return math.inf
        v = r.get("schedule_max_normalized_error")
        return -math.inf if v is None else v

    return sorted(rows, key=badness, reverse=True)[:n]


def campaign_json(spec: CampaignSpec, rows: list[dict], found: dict, summary: dict, out: Path,
                  split: dict | None = None) -> dict:
    sessions = found["sessions"]
    sim = sum(s["simulated_s"] for s in sessions)
    wall = sum(s["wall_s"] for s in sessions)
    doc = {
        "campaign": spec.name, "spec": spec.source, "laws": list(spec.laws), "draws": spec.runs,
        "sweep_cells": len(spec.cells), "runs_planned": len(spec.plan()), "runs_stored": len(rows),
        "failed": sum("failed" in r for r in rows), "crashed": sum("crashed" in r for r in rows),
        "simulated_s": float(sum(r.get("duration_s") or 0.0 for r in rows)),
        # over the sessions that ended; a session killed part-way leaves its runs but not its wall time
        "aggregate_realtime_factor": sim / wall if wall > 0 else None,
        "code_sha256": found.get("code_sha256"),  # the flight code that flew the stored runs
        "sessions": sessions,
        "runs_from_killed_sessions": len(rows) - sum(s["flown"] for s in sessions),
        "journal": {"torn_lines_dropped": found["torn"], "duplicates_dropped": found["duplicates"],
                    "stored_outside_plan": found["stored_outside_plan"]},
        "summary": summary,
        "held_by_cell": held_by_cell(spec, rows),
        "cause_split": split,
    }
    (out / "campaign.json").write_text(json.dumps(json_safe(doc), indent=1) + "\n")
    return doc


def write_report(spec: CampaignSpec, rows: list[dict], summary: dict, doc: dict, out: Path, out_label: str,
                 figures: list[str]) -> Path:
    def fmt(v, f=".3f"):
        return "—" if v is None else format(v, f)

    lines = [f"# Campaign `{spec.name}`", "",
             f"Spec `{spec.source}`: {spec.runs} draws × {len(spec.cells)} sweep cell(s) × "
             f"{len(spec.laws)} laws = {doc['runs_planned']} runs; {doc['runs_stored']} stored, "
             f"{doc['failed']} failed, {doc['crashed']} crashed. Master seed {spec.seed}; every law flies the "
             f"same draws. Judged against the truth (docs/metrics.md).", ""]
    if spec.vary or spec.sweep:
        lines += ["| key | varied as |", "|---|---|"]
        for v in spec.vary:
            lines.append(f"| `{v.key}` | {v.kind} {json.dumps(json_safe(_listed(v.args)))}"
                         f"{'' if v.mode == 'set' else f' ({v.mode})'} |")
        for key, vals in spec.sweep:
            lines.append(f"| `{key}` | sweep {json.dumps(json_safe(list(vals)))} |")
        lines.append("")
    laws = list(summary)
    lines += ["| | " + " | ".join(laws) + " |", "|---|" + "---|" * len(laws)]

    def row(name, fn):
        lines.append(f"| {name} | " + " | ".join(fn(summary[law]) for law in laws) + " |")

    row("runs (failed, crashed)", lambda s: f"{s['runs']} ({s['failed']}, {s['crashed']})")
    row("held the bound schedule (no truth sample past it)",
        lambda s: "—" if s["schedule_held_fraction"] is None else
        f"{100 * s['schedule_held_fraction']:.1f} % ({100 * s['schedule_held_interval'][0]:.1f}–"
        f"{100 * s['schedule_held_interval'][1]:.1f})")
    for q in ("median", "p90", "max"):
        row(f"max normalized truth error against the schedule, {q}",
            lambda s, q=q: fmt(s["schedule_max_normalized_error"][q]))
    row("convergence time s, median (runs unconverged)",
        lambda s: f"{fmt(s['convergence_time_s']['median'], '.0f')} ({s['unconverged']})")
    row("settle spread, median (runs unsettled)", lambda s: f"{fmt(s['settle_spread']['median'])} ({s['unsettled']})")
    row("electric energy MJ, median", lambda s: fmt(s["electric_energy_mj_median"], ".1f"))
    row("left the schedule first on (runs)",
        lambda s: ", ".join(f"{a} {n}" for a, n in s["first_violation_axis"].items()) or "—")
    row("allocation short in the 10 s before, median", lambda s: _pct(s["violation_allocation_short_median"]))
    row("allocation short, periods, median", lambda s: _pct(s["saturation_fraction_median"]))
    row("fin rate RMS rad/s, median (commands)",
        lambda s: f"{fmt(s['fin_rate_rms_rad_s_median'])} ({fmt(s['fin_command_rate_rms_rad_s_median'], '.2f')})")
    row("tilt travel rad/h, median", lambda s: fmt(s["tilt_travel_mean_rad_per_h_median"], ".0f"))
    row("fins at a limit, median", lambda s: _pct(s["fins_at_limit_fraction_median"]))
    row("electric power kW, median of mean / of peak",
        lambda s: ("—" if s["power_mean_w_median"] is None else
                   f"{s['power_mean_w_median'] / 1e3:.1f} / {s['power_peak_w_median'] / 1e3:.1f}"))
    cells = doc.get("held_by_cell")
    if cells:
        swept = [k for k, vals in spec.sweep if len(vals) > 1]
        lines += ["", "## Held, sweep cell by cell", "",
                  "The table above pools every cell; here each cell's runs (held, Wilson 95 % interval).", "",
                  "| cell | " + " | ".join(f"`{k}`" for k in swept) + " | " + " | ".join(spec.laws) + " |",
                  "|---|" + "---|" * (len(swept) + len(spec.laws))]
        for cell in cells:
            held = [(f"{v['held']}/{v['runs']} ({100 * v['interval'][0]:.1f}–{100 * v['interval'][1]:.1f} %)"
                     if v["runs"] else "—") for v in cell["laws"].values()]
            lines.append(f"| {cell['cell']} | " + " | ".join(json.dumps(json_safe(cell["values"][k])) for k in swept)
                         + " | " + " | ".join(held) + " |")
    lines += ["", "## Worst runs", "",
              "Failed and crashed runs first, then by the largest normalized truth error against the schedule. "
              "Each re-flies alone with its command.", "",
              "| run | law | max error / schedule | outcome | re-fly |", "|---|---|---|---|---|"]
    for r in worst(rows):
        outcome = ("failed: " + r["failed"][:80]) if "failed" in r else ("crashed" if "crashed" in r else
                                                                         ("held" if r.get("schedule_held") else
                                                                          "left the schedule"))
        lines.append(f"| {r['id']} | {r['law']} | {fmt(r.get('schedule_max_normalized_error'))} | {outcome} | "
                     f"`airship-fc simulate --scenario {out_label}/runs/{r['id']}.toml --out {out_label}/refly/{r['id']}`"
                     " |")
    split = doc.get("cause_split")
    if split:
        lines += ["", "## Cause split", "",
                  "Each law's worst runs that left the schedule, flown again with one cause taken away at a time "
                  "(docs/campaigns.md, \"Cause split\"): the max normalized truth error against the schedule of "
                  "each variant (bold: held), and the cause whose removal alone makes the run hold.", ""]
        for law, causes in split["causes"].items():
            lines.append(f"- {law.upper()}: " + "; ".join(f"{c}: {n}" for c, n in sorted(causes.items(),
                                                                                        key=lambda kv: -kv[1])))
        lines += ["", "| run | law | as flown (axis) | " + " | ".join(v.replace("_", " ") for v in VARIANTS)
                  + " | cause |", "|---|---|---|" + "---|" * len(VARIANTS) + "---|"]
        for run in split["runs"]:
            cells = [("—" if run["variants"][v] is None else
                      (f"**{run['variants'][v]:.2f}**" if run["held"][v] else f"{run['variants'][v]:.2f}"))
                     for v in VARIANTS]
            lines.append(f"| {run['id']} | {run['law']} | {fmt(run['max_normalized_error'], '.2f')} ({run['axis']}) | "
                         + " | ".join(cells) + f" | {run['cause']} |")
    rtf = doc["aggregate_realtime_factor"]
    lines += ["", f"Simulated {doc['simulated_s'] / 3600:.1f} h; aggregate real-time factor "
              f"{fmt(rtf, '.0f')} (simulated seconds / wall seconds of the sessions that flew them).", ""]
    lines += [f"![{f}]({f})" for f in figures] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _pct(v) -> str:
    return "—" if v is None else f"{100 * v:.0f} %"


def _listed(args):
    return [a.tolist() if isinstance(a, np.ndarray) else a for a in args]


def write_figures(spec: CampaignSpec, rows: list[dict], out: Path) -> list[str]:
    """The two figures (matplotlib, Agg); none without matplotlib (the report says so)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    laws = list(spec.laws)
    ok = [r for r in rows if "failed" not in r and "crashed" not in r]
    panels = [("schedule_max_normalized_error", "max |e|/ϖ against the schedule (truth)", True, 1.0),
              ("convergence_time_s", "convergence time s (slowest axis)", False, None),
              ("settle_spread", "settle spread (|e|/ϖ ≤ 0.5)", False, None)]
    energy = any(r.get("electric_energy_j") is not None for r in ok)
    panels.append(("electric_energy_j", "electric energy MJ", False, None) if energy else
                  ("control_rms", "|control RMS| (N, N·m)", True, None))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.0 * len(panels), 3.4), dpi=70)
    for ax, (key, title, log, line) in zip(axes, panels):
        data = []
        for law in laws:
            vals = []
            for r in ok:
                if r["law"] == law and r.get(key) is not None:
                    v = r[key]
                    v = float(np.linalg.norm(v)) if isinstance(v, list) else float(v)
                    vals.append(v / 1e6 if key == "electric_energy_j" else v)
            data.append(vals or [np.nan])
        if all(math.isnan(v) for d in data for v in d):
            ax.text(0.5, 0.5, "no run of any law\nreached it (docs/metrics.md)", ha="center", va="center",
                    transform=ax.transAxes, fontsize=9, color="0.4")
        ax.boxplot(data, showfliers=True, flierprops={"markersize": 2})
        ax.set_xticks(range(1, len(laws) + 1), [w.upper() for w in laws])
        if log:
            ax.set_yscale("log")
        if line is not None:
            ax.axhline(line, color="tab:red", lw=0.8, ls="--")
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{spec.name}: {len(rows)} runs", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / FIGURES[0])
    plt.close(fig)
    written = [FIGURES[0]]
    comps = varied_components(spec, rows)
    if comps:
        cols = min(3, len(comps))
        nrow = math.ceil(len(comps) / cols)
        fig, axes = plt.subplots(nrow, cols, figsize=(4.2 * cols, 2.6 * nrow), dpi=60, squeeze=False)
        for ax, (label, col, i) in zip(axes.flat, comps):
            for law in laws:
                mine = [r for r in rows if r["law"] == law]
                x = np.array([r[col] if i is None else r[col][i] for r in mine], dtype=float)
                bad = np.array([not r.get("schedule_held") for r in mine], dtype=float)
                edges = np.unique(np.quantile(x, np.linspace(0, 1, 6)))
                if edges.size < 2:
                    continue
                idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
                centres = [x[idx == b].mean() for b in range(edges.size - 1) if np.any(idx == b)]
                prob = [bad[idx == b].mean() for b in range(edges.size - 1) if np.any(idx == b)]
                ax.plot(centres, prob, marker="o", ms=3, label=law.upper())
            ax.set_xlabel(label, fontsize=8)
            ax.set_ylabel("P(left the schedule)", fontsize=8)
            ax.set_ylim(-0.05, 1.05)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(comps):]:
            ax.set_visible(False)
        axes.flat[0].legend(fontsize=7)
        fig.suptitle("probability of a truth sample past the bound schedule, by quintile of each varied parameter",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(out / FIGURES[1])
        plt.close(fig)
        written.append(FIGURES[1])
    return written
