"""The service's flight record (``--record FILE.npz``): one row per control step in which it
computed a command, kept in memory and written at exit (meant for demo-length flights; the
telemetry log is the record of a long one)."""

from __future__ import annotations

import json

import numpy as np


class FlightRecord:
    """Rows of :data:`FIELDS`; ``save`` writes them as arrays (n,) or (n, 6) plus ``meta`` (JSON)."""

    FIELDS = ("step", "t", "y", "x", "y_ref", "y_ref_dot", "e1", "e2", "varpi", "wrench", "delta_hat", "violation",
              "mode")

    def __init__(self):
        self.rows = {k: [] for k in self.FIELDS}

    def add(self, **row) -> None:
        for k in self.FIELDS:
            self.rows[k].append(row[k])
        for k in ("commands", "demand", "unmet"):  # with actuators: allocation commands (N, rad), law's wrench
            if k in row:
                self.rows.setdefault(k, []).append(row[k])

    def save(self, path, meta: dict) -> None:
        arrays = {k: np.asarray(v) for k, v in self.rows.items()}
        np.savez(path, **arrays, meta=json.dumps(meta))
