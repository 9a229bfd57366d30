"""Starting the product's programs as child processes on loopback (the demo, the benchmarks,
the end-to-end tests): a free port to give them, and waiting for the line that says a child
is ready (never a sleep that is usually long enough)."""

from __future__ import annotations

import select
import socket
import time

from airship_fc.errors import AirshipFcError

LOOPBACK = "127.0.0.1"


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port on 127.0.0.1 that nothing uses now (UDP by default; ``socket.SOCK_STREAM`` for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def wait_for_line(proc, marker: str, timeout_s: float = 30.0) -> str:
    """Read a child's stderr (text mode) until a line containing ``marker``; return that line.
    Raises naming the child and what it printed when it exits or ``timeout_s`` passes first."""
    end = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < end:
        ready, _, _ = select.select([proc.stderr], [], [], 0.1)
        if not ready:
            continue
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if marker in line:
            return line
    raise AirshipFcError(f"{' '.join(map(str, proc.args[:4]))} did not print {marker!r} "
                         f"(exit {proc.poll()}); its stderr so far: {''.join(seen)[-2000:]}")
