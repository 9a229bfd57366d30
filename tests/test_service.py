"""The control service over real UDP sockets on 127.0.0.1, as separate processes."""

import math
import time

import numpy as np
import pytest

from airship_fc.analysis.flightlog import mavlink_flight
from airship_fc.analysis.metrics import compute_metrics
from airship_fc.demo import run_demo
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.tlog import read_tlog
from airship_fc.scenario import paper_scenario
from airship_fc.simulation import SimulationResult, simulate
from tests.foreign_logs import no_fix_then_fix
from tests.mavlink_peer import (
    LOOPBACK,
    Peer,
    finish,
    free_port,
    mavlink,
    start,
    start_service,
    start_sitl,
    summary,
)
from tests.test_mavlink_state import ARDUPILOT_LOG

PAPER = paper_scenario()
Y0, X0 = PAPER.y0.tolist(), PAPER.x0.tolist()


@pytest.mark.e2e
def test_lockstep_flight_over_mavlink_is_bit_identical_to_the_in_process_simulation(tmp_path):
    run_demo(tmp_path, 20.0, "ftss", None, quiet=True, zenoh_listen=f"tcp/{LOOPBACK}:{free_port()}")
    over_mavlink = SimulationResult.load_npz(tmp_path / "timeseries.npz")
    in_process = simulate(PAPER, duration_s=20.0)
    for name in ("t", "y", "x", "e1", "e2", "varpi", "wrench", "delta_hat", "disturbance"):
        np.testing.assert_array_equal(getattr(over_mavlink, name), getattr(in_process, name), err_msg=name)
    a, b = compute_metrics(over_mavlink), compute_metrics(in_process)
    for key in ("max_normalized_error", "bound_violations", "convergence_time_s", "convergence_spread",
                "estimation_error_rms"):
        assert a[key] == b[key], key
    # the demo's log holds every setpoint that was sent: one per step, and the same again when the
    # vehicle re-sent a step whose setpoint it had not received in time (a loaded machine)
    setpoints = [m for _, m in mavlink_flight(tmp_path / "flight.mcap").messages
                 if m.get_type() == "AIRSHIP_WRENCH_SETPOINT"]
    assert sorted({m.step for m in setpoints}) == list(range(2000))
    np.testing.assert_array_equal([list(m.force) + list(m.torque) for m in setpoints], in_process.wrench[
        [m.step for m in setpoints]])


def _truth_match(record, truth, tol_pos, tol_att, tol_vel):
    """Every state the service used is a (quantized) truth state of the SITL."""
    q = truth["q"]
    for y, x in zip(record["y"][::10], record["x"][::10]):
        i = int(np.argmin(np.linalg.norm(q[:, :3] - y[:3], axis=1)))
        assert np.abs(q[i, :3] - y[:3]).max() < tol_pos, (i, q[i], y, x)
        assert np.abs(q[i, 3:6] - y[3:]).max() < tol_att, (i, q[i], y, x)
        assert np.abs(q[i, 6:9] - x[:3]).max() < tol_vel, (i, q[i], y, x)


@pytest.mark.e2e
@pytest.mark.parametrize("streams, source, tol_pos, tol_vel", [
    ("attitude,local_position,sys_status", "LOCAL_POSITION_NED+ATTITUDE", 0.01, 1e-3),
    ("attitude,global_position,sys_status", "GLOBAL_POSITION_INT+ATTITUDE", 0.05, 0.03),
])
def test_service_falls_back_when_odometry_is_absent(tmp_path, streams, source, tol_pos, tol_vel):
    port = free_port()
    home = "47.397742,8.545594,0"
    sitl = start_sitl(port, "--streams", streams, "--telemetry-rate", "50", "--duration", "20", "--home", home,
                      "--truth-log", str(tmp_path / "truth.npz"))
    fc = start_service(port, "--duration", "2", "--home", home, "--record", str(tmp_path / "rec.npz"))
    rc, out, err = finish(fc)
    sitl.terminate()
    _, _, sitl_err = finish(sitl)
    assert rc == 0, err
    s = summary(out)
    assert s["state_source"] == source, s
    assert "setpoints applied 0" not in sitl_err, sitl_err
    record = np.load(tmp_path / "rec.npz")
    truth = np.load(tmp_path / "truth.npz")
    assert record["y"].shape[0] > 50
    _truth_match(record, truth, tol_pos, 1e-6, tol_vel)


