"""The ``airship-fc`` command: ``simulate`` one law, ``reproduce`` the paper's Section 5,
``run`` the control service, ``demo`` the whole product, ``plot`` a recorded flight,
``check-bounds`` a reference against the actuators, ``campaign`` many seeded flights.

Errors the user can fix (bad file, bad key, bad value) print one line naming the problem
and exit with status 2; they never print a traceback. ``-v`` / ``--quiet`` set how much the
library reports on stderr (``airship_fc.console``); results go to stdout.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

from airship_fc.analysis.metrics import compute_metrics, json_safe
from airship_fc.console import add_verbosity_arguments, fail, setup_logging
from airship_fc.core.laws import LAWS
from airship_fc.core.observers import OBSERVERS
from airship_fc.errors import AirshipFcError
from airship_fc.progress import Progress
from airship_fc.scenario import load_scenario
from airship_fc.simulation import ENGINES, simulate

# Each command imports what only it needs where it runs (the service stack and pymavlink for
# run, demo and plot; matplotlib for the figures): `simulate` starts sooner.

log = logging.getLogger(__name__)


def _parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; the flags of ``run`` (the service's, which import the MAVLink dialect: 0.3 s)
    are added only when ``command`` is ``run``."""
    p = argparse.ArgumentParser(prog="airship-fc", description="Flight controller for stratospheric airships.")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--scenario", type=Path, default=None,
                        help="scenario TOML (default: the paper's Section 5 scenario)")
        sp.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
        sp.add_argument("--observer", choices=sorted(OBSERVERS), default=None,
                        help="FTSDO variant (default: the scenario's, 'paper')")
        sp.add_argument("--out", type=Path, required=True, help="output folder (created)")
        add_verbosity_arguments(sp, "no progress bar; warnings and errors only")

    s = sub.add_parser("simulate", help="fly one law in the lockstep simulation; write time series and metrics")
    s.add_argument("--controller", choices=sorted(LAWS), default=None, help="control law (default: the scenario's)")
    s.add_argument("--engine", choices=ENGINES, default="auto",
                   help="auto (default): the compiled loop where it applies (exact state, no sensors; "
                        "needs numba), else the readable one; python: always the readable one; compiled: refuse "
                        "what it cannot fly")
    s.add_argument("--log", type=Path, default=None, metavar="FILE.mcap",
                   help="also write the flight's telemetry and truth as an MCAP log (rotated as the service's); "
                        "with actuators the flight is flown in windows and logged as it goes, in bounded memory, "
                        "and only the log and metrics.json are written (a flight of days fits)")
    s.add_argument("--window", type=float, default=600.0, help="seconds of the flight held in memory with --log")
    s.add_argument("--log-rotate-s", type=float, default=3600.0, help="a new log file every this many s (default 1 h)")
    common(s)
    r = sub.add_parser("reproduce", help="all three laws on the paper scenario: Figures 3-16, metrics, report")
    common(r)
    r.add_argument("--jobs", type=int, default=None, help="parallel simulations (default: min(3, cores))")
    r.add_argument("--save-timeseries", action="store_true", help="also write <law>.npz for every law")
    run = sub.add_parser("run", help="the control service: fly a MAVLink vehicle (docs/mavlink.md)")
    if command == "run":
        from airship_fc.service.cli import add_run_arguments

        add_run_arguments(run)
    add_verbosity_arguments(run)
    pl = sub.add_parser("plot", help="figures of a recorded flight (.jsonl telemetry log, .tlog, .npz)")
    pl.add_argument("log", type=Path)
    pl.add_argument("--out", type=Path, required=True)
    add_verbosity_arguments(pl)
    d = sub.add_parser("demo", help="SITL + service as two processes over MAVLink/UDP: fly, log, plot")
    d.add_argument("--duration", type=float, default=300.0, help="simulated seconds (default 300)")
    d.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    d.add_argument("--controller", choices=sorted(LAWS), default="ftss")
    d.add_argument("--observer", choices=sorted(OBSERVERS), default=None)
    d.add_argument("--scenario", type=Path, default=None)
    add_verbosity_arguments(d, "no progress bar; warnings and errors only")
    d.add_argument("--zenoh-listen", default="tcp/127.0.0.1:7447",
                   help="Zenoh endpoint of the service's telemetry (airship-gcs connects here)")
    c = sub.add_parser("campaign", help="many seeded flights of a spec's distributions, every law; resumable; "
                                         "local processes or a Dask cluster (docs/campaigns.md)")
    c.add_argument("spec", type=Path, help="campaign spec TOML (e.g. airship_fc/data/campaign_example.toml)")
    c.add_argument("--out", type=Path, required=True,
                   help="output folder; run the same command again to continue a campaign stopped part-way")
    c.add_argument("--runs", type=int, default=None, help="draws (default: the spec's [campaign] runs)")
    c.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    c.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="fly on this Dask scheduler's workers instead of local processes")
    c.add_argument("--batch", type=int, default=1, help="runs per task (default 1)")
    c.add_argument("--report-only", action="store_true",
                   help="fly nothing: write results.parquet, campaign.json, report.md and the figures of the runs "
                        "stored in --out (also those another version of airship_fc flew)")
    c.add_argument("--split", type=int, default=0, metavar="N",
                   help="the cause split of each law's N worst runs that left the schedule: each flown again "
                        "with exact state, without turbulence, with unlimited actuators, and with the first two "
                        "together; the report attributes each failure (docs/campaigns.md)")
    add_verbosity_arguments(c, "no progress bar; warnings and errors only")
    sp = sub.add_parser("split", help="the cause split of one scenario: flown as it is, with exact state, without "
                                      "turbulence, with unlimited actuators, and with exact state without "
                                      "turbulence; which cause's removal makes it hold (docs/campaigns.md)")
    sp.add_argument("--scenario", type=Path, required=True, help="scenario TOML (a campaign's runs/<id>.toml too)")
    sp.add_argument("--controller", choices=sorted(LAWS), default=None, help="law (default: the scenario's)")
    sp.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    sp.add_argument("--out", type=Path, default=None, help="also write split.json here")
    sp.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores)")
    add_verbosity_arguments(sp)
    cb = sub.add_parser("check-bounds", help="is the scenario's bound schedule achievable with its actuators? "
                                             "(exit 0 yes, 1 another is proposed, 2 no)")
    cb.add_argument("--scenario", type=Path, default=None, help="the scenario (or --campaign's, with --batch)")
    cb.add_argument("--controller", choices=sorted(LAWS), default=None, help="law (default: the scenario's)")
    cb.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    cb.add_argument("--batch", type=int, default=None, metavar="N",
                    help="predict P(hold) from N flights with turbulence, sensors and actuators (docs/campaigns.md)")
    cb.add_argument("--campaign", type=Path, default=None, help="with --batch: draw the N flights from this campaign")
    cb.add_argument("--cell", type=int, default=0, help="with --campaign: its sweep cell (default 0)")
    cb.add_argument("--seed", type=int, default=None, help="with --batch: the draws' seed (default: the campaign's)")
    cb.add_argument("--target", type=float, default=0.95, help="with --batch: the P(hold) to accept (default 0.95)")
    cb.add_argument("--workers", type=int, default=None, help="with --batch: local worker processes")
    cb.add_argument("--scheduler", default=None, help="with --batch: a Dask scheduler address")
    cb.add_argument("--out", type=Path, default=None, help="with --batch: write the predictions here (JSON)")
    cb.add_argument("--no-proposal", action="store_true", help="with --batch: predict the schedule only")
    add_verbosity_arguments(cb)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser(argv[0] if argv else None).parse_args(argv)
    prog = f"airship-fc {args.command}"
    setup_logging(prog, args.verbose, args.quiet)
    try:
        if getattr(args, "duration", None) is not None and not (args.duration > 0):
            raise AirshipFcError(f"--duration must be > 0 s, got {args.duration}")
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "run":
            from airship_fc.service.service import run_main

            return run_main(args)
        if args.command == "plot":
            from airship_fc.analysis.flightlog import plot_flight

            figures, notes, damage = plot_flight(args.log, args.out)
            for n in notes:
                print(f"note: {n}")
            print(f"wrote {len(figures)} figures to {args.out}")
            return 1 if damage else 0  # as airship-replay: done, but only up to the damage
        if args.command == "campaign":
            return _campaign(args)
        if args.command == "split":
            return _split(args)
        if args.command == "check-bounds":
            from airship_fc import check_bounds  # here: it flies simulations, the others need not

            if args.batch is not None:
                if (args.scenario is None) == (args.campaign is None):
                    raise AirshipFcError("check-bounds --batch needs --scenario or --campaign (one of them)")
                return check_bounds.main_predict(args)
            if args.scenario is None or args.campaign is not None:
                raise AirshipFcError("check-bounds needs --scenario (--campaign goes with --batch)")
            return check_bounds.main_check(_load(args), args.controller)
        if args.command == "demo":
            from airship_fc.demo import run_demo

            return run_demo(args.out, args.duration, args.controller, args.observer, args.quiet, args.scenario,
                            args.zenoh_listen)
        return _reproduce(args)
    except AirshipFcError as exc:
        return fail("airship-fc", exc)
    except KeyboardInterrupt:
        print("airship-fc: interrupted", file=sys.stderr)
        return 130


