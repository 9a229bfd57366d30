"""Issue 27, finding 5: a ground station's flood of requests against the real-time service.

A PARAM_SET flood (3,000 a second for 5 s, from a ground station on the service's own output,
``airship-fc run --out``) while SITL and service fly the paper scenario in real time, each a
process, over real UDP. On main
02e189c each accepted set was fsynced on the event loop: ~1,000 a second were handled, 65-70 %
of the vehicle's states were lost, state -> setpoint p99 went from 1.1 to 42 ms, and the
summary said 0 overruns. Now the requests wait behind the states (service/ground_queue.py) and
the file is written off the loop (service/param_store.py).
"""

import re
import threading
import time

import pytest

from airship_fc.service.parameters import load_parm
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start_service, start_sitl, summary

pytestmark = pytest.mark.realtime
RATE_HZ, FLOOD_S = 3000, 5.0


def _flood(peer: Peer, target, stop: threading.Event, sent: list) -> None:
    """PARAM_SET of FTSS_ALPHA1 (alternately 0.30 and 0.31) at RATE_HZ, in bursts each 10 ms."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    frames = [mavlink.MAVLink_param_set_message(1, 1, b"FTSS_ALPHA1", v, mavlink.MAV_PARAM_TYPE_REAL32).pack(mav)
              for v in (0.30, 0.31)]
    t0, n = time.monotonic(), 0
    while not stop.is_set() and time.monotonic() - t0 < FLOOD_S:
        due = int((time.monotonic() - t0) * RATE_HZ)
        while n < due:
            peer.sock.sendto(frames[n % 2], target)
            n += 1
        time.sleep(0.01)
    sent.append(n)


def test_a_param_set_flood_costs_the_loop_no_state_and_is_counted(tmp_path):
    port, gcs_port = free_port(), free_port()
    sitl = start_sitl(port, "--duration", "60")
    fc = start_service(port, "--duration", "12", "--params", str(tmp_path / "p.parm"), "--out",
                       f"udp:{LOOPBACK}:{gcs_port}")
    gcs = Peer(system_id=255, port=gcs_port)
    stop, sent = threading.Event(), []
    try:  # (the ground station learns the service's address from its first heartbeat)
        heard = gcs.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        assert heard and heard[-1].get_type() == "HEARTBEAT", "the service was not heard"
        flooder = threading.Thread(target=_flood, args=(gcs, gcs.target, stop, sent))
        flooder.start()
        flooder.join(FLOOD_S + 10)
        rc, out, err = finish(fc)
    finally:
        stop.set()
        sitl.terminate()
        _, sitl_out, sitl_err = finish(sitl)
        gcs.close()
    assert rc == 0, err
    s = summary(out)
    received = s["frames_received_by_type"]["AIRSHIP_STATE"]
    missed = s["states_missed"]
    # every state the vehicle sent reached the loop (<= 1 % lost, against 65-70 % before) ...
    assert missed <= 0.01 * (received + missed), (missed, received)
    # ... and was answered: the SITL applied a setpoint for >= 99 % of the service's periods
    applied = int(re.search(r"setpoints applied (\d+)", sitl_out + sitl_err).group(1))
    assert applied >= 0.99 * s["steps"], (applied, s["steps"])
    # the flood is accounted for: handled or dropped (counted), none vanished in the service
    ground = s["ground_requests"]
    arrived = s["frames_received_by_type"].get("PARAM_SET", 0)
    assert ground["handled"] + sum(ground["dropped"].values()) >= arrived - 1 > 0.5 * sent[0]
    assert s["rejected_by_reason"].get("ground_queue_full", 0) == sum(ground["dropped"].values())
    # overruns are reported, whatever they are: the periods lost, and when each stall began (one
    # time per stall, the first 100: a stall of several periods is one time and several overruns)
    times = s["overrun_times_s"]
    assert (s["overruns"] == 0) == (times == []) and len(times) <= min(s["overruns"], 100)
    assert times == sorted(set(times))
    # the file holds the last value set, whole
    values, problems = load_parm(tmp_path / "p.parm")
    assert problems == [] and values["FTSS_ALPHA1"] in (pytest.approx(0.30), pytest.approx(0.31))
