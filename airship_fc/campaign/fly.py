"""One run of a campaign: its scenario document in, one row of parameters and metrics out.

This is what a worker executes, in a local process or on a Dask worker: it needs nothing but
the document (no shared file system beyond airship_fc's own data), and its row depends on
nothing else — the same document gives the same row anywhere (``wall_s`` aside).
"""

from __future__ import annotations

import functools
import time
import traceback

from airship_fc.analysis.metrics import compute_metrics
from airship_fc.campaign.journal import flight_code_sha256
from airship_fc.errors import AirshipFcError
from airship_fc.scenario import scenario_from_dict
from airship_fc.simulation import simulate

#: the metrics a row keeps (docs/metrics.md); vectors are per axis n, e, d, roll, pitch, yaw
#: (errors) or Fx..Mz (wrenches)
SCALARS = ("schedule_max_normalized_error", "schedule_violations", "schedule_first_violation_s",
           "schedule_worst_axis", "max_normalized_error", "bound_violations", "convergence_spread", "settle_spread",
           "electric_energy_j", "saturation_fraction", "duration_s")
VECTORS = ("error_rms", "control_rms", "control_increment_rms", "schedule_axis_max_normalized_error")
#: the actuator-health metrics a row keeps (docs/metrics.md "Actuator health")
HEALTH = ("fin_rate_rms_rad_s", "fin_command_rate_rms_rad_s", "tilt_travel_mean_rad_per_h", "fins_at_limit_fraction",
          "power_mean_w", "power_peak_w")


def fly(run_id: str, doc: dict) -> dict:
    """Fly one run. A run the model or the scenario refuses is a row with ``failed`` (the
    message); an unexpected exception is one with ``crashed`` (the traceback): the campaign
    goes on and the report counts both."""
    t0 = time.perf_counter()
    row = {"id": run_id}
    try:
        m = compute_metrics(simulate(scenario_from_dict(doc, source=f"run {run_id}")))
    except AirshipFcError as exc:
        return {**row, "failed": str(exc), "wall_s": time.perf_counter() - t0}
    except Exception:  # noqa: BLE001 - a bug in one run must not end thousands: recorded, counted, shown
        return {**row, "crashed": traceback.format_exc(limit=8), "wall_s": time.perf_counter() - t0}
    row.update({k: m.get(k) for k in SCALARS})
    row.update({k: m.get(k) for k in VECTORS})
    row["schedule_held"] = m.get("schedule_violations") == 0
    v = m.get("schedule_violation") or {}  # the first violation: which axis, was the allocation short, the estimate
    row["violation_axis"], row["violation_time_s"] = v.get("axis"), v.get("time_s")
    row["violation_allocation_short"] = v.get("allocation_short_fraction")
    row["violation_estimate_error_bound_fraction"] = v.get("estimate_error_bound_fraction")
    health = m.get("actuator_health") or {}
    row.update({k: health.get(k) for k in HEALTH})
    row["estimator_error_rms"] = m.get("estimator_error_rms")  # y then x, 12 (None with exact state)
    row["estimate_max_normalized_error"] = (m.get("estimate") or {}).get("max_normalized_error")
    act = m.get("actuators") or {}
    row["bound_rearms"], row["bound_time_held_s"] = act.get("rearms"), act.get("bound_time_held_s")
    conv, settle = m.get("convergence_time_s") or [], m.get("settle_time_s") or []
    row["convergence_time_s"] = max(conv) if conv and None not in conv else None
    row["settle_time_s"] = max(settle) if settle and None not in settle else None
    row["wall_s"] = time.perf_counter() - t0
    return row


def fly_batch(jobs: list[tuple[str, dict]]) -> tuple[str, list[dict]]:
    """Several runs in one task (fewer round trips to the pool or the scheduler), and the hash of
    the flight code that flew them (a worker with other code is refused by the campaign)."""
    return _code(), [fly(run_id, doc) for run_id, doc in jobs]


@functools.cache
def _code() -> str:
    return flight_code_sha256()
