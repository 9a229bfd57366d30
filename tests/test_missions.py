"""The mission microservice and the commands around it (home, reposition, message intervals,
autopilot version, standard modes), conformance over real UDP: a pymavlink ground station on
the SITL's ground-station output, the service (component 1, the autopilot) behind it, both real processes.

The sequences are mavlink.io/en/services/mission.html's: upload item by item, a lost request
resent after 250 ms, an out-of-order item dropped and the expected one requested again, a
repeat ignored, the upload cancelled after 5 resends; a bad item ends the upload with its
MAV_MISSION_RESULT and the mission in force is untouched; download; clear; set current."""

import math
import time
from contextlib import contextmanager

import pytest

from airship_fc.mavlink.state import Home, ned_to_global
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start_service, start_sitl, summary

HOME = Home(47.397742, 8.545594, 0.0)  # the SITL's default home
FC = (1, 1)
#: custom_mode in PX4's layout (main << 16 | sub << 24: px4_custom_mode.h), as the service sends it
PX4_MANUAL, PX4_HOLD, PX4_MISSION, PX4_RETURN = 1 << 16, 4 << 16 | 3 << 24, 4 << 16 | 4 << 24, 4 << 16 | 5 << 24
NAN = float("nan")


def item(seq, north, east, down=-18930.0, command=mavlink.MAV_CMD_NAV_WAYPOINT, frame=None, p1=0.0, p2=0.0,
         p4=NAN):
    """A MISSION_ITEM_INT at NED metres from home, in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT."""
    lat, lon, alt = ned_to_global(north, east, down, HOME)
    frame = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if frame is None else frame
    return mavlink.MAVLink_mission_item_int_message(*FC, seq, frame, command, 0, 1, p1, p2, 0.0, p4,
                                                    int(round(lat * 1e7)), int(round(lon * 1e7)), alt - HOME.alt_m, 0)


def home_item():
    return item(0, 0.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_GLOBAL)


MISSION = [home_item(), item(1, 2100.0, 2100.0, p1=5.0), item(2, 2150.0, 2050.0),
           item(3, 0, 0, command=mavlink.MAV_CMD_DO_CHANGE_SPEED, frame=mavlink.MAV_FRAME_MISSION, p2=2.0)]


class Gcs(Peer):
    def wait(self, kind, timeout_s=5.0, where=lambda m: True):
        """The next message of type ``kind`` from the service (component 1) satisfying ``where``."""
        got = self.receive(timeout_s, until=lambda m: m.get_type() == kind and m.get_srcComponent() == 1 and where(m))
        last = got[-1] if got else None
        assert last is not None and last.get_type() == kind and where(last), f"no {kind} within {timeout_s} s"
        return last

    def upload(self, items, answer=None):
        """Upload ``items``, answering each MISSION_REQUEST_INT with ``answer(request)`` (a list
        of messages to send; default: the item asked for). Returns (MISSION_ACK, requests seen)."""
        answer = answer or (lambda req: [items[req.seq]])
        self.send(mavlink.MAVLink_mission_count_message(*FC, len(items), 0))
        requests = []
        end = time.monotonic() + 15.0
        while time.monotonic() < end:
            for m in self.receive(1.0, until=lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")):
                if m.get_srcComponent() != 1:
                    continue
                if m.get_type() == "MISSION_ACK":
                    return m, requests
                if m.get_type() == "MISSION_REQUEST_INT":
                    requests.append(m)
                    for out in answer(m):
                        self.send(out)
        pytest.fail(f"no MISSION_ACK; requests {[r.seq for r in requests]}")

    def download(self):
        self.send(mavlink.MAVLink_mission_request_list_message(*FC, 0))
        count = self.wait("MISSION_COUNT").count
        got = []
        for seq in range(count):
            self.send(mavlink.MAVLink_mission_request_int_message(*FC, seq, 0))
            got.append(self.wait("MISSION_ITEM_INT", where=lambda m, s=seq: m.seq == s))
        self.send(mavlink.MAVLink_mission_ack_message(*FC, mavlink.MAV_MISSION_ACCEPTED, 0))
        return got


@contextmanager
def _flight(sitl_args=(), fc_args=()):
    """The SITL (its ground-station output to a pymavlink GCS) and the service behind it, until
    the service knows home; yields (gcs, fc, result): ``result["out"]`` is the service's
    stdout (its summary) once the block is left (both processes stopped)."""
    gcs_port, port = free_port(), free_port()
    sitl = start_sitl(port, "--out", f"udpout:{LOOPBACK}:{gcs_port}", *sitl_args)
    fc = start_service(port, "--no-telemetry", *fc_args)
    gcs = Gcs(255, 190, port=gcs_port)
    result = {}
    try:
        gcs.wait("HEARTBEAT", 20.0)
        gcs.wait_service_home()
        yield gcs, fc, result
    finally:
        gcs.close()
        if fc.returncode is None:  # not stopped and read by the test itself
            fc.terminate()
            rc, out, err = finish(fc)
            print("service stderr:", err[-3000:])  # shown when the test fails
            result["out"] = out
        sitl.terminate()
        finish(sitl)


@pytest.fixture(scope="module")
def link():
    with _flight(("--duration", "600"), ("--duration", "550")) as (gcs, fc, _):
        yield gcs, fc


def _same(a, b) -> bool:
    return (a.seq, a.frame, a.command, a.x, a.y) == (b.seq, b.frame, b.command, b.x, b.y) and \
        all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(
            (a.param1, a.param2, a.param4, a.z), (b.param1, b.param2, b.param4, b.z)))


