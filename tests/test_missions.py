"""The mission microservice, conformance over real UDP: a pymavlink ground station on the
SITL's ground-station output, the service (component 191) behind it, both real processes.

The sequences are mavlink.io/en/services/mission.html's: upload item by item, a lost request
resent after 250 ms, an out-of-order item dropped and the expected one requested again, a
repeat ignored, the upload cancelled after 5 resends; a bad item ends the upload with its
MAV_MISSION_RESULT and the mission in force is untouched; download; clear; set current."""

import math
import time

import pytest

from airship_fc.mavlink.state import Home, ned_to_global
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start_service, start_sitl, summary

HOME = Home(47.397742, 8.545594, 0.0)  # the SITL's default home
FC = (1, 191)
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
        """The next message of type ``kind`` from the service (component 191) satisfying ``where``."""
        got = self.receive(timeout_s, until=lambda m: m.get_type() == kind and m.get_srcComponent() == 191 and where(m))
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
                if m.get_srcComponent() != 191:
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


@pytest.fixture(scope="module")
def link():
    gcs_port, port = free_port(), free_port()
    sitl = start_sitl(port, "--out", f"udpout:{LOOPBACK}:{gcs_port}", "--duration", "600")
    fc = start_service(port, "--duration", "550", "--no-telemetry")
    gcs = Gcs(255, 190, port=gcs_port)
    try:
        gcs.wait("HEARTBEAT", 20.0)
        gcs.receive(10.0, until=lambda m: m.get_type() == "HOME_POSITION")  # the service knows home from it
        gcs.wait("HEARTBEAT", 3.0)  # the service has heard the SITL's HOME_POSITION too (both sent at 1 Hz)
        yield gcs, fc
    finally:
        gcs.close()
        fc.terminate()
        sitl.terminate()
        finish(sitl)


def _same(a, b) -> bool:
    return (a.seq, a.frame, a.command, a.x, a.y) == (b.seq, b.frame, b.command, b.x, b.y) and \
        all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(
            (a.param1, a.param2, a.param4, a.z), (b.param1, b.param2, b.param4, b.z)))


def test_upload_then_download_gives_back_the_mission(link):
    gcs, _ = link
    ack, requests = gcs.upload(MISSION)
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED and [r.seq for r in requests] == [0, 1, 2, 3]
    got = gcs.download()
    assert len(got) == len(MISSION) and all(_same(a, b) for a, b in zip(got, MISSION))
    # a request past the end is an error, not silence
    gcs.send(mavlink.MAVLink_mission_request_int_message(*FC, 9, 0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE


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


def test_an_abandoned_upload_is_cancelled_after_five_resends_and_other_mission_types_are_unsupported(link):
    gcs, _ = link
    gcs.send(mavlink.MAVLink_mission_count_message(*FC, 3, 0))
    got = gcs.receive(4.0, until=lambda m: m.get_type() == "MISSION_ACK" and m.get_srcComponent() == 191)
    requests = [m for m in got if m.get_type() == "MISSION_REQUEST_INT"]
    assert [r.seq for r in requests] == [0] * 6  # the first and five resends
    assert got[-1].get_type() == "MISSION_ACK" and got[-1].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
    gcs.send(mavlink.MAVLink_mission_count_message(*FC, 2, mavlink.MAV_MISSION_TYPE_FENCE))
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED and ack.mission_type == mavlink.MAV_MISSION_TYPE_FENCE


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


def test_the_summary_counts_what_the_transfers_did(link):
    gcs, fc = link
    fc.terminate()
    rc, out, err = finish(fc)
    assert rc == 0, err
    m = summary(out)["mission"]
    assert m["uploads"] >= 3 and m["uploads_rejected"] >= 6 and m["upload_timeouts"] >= 1
    assert m["requests_resent"] >= 6 and m["items_dropped"] >= 2 and m["downloads"] >= 3
