"""Running a campaign's plan: the journal in ``DIR/rows.jsonl`` (resumable at any moment), the
runs' documents in ``DIR/runs/``, the flights on a local process pool or a Dask cluster.

Local: a ``ProcessPoolExecutor`` of spawned processes (``--workers``, default the machine's
cores). Dask: ``--scheduler tcp://HOST:PORT`` connects a ``distributed.Client`` to a running
scheduler; its workers fly the runs (they need airship_fc installed, the same version: the
journal's header holds the flight code's hash, and each row is checked against it). Either
way a run's row is appended to the journal the moment it is back, so a campaign killed at any
point continues, when the same command is run again, with exactly the runs not yet stored.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

import tomli_w

from airship_fc.campaign.fly import fly_batch
from airship_fc.campaign.journal import append, flight_code_sha256, read_journal
from airship_fc.campaign.spec import CampaignSpec, Run, resolve_files
from airship_fc.campaign.split import SEP, VARIANTS, attribute, split_ids, variant_document
from airship_fc.errors import AirshipFcError
from airship_fc.files import read_toml
from airship_fc.progress import Progress
from airship_fc.scenario import scenario_from_dict

JOURNAL = "rows.jsonl"
log = logging.getLogger(__name__)


def header(spec: CampaignSpec) -> dict:
    return {"journal": "airship_fc.campaign/1", "campaign": spec.identity(), "code_sha256": flight_code_sha256()}


def write_documents(spec: CampaignSpec, plan: list[Run], out: Path) -> dict[str, dict]:
    """Each run's scenario as ``out/runs/<id>.toml`` (written once, atomically); id -> document."""
    folder = out / "runs"
    folder.mkdir(parents=True, exist_ok=True)
    docs = {}
    for run in plan:
        doc = spec.document(run)
        docs[run.id] = doc
        path = folder / f"{run.id}.toml"
        if not path.exists():
            tmp = path.with_suffix(".toml.tmp")
            tmp.write_text(f"# campaign {spec.name}, run {run.id}: draw {run.sample} (seed {run.seed}), "
                           f"sweep cell {run.cell}, law {run.law}\n" + tomli_w.dumps(doc))
            os.replace(tmp, path)
    return docs


def stored_rows(spec: CampaignSpec, out: Path, any_code: bool = False) -> tuple[list[dict], dict]:
    """The runs in the journal (first of each id) and what reading it found (torn lines,
    duplicates, sessions, the flight code that flew them). ``any_code``: a journal of this
    campaign flown by other flight code is read too (to write its report again)."""
    path = out / JOURNAL
    if not path.exists() or path.stat().st_size == 0:
        return [], {"torn": 0, "duplicates": 0, "sessions": [], "code_sha256": None}
    code = [None]

    def same(head, mine):
        code[0] = head.get("code_sha256")
        return head == mine or (any_code and head.get("campaign") == mine["campaign"])

    lines, torn = read_journal(path, header(spec), "campaign", same)
    rows, seen, dup, sessions = [], set(), 0, []
    for line in lines:
        if "session" in line:
            sessions.append(line["session"])
        elif line.get("id") in seen:
            dup += 1
        else:
            seen.add(line.get("id"))
            rows.append(line)
    return rows, {"torn": torn, "duplicates": dup, "sessions": sessions, "code_sha256": code[0]}


def execute(spec: CampaignSpec, out: Path, workers: int | None = None, scheduler: str | None = None,
            batch: int = 1, quiet: bool = False, report_only: bool = False) -> tuple[list[dict], dict]:
    """Fly the runs of the plan not yet in ``out``'s journal (none with ``report_only``);
    returns (every stored row of the plan, in plan order; what happened: counts and this
    session's record)."""
    t0 = time.perf_counter()
    plan = spec.plan()
    order = {r.id: i for i, r in enumerate(plan)}
    if report_only:
        if not (out / JOURNAL).exists():
            raise AirshipFcError(f"{out / JOURNAL} does not exist: nothing to report")
        rows, found = stored_rows(spec, out, any_code=True)
        if found["code_sha256"] != header(spec)["code_sha256"]:
            log.warning("%s was flown by other flight code (%s); its report is written as it was flown",
                        out / JOURNAL, str(found["code_sha256"])[:12])
        done = {r["id"] for r in rows}
        rows = sorted((r for r in rows if r["id"] in order), key=lambda r: order[r["id"]])
        return rows, {**found, "this_session": None, "stored_outside_plan": len(done - set(order))}
    out.mkdir(parents=True, exist_ok=True)
    rows, found = stored_rows(spec, out)
    done = {r["id"] for r in rows}
    todo = [r for r in plan if r.id not in done]
    docs = write_documents(spec, plan, out)
    if done:
        log.info("continuing %s: %d runs stored in %s, %d to fly%s", spec.name, len(done), out / JOURNAL, len(todo),
                 f" ({found['torn']} torn line dropped)" if found["torn"] else "")
    batches = [[(r.id, docs[r.id]) for r in todo[i:i + batch]] for i in range(0, len(todo), batch)]
    where = scheduler or f"local, {workers or os.cpu_count()} workers"
    bar = Progress(f"campaign {spec.name}", len(plan), unit="run", disable=quiet, unit_scale=False)
    bar(len(rows))
    sim_s = 0.0
    with open(out / JOURNAL, "a") as fh:
        if fh.tell() == 0:
            append(fh, header(spec))
        code = header(spec)["code_sha256"]
        for worker_code, result in (_dask(batches, scheduler) if scheduler else _local(batches, workers)):
            if worker_code != code:
                raise AirshipFcError(f"a worker flies other flight code ({worker_code[:12]}, here {code[:12]}): "
                                     "install the same airship_fc on every worker")
            for row in result:
                append(fh, row)
                rows.append(row)
                sim_s += row.get("duration_s") or 0.0
            bar(len(rows))
        wall = time.perf_counter() - t0
        session = {"where": where, "batch": batch, "flown": len(todo), "simulated_s": sim_s, "wall_s": wall}
        if todo:
            append(fh, {"session": session})
            found["sessions"].append(session)
    bar.close()
    rows = sorted((r for r in rows if r["id"] in order), key=lambda r: order[r["id"]])
    # a new journal's runs were flown by this code (what its header says)
    return rows, {**found, "code_sha256": found["code_sha256"] or code, "this_session": session,
                  "stored_outside_plan": len(done - set(order))}


