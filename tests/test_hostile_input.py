"""Issue 27's findings, in flight: a hostile or careless ground station against the service,
in-process (a lockstep ControlService, each message packed by the ground station's own MAVLink
identity and handed to the service's endpoint as its socket would; every frame it sends parsed
back). Each test is a finding of the issue that broke on main 02e189c (docs/reliability.md,
"Hostile input on the new surfaces")."""

import math
import struct

import numpy as np
import pytest

from airship_fc.mavlink import messages
from airship_fc.mavlink.enums import FailsafeFlag, Mode
from airship_fc.mavlink.link import mavlink
from airship_fc.mavlink.mode_codes import custom_mode
from tests.test_command_protocol import ACCEPTED, DENIED, VEHICLE, Bench, command_long, of_type, the_ack

pytestmark = pytest.mark.unit
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


class Flight(Bench):
    """A bench flying the paper scenario in lockstep, armed; each :meth:`period` sends the
    vehicle's next state, ``offset_m`` north of where the reference is (at rest)."""

    def __init__(self, **config):
        super().__init__(home=(47.0, 8.0, 0.0), arm_at_start=True, **config)
        self.vehicle_ready()
        self.k = 0

    def period(self, offset_m: float = 10.0) -> list:
        self.k += 1
        y = self.svc.controller.reference.evaluate(self.k * self.svc.dt)[0]  # where the reference is now
        y[0] += offset_m
        return self.deliver(messages.airship_state(10_000 * self.k, self.k, list(y), [0.0] * 6), src=VEHICLE)

    def param_set(self, name: str, value: float, param_type: int = REAL32) -> float:
        """PARAM_SET (an INT32 ``value`` that is an integer of 32 bits encoded bytewise, as MAVSDK
        does; any other sent as its float's bytes): the value the answer says is in force."""
        if param_type == INT32 and value == int(value) and -2**31 <= value < 2**31:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        out = self.deliver(mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, param_type))
        [answer] = of_type(out, "PARAM_VALUE")
        if answer.param_type == INT32:
            return float(struct.unpack("<i", struct.pack("<f", answer.param_value))[0])
        return answer.param_value

    def setpoint(self, out) -> np.ndarray:
        [sp] = of_type(out, "AIRSHIP_WRENCH_SETPOINT")
        return np.array(list(sp.force) + list(sp.torque))


def test_an_absurd_gain_is_refused_in_flight_and_the_setpoints_stay_sane():
    """Finding 1: FTSS_ALPHA1 = 1e38 (and AFO_L1, FTSS_G1 = 3e38) was accepted and persisted; the
    setpoints reached 1.5e183 N. Now each is refused, answered with the value in force, and the
    flight goes on with the same gains."""
    f, quiet = Flight(), Flight()  # the same flight, without the hostile ground station
    assert np.array_equal(f.setpoint(f.period()), quiet.setpoint(quiet.period()))
    for name, value in (("FTSS_ALPHA1", 1e38), ("FTSS_ALPHA1", 1e4), ("FTSS_G1", 3e38), ("FTSS_BETA2", 1e38),
                        ("AFO_L1", 1e38), ("PDO_K2", 1e38)):
        before = f.svc.parameters.table.value(name)
        assert f.param_set(name, value) == pytest.approx(before)
    for _ in range(20):
        assert np.array_equal(f.setpoint(f.period()), quiet.setpoint(quiet.period()))  # bit for bit
        assert f.svc.modes.mode == Mode.TRACKING
    assert f.svc.summary()["parameters"]["refused"] == 6


