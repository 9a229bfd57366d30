"""Progress of long runs (simulations, reproductions, the demo) on stderr, drawn by tqdm: the
bar, the rate and the ETA. On a terminal it redraws in place; in a log (CI) it writes a new
state at most every 10 s. ``--quiet`` turns it off."""

from __future__ import annotations

import sys

from tqdm import tqdm


class Progress:
    """A callable ``progress(done, total=None)`` with absolute counts, as the simulation
    reports them; ``close()`` ends the bar."""

    def __init__(self, label: str, total: int, unit: str = "step", disable: bool = False, stream=None,
                 unit_scale: bool = True):
        stream = stream or sys.stderr
        tty = hasattr(stream, "isatty") and stream.isatty()
        self.bar = tqdm(total=max(1, int(total)), desc=label, unit=unit, unit_scale=unit_scale, disable=disable,
                        file=stream, mininterval=0.2 if tty else 10.0, dynamic_ncols=tty, leave=True)

    def __call__(self, done: int, total: int | None = None) -> None:
        if total is not None:
            self.bar.total = max(1, int(total))
        done = min(int(done), self.bar.total)
        if done > self.bar.n:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        self.bar.close()