def _state(step=0, y=Y0, x=X0):
    return mavlink.MAVLink_airship_state_message(step * 10_000, step, list(y[:3]), list(y[3:]), list(x[:3]),
                                                 list(x[3:]))


def _heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_AIRSHIP, 0, 0, 0, 4, 3)


def _serve_fake_vehicle(vehicle: Peer, fc, script, seconds):
    """Wait for the service, then run ``script(t)`` every 10 ms for ``seconds``; return
    everything received, with receive times."""
    got = vehicle.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")
    vehicle.send(_heartbeat())
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < seconds:
        script(time.monotonic() - t0, k)
        k += 1
        got += vehicle.receive(0.01)
    fc.terminate()
    got += vehicle.receive(0.2)
    return t0, got


def _setpoints(msgs):
    return [m for m in msgs if m.get_type() == "AIRSHIP_WRENCH_SETPOINT"]


@pytest.mark.realtime
def test_failsafe_when_telemetry_stops_and_recovery_when_it_resumes(tmp_path):
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--failsafe-periods", "10", "--rate", "100")
    vehicle.target = None
    log = {}
    sent = []  # when each state of the first stream left

    def script(t, k):
        if t < 1.0 or t >= 1.5:  # stream, fall silent for 0.5 s, stream again
            vehicle.send(_state(k))
            log.setdefault("resume" if t >= 1.5 else "last", time.monotonic())
            if t < 1.0:
                log["last"] = time.monotonic()
                sent.append(log["last"])
        if k % 100 == 0:
            vehicle.send(_heartbeat())

    _, msgs = _serve_fake_vehicle(vehicle, fc, script, 2.5)
    rc, out, err = finish(fc)
    vehicle.close()
    sp = _setpoints(msgs)
    assert sp and all(all(math.isfinite(v) for v in list(m.force) + list(m.torque)) for m in sp)

    def zero(m):
        return not any(m.force) and not any(m.torque) and m.valid_mask == 0x3F

    first_zero = next(m._t_rx for m in sp if m._t_rx > log["last"] and zero(m))
    entry = first_zero - log["last"]
    back = next(m._t_rx for m in sp if m._t_rx > log["resume"] and not zero(m))
    recovery = back - log["resume"]
    assert 0.09 <= entry <= 0.25, f"failsafe entered {entry:.3f} s after the last state (10 periods = 0.1 s)"
    assert recovery <= 0.1, f"recovered {recovery:.3f} s after state resumed"
    status = [m for m in msgs if m.get_type() == "AIRSHIP_CONTROL_STATUS"]
    assert Mode.FAILSAFE in [m.mode for m in status] and Mode.TRACKING in [m.mode for m in status if m._t_rx > back]  # failsafe, then tracking
    # No failsafe while state flowed. On a loaded machine this test's loop, or the service, may
    # not run for a failsafe time (seen beside a CPU hog): the service is then right to fall back,
    # but only around such a stall: from 10 periods after it began until shortly after it ended.
    # A stall shows as a gap in the states sent or in the setpoints received.
    rx = [m._t_rx for m in sp if m._t_rx < log["last"]]
    gaps = [(a, b) for times in (sent, rx) for a, b in zip(times, times[1:]) if b - a >= 0.09]
    early = [m._t_rx for m in sp if m._t_rx < log["last"] and zero(m)]
    assert all(any(a + 0.09 <= t <= b + 0.3 for a, b in gaps) for t in early), (early, gaps)


@pytest.mark.e2e
def test_wrong_sender_malformed_and_non_finite_frames_are_ignored_and_counted():
    vehicle = Peer(system_id=1, component_id=1)
    intruder = Peer(system_id=9, component_id=1)
    fc = start_service(vehicle.port, "--rate", "100")
    rng = np.random.default_rng(1)

    def script(t, k):
        vehicle.send(_state(k))
        if k % 100 == 0:
            vehicle.send(_heartbeat())
        # another system on the same link (a router multiplexing several vehicles)
        vehicle.send_raw(_state(k, y=[0.0] * 6).pack(intruder.mav))
        vehicle.send_raw(bytes(rng.integers(0, 256, size=40, dtype=np.uint8)))  # junk
        bad = bytearray(_state(k).pack(vehicle.mav))
        bad[-1] ^= 0xFF  # broken CRC
        vehicle.send_raw(bytes(bad))
        vehicle.send(_state(k, x=[float("nan")] + X0[1:]))  # a NaN state

    _, msgs = _serve_fake_vehicle(vehicle, fc, script, 1.5)
    rc, out, err = finish(fc)
    vehicle.close()
    intruder.close()
    s = summary(out)
    reasons = s["rejected_by_reason"]
    assert reasons.get("wrong_system", 0) > 50
    assert reasons.get("non_finite:AIRSHIP_STATE", 0) > 50
    assert reasons.get("bad_crc", 0) + reasons.get("bad_data", 0) > 50
    assert s["failsafe_events"] == []  # the flight continued
    sp = _setpoints(msgs)
    assert len(sp) > 100 and all(math.isfinite(v) for m in sp for v in list(m.force) + list(m.torque))
    assert any(m.force[0] != 0 for m in sp[-10:])
    status = [m for m in msgs if m.get_type() == "AIRSHIP_CONTROL_STATUS"]
    assert status[-1].frames_rejected > 150