def fly_batches(batches, workers: int | None = None, scheduler: str | None = None):
    """(flight code, rows) of each batch of (run id, document) jobs as it finishes: on the Dask
    scheduler at ``scheduler``, else on ``workers`` local processes."""
    return _dask(batches, scheduler) if scheduler else _local(batches, workers)


def _local(batches, workers):
    if not batches:
        return
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count(), mp_context=get_context("spawn")) as pool:
        for f in as_completed([pool.submit(fly_batch, b) for b in batches]):
            yield f.result()


def _dask(batches, address: str):
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError:
        raise AirshipFcError("--scheduler needs Dask's distributed: pip install 'airship_fc[dask]'") from None
    if not batches:
        return
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise AirshipFcError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    with client:
        futures = client.map(fly_batch, batches, pure=False)
        for f in dask_completed(futures):
            yield f.result()
            f.release()


SPLIT_JOURNAL = "split.jsonl"


def split_candidates(rows: list[dict], laws, n: int) -> list[dict]:
    """Per law, its ``n`` runs that left the schedule by the most (failed and crashed runs are
    not split: they did not fly to the end)."""
    out = []
    for law in laws:
        left = [r for r in rows if r["law"] == law and "failed" not in r and "crashed" not in r
                and not r.get("schedule_held") and r.get("schedule_max_normalized_error") is not None]
        out += sorted(left, key=lambda r: r["schedule_max_normalized_error"], reverse=True)[:n]
    return out


def execute_split(spec: CampaignSpec, out: Path, rows: list[dict], n: int, workers: int | None = None,
                  scheduler: str | None = None, quiet: bool = False, fly: bool = True) -> list[dict]:
    """The cause split (campaign/split.py) of each law's ``n`` worst runs: their variants flown
    (those not yet in ``out/split.jsonl``; none when not ``fly``) and every stored variant row
    of those runs returned."""
    chosen = split_candidates(rows, spec.laws, n)
    plan = {r.id: r for r in spec.plan()}
    path = out / SPLIT_JOURNAL
    stored = []
    if path.exists() and path.stat().st_size:
        lines, _ = read_journal(path, header(spec), "campaign split", 
                                 lambda h, m: h == m or (not fly and h.get("campaign") == m["campaign"]))
        stored = [line for line in lines if "id" in line]
    have = {r["id"] for r in stored}
    todo = [(vid, variant_document(spec.document(plan[r["id"]]), vid.split(SEP)[1]))
            for r in chosen for vid in split_ids(r["id"]) if vid not in have]
    if fly and todo:
        bar = Progress(f"cause split of {len(chosen)} runs", len(todo), unit="run", disable=quiet, unit_scale=False)
        done = 0
        with open(path, "a") as fh:
            if fh.tell() == 0:
                append(fh, header(spec))
            batches = [[job] for job in todo]
            for _, result in (_dask(batches, scheduler) if scheduler else _local(batches, workers)):
                for row in result:
                    append(fh, row)
                    stored.append(row)
                    done += 1
                bar(done)
        bar.close()
    wanted = {vid for r in chosen for vid in split_ids(r["id"])}
    return [r for r in stored if r["id"] in wanted]


def split_scenario(path: Path, law: str | None, duration_s: float | None, workers: int | None = None) -> dict:
    """``airship-fc split``: the scenario at ``path`` flown as it is (``as_flown``) and in each
    variant of the cause split, on local processes. Returns {"scenario", "runs": flight ->
    its row, "held": flight -> held the schedule (None: failed or crashed), "cause": None when
    the flight as it is holds, else :func:`~airship_fc.campaign.split.attribute`'s}."""
    doc = resolve_files(read_toml(path, AirshipFcError, "scenario"), path.parent)
    if law is not None:
        doc.setdefault("controller", {})["law"] = law
    if duration_s is not None:
        doc.setdefault("scenario", {})["duration_s"] = duration_s
    scenario_from_dict(doc, source=str(path))  # a wrong scenario refused here, once, not in five workers
    jobs = [("as_flown", doc)] + [(v, variant_document(doc, v)) for v in VARIANTS]
    rows = {}
    for _, result in _local([[job] for job in jobs], workers):
        for row in result:
            rows[row["id"]] = row
    rows = {v: rows[v] for v, _ in jobs}
    held = {v: (None if "failed" in r or "crashed" in r else bool(r.get("schedule_held"))) for v, r in rows.items()}
    return {"scenario": str(path), "runs": rows, "held": held, "cause": None if held["as_flown"] else attribute(held)}