def _load(args):
    scenario = load_scenario(args.scenario)
    if args.duration is not None:
        scenario = scenario.with_overrides(duration_s=args.duration)
    return scenario


def _split(args) -> int:
    """``airship-fc split``: exit 0 when the flight as it is holds its schedule, 1 when not."""
    from airship_fc.analysis.metrics import json_safe
    from airship_fc.campaign.execute import split_scenario  # here: it flies in a process pool

    if args.workers is not None and args.workers < 1:
        raise AirshipFcError(f"--workers must be >= 1, got {args.workers}")
    got = split_scenario(args.scenario, args.controller, args.duration, args.workers)
    print(f"{'flight':24s} {'max |e|/schedule':>17s}  {'first left on':14s} held")
    for v, r in got["runs"].items():
        err = r.get("schedule_max_normalized_error")
        outcome = ("failed: " + r["failed"] if "failed" in r else
                   "crashed: " + r["crashed"].strip().splitlines()[-1] if "crashed" in r else
                   "yes" if got["held"][v] else "no")
        print(f"{v:24s} {'—' if err is None else format(err, '.3f'):>17s}  {str(r.get('violation_axis') or '—'):14s} "
              f"{outcome}")
    print("cause: " + ("none (the flight holds its schedule)" if got["cause"] is None else got["cause"]))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "split.json").write_text(json.dumps(json_safe(got), indent=1) + "\n")
        print(f"wrote {args.out / 'split.json'}")
    return 0 if got["held"]["as_flown"] else 1