@pytest.mark.e2e
def test_upload_then_download_gives_back_the_mission(link):
    gcs, _ = link
    ack, requests = gcs.upload(MISSION)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and [r.seq for r in requests] == [0, 1, 2, 3]
    got = gcs.download()
    assert len(got) == len(MISSION) and all(_same(a, b) for a, b in zip(got, MISSION))
    # a request past the end is an error, not silence
    gcs.send(mavlink.MAVLink_mission_request_int_message(*FC, 9, 0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE


@pytest.mark.e2e
def test_a_lost_item_is_requested_again_after_250_ms_and_repeats_and_out_of_order_items_are_dropped(link):
    gcs, _ = link
    state = {"lost": False, "stamps": []}

    def answer(req):
        state["stamps"].append((req.seq, time.monotonic()))
        if req.seq == 1 and not state["lost"]:
            state["lost"] = True
            return []  # the item "lost": the service must ask again
        if req.seq == 2:
            return [MISSION[3], MISSION[1], MISSION[2]]  # out of order, a repeat, then the one asked for
        return [MISSION[req.seq]]

    ack, requests = gcs.upload(MISSION, answer)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    seqs = [s for s, _ in state["stamps"]]
    assert seqs[:3] == [0, 1, 1]  # asked again for 1
    t1 = [t for s, t in state["stamps"] if s == 1]
    assert t1[1] - t1[0] >= 0.2  # after the item timeout, not at once
    # item 3 sent when 2 was asked: dropped and 2 asked for again; the repeat of 1 ignored
    assert seqs.count(2) >= 2 and seqs[-1] == 3
    assert all(_same(a, b) for a, b in zip(gcs.download(), MISSION))


@pytest.mark.e2e
@pytest.mark.parametrize("bad, result", [
    (item(2, 2150.0, 2050.0, command=mavlink.MAV_CMD_NAV_LAND), mavlink.MAV_MISSION_UNSUPPORTED),
    (item(2, 2150.0, 2050.0, frame=mavlink.MAV_FRAME_BODY_FRD), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
    (item(2, 2150.0, 2050.0, down=NAN), mavlink.MAV_MISSION_INVALID_PARAM7),
    (item(2, 2150.0, 2050.0, p1=NAN), mavlink.MAV_MISSION_INVALID_PARAM1),
    (item(2, 60_000.0, 2050.0), mavlink.MAV_MISSION_INVALID),  # 60 km from home
    (item(2, 2150.0, 2050.0, down=500.0), mavlink.MAV_MISSION_INVALID_PARAM7),  # below home
], ids=["unknown-command", "frame", "nan-altitude", "nan-hold", "too-far", "below-home"])
def test_a_bad_item_rejects_the_upload_with_its_result_and_the_mission_stays(link, bad, result):
    gcs, _ = link
    assert gcs.upload(MISSION)[0].type == mavlink.MAV_MISSION_ACCEPTED
    ack, requests = gcs.upload(MISSION[:2] + [bad] + MISSION[3:])
    assert ack.type == result and requests[-1].seq == 2  # ended at the bad item
    text = gcs.wait("STATUSTEXT", where=lambda m: "Mission rejected" in m.text)
    assert "item 2" in text.text
    assert all(_same(a, b) for a, b in zip(gcs.download(), MISSION))  # nothing half-applied


@pytest.mark.e2e
def test_an_abandoned_upload_is_cancelled_after_five_resends_and_other_mission_types_are_unsupported(link):
    gcs, _ = link
    gcs.send(mavlink.MAVLink_mission_count_message(*FC, 3, 0))
    got = gcs.receive(4.0, until=lambda m: m.get_type() == "MISSION_ACK" and m.get_srcComponent() == 1)
    requests = [m for m in got if m.get_type() == "MISSION_REQUEST_INT"]
    assert [r.seq for r in requests] == [0] * 6  # the first and five resends
    assert got[-1].get_type() == "MISSION_ACK" and got[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    gcs.send(mavlink.MAVLink_mission_count_message(*FC, 2, mavlink.MAV_MISSION_TYPE_FENCE))
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED and ack.mission_type == mavlink.MAV_MISSION_TYPE_FENCE


@pytest.mark.e2e
def test_clear_set_current_and_home(link):
    gcs, _ = link
    assert gcs.upload(MISSION)[0].type == mavlink.MAV_MISSION_ACCEPTED
    gcs.send(mavlink.MAVLink_mission_set_current_message(*FC, 2))
    assert gcs.wait("MISSION_CURRENT", where=lambda m: m.seq == 2).total == 3
    gcs.send(mavlink.MAVLink_mission_set_current_message(*FC, 7))
    assert "Set current 7 refused" in gcs.wait("STATUSTEXT", where=lambda m: "Set current" in m.text).text
    gcs.send(mavlink.MAVLink_command_long_message(*FC, mavlink.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0))
    home = gcs.wait("HOME_POSITION")
    assert (home.latitude, home.longitude) == (round(HOME.lat_deg * 1e7), round(HOME.lon_deg * 1e7))
    gcs.send(mavlink.MAVLink_mission_clear_all_message(*FC, 0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert gcs.download() == []
    assert gcs.wait("MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_NO_MISSION


def _until_acked(gcs, msg, attempts: int = 5):
    """Send ``msg`` until its MISSION_ACK comes, as a ground station retries (a guided item is
    idempotent): over loopback UDP an answer can still be lost, when the ground station's socket
    buffer fills with the vehicle's forwarded streams while nobody reads it (seen beside a CPU hog)."""
    for _ in range(attempts):
        gcs.send(msg)
        got = gcs.receive(3.0, until=lambda m: m.get_type() == "MISSION_ACK" and m.get_srcComponent() == 1)
        if got and got[-1].get_type() == "MISSION_ACK":
            return got[-1]
    raise AssertionError(f"no MISSION_ACK after {attempts} attempts")


def _command(gcs, command, *params, x=None, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
    """COMMAND_LONG (or COMMAND_INT when ``x`` = (lat e7, lon e7, z) is given); the COMMAND_ACK's result."""
    if x is None:
        p = list(params) + [0.0] * (7 - len(params))
        gcs.send(mavlink.MAVLink_command_long_message(*FC, command, 0, *p))
    else:
        p = list(params) + [0.0] * (4 - len(params))
        gcs.send(mavlink.MAVLink_command_int_message(*FC, frame, command, 0, 0, *p, *x))
    return gcs.wait("COMMAND_ACK", where=lambda m: m.command == command).result


@pytest.mark.e2e
def test_autopilot_version_says_what_the_service_does(link):
    gcs, _ = link
    assert _command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mavlink.MAV_RESULT_ACCEPTED
    caps = gcs.wait("AUTOPILOT_VERSION").capabilities
    for bit in ("MISSION_INT", "MISSION_FLOAT", "COMMAND_INT", "PARAM_FLOAT", "MAVLINK2"):
        assert caps & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    for bit in ("FTP", "MISSION_FENCE", "MISSION_RALLY", "SET_POSITION_TARGET_LOCAL_NED", "TERRAIN"):
        assert not caps & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit
    assert _command(gcs, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.wait("AUTOPILOT_VERSION").capabilities == caps


@pytest.mark.e2e
def test_sys_status_reports_arming_readiness_and_no_fence_breach(link):
    gcs, _ = link
    st = gcs.wait("SYS_STATUS", 3.0)
    prearm, fence = mavlink.MAV_SYS_STATUS_PREARM_CHECK, mavlink.MAV_SYS_STATUS_GEOFENCE
    assert st.onboard_control_sensors_present & prearm and st.onboard_control_sensors_health & prearm  # armed
    assert st.onboard_control_sensors_health & fence and st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_AHRS


def _rate(gcs, kind, seconds):
    got = gcs.receive(seconds)
    return sum(1 for m in got if m.get_type() == kind and m.get_srcComponent() == 1) / seconds


@pytest.mark.e2e
def test_message_intervals_are_set_read_and_switched_off(link):
    gcs, _ = link
    mid = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
    assert _command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 200_000) == mavlink.MAV_RESULT_ACCEPTED
    assert _command(gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.wait("MESSAGE_INTERVAL").interval_us == 200_000
    assert 3.5 <= _rate(gcs, "MISSION_CURRENT", 3.0) <= 6.5  # 5 Hz
    assert _command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, -1) == mavlink.MAV_RESULT_ACCEPTED
    gcs.receive(0.3)
    assert _rate(gcs, "MISSION_CURRENT", 2.5) == 0.0
    assert _command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0) == mavlink.MAV_RESULT_ACCEPTED  # its default
    _command(gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mid)
    assert gcs.wait("MESSAGE_INTERVAL").interval_us == 1_000_000
    assert _command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_VFR_HUD, 1e5) == \
        mavlink.MAV_RESULT_UNSUPPORTED  # the service does not stream it


@pytest.mark.e2e
def test_reposition_moves_the_hold_point_and_is_refused_outside_loiter(link):
    gcs, _ = link
    lat, lon, alt = ned_to_global(2100.0, 2100.0, -18930.0, HOME)
    x = (int(round(lat * 1e7)), int(round(lon * 1e7)), alt - HOME.alt_m)
    # in AUTO without the CHANGE_MODE flag: denied, and said why
    assert _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, x=x) == mavlink.MAV_RESULT_DENIED
    assert "not in LOITER" in gcs.wait("STATUSTEXT", where=lambda m: "Reposition" in m.text).text
    far = ned_to_global(90_000.0, 0.0, -18930.0, HOME)
    assert _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                    x=(int(far[0] * 1e7), int(far[1] * 1e7), 18930.0)) == mavlink.MAV_RESULT_DENIED
    assert _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN,
                    x=x) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.wait("HEARTBEAT", where=lambda m: m.custom_mode == PX4_HOLD).custom_mode == PX4_HOLD  # LOITER (PX4's AUTO.LOITER)
    assert _command(gcs, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5) == \
        mavlink.MAV_RESULT_ACCEPTED  # back to AUTO for the other tests


@pytest.mark.e2e
def test_hostile_values_in_mission_messages_and_commands_are_refused_not_raised(link):
    """Non-finite and out-of-range numbers from an allowed ground station: each answered with
    a refusal (no internal error, which the summary test below would count)."""
    gcs, _ = link
    inf = float("inf")
    assert _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, inf, inf, 18930.0) == mavlink.MAV_RESULT_DENIED
    assert _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, NAN, NAN, NAN, inf, 95.0, 8.5, 18930.0) == \
        mavlink.MAV_RESULT_DENIED
    for command in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE,
                    mavlink.MAV_CMD_DO_SET_STANDARD_MODE, mavlink.MAV_CMD_DO_SET_MISSION_CURRENT):
        assert _command(gcs, command, NAN, inf) in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED)
    legacy = mavlink.MAVLink_mission_item_message(*FC, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, 16, 0, 1, 0, 0, 0,
                                                  NAN, inf, -inf, 18930.0, 0)
    ack, _ = gcs.upload([home_item(), legacy], answer=lambda req: [home_item() if req.seq == 0 else legacy])
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM5_X


