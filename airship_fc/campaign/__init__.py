"""``airship-fc campaign``: thousands of seeded flights of one scenario, its keys drawn from
distributions and swept, every law on the same draws (docs/campaigns.md)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from airship_fc.campaign.execute import execute, execute_split
from airship_fc.campaign.report import (
    RESULTS,
    campaign_json,
    split_summary,
    summarize,
    table_rows,
    write_figures,
    write_parquet,
    write_report,
)
from airship_fc.campaign.spec import load_spec
from airship_fc.errors import AirshipFcError

__all__ = ["run_campaign", "load_spec"]
log = logging.getLogger(__name__)


def run_campaign(spec_path, out: Path, runs: int | None = None, workers: int | None = None,
                 scheduler: str | None = None, batch: int = 1, quiet: bool = False, report_only: bool = False,
                 label: str | None = None, split: int = 0) -> dict:
    """Fly (or continue) the campaign of ``spec_path`` into ``out`` and write its results;
    returns campaign.json's document. ``report_only``: fly nothing, write the results of the
    runs stored (also when another version of the flight code flew them); ``label``: the folder
    the report's re-fly commands name (default ``out``); ``split``: the cause split of each
    law's ``split`` worst runs (campaign/split.py; with ``report_only`` the variants stored)."""
    try:
        import pyarrow  # noqa: F401 - before any flight, not after hours of them
    except ImportError:
        raise AirshipFcError("airship-fc campaign writes results.parquet with pyarrow: "
                             "pip install 'airship_fc[campaign]'") from None
    spec = load_spec(spec_path, runs)
    rows, found = execute(spec, out, workers, scheduler, batch, quiet, report_only)
    t0 = time.perf_counter()
    table = table_rows(spec, rows)
    write_parquet(table, out / RESULTS)
    summary = summarize(table, spec.laws)
    split_rows = execute_split(spec, out, table, split, workers, scheduler, quiet, fly=not report_only) if split else []
    figures = write_figures(spec, table, out)
    doc = campaign_json(spec, table, found, summary, out, split_summary(table, split_rows))
    write_report(spec, table, summary, doc, out, label or str(out), figures)
    log.info("%d of %d runs in %s (results and figures in %.1f s)", doc["runs_stored"], doc["runs_planned"], out,
             time.perf_counter() - t0)
    return doc