def _campaign(args) -> int:
    from airship_fc.campaign import run_campaign  # here: pyarrow and tomli-w load only for campaigns

    for name in ("runs", "workers", "batch"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise AirshipFcError(f"--{name} must be >= 1, got {v}")
    if args.split < 0:
        raise AirshipFcError(f"--split must be >= 0, got {args.split}")
    doc = run_campaign(args.spec, args.out, args.runs, args.workers, args.scheduler, args.batch, args.quiet,
                       args.report_only, split=args.split)
    print(f"wrote {args.out / 'results.parquet'}, {args.out / 'campaign.json'} and {args.out / 'report.md'}: "
          f"{doc['runs_stored']} runs, {doc['failed']} failed, {doc['crashed']} crashed, aggregate real-time factor "
          f"{doc['aggregate_realtime_factor'] or 0:.0f}")
    if doc["crashed"]:
        print(f"airship-fc campaign: {doc['crashed']} runs crashed (a bug): their tracebacks are in "
              f"{args.out / 'rows.jsonl'}", file=sys.stderr)
        return 1
    return 0


def _simulate(args) -> int:
    scenario = _load(args)
    law = args.controller or scenario.law
    if args.log is not None and scenario.actuators is not None and args.engine != "python":
        return _simulate_logged(args, scenario, law)
    bar = Progress(f"simulate {law}", scenario.n_steps, disable=args.quiet)
    try:
        result = simulate(scenario, law=law, observer=args.observer, progress=bar, engine=args.engine)
    except ValueError as exc:
        raise AirshipFcError(str(exc)) from None
    bar.close()
    args.out.mkdir(parents=True, exist_ok=True)
    result.save_npz(args.out / "timeseries.npz")
    metrics = {law: compute_metrics(result)}
    (args.out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
    if args.log is not None:
        from airship_fc.analysis.simlog import SimulationLog

        writer = _sim_log_writer(args, scenario, law, result.meta["observer"])
        SimulationLog(writer, scenario.control_dt, law, result.meta["observer"]).result(result)
        writer.close()
        print(f"wrote {', '.join(str(f) for f in writer.files)}")
    print(f"wrote {args.out / 'timeseries.npz'} and {args.out / 'metrics.json'}")
    return 0


def _sim_log_writer(args, scenario, law, observer):
    from airship_fc.analysis.simlog import open_log

    return open_log(args.log, scenario, law, observer, args.log_rotate_s)


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def _simulate_logged(args, scenario, law) -> int:
    """A flight with actuators flown in windows and logged as it goes (bounded memory): the
    log, and metrics.json with what the windows saw and the process' RSS every flight hour."""
    from airship_fc.analysis.simlog import SimulationLog
    from airship_fc.simulation import fly_windows

    observer = args.observer or scenario.observer
    args.out.mkdir(parents=True, exist_ok=True)
    writer = _sim_log_writer(args, scenario, law, observer)
    slog = SimulationLog(writer, scenario.control_dt, law, observer)
    hour = round(3600.0 / scenario.control_dt)
    rss = []  # (flight hour, MB)

    def on_window(k0, rows):
        slog.window(k0, rows)
        k1 = k0 + len(rows["e1"])
        if k1 // hour > k0 // hour or k0 == 0:
            rss.append([k1 * scenario.control_dt / 3600.0, round(_rss_mb(), 1)])

    n = scenario.with_overrides(duration_s=args.duration).n_steps if args.duration else scenario.n_steps
    bar = Progress(f"simulate {law} (logged)", n, disable=args.quiet)
    t0 = time.perf_counter()
    try:
        meta = fly_windows(scenario, on_window, law, observer, args.duration, args.window, bar)
    except ValueError as exc:
        raise AirshipFcError(str(exc)) from None
    finally:
        writer.close()
    bar.close()
    size = sum(f.stat().st_size for f in writer.files if f.exists())
    hours = meta["duration_s"] / 3600.0
    metrics = {law: {"duration_s": meta["duration_s"], "wall_time_s": time.perf_counter() - t0,
                     "max_normalized_error": slog.max_normalized_error, "violations": slog.violations,
                     "log_files": [str(f) for f in writer.files], "log_bytes": size,
                     "log_mb_per_flight_hour": size / 1e6 / hours, "samples": slog.samples,
                     "rss_mb_by_flight_hour": rss, "meta": meta}}
    (args.out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
    print(f"wrote {len(writer.files)} log files ({size / 1e6:.1f} MB, {size / 1e6 / hours:.1f} MB per flight hour, "
          f"{slog.samples} samples) and {args.out / 'metrics.json'}; RSS {rss[0][1]:.0f} -> {rss[-1][1]:.0f} MB")
    return 0


_PROGRESS = None


def _init_worker(shared) -> None:
    global _PROGRESS
    _PROGRESS = shared


def _run_law(index: int, law: str, scenario_path, duration, observer):
    scenario = load_scenario(scenario_path)
    if duration is not None:
        scenario = scenario.with_overrides(duration_s=duration)

    def report(k, n):
        if _PROGRESS is not None:
            _PROGRESS[index] = k

    return simulate(scenario, law=law, observer=observer, progress=report)


def _reproduce(args) -> int:
    scenario = _load(args)  # validate before starting any worker
    laws = ["ftss", "ft", "sm"]
    jobs = args.jobs or min(3, os.cpu_count() or 1)
    ctx = get_context("spawn")
    shared = ctx.Array("q", len(laws))
    n = scenario.n_steps
    bar = Progress("reproduce ftss+ft+sm", n * len(laws), disable=args.quiet)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(shared,)) as pool:
        futures = {law: pool.submit(_run_law, i, law, args.scenario, args.duration, args.observer)
                   for i, law in enumerate(laws)}
        while not all(f.done() for f in futures.values()):
            bar(sum(shared[:]))
            time.sleep(0.25)
        results = {law: f.result() for law, f in futures.items()}
    bar(n * len(laws))
    bar.close()
    args.out.mkdir(parents=True, exist_ok=True)
    metrics = {law: compute_metrics(r) for law, r in results.items()}
    (args.out / "metrics.json").write_text(json.dumps(json_safe(metrics), indent=2) + "\n")
    if args.save_timeseries:
        for law, r in results.items():
            r.save_npz(args.out / f"{law}.npz")
    log.info("drawing figures...")
    from airship_fc.analysis.plots import write_figures
    from airship_fc.analysis.report import write_report

    figures = write_figures(results, args.out)
    report = write_report(json_safe(metrics), args.out, scenario.name, figures)
    wall = time.perf_counter() - t0
    print(f"wrote {len(figures)} figures, {args.out / 'metrics.json'} and {report} in {wall:.1f} s")
    for law, m in metrics.items():
        spread = m["convergence_spread"]
        print(f"  {law:5s} max|e|/ϖ = {m['max_normalized_error']:.3f}  violations = {m['bound_violations']}  "
              f"convergence spread = {spread if spread is None else round(spread, 3)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