@pytest.mark.e2e
def test_standard_modes_are_listed_reported_and_set(link):
    gcs, _ = link
    assert _command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, 0) == \
        mavlink.MAV_RESULT_ACCEPTED
    modes = [gcs.wait("AVAILABLE_MODES", where=lambda m, i=i: m.mode_index == i) for i in range(1, 6)]
    assert [(m.number_modes, m.custom_mode, m.mode_name) for m in modes] == \
        [(5, PX4_MANUAL, "Manual"), (5, PX4_HOLD, "Hold"), (5, PX4_MISSION, "Mission"), (5, PX4_RETURN, "Return"),
         (5, 0, "Failsafe")]  # PX4's layout and names
    assert [m.standard_mode for m in modes] == [mavlink.MAV_STANDARD_MODE_NON_STANDARD,
                                                mavlink.MAV_STANDARD_MODE_POSITION_HOLD,
                                                mavlink.MAV_STANDARD_MODE_MISSION, mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY,
                                                mavlink.MAV_STANDARD_MODE_NON_STANDARD]
    assert [bool(m.properties & mavlink.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE) for m in modes] == \
        [False, False, False, False, True]  # the failsafe is entered, not chosen
    assert _command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_CURRENT_MODE) == \
        mavlink.MAV_RESULT_ACCEPTED
    now = gcs.wait("CURRENT_MODE")
    assert (now.custom_mode, now.standard_mode, now.intended_custom_mode) == (PX4_MISSION, mavlink.MAV_STANDARD_MODE_MISSION,
                                                                              PX4_MISSION)
    assert _command(gcs, mavlink.MAV_CMD_DO_SET_STANDARD_MODE, mavlink.MAV_STANDARD_MODE_POSITION_HOLD) == \
        mavlink.MAV_RESULT_ACCEPTED
    assert gcs.wait("CURRENT_MODE", where=lambda m: m.custom_mode == PX4_HOLD).standard_mode == \
        mavlink.MAV_STANDARD_MODE_POSITION_HOLD  # sent on the change, not only at 0.5 Hz
    assert _command(gcs, mavlink.MAV_CMD_DO_SET_STANDARD_MODE, mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD) == \
        mavlink.MAV_RESULT_UNSUPPORTED
    assert _command(gcs, mavlink.MAV_CMD_DO_SET_STANDARD_MODE, mavlink.MAV_STANDARD_MODE_MISSION) == \
        mavlink.MAV_RESULT_ACCEPTED
    assert gcs.wait("CURRENT_MODE", where=lambda m: m.custom_mode == PX4_MISSION)


