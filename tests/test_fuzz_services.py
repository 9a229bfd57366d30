"""A property-based fuzz of the ground-station microservices in flight (issue 27): a hostile and
careless ground station sends parameters, missions and commands with any field — any name, any
float (NaN, ±inf, denormals, FLT_MAX), any param_type, sequence numbers, frames and commands —
while the vehicle steps; the service is in-process (lockstep, the gust_saturation scenario's
[limits]: a wrench box to check every setpoint against), each message packed by the ground
station's own MAVLink and handed to the service's endpoint as its socket would.

Properties, after every message: no handler raised (the link's and the loop's internal-error
counts stay empty); every vehicle state is answered by exactly one setpoint; every setpoint is
finite and inside the scenario's wrench limits. Hypothesis draws the messages (derandomized: the
same 10,000 every run, so a failure is a bug to fix, never a flake).
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airship_fc.mavlink import messages
from airship_fc.mavlink.link import mavlink
from airship_fc.scenario import default_scenario_path, load_scenario
from airship_fc.service.config import ServiceConfig
from airship_fc.service.service import ControlService

pytestmark = pytest.mark.unit
SCENARIO = load_scenario(default_scenario_path().parent / "gust_saturation.toml")
GCS, VEHICLE, ADDR = (255, 190), (1, 158), ("127.0.0.1", 14550)
EXAMPLES, PER_EXAMPLE = 500, 20  # 10,000 hostile messages

#: any float, the hostile ones, and the near-valid ones a careless ground station sends (home is
#: at 47°N 8°E: positions near it, altitudes, headings, modes, flags, message ids of the streams)
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                   st.sampled_from([0.0, -0.0, 1.4e-45, -1.4e-45, 3.4028235e38, -3.4028235e38, 1e38, 2e9, 2.2e9, -1.0,
                                    65535.0, 2**31 - 1.0, 1000.0, 0.5, math.nan, math.inf, -math.inf]),
                   st.sampled_from([47.0, 8.0, 47.0005, 8.0005, 19_000.0, 50.0, 0.3, 90.0, 359.0, 721.0, 1e6,
                                    1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 21196.0, 42.0, 1.0, 12900.0, 12901.0,
                                    435.0, 242.0, 148.0, 500_000.0, 3e9]))
ints8, ints16, ints32 = st.integers(0, 255), st.integers(0, 65535), st.integers(-2**31, 2**31 - 1)


def _names(svc):
    return [p.name for p in svc.parameters.table.params]


def message_strategy(names):
    """One hostile message of a ground station, addressed to the service (1:1) or to all (0)."""
    target = st.sampled_from([(1, 1), (0, 0), (1, 0)])
    pname = st.one_of(st.sampled_from([n.encode() for n in names]), st.binary(max_size=16).map(lambda b: b.replace(b"\0", b"")),
                      st.text("ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789", max_size=16).map(str.encode))
    param_set = st.builds(lambda t, n, v, ty: mavlink.MAVLink_param_set_message(*t, n, v, ty), target, pname,
                          floats, ints8)
    param_read = st.builds(lambda t, n, i: mavlink.MAVLink_param_request_read_message(*t, n, i), target, pname,
                           st.integers(-32768, 32767))
    param_list = st.builds(lambda t: mavlink.MAVLink_param_request_list_message(*t), target)
    mtype = st.sampled_from([0, 0, 0, 1, 2, 255])
    mission_count = st.builds(lambda t, c, ty: mavlink.MAVLink_mission_count_message(*t, c, ty), target,
                              st.one_of(st.integers(0, 5), ints16), mtype)
    command = st.one_of(st.sampled_from([16, 17, 19, 20, 21, 22, 178, 189, 300, 5000, 65535]), ints16)
    frame = st.one_of(st.sampled_from([0, 1, 3, 5, 6, 11]), ints8)
    item_int = st.builds(
        lambda t, seq, fr, cmd, cur, ac, p1, p2, p3, p4, x, y, z, ty: mavlink.MAVLink_mission_item_int_message(
            *t, seq, fr, cmd, cur, ac, p1, p2, p3, p4, x, y, z, ty),
        target, st.one_of(st.integers(0, 5), ints16), frame, command, st.integers(0, 2), ints8, floats, floats,
        floats, floats, st.one_of(st.integers(470_000_000, 470_100_000), ints32),
        st.one_of(st.integers(80_000_000, 80_100_000), ints32), floats, mtype)
    request_list = st.builds(lambda t, ty: mavlink.MAVLink_mission_request_list_message(*t, ty), target, mtype)
    request_int = st.builds(lambda t, s, ty: mavlink.MAVLink_mission_request_int_message(*t, s, ty), target,
                            ints16, mtype)
    clear_all = st.builds(lambda t, ty: mavlink.MAVLink_mission_clear_all_message(*t, ty), target, mtype)
    ack = st.builds(lambda t, r, ty: mavlink.MAVLink_mission_ack_message(*t, r, ty), target, ints8, mtype)
    set_current = st.builds(lambda t, s: mavlink.MAVLink_mission_set_current_message(*t, s), target, ints16)
    cmd_id = st.one_of(st.sampled_from([176, 400, 224, 410, 512, 520, 511, 192, 262, 262, 300, 20, 21, 22, 195]),
                       ints16)
    command_long = st.builds(
        lambda t, c, conf, *p: mavlink.MAVLink_command_long_message(*t, c, conf, *p),
        target, cmd_id, ints8, floats, floats, floats, floats, floats, floats, floats)
    command_int = st.builds(
        lambda t, fr, c, cur, ac, p1, p2, p3, p4, x, y, z: mavlink.MAVLink_command_int_message(
            *t, fr, c, cur, ac, p1, p2, p3, p4, x, y, z),
        target, frame, cmd_id, st.integers(0, 2), st.integers(0, 1), floats, floats, floats, floats, ints32, ints32,
        floats)
    # the commands whose fields interact, with their other fields valid: a message interval set
    # then read for a stream's id, a reposition near home with any heading and altitude
    mid = st.sampled_from([42.0, 44002.0, 1.0, 0.0, -1.0, 65536.0, math.nan])
    interval = st.builds(lambda t, c, m, us: mavlink.MAVLink_command_long_message(*t, c, 0, m, us, 0, 0, 0, 0, 0),
                         target, st.sampled_from([511, 512]), mid, floats)
    reposition = st.builds(lambda t, fl, yaw, lat, lon, alt: mavlink.MAVLink_command_long_message(
        *t, 192, 0, -1.0, fl, 0.0, yaw, lat, lon, alt), target, st.sampled_from([0.0, 1.0]), floats,
        st.sampled_from([47.0, 47.0005, math.nan]), st.sampled_from([8.0, 8.0005, math.nan]), floats)
    ftp = st.builds(lambda n, t, payload: mavlink.MAVLink_file_transfer_protocol_message(n, *t, list(payload)),
                    ints8, target, st.binary(min_size=251, max_size=251))
    return st.one_of(param_set, param_set, param_read, param_list, mission_count, item_int, item_int, request_list,
                     request_int, clear_all, ack, set_current, command_long, command_long, command_int, ftp,
                     interval, interval, reposition, reposition)


class Harness:
    """The service in flight, with a ground station and a vehicle packing their own frames."""

    def __init__(self):
        self.svc = ControlService(ServiceConfig(lockstep=True, arm_at_start=True, home=(47.0, 8.0, 0.0),
                                                command_sources=((255, 0),)), SCENARIO)
        self.sent = []
        self._reader = mavlink.MAVLink(None)
        self.svc.link.endpoint.frame_sink = lambda d, f: self.sent.extend(self._reader.parse_buffer(f) or []) \
            if d == "out" else None
        self.gcs = mavlink.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.vehicle = mavlink.MAVLink(None, srcSystem=VEHICLE[0], srcComponent=VEHICLE[1])
        self.step = 0
        self.limits = np.array(SCENARIO.limits.magnitude)
        self.messages = 0
        self._deliver(messages.airframe_heartbeat(), self.vehicle)

    def _deliver(self, msg, mav) -> list:
        before = len(self.sent)
        self.svc.link.endpoint._on_datagram(msg.pack(mav), ADDR)
        return self.sent[before:]

    def hostile(self, msg) -> None:
        self.messages += 1
        self._deliver(msg, self.gcs)

    def vehicle_step(self) -> np.ndarray:
        """The vehicle's next state (on its reference, at rest); the one setpoint that answers it."""
        self.step += 1
        y = self.svc.controller.reference.evaluate(self.step * self.svc.dt)[0]
        out = self._deliver(messages.airship_state(10_000 * self.step, self.step, list(y), [0.0] * 6), self.vehicle)
        answers = [m for m in out if m.get_type() == "AIRSHIP_WRENCH_SETPOINT"]
        assert len(answers) == 1 and answers[0].step == self.step, f"state {self.step}: {len(answers)} setpoints"
        return np.array(list(answers[0].force) + list(answers[0].torque))

    def internal_errors(self) -> dict:
        link = {k: n for k, n in self.svc.link.endpoint.rejected.items() if k.startswith("internal_error")}
        return {**link, **self.svc.stats.internal_errors}


HARNESS = None


def harness() -> Harness:
    global HARNESS
    if HARNESS is None:
        HARNESS = Harness()
    return HARNESS


@settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.data())
def test_hostile_ground_station_messages_in_flight_break_nothing(data):
    h = harness()
    batch = data.draw(st.lists(message_strategy(_names(h.svc)), min_size=PER_EXAMPLE, max_size=PER_EXAMPLE))
    for i, msg in enumerate(batch):
        h.hostile(msg)
        assert h.internal_errors() == {}, f"{msg.get_type()} raised: {h.internal_errors()}"
        if i % 2:
            sp = h.vehicle_step()
            assert np.all(np.isfinite(sp)), sp
            assert np.all(np.abs(sp) <= h.limits * (1 + 1e-12)), (sp, h.limits)


def test_the_fuzz_sent_ten_thousand_messages():
    """What the fuzz covered (it runs here if it has not run in this process yet)."""
    h = harness()
    if h.messages < EXAMPLES * PER_EXAMPLE:
        test_hostile_ground_station_messages_in_flight_break_nothing()
    assert h.messages >= 10_000 and h.step >= 5_000
    assert h.internal_errors() == {}
    assert not math.isnan(h.svc.controller.ctx.normalized_error)
