"""What every command-line entry point shares: logging set from ``-v`` / ``--quiet``, and the
one-line error exit.

Library modules report through ``logging.getLogger(__name__)`` and never print; results a
user asked for (summaries, file lists, JSON) go to stdout from the entry points. On stderr a
diagnostic reads ``airship-fc: message``, a warning ``airship-fc: warning: message``, an error
``airship-fc: error: message``; ``-v`` shows debug messages too, with the module that wrote
them; ``--quiet`` shows warnings and errors only.
"""

from __future__ import annotations

import argparse
import logging
import sys


class _Format(logging.Formatter):
    def __init__(self, prog: str, verbose: bool):
        super().__init__()
        self.prog = prog
        self.verbose = verbose

    def format(self, record: logging.LogRecord) -> str:
        level = "" if record.levelno == logging.INFO else f"{record.levelname.lower()}: "
        where = f"[{record.name}] " if self.verbose else ""
        text = f"{self.prog}: {level}{where}{record.getMessage()}"
        if record.exc_info:
            text += "\n" + self.formatException(record.exc_info)
        return text


def add_verbosity_arguments(parser: argparse.ArgumentParser, quiet_help: str = "warnings and errors only") -> None:
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more diagnostics (debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help=quiet_help)


def setup_logging(prog: str, verbose: int = 0, quiet: bool = False, stream=None) -> None:
    """Configure the root logger once for an entry point (replacing an earlier setup)."""
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(_Format(prog, verbose > 0))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose else (logging.WARNING if quiet else logging.INFO))


def fail(prog: str, exc: BaseException, status: int = 2) -> int:
    """Report a user-fixable error in one line (no traceback) and return the exit status."""
    print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
    return status