def test_a_wrench_past_plausibility_is_a_failsafe_that_ends_when_its_cause_is_gone():
    """Finding 1's other half: whatever drives the law's wrench out of physical plausibility (here
    a gain within its range, 1000 1/s, far too high for this airship: 1.3e4 m/s² asked) is
    FAILSAFE — reported in the HEARTBEAT's custom mode, the flags, the events and the summary,
    zero sent — and when the gain is restored the law, restarted from the state, flies again:
    TRACKING, setpoints as before. It neither flaps (one enter, one exit) nor is silent."""
    f = Flight()
    for _ in range(3):
        f.period()
    assert f.param_set("FTSS_ALPHA1", 1000.0) == 1000.0
    sent = [f.setpoint(f.period()) for _ in range(10)]
    modes = f.svc.modes
    assert modes.mode == Mode.FAILSAFE and modes.flags & FailsafeFlag.COMMAND_FAULT
    assert all(np.all(sp == 0.0) for sp in sent)  # (no limiter here: zero at once)
    before = len(f.sent)
    f.svc.link.send_heartbeat(modes.mode, modes.armed)  # (what the heartbeat task sends each second)
    [hb] = of_type(f.sent[before:], "HEARTBEAT")
    assert hb.custom_mode == custom_mode(Mode.FAILSAFE) and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert f.param_set("FTSS_ALPHA1", 0.3) == pytest.approx(0.3)
    f.period()  # the probe of this period is plausible: back from the next
    assert modes.mode == Mode.TRACKING and modes.flags == FailsafeFlag(0)
    resumed = [f.setpoint(f.period()) for _ in range(5)]
    m_inv = f.svc.controller.model.M_inv
    assert all(0 < np.abs(m_inv @ sp).max() < 100.0 for sp in resumed)  # flying again, and plausibly
    report = f.svc.summary()
    assert [e.split(":")[0] for e in report["failsafe_events"]] == ["enter", "exit"]
    assert "wrench implausible: " in report["failsafe_events"][0] and "past 10000" in report["failsafe_events"][0]


def test_a_non_finite_reposition_is_denied_and_the_flight_goes_on():
    """Finding 4: DO_REPOSITION with yaw = inf was ACCEPTED, then math.remainder raised every
    period (FAILSAFE, zero wrench, 501 internal errors in 5 s); the failsafe history grew
    without bound. Now it is DENIED and the next periods fly on."""
    f = Flight()
    f.period()
    out = f.deliver(command_long(mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0,
                                 math.inf, 47.0, 8.0, 50.0))
    assert the_ack(out, mavlink.MAV_CMD_DO_REPOSITION).result == DENIED
    for _ in range(50):
        f.period()
    assert f.svc.stats.internal_errors == {} and f.svc.modes.mode == Mode.TRACKING
    assert f.svc.summary()["failsafe_events"] == []


def test_the_failsafe_history_is_bounded_and_counts_what_it_drops():
    """Finding 4's other half: 1,002 history entries in 5 s. The summary keeps the last 200 and
    counts the others."""
    f = Flight()
    modes = f.svc.modes
    for i in range(600):
        modes.internal_fault(f"injected {i}")
        modes.period(True)
    report = f.svc.summary()
    assert len(report["failsafe_events"]) == 200 == len(report["failsafe_event_steps"])
    assert report["failsafe_events_dropped"] == 1000 and report["failsafe_events"][-1] == "exit"
    assert len(modes.history) <= 400


@pytest.mark.parametrize("seconds, result", [(2_000.0, ACCEPTED), (2_148.0, DENIED), (1e9, DENIED)])
def test_a_message_interval_past_what_message_interval_can_say_is_denied(seconds, result):
    """Finding 8: SET_MESSAGE_INTERVAL above 2,147 s made the next GET answer ACCEPTED with no
    MESSAGE_INTERVAL (struct.error: interval_us is an int32). Now such an interval is DENIED, and
    every GET is answered with a MESSAGE_INTERVAL."""
    f = Flight()
    mid = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
    out = f.deliver(command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, seconds * 1e6))
    assert the_ack(out, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL).result == result
    out = f.deliver(command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid))
    assert the_ack(out, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL).result == ACCEPTED
    [report] = of_type(out, "MESSAGE_INTERVAL")
    assert report.interval_us == (round(seconds * 1e6 / 1e4) * 1e4 if result == ACCEPTED else 1_000_000)
    assert f.internal_errors() == {}


def test_a_message_interval_of_id_minus_one_is_denied_not_answered_for_id_zero():
    """Finding 8: GET_MESSAGE_INTERVAL for id -1 answered for id 0 (HEARTBEAT)."""
    f = Flight()
    out = f.deliver(command_long(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, -1))
    assert the_ack(out, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL).result == DENIED and not of_type(out, "MESSAGE_INTERVAL")


def test_the_failsafe_periods_cannot_be_switched_off_over_mavlink():
    """Finding 3: FS_PERIODS = 2e9 (1e38, FLT_MAX) was accepted and persisted; a later vehicle
    silence gave no failsafe. Each is refused, as an INT32 set and as a REAL32 one."""
    f = Flight()
    for value in (2e9, 1e38, 3.4028235e38, 1001.0):
        for param_type in (INT32, REAL32):
            assert f.param_set("FS_PERIODS", value, param_type) == 50.0
    assert f.svc.modes.failsafe_periods == 50
