"""An append-only log file flushed at least once a second while written (so a crash loses at
most ~1 s): the tlog writer's (the MCAP flight log closes a chunk every second instead)."""

from __future__ import annotations

import time


class FlushingFile:
    def __init__(self, path, mode: str = "ab", encoding: str | None = None):
        self._fh = open(path, mode, encoding=encoding)
        self._last_flush = time.monotonic()

    def tell(self) -> int:
        return self._fh.tell()

    def write(self, data) -> None:
        self._fh.write(data)
        now = time.monotonic()
        if now - self._last_flush >= 1.0:
            self._fh.flush()
            self._last_flush = now

    def flush(self) -> None:
        self._fh.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()
