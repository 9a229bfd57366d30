"""What a fixed-rate Python process does before its loop starts: keep the garbage collector out
of the control period, and optionally run at a real-time scheduling priority.

A full collection of the service's start-up heap (~33,000 objects: numpy, pymavlink, zenoh)
takes 5-9 ms here, most of a 10 ms period. :func:`prepare_loop` collects once and freezes
what survives, so later collections only walk objects made in flight (a few hundred), and
:class:`GcMonitor` counts and times every collection so a pause shows in the summary.
"""

from __future__ import annotations

import gc
import logging
import os
import sys
import time

from airship_fc.validate import integer

log = logging.getLogger(__name__)

SWITCH_INTERVAL_S = 0.0005


class GcMonitor:
    """Counts garbage collections by generation and keeps the longest pause (s)."""

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        self.max_pause_s = 0.0
        self._t0 = 0.0
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        self.collections[info["generation"]] += 1
        pause = time.perf_counter() - self._t0
        if pause > self.max_pause_s:
            self.max_pause_s = pause

    def reset(self) -> None:
        self.collections = [0, 0, 0]
        self.max_pause_s = 0.0

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)

    def summary(self) -> dict:
        return {"collections_by_generation": list(self.collections), "max_pause_ms": 1e3 * self.max_pause_s}


def check_priority(priority: int | None, key: str) -> int | None:
    """None (normal scheduling) or a SCHED_FIFO priority 1-99."""
    if priority is None:
        return None
    return integer(priority, key, ge=1, le=99, expected="an integer 1-99 (SCHED_FIFO priority)")


def prepare_loop(priority: int | None, who: str) -> str:
    """Collect and freeze the heap, shorten the GIL switch interval; with ``priority``, move the
    calling thread (only: the telemetry and Zenoh threads keep the normal policy) to SCHED_FIFO
    at that priority.
    Returns the scheduling policy in effect, e.g. ``"SCHED_FIFO 50"`` or ``"SCHED_OTHER"``.
    Without the permission (CAP_SYS_NICE or an rtprio limit) it warns (naming ``who``) and
    goes on."""
    gc.collect()
    gc.freeze()
    # A thread waiting for the GIL asks for it after the switch interval (default 5 ms, half a
    # 100 Hz period): the telemetry thread must hand it back to the control loop sooner.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    if priority is None:
        return "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        log.warning("%s: real-time priority %d refused (%s); running at normal priority", who, priority, exc)
        return "SCHED_OTHER"
    return f"SCHED_FIFO {priority}"
