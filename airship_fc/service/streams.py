"""The service's periodic MAVLink messages and the message-interval microservice
(MAV_CMD_SET_MESSAGE_INTERVAL / MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.io/en/services/
message_interval.html): which message is streamed every how many control periods.

Each stream has its interval (None: off) and its default; a message is sent in the periods
its interval divides (counted in periods served), made by the function the service gave for it.
"""

from __future__ import annotations

import math
from typing import Callable

from airship_fc.mavlink import messages
from airship_fc.mavlink.link import mavlink

INT32_MAX = 2**31 - 1


class Streams:
    """``makers``: message id -> (default interval s, function making the message); ``dt``
    the control period, the shortest interval a stream can have."""

    def __init__(self, makers: dict[int, tuple[float, Callable[[], object]]], dt: float, send: Callable):
        self.dt, self.send = dt, send
        self.makers = {mid: make for mid, (_, make) in makers.items()}
        #: message id -> [interval s (None: off), default s]
        self.intervals = {mid: [default, default] for mid, (default, _) in makers.items()}

    def every(self, interval_s: float) -> int:
        """The periods between two messages of a stream at ``interval_s`` (what it is sent at)."""
        return max(1, round(interval_s / self.dt))

    def period(self, periods_served: int) -> None:
        """Send what is due in the ``periods_served``-th period."""
        for mid, (interval, _) in self.intervals.items():
            if interval is not None and periods_served % self.every(interval) == 0:
                msg = self.makers[mid]()
                if msg is not None:  # (a maker with nothing true to say yet: no state, no home)
                    self.send(msg)

    # -- MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL ---------------------------------
    def set_interval(self, msg) -> int:
        """param1 the message id (one of the streams, else UNSUPPORTED), param2 the interval in
        µs (-1: off, 0: its default; > 0: at most the control rate, what the loop can send, and at
        most 2,147 s, what MESSAGE_INTERVAL's int32 can say; else DENIED)."""
        mid, us = msg.param1, msg.param2
        if not (math.isfinite(mid) and math.isfinite(us)) or int(mid) not in self.intervals:
            return mavlink.MAV_RESULT_UNSUPPORTED
        stream = self.intervals[int(mid)]
        if us == -1:
            stream[0] = None
        elif us == 0:
            stream[0] = stream[1]
        elif 0 < us <= INT32_MAX:  # (MESSAGE_INTERVAL's interval_us is an int32: past it, nothing could report it)
            stream[0] = max(us * 1e-6, self.dt)
        else:
            return mavlink.MAV_RESULT_DENIED
        return mavlink.MAV_RESULT_ACCEPTED

    def get_interval(self, msg):
        """MESSAGE_INTERVAL (µs; -1 off, 0 not streamed) of message id param1: the interval it is
        sent at (a whole number of control periods; the one asked for is rounded to it). An id
        that is not a message id (not finite, negative, past MESSAGE_INTERVAL's uint16) DENIED."""
        p1 = msg.param1
        if not (math.isfinite(p1) and p1 == int(p1) and 0 <= p1 <= 0xFFFF):
            return mavlink.MAV_RESULT_DENIED, []
        mid = int(p1)
        stream = self.intervals.get(mid)
        us = 0 if stream is None else (-1 if stream[0] is None else int(round(self.every(stream[0]) * self.dt * 1e6)))
        return mavlink.MAV_RESULT_ACCEPTED, [messages.message_interval(mid, us)]