@pytest.mark.e2e
def test_a_repositioned_airship_flies_there_and_holds(tmp_path):
    """Lockstep at 10 Hz (a flight of minutes in seconds): DO_REPOSITION with CHANGE_MODE, then
    a guided item (current = 2, MAVProxy's ``guided``): the truth comes to rest on each point."""
    cfg = tmp_path / "fc.toml"
    cfg.write_text("[service]\nmission_speed_m_s = 5.0\nmission_accel_m_s2 = 0.5\nmission_yaw_rate_deg_s = 10.0\n"
                   "mission_yaw_accel_deg_s2 = 5.0\n")
    with _flight(("--lockstep", "--rate", "10", "--duration", "3000"),
                 ("--lockstep", "--rate", "10", "--duration", "2900", "--config", str(cfg))) as (gcs, fc, flight):
        for target in ((2100.0, 2100.0, -18950.0), (2050.0, 2150.0, -18940.0)):
            lat, lon, alt = ned_to_global(*target, HOME)
            if target[0] == 2100.0:
                result = _command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                                  0, NAN, x=(int(round(lat * 1e7)), int(round(lon * 1e7)), alt - HOME.alt_m))
                assert result == mavlink.MAV_RESULT_ACCEPTED
            else:
                guided = mavlink.MAVLink_mission_item_int_message(
                    *FC, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, NAN,
                    int(round(lat * 1e7)), int(round(lon * 1e7)), alt - HOME.alt_m, 0)
                assert _until_acked(gcs, guided).type == mavlink.MAV_MISSION_ACCEPTED

            def settled(m, target=target):
                return (m.get_type() == "AIRSHIP_STATE" and math.dist(m.position_ned, target) < 1.0
                        and math.hypot(*m.velocity_frd) < 0.05)

            got = gcs.receive(120.0, until=settled)
            assert got and settled(got[-1]), f"never at rest on {target}"
    s = summary(flight["out"])
    assert s["mode"] == "loiter" and s["failsafe_events"] == []


