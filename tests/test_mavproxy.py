"""MAVProxy — the real ground station, installed by the README's test command — on the SITL's
ground-station output, operating the service behind it — the vehicle's autopilot, component 1, so
with MAVProxy's defaults (no ``--target-component``): what an operator types."""

import queue
import re
import subprocess
import sys
import sysconfig
import threading
import time
from pathlib import Path

import pytest

from airship_fc.mavlink.state import Home, ned_to_global
from airship_fc.mavlink.tlog import read_tlog
from airship_fc.service.parameters import load_parm
from tests.mavlink_peer import (
    LOOPBACK,
    Peer,
    finish,
    free_port,
    start_service,
    start_sitl,
    summary,
    zenoh_endpoint,
)
from tests.test_param_protocol import documented_parameters
from tests.test_telemetry import Listener

pytestmark = pytest.mark.e2e

#: installed with this interpreter's scripts (pip install --no-deps MAVProxy, the README's test command)
MAVPROXY = Path(sysconfig.get_path("scripts")) / "mavproxy.py"


class MavProxy:
    """mavproxy.py as a subprocess: commands on its stdin, its console lines read as they come."""

    def __init__(self, port: int, state_dir: Path, modules: str = "link,param,mode,arm,ftp"):
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:{LOOPBACK}:{port}", "--nowait", f"--state-basedir={state_dir}", f"--default-modules={modules}"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 20.0) -> re.Match:
        """The first console line from now on matching ``pattern``; fails naming what was seen."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout_s
        while True:  # (the deadline checked on every line: a console printing on and on must not outlast it)
            left = end - time.monotonic()
            try:
                if left <= 0:
                    raise queue.Empty
                line = self.lines.get(timeout=left)
            except queue.Empty:
                pytest.fail(f"MAVProxy never printed /{pattern}/; last lines: {self.seen[-15:]}")
            self.seen.append(line)
            m = rx.search(line)
            if m:
                return m

    def expect_mode(self, name: str, timeout_s: float = 20.0) -> None:
        """Until MAVProxy's prompt shows mode ``name`` (PX4's name; it shows the vehicle
        heartbeat's custom_mode, which pymavlink names only for ArduPilot and PX4 autopilots: for
        this generic one the number, PX4's layout, ``Mode(N)``): asks for the mode list, whose
        output line starts with the prompt, until it does."""
        custom = {"MANUAL": 1 << 16, "LOITER": 4 << 16 | 3 << 24, "MISSION": 4 << 16 | 4 << 24}[name]
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.send("mode")
            try:
                self.expect(r"Available modes", timeout_s=2.0)
            except pytest.fail.Exception:
                continue
            if self.seen[-1].startswith(f"Mode({custom})> "):
                return
            time.sleep(0.2)  # the next heartbeat (1 Hz) brings the new mode
        pytest.fail(f"MAVProxy never showed mode {name}; last lines: {self.seen[-10:]}")

    def close(self):
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def test_mavproxy_sets_parameters_switches_modes_by_name_and_arms(tmp_path):
    endpoint = zenoh_endpoint()
    listener = Listener(endpoint, listen=True)
    mp_port, port = free_port(), free_port()
    sitl = start_sitl(port, "--out", f"udpout:{LOOPBACK}:{mp_port}", "--duration", "120")
    fc = start_service(port, "--duration", "100", "--params", str(tmp_path / "airship.parm"),
                       "--zenoh-connect", endpoint, "--zenoh-listen", zenoh_endpoint())
    mp = MavProxy(mp_port, tmp_path / "mavproxy")
    try:
        mp.expect(r"Detected vehicle 1:1\b")
        # MAVProxy tries parameter FTP first: answered "no such file" at once, it falls back to
        # PARAM_REQUEST_LIST well within its own FTP timeout
        t0 = time.monotonic()
        mp.send("param fetch")
        mp.expect(rf"Received {len(documented_parameters())} parameters")
        assert time.monotonic() - t0 < 4.0 and not any("FTP: request timed out" in line for line in mp.seen)
        mp.send("param show FTSS_ALPHA1")
        assert float(mp.expect(r"^(?:\S+> )*FTSS_ALPHA1\s+(\S+)").group(1)) == pytest.approx(0.3)
        # a gain: set, answered, in force — the service's own event on Zenoh says so
        mp.send("param set FTSS_ALPHA1 0.5")
        mp.expect(r"AP: FTSS_ALPHA1 = 0\.5")
        mp.send("param show FTSS_ALPHA1")
        assert float(mp.expect(r"^(?:\S+> )*FTSS_ALPHA1\s+(\S+)").group(1)) == pytest.approx(0.5)
        event = listener.wait_for(1, "param_set events", lambda p: p["topic"] == "events" and p["event"] == "param_set")
        assert event[0]["detail"] == "FTSS_ALPHA1 0.3 -> 0.5"
        # out of range: refused, and MAVProxy is told so
        mp.send("param set FTSS_P1 1.5")
        mp.expect(r"AP: FTSS_P1: 1\.5 refused: >= 0\.01 and < 1")
        mp.expect(r"Failed to set FTSS_P1 to 1\.5")
        # modes by name: MAVProxy sends Blimp's numbers for an airship (docs/decisions.md §30)
        mp.expect_mode("MISSION")  # tracking
        mp.send("mode MANUAL")
        mp.expect(r"DO_SET_MODE: ACCEPTED")
        mp.expect_mode("MANUAL")  # standby
        mp.send("mode AUTO")
        mp.expect(r"DO_SET_MODE: ACCEPTED")
        mp.expect_mode("MISSION")
        mp.send("mode VELOCITY")  # not a mode of the service
        mp.expect(r"DO_SET_MODE: DENIED")
        # disarm and arm: MAVProxy reads ARMED / DISARMED from the heartbeat
        mp.send("disarm")
        mp.expect(r"DISARMED")
        mp.send("arm throttle")
        mp.expect(r"(?<!DIS)ARMED")
        modes = listener.wait_for(2, "mode_change events", lambda p: p["topic"] == "events" and p["event"] == "mode_change")
        assert [m["detail"] for m in modes] == ["tracking -> standby (command)", "standby -> tracking (command)"]
    finally:
        mp.close()
        listener.close()
        fc.terminate()
        rc, out, err = finish(fc)
        sitl.terminate()
        finish(sitl)
    assert load_parm(tmp_path / "airship.parm") == ({"FTSS_ALPHA1": pytest.approx(0.5)}, [])  # written as it stopped
    s = summary(out)
    assert s["parameters"]["refused"] >= 1 and s["parameters"]["set"] == {"FTSS_ALPHA1": pytest.approx(0.5)}


def _wpl_file(path: Path, points_ned, home: Home) -> None:
    """A QGC WPL 110 waypoint file (what MAVProxy's ``wp save`` and QGroundControl write): item
    0 home, then NAV_WAYPOINTs at NED ``points_ned`` (m from home), relative altitude."""
    lines = ["QGC WPL 110", f"0\t1\t0\t16\t0\t0\t0\t0\t{home.lat_deg:.7f}\t{home.lon_deg:.7f}\t{home.alt_m:.2f}\t1"]
    for i, (n, e, d) in enumerate(points_ned, 1):
        lat, lon, alt = ned_to_global(n, e, d, home)
        lines.append(f"{i}\t0\t3\t16\t2\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{alt - home.alt_m:.2f}\t1")
    path.write_text("\n".join(lines) + "\n")


def test_mavproxy_loads_a_waypoint_file_that_is_then_flown_item_by_item(tmp_path):
    """``wp load`` of a QGC WPL 110 file: uploaded over the mission protocol and flown in real
    time (10 Hz, an airship at rest holding station at its start, fast mission limits set by
    ``param set``), a MISSION_ITEM_REACHED and "Reached waypoint #n" per item, then station
    keeping; ``wp list`` downloads it back; ``guided`` moves the hold point (LOITER)."""
    home = Home(47.397742, 8.545594, 0.0)  # the SITL's
    points = [(1990.0, 2050.0, -18930.0), (1990.0, 2070.0, -18930.0), (1975.0, 2070.0, -18935.0)]
    _wpl_file(tmp_path / "mission.txt", points, home)
    scenario = str(Path(__file__).parent / "data" / "at_rest.toml")
    mp_port, port = free_port(), free_port()
    observer = Peer(255, 195)  # the test's own link, for what MAVProxy does not print
    sitl = start_sitl(port, "--scenario", scenario, "--rate", "10", "--out", f"udpout:{LOOPBACK}:{mp_port}",
                      "--out", f"udpout:{LOOPBACK}:{observer.port}", "--duration", "400")
    fc = start_service(port, "--scenario", scenario, "--rate", "10", "--mode", "loiter", "--duration", "380",
                       "--no-telemetry")
    mp = MavProxy(mp_port, tmp_path / "mavproxy", modules="link,param,mode,arm,ftp,wp")
    try:
        # the service places a mission about home and refuses one before it knows it (MAVProxy
        # hides GET_HOME_POSITION's ACK): uploaded right at connection, it would be refused
        observer.receive(20.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        observer.wait_service_home()
        mp.expect(r"Detected vehicle 1:1\b")
        mp.send("param fetch")
        mp.expect(rf"Received {len(documented_parameters())} parameters")
        for name, value in (("MIS_SPEED", 5), ("MIS_ACCEL", 1), ("MIS_YAW_RATE", 30), ("MIS_YAW_ACCEL", 30)):
            mp.send(f"param set {name} {value}")
            mp.expect(rf"AP: {name} = {value}")
        mp.expect_mode("LOITER")  # holding station at its start
        mp.send(f"wp load {tmp_path / 'mission.txt'}")
        mp.expect(r"Loaded 4 waypoints")
        mp.expect(r"Sent all 4 waypoints")
        mp.expect(r"MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mp.send("mode AUTO")
        mp.expect(r"DO_SET_MODE: ACCEPTED")
        t_auto = time.monotonic()
        for seq in (1, 2, 3):
            mp.expect(rf"AP: Reached waypoint #{seq}", timeout_s=90.0)
            print(f"waypoint {seq} reached {time.monotonic() - t_auto:.1f} s after AUTO")
        mp.expect(r"AP: Mission complete", timeout_s=30.0)
        mp.send("wp list")
        mp.expect(r"Requesting 4 waypoints")
        saved = Path(mp.expect(r"Saved 4 waypoints to (\S+)").group(1))
        # what came back is what was loaded: frame, command, position, hold of every item
        rows = [line.split("\t") for line in (tmp_path / "mission.txt").read_text().splitlines()[1:]]
        back = [line.split("\t") for line in saved.read_text().splitlines()[1:]]
        assert [(r[2], r[3], float(r[4]), float(r[10])) for r in back] == \
            [(r[2], r[3], float(r[4]), float(r[10])) for r in rows]
        for a, b in zip(back, rows):  # MAVProxy writes 6 decimals of a degree (0.1 m)
            assert (float(a[8]), float(a[9])) == pytest.approx((float(b[8]), float(b[9])), abs=1e-6)
        # "fly there and hold": MAVProxy's guided (ArduPilot's guided item), into LOITER
        lat, lon, alt = ned_to_global(1980.0, 2060.0, -18930.0, home)
        mp.send(f"guided {lat:.7f} {lon:.7f} {alt:.1f}")
        mp.expect_mode("LOITER")
    finally:
        mp.close()
        observer.close()
        fc.terminate()
        rc, out, err = finish(fc)
        sitl.terminate()
        finish(sitl)
        # what the service says, shown when the test fails (pytest prints captured output)
        print("service stderr:", err[-3000:])
        print("service summary:", out[-3000:])
    # what the ground station received (MAVProxy only reads MISSION_ITEM_REACHED): its own tlog
    reached = [m.seq for _, m in read_tlog(tmp_path / "mavproxy" / "mav.tlog")
               if m.get_type() == "MISSION_ITEM_REACHED" and (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)]
    assert reached == [1, 2, 3]
    s = summary(out)
    assert s["mission"]["reached"] == [1, 2, 3] and s["mission"]["uploads"] == 1 and s["mission"]["downloads"] >= 1
    assert s["mission"]["state"] == 5  # MISSION_STATE_COMPLETE
    assert s["mode"] == "loiter"
    assert s["failsafe_events"] == []
