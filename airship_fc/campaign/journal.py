"""The append-only journal of a long batch of flights (a campaign's ``rows.jsonl``, a seed
sweep's): the first line names what the batch is, then one JSON line per finished run, each
flushed and fsynced the moment it is written. A crash (SIGKILL, power) can tear only the last
line; reading drops it, counts it, and cuts it from the file so that appending starts clean.
A run's line is either all there or not at all: the batch continues with the runs not in it
and never loses or repeats one.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import airship_fc
from airship_fc.analysis.metrics import json_safe
from airship_fc.errors import AirshipFcError

#: the sources a flight's numbers depend on: a journal continues only if they are what it began with
FLIGHT_SOURCES = ("core", "sim", "data", "simulation.py", "build.py", "compiled.py", "scenario.py", "validate.py",
                  "files.py", "airframe.py", "analysis/metrics.py", "analysis/actuator_health.py", "campaign/fly.py")


def flight_code_sha256() -> str:
    """One hash over :data:`FLIGHT_SOURCES` (file names and bytes, in a fixed order)."""
    root = Path(airship_fc.__file__).parent
    h = hashlib.sha256()
    for entry in FLIGHT_SOURCES:
        p = root / entry
        if not p.exists():  # (a renamed source must be renamed here: never hashed silently without it)
            raise FileNotFoundError(f"flight source {entry} is gone: update FLIGHT_SOURCES")
        for f in sorted(p.rglob("*")) if p.is_dir() else [p]:
            if f.is_file() and f.suffix in (".py", ".toml", ".csv"):
                h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def read_journal(path: Path, header: dict, what: str = "journal", same=None) -> tuple[list[dict], int]:
    """The lines after the header of ``path`` and the number of torn lines dropped. Refused
    (AirshipFcError) when its header is not ``header`` (or, with ``same(head, header)``, when
    that says they differ)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)
    lines = data.decode(errors="replace").splitlines()
    if not lines:
        return [], 0
    try:
        head = json.loads(lines[0])
    except json.JSONDecodeError:
        head = None
    if not (head == header if same is None else isinstance(head, dict) and same(head, header)):
        raise AirshipFcError(f"{path} is a {what} with other settings or flight code; use another --out")
    rows, torn = [], 0
    for line in lines[1:]:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            torn += 1
    return rows, torn


def append(fh, doc) -> None:
    """One line (NaN and inf as null), on disk when this returns."""
    fh.write(json.dumps(json_safe(doc), allow_nan=False) + "\n")
    fh.flush()
    os.fsync(fh.fileno())