@pytest.mark.e2e
def test_an_uploaded_mission_is_checked_against_the_actuators_and_flown_into_the_wind(tmp_path):
    """With actuators (the stratosphere scenario: wind, sensors, propellers and fins), each
    accepted mission is walked along by inverse dynamics in a worker thread, in the estimated
    wind, and the operator is told the verdict; then it is flown, nose into the relative wind
    (tests/test_mission.py has the one that does not fit)."""
    scenario = "airship_fc/data/stratosphere_wind.toml"
    mission = [home_item(), item(1, 60.0, -3.0, -18998.0, p2=10.0), item(2, 60.0, 50.0, -18998.0, p2=10.0)]
    with _flight(("--scenario", scenario, "--lockstep", "--duration", "3000"),
                 ("--scenario", scenario, "--lockstep", "--duration", "2900")) as (gcs, fc, flight):
        assert gcs.upload(mission)[0].type == mavlink.MAV_MISSION_ACCEPTED
        verdict = gcs.wait("STATUSTEXT", 60.0, where=lambda m: m.text.startswith("Mission "))
        assert verdict.text == "Mission fits the actuators" and verdict.severity == mavlink.MAV_SEVERITY_INFO
        # the mission's end, from MISSION_CURRENT (streamed at 1 Hz, so one lost datagram is not the
        # end of the wait, as a lost MISSION_ITEM_REACHED was when a loaded machine's socket overflowed);
        # which items were reached, and in what order, is the service's own record below
        gcs.wait("MISSION_CURRENT", 600.0, where=lambda m: m.mission_state == mavlink.MISSION_STATE_COMPLETE)
    s = summary(flight["out"])
    check = s["mission"]["check"]
    assert check["feasible"] is True and "fits the actuators" in check["detail"] and check["duration_s"] > 30.0
    assert s["mission"]["reached"] == [1, 2]


@pytest.mark.e2e
def test_the_summary_counts_what_the_transfers_did(link):
    gcs, fc = link
    fc.terminate()
    rc, out, err = finish(fc)
    assert rc == 0, err
    assert not [k for k in summary(out)["rejected_by_reason"] if k.startswith("internal_error")]
    m = summary(out)["mission"]
    assert m["uploads"] >= 3 and m["uploads_rejected"] >= 6 and m["upload_timeouts"] >= 1
    assert m["requests_resent"] >= 6 and m["items_dropped"] >= 2 and m["downloads"] >= 3  # the last test of the module's service: it stops it
