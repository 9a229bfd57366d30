"""The parameter microservice (mavlink.io/en/services/parameter.html), as GCS_Param does it:
PARAM_REQUEST_LIST sends the list whole, PARAM_REQUEST_READ answers by name (or by index
when param_index >= 0), PARAM_SET answers with the value in force — the new one, or on refusal
PARAM_ERROR (why, as a MAV_PARAM_ERROR), the unchanged value and a STATUSTEXT saying why. A read
or a set of a parameter that does not exist is answered PARAM_ERROR DOES_NOT_EXIST (and a set
also a STATUSTEXT), and counted.

A value set is applied at once (the next period uses it), told as an event and persisted to
``params_file`` off the event loop (:mod:`airship_fc.service.param_store`: a flood of sets costs
the loop no write); a value that could not be written is still in force, said NOT SAVED and
counted in ``save_errors``. A PARAM_SET whose ``param_type`` is not the parameter's is refused
(an integer parameter also takes REAL32, pymavlink's default, if its value is whole).

At start the values persisted in earlier runs are applied, all at once (values valid only
together, Ω_0 ≥ Ω_∞, go in together); a line that cannot be read or applied (an unknown name, a
value out of range) is reported and skipped, never fatal, and kept in the file for a run that
can use it (another scenario's LIM_* parameters).
"""

from __future__ import annotations

import logging
import re
from collections import Counter
from typing import Callable

from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import PARAM_ERRORS
from airship_fc.runtime.log_limit import LimitedLog
from airship_fc.service.modes import Event
from airship_fc.service.param_store import ParamStore
from airship_fc.service.parameters import ParameterTable, ParamRefused, load_parm

log = logging.getLogger(__name__)
MESSAGES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
#: the param_types an integer parameter's PARAM_SET may carry (the integer types, and REAL32)
INTEGER_TYPES = frozenset({mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT16,
                           mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32,
                           REAL32})


def brief(message: str) -> str:
    """A refusal's message as a STATUSTEXT's 50 characters hold it: the range without its
    wording ("1e+38 refused: > 0 and <= 1000"), the rest as it is."""
    message = re.sub(r"expected (a number|an integer) ", "", message)
    return re.sub(r", got [^(]*(\([\w.]+\))?$", "", message).rstrip()