@pytest.mark.e2e
def test_operator_switches_modes_with_command_long():
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--rate", "100")
    acks = []

    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)  # a GCS whose frames the vehicle routes

    def command(mode, cmd=mavlink.MAV_CMD_DO_SET_MODE, mav=gcs):
        vehicle.send_raw(mavlink.MAVLink_command_long_message(1, 191, cmd, 0, 1, mode, 0, 0, 0, 0, 0).pack(mav))

    def script(t, k):
        vehicle.send(_state(k))
        if k == 30:
            command(Mode.STANDBY, mav=vehicle.mav)  # from the vehicle's own autopilot: any sender may command
        if k == 50:
            command(Mode.STANDBY)
        if k == 100:
            command(Mode.TRACKING)
        if k == 120:
            command(Mode.STANDBY, cmd=mavlink.MAV_CMD_NAV_LAND)  # not ours

    t0, msgs = _serve_fake_vehicle(vehicle, fc, script, 1.8)
    finish(fc)
    vehicle.close()
    acks = [(m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert acks[:3] == [(176, mavlink.MAV_RESULT_ACCEPTED)] * 3
    assert (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_RESULT_UNSUPPORTED) in acks and len(acks) == 4
    modes = [m.mode for m in msgs if m.get_type() == "AIRSHIP_CONTROL_STATUS"]
    assert Mode.STANDBY in modes and modes[-1] == Mode.TRACKING
    # no setpoints while in standby: a gap of at least ~0.4 s between the two commands
    times = [m._t_rx for m in _setpoints(msgs)]
    assert max(np.diff(times)) > 0.35


@pytest.mark.realtime
def test_the_stale_state_failsafe_follows_the_rate_the_vehicle_streams(tmp_path):
    """Issue 12: a vehicle streaming its state at a few Hz (ArduPilot's default position
    stream) tripped the 0.5 s stale-state failsafe between every two states. Now a state is
    stale after three of the vehicle's own intervals (2 Hz: 1.5 s): no failsafe while the
    vehicle streams, the failsafe once it stops."""
    port = free_port()
    sitl = start_sitl(port, "--streams", "attitude,local_position,sys_status", "--telemetry-rate", "2",
                      "--duration", "5")
    fc = start_service(port, "--duration", "9")
    rc, out, err = finish(fc)
    finish(sitl)
    assert rc == 0, err
    s = summary(out)
    assert s["state_interval_ms"] == pytest.approx(500.0, rel=0.05) and s["stale_after_s"] == pytest.approx(1.5, rel=0.05)
    assert s["failsafe_events"] == ["enter: state stale"], s["failsafe_events"]  # only when the stream ended
    assert s["mode"] == "failsafe"


def _stream(vehicle, frames, got, speed=20.0):
    """Send a log's ``frames`` [(t, raw)] at ``speed``x, collecting what comes back."""
    t_log0, t0 = frames[0][0], time.monotonic()
    for t, raw in frames:
        while time.monotonic() - t0 < (t - t_log0) / speed:
            got += vehicle.receive(0.005)
        vehicle.send_raw(raw)


@pytest.mark.e2e
def test_a_vehicle_that_is_not_an_airship_is_never_controlled(tmp_path):
    """Issue 12: connected to a quadrotor, the service tracked the paper's absolute rose and
    commanded ~9e9 N. Now a vehicle whose HEARTBEAT type is not an airship gets no setpoint,
    a STATUSTEXT and an event say why, and a ground station's TRACKING is DENIED."""
    path = tmp_path / "copter.tlog"
    no_fix_then_fix(path, fix_at_s=2.0, dropout=None, duration_s=12.0)  # a fix: states are valid
    frames = [(t, bytes(m.get_msgbuf())) for t, m in read_tlog(path)]
    vehicle = Peer(system_id=1, component_id=1)
    gcs = Peer(system_id=255)
    fc = start_service(vehicle.port, "--rate", "50", "--out", f"udpout:{LOOPBACK}:{gcs.port}")
    got = vehicle.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")
    _stream(vehicle, frames, got, speed=4.0)
    assert gcs.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")  # learns where the service is
    gcs.send(mavlink.MAVLink_command_long_message(1, 191, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                  mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Mode.TRACKING,
                                                  0, 0, 0, 0, 0))
    acks = gcs.receive(10.0, until=lambda m: m.get_type() == "COMMAND_ACK")
    got += vehicle.receive(0.2)
    fc.terminate()
    rc, out, err = finish(fc)
    vehicle.close()
    gcs.close()
    s = summary(out)
    assert "MAV_TYPE 2 (MAV_TYPE_QUADROTOR)" in s["vehicle_refused"] and s["mode"] == "standby"
    assert s["steps"] > 0 and not _setpoints(got)  # periods ran, not one setpoint
    assert not [m for m in got if m.get_type() == "AIRSHIP_ACTUATOR_SETPOINT"]
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
    assert any("not an airship (type 2)" in t for t in texts), texts
    ack = [m for m in acks if m.get_type() == "COMMAND_ACK"][-1]
    assert ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == mavlink.MAV_RESULT_DENIED
    assert "vehicle refused" in err


@pytest.mark.e2e
def test_ardupilot_log_streamed_to_the_service(tmp_path):
    """A real ArduCopter log (no ODOMETRY, no GPS fix) replayed as a vehicle the service is
    allowed to fly: the service names the missing fix, does not arm without one (PreArm, as
    ArduPilot), sends no setpoint at all, and does not crash."""
    frames = [(t, bytes(m.get_msgbuf())) for t, m in read_tlog(ARDUPILOT_LOG)
              if m.get_srcSystem() == 1 and m.get_srcComponent() == 1]
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--rate", "50", "--allow-non-airship")
    got = vehicle.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")
    _stream(vehicle, frames, got)
    got += vehicle.receive(0.3)
    fc.terminate()
    rc, out, err = finish(fc)
    vehicle.close()
    s = summary(out)
    # every no-fix frame that arrived is counted as one (at 20x the log's pace UDP may drop some
    # of the 176 on a loaded machine: the property is that none that came is lost uncounted)
    received = s["frames_received_by_type"]["GLOBAL_POSITION_INT"]
    assert 0 < received <= 176 and s["rejected_by_reason"]["no_fix:GLOBAL_POSITION_INT"] == received
    assert s["armed"] is False and s["state_source"] is None and not _setpoints(got)
    assert s["failsafe_events"] == []  # disarmed: nothing is commanded, so there is nothing to fail safe
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
    assert "PreArm: no valid state (position fix)" in texts, texts
    hb = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert not hb[-1].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb[-1].type == mavlink.MAV_TYPE_AIRSHIP and hb[-1].get_srcComponent() == 191


@pytest.mark.e2e
@pytest.mark.parametrize("url, message", [
    ("tcp:127.0.0.1:5760", "unknown transport"),
    ("udpout:127.0.0.1", "bad MAVLink URL"),
    ("udpout:localhost:99999", "port must be 1-65535"),
    ("udpout:airship.example:14550", "not an IP address"),
])
def test_bad_url_is_a_clear_error(url, message):
    rc, out, err = finish(start(["airship_fc.cli", "run", "--no-telemetry", "--connect", url]))
    assert rc == 2 and message in err and "Traceback" not in err


@pytest.mark.e2e
def test_port_in_use_and_unreachable_vehicle_are_clear_errors():
    busy = Peer()
    rc, _, err = finish(start(["airship_fc.cli", "run", "--no-telemetry", "--connect", f"udpin:{LOOPBACK}:{busy.port}"]))
    busy.close()
    assert rc == 2 and "cannot listen on" in err and "Traceback" not in err
    rc, _, err = finish(start(["airship_fc.cli", "run", "--no-telemetry", "--connect", f"udpout:{LOOPBACK}:{free_port()}",
                               "--connect-timeout", "1"]))
    assert rc == 2 and "no MAVLink vehicle heard" in err and "connection refused" in err and "Traceback" not in err


@pytest.mark.realtime
def test_real_time_flight_with_the_sitl_converges_inside_the_bounds(tmp_path):
    """SITL and service each on their own real-time clock (100 Hz), state and setpoints
    crossing UDP asynchronously: the default real-time observer keeps the loop stable."""
    port = free_port()
    sitl = start_sitl(port, "--duration", "60")
    fc = start_service(port, "--duration", "10", "--record", str(tmp_path / "rec.npz"))
    rc, out, err = finish(fc)
    sitl.terminate()
    finish(sitl)
    assert rc == 0, err
    s = summary(out)
    assert s["observer"] == "accel-free" and s["mode"] == "tracking" and s["failsafe_events"] == []
    r = np.load(tmp_path / "rec.npz")
    assert (np.abs(r["e1"]) / r["varpi"]).max() < 1.0
    assert np.abs(r["e1"][-1, :3]).max() < 0.2  # m, from 70 m at the start
    assert np.abs(r["wrench"]).max() < 1e7


@pytest.mark.e2e
def test_embedded_sitl_lockstep_is_also_bit_identical(tmp_path):
    """With the paper's observer named (the service's default is the acceleration-free one,
    in lockstep as in real time: docs/decisions.md §16)."""
    rc, out, err = finish(start(["airship_fc.cli", "run", "--sitl", "--lockstep", "--no-telemetry", "--connect",
                                 f"udpout:{LOOPBACK}:{free_port()}", "--duration", "5", "--observer", "paper",
                                 "--record", str(tmp_path / "rec.npz")]))
    assert rc == 0, err
    assert summary(out)["observer"] == "paper"
    r = np.load(tmp_path / "rec.npz")
    ref = simulate(PAPER, duration_s=5.0)
    np.testing.assert_array_equal(r["wrench"], ref.wrench)
    np.testing.assert_array_equal(r["y"], ref.y)


@pytest.mark.e2e
@pytest.mark.parametrize("text, message", [
    ("[service]\nrate = 100\n", "'service.rate': unknown key"),
    ("[service]\nrate_hz = -5\n", "'service.rate_hz': must be a positive"),
    ("[service]\nfailsafe_periods = 0\n", "'service.failsafe_periods'"),
    ("[service]\nrealtime_priority = 0\n", "'service.realtime_priority': expected an integer 1-99"),
    ("[service]\nlockstep = \"yes\"\n", "'service.lockstep': expected true or false"),
    ("[service]\nconnection = 7\n", "'service.connection': expected a string"),
    ("[service]\nstatus_rate_hz = -1\n", "'service.status_rate_hz': expected a number > 0"),
    ("[service]\noutputs = \"udp:127.0.0.1:1\"\n", "'service.outputs': expected a list"),
    ("[service]\ncommand_sources = [[300, 1]]\n", "'service.command_sources': expected [system 1-255"),
    ("[service]\nbound_recovery_periods = 1.5\n", "'service.bound_recovery_periods': expected an integer"),
    ("[service]\nrealtime_priority = \"high\"\n", "'service.realtime_priority'"),
    ("[sevice]\n", "'sevice': unknown section"),
    ("[service\n", "not valid TOML"),
])
def test_bad_config_file_is_named(tmp_path, text, message):
    cfg = tmp_path / "fc.toml"
    cfg.write_text(text)
    rc, _, err = finish(start(["airship_fc.cli", "run", "--no-telemetry", "--config", str(cfg)]))
    assert rc == 2 and message in err and "fc.toml" in err and "Traceback" not in err


@pytest.mark.e2e
def test_before_any_state_the_status_says_the_state_age_is_unknown():
    """Issue 12: AIRSHIP_CONTROL_STATUS said the state was 1e9 s old before any state; NaN
    (unknown) is what it is, and what a ground station can tell from a number."""
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--rate", "100")
    vehicle.target = None
    try:
        vehicle.receive(30.0, until=lambda m: m.get_type() == "HEARTBEAT")
        vehicle.send(_heartbeat())
        got = vehicle.receive(30.0, until=lambda m: m.get_type() == "AIRSHIP_CONTROL_STATUS")
    finally:
        fc.terminate()
        finish(fc)
        vehicle.close()
    status = [m for m in got if m.get_type() == "AIRSHIP_CONTROL_STATUS"]
    assert status and math.isnan(status[-1].state_age), status