class ParamProtocol:
    """``table`` the parameters; ``send(msg)``, ``say(text)`` (STATUSTEXT), ``publish(events)``;
    ``tracking()`` whether the law flies now (parameters not ``in_flight`` are refused then);
    ``path`` the file values set persist in (None: not persisted)."""

    def __init__(self, table: ParameterTable, send: Callable, say: Callable[[str], None], publish: Callable,
                 tracking: Callable[[], bool], path: str | None):
        self.table, self.send, self.say, self.publish, self.tracking = table, send, say, publish, tracking
        self.path = path
        self.values: dict[str, float] = {}  # what was set over MAVLink (persisted)
        self.kept: dict[str, float] = {}  # lines of the file this run could not apply (kept in it)
        self.load_skipped: list[str] = []  # why each was skipped
        self.refused = 0  # PARAM_SETs refused
        self.unanswered: Counter = Counter()  # reads and sets of unknown parameters, by reason
        self.errors: Counter = Counter()  # PARAM_ERRORs sent, by MAV_PARAM_ERROR
        self.store = None if path is None else ParamStore(path)
        self.log = LimitedLog(log)  # (a flood of sets must not become a flood of log writes)

    @property
    def save_errors(self) -> int:
        """Values set (in force) whose write to ``path`` failed."""
        return 0 if self.store is None else self.store.errors

    def load(self) -> None:
        """The values set over MAVLink in earlier runs (``path``), applied at start: all at once;
        if that is refused, one by one until none more applies (values valid only together go
        in as a pair would); what is left is reported and skipped."""
        if self.path is None:
            return
        values, problems = load_parm(self.path)
        try:
            self.table.set_many(values)
            applied = dict(values)
        except ParamRefused:
            applied, left = {}, dict(values)
            while left:
                progress = False
                for name, value in list(left.items()):
                    try:
                        self.table.set_many({name: value})
                    except ParamRefused:
                        continue
                    applied[name] = left.pop(name)
                    progress = True
                if not progress:
                    break
            for name, value in left.items():
                try:
                    self.table.set_many({name: value})
                except ParamRefused as exc:
                    problems.append(f"{name} {value:g}: {exc}")
                self.kept[name] = value
        for text in problems:
            log.warning("%s: skipped: %s", self.path, text)
        self.load_skipped = problems
        self.values = applied
        if values:
            log.info("%d parameters loaded from %s (%d skipped)", len(applied), self.path, len(problems))

    def tick(self) -> None:
        """Once a period: tell the operator of a write that failed (on the loop, not the writer's thread)."""
        if self.store is None:
            return
        for why in self.store.take_failures():
            self.publish([Event("param_not_saved", f"{self.path}: {why}")])
            self.say("parameters NOT SAVED (in force)")

    def close(self) -> None:
        """Write what is pending (the service stops)."""
        if self.store is not None:
            self.store.close()

    # -- the microservice ----------------------------------------------------------------
    def handle(self, msg, now_s: float) -> None:
        name, table = msg.get_type(), self.table
        if name == "PARAM_REQUEST_LIST":
            for i in range(len(table)):
                self._send(i)
            return
        if name == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index < len(table):
                    self._send(msg.param_index)
                else:
                    self.unanswered["param_index_unknown"] += 1
                    self._error(msg, "", msg.param_index, PARAM_ERRORS["DOES_NOT_EXIST"])
                return
            pid = msg.param_id  # pymavlink: text, its NUL padding stripped
            if pid in table.by_name:
                self._send(table.index(pid))
            else:
                self.unanswered["param_unknown"] += 1
                self._error(msg, pid, -1, PARAM_ERRORS["DOES_NOT_EXIST"])
            return
        pid = msg.param_id  # PARAM_SET
        if pid not in table.by_name:
            self.unanswered["param_unknown"] += 1
            self._error(msg, pid, -1, PARAM_ERRORS["DOES_NOT_EXIST"])
            self.say(f"param {pid} unknown"[:50])
            return
        p = table.by_name[pid]
        if msg.param_type not in (INTEGER_TYPES if p.integer else (REAL32,)):
            self.refused += 1
            why = f"{pid}: param_type {msg.param_type}, expected {'INT32' if p.integer else 'REAL32'}"
            self.publish([Event("param_refused", why)])
            self._error(msg, pid, -1, PARAM_ERRORS["TYPE_MISMATCH"])
            self._send(table.index(pid))  # the value in force, unchanged
            self.say(why[:50])
            return
        text, error = self.set(pid, messages.param_number(msg.param_value, msg.param_type))
        if error:  # the error first (a client that waits for the new value stops there), then the value
            self._error(msg, pid, -1, error)
        self._send(table.index(pid))  # then what the operator reads
        if text:
            self.say(text[:50])

    def set(self, name: str, value: float) -> tuple[str, int]:
        """Apply a ground station's value: persisted and told as an event, or refused with the
        reason as event. Returns the STATUSTEXT to send after the PARAM_VALUE answer and, for a
        refusal, its MAV_PARAM_ERROR (0: none): PERMISSION_DENIED for a parameter that cannot
        change while the law flies, VALUE_OUT_OF_RANGE for any other refused value."""
        old = self.table.value(name)
        try:
            new = self.table.set(name, value, tracking=self.tracking())
        except ParamRefused as exc:
            self.log.log("PARAM_SET refused", logging.WARNING, "PARAM_SET refused: %s", exc)
            self.refused += 1
            self.publish([Event("param_refused", str(exc))])
            error = PARAM_ERRORS["PERMISSION_DENIED"] if exc.in_flight else \
                PARAM_ERRORS["VALUE_OUT_OF_RANGE"]
            return f"{name}: {brief(exc.message)}", error
        if new != old:
            self.values[name] = new
            self.kept.pop(name, None)
            if self.store is not None:
                self.store.save({**self.kept, **self.values})  # written off the loop
        self.log.log("parameter set", logging.INFO, "parameter %s: %g -> %g", name, old, new)
        self.publish([Event("param_set", f"{name} {old:g} -> {new:g}")])
        return f"{name} = {new:g}", 0

    def _error(self, request, name: str, index: int, error: int) -> None:
        self.errors[error] += 1
        self.send(messages.param_error(request.get_srcSystem(), request.get_srcComponent(), name, index, error))

    def _send(self, index: int) -> None:
        table = self.table
        p = table.params[index]
        self.send(messages.param_value(p.name, table.value(p.name), p.integer, len(table), index))

    def report(self, ftp_answered: int) -> dict:
        return {"count": len(self.table), "set": dict(self.values), "ftp_answered": ftp_answered,
                "refused": self.refused, "param_errors_sent": {name: self.errors[e] for name, e in PARAM_ERRORS.items()
                                                               if self.errors[e]},
                "file": self.path, "save_errors": self.save_errors,
                "load_skipped": list(self.load_skipped)}
