"""airship-sitl as a MAVLink vehicle, seen by a plain pymavlink ground station on loopback."""

import math
import tomllib

import numpy as np
import pytest

from airship_fc.core.kinematics import rot_zeta
from airship_fc.mavlink.enums import Mode
from airship_fc.scenario import default_scenario_path
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start_sitl
from tests.test_scenario import _to_toml


@pytest.fixture
def calm_scenario(tmp_path):
    """The paper scenario at rest, without disturbance: only our wrench moves it."""
    with open(default_scenario_path(), "rb") as fh:
        doc = tomllib.load(fh)
    doc["disturbance"] = {"kind": "none"}
    doc["initial"]["velocity_frd_m_s"] = [0.0, 0.0, 0.0]
    doc["initial"]["attitude_rad"] = [0.0, 0.0, math.pi / 6]
    path = tmp_path / "calm.toml"
    path.write_text(_to_toml(doc))
    return path


def _odometry(msgs):
    return [m for m in msgs if m.get_type() == "ODOMETRY"]


def _setpoint(force, torque=(0.0, 0.0, 0.0), step=0):
    return mavlink.MAVLink_airship_wrench_setpoint_message(0, step, 1, 1, 12, 0x3F, list(force), list(torque))


@pytest.mark.e2e
@pytest.mark.parametrize("component", [158, 1], ids=["airframe", "vehicle-with-its-own-autopilot"])
def test_gcs_sees_an_airship_and_its_odometry(calm_scenario, component):
    """The SITL's streams as a ground station hears them. As the airframe under a flight
    controller (component 158, the default): a HEARTBEAT of no autopilot and no mode, the states,
    and no SYS_STATUS or GLOBAL_POSITION_INT (the vehicle's are its flight controller's: one per
    system). As a vehicle with its own autopilot (``--component 1``): a generic autopilot's
    HEARTBEAT, SYS_STATUS and GLOBAL_POSITION_INT too."""
    port = free_port()
    sitl = start_sitl(port, "--scenario", str(calm_scenario), "--duration", "30", "--component", str(component))
    gcs = Peer(target=(LOOPBACK, port))
    try:
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        msgs = gcs.receive(2.5)
    finally:
        sitl.terminate()
        finish(sitl)
        gcs.close()
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert hb and all(m.type == mavlink.MAV_TYPE_AIRSHIP for m in hb) and hb[0].get_srcSystem() == 1
    assert {m.get_srcComponent() for m in msgs} == {component}
    autopilot = mavlink.MAV_AUTOPILOT_INVALID if component == 158 else mavlink.MAV_AUTOPILOT_GENERIC
    assert all(m.autopilot == autopilot for m in hb)
    if component == 158:
        assert all((m.base_mode, m.custom_mode) == (0, 0) for m in hb)
    odo = _odometry(msgs)
    assert len(odo) > 100  # the control rate, 100 Hz
    o = odo[0]
    assert (o.frame_id, o.child_frame_id) == (1, 12)  # MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD
    np.testing.assert_allclose([o.x, o.y, o.z], [1970.0, 2050.0, -18930.0], atol=0.01)
    types = {m.get_type() for m in msgs}
    assert {"ATTITUDE", "LOCAL_POSITION_NED", "AIRSHIP_STATE"} <= types
    vehicle_only = {"GLOBAL_POSITION_INT", "SYS_STATUS"}
    assert vehicle_only <= types if component == 1 else not vehicle_only & types


@pytest.mark.e2e
def test_a_wrench_setpoint_moves_the_vehicle_the_right_way(calm_scenario):
    port = free_port()
    sitl = start_sitl(port, "--scenario", str(calm_scenario), "--speedup", "5", "--duration", "60")
    gcs = Peer(target=(LOOPBACK, port))
    force = (0.0, 2e4, 0.0)  # body +y (starboard)
    try:
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        start = _odometry(gcs.receive(0.3))[-1]
        for _ in range(20):  # 1 s of wall time = 5 s simulated, one setpoint every 0.25 s simulated
            gcs.send(_setpoint(force))
            gcs.receive(0.05)
        pushed = _odometry(gcs.receive(0.05))[-1]
        after = _odometry(gcs.receive(1.0))[-1]  # setpoints stopped: zero wrench after 0.5 s
    finally:
        sitl.terminate()
        _, _, err = finish(sitl)
        gcs.close()
    assert pushed.vy > 1.0 and abs(pushed.vx) < 0.1 * pushed.vy
    # the displacement points along the body's starboard axis in NED (yaw 30°)
    d = np.array([pushed.x - start.x, pushed.y - start.y, pushed.z - start.z])
    starboard = rot_zeta(0.0, 0.0, math.pi / 6) @ [0.0, 1.0, 0.0]
    assert d @ starboard > 0.95 * np.linalg.norm(d)
    # without setpoints the vehicle no longer accelerates (drag only)
    assert after.vy <= pushed.vy + 0.05
    assert "setpoints applied" in err


@pytest.mark.e2e
def test_setpoints_from_another_system_or_with_nan_are_ignored(calm_scenario):
    port = free_port()
    sitl = start_sitl(port, "--scenario", str(calm_scenario), "--speedup", "5", "--duration", "60",
                      "--controller-sysid", "200")
    gcs = Peer(system_id=255, target=(LOOPBACK, port))
    ctl = Peer(system_id=200, target=(LOOPBACK, port))
    try:
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        for _ in range(10):
            gcs.send(_setpoint((0.0, 2e5, 0.0)))  # wrong sender
            ctl.send(_setpoint((float("nan"), 2e5, 0.0)))  # right sender, NaN
            gcs.receive(0.05)
        last = _odometry(gcs.receive(0.1))[-1]
    finally:
        sitl.terminate()
        _, _, err = finish(sitl)
        gcs.close()
        ctl.close()
    assert abs(last.vy) < 1e-3
    assert "'wrong_sender': 10" in err and "'non_finite': 10" in err


@pytest.mark.e2e
def test_a_ground_station_on_the_vehicle_output_sees_and_commands_the_service():
    """Routing through the vehicle, as with ArduPilot: a GCS on the SITL's --out sees the
    service (component 1, the autopilot) and its DO_SET_MODE reaches it and is acknowledged."""
    from tests.mavlink_peer import start_service

    gcs = Peer(system_id=255, component_id=190)
    port = free_port()
    sitl = start_sitl(port, "--out", f"udp:{LOOPBACK}:{gcs.port}", "--duration", "60")
    fc = start_service(port, "--duration", "6")
    try:
        got = gcs.receive(6.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        hb = got[-1]
        assert hb.type == mavlink.MAV_TYPE_AIRSHIP and hb.custom_mode == 4 << 16 | 4 << 24  # PX4's AUTO.MISSION
        gcs.target = (LOOPBACK, port)
        gcs.send(mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, Mode.STANDBY, 0, 0, 0, 0, 0))
        acks = [m for m in gcs.receive(2.0, until=lambda m: m.get_type() == "COMMAND_ACK")
                if m.get_type() == "COMMAND_ACK"]
        status = [m for m in gcs.receive(0.5) if m.get_type() == "AIRSHIP_CONTROL_STATUS"]
    finally:
        fc.terminate()
        sitl.terminate()
        finish(fc)
        finish(sitl)
        gcs.close()
    assert len(acks) == 1 and acks[0].command == 176 and acks[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert status and status[-1].mode == Mode.STANDBY


@pytest.mark.e2e
def test_sensor_noise_has_the_configured_spread(calm_scenario):
    port = free_port()
    noise = ["0.5", "0.5", "0.5", "0.01", "0.01", "0.01"] + ["0"] * 6
    sitl = start_sitl(port, "--scenario", str(calm_scenario), "--noise", ",".join(noise), "--seed", "3",
                      "--duration", "30")
    gcs = Peer(target=(LOOPBACK, port))
    try:
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        odo = _odometry(gcs.receive(3.0))
    finally:
        sitl.terminate()
        finish(sitl)
        gcs.close()
    x = np.array([o.x for o in odo])
    roll = np.array([math.atan2(2 * (o.q[0] * o.q[1] + o.q[2] * o.q[3]), 1 - 2 * (o.q[1] ** 2 + o.q[2] ** 2))
                     for o in odo])
    assert len(odo) > 200
    assert 0.4 < x.std() < 0.6 and abs(x.mean() - 1970.0) < 0.15
    assert 0.008 < roll.std() < 0.012
    assert np.all(np.array([o.vx for o in odo]) == 0.0)  # no velocity noise configured


@pytest.mark.realtime
def test_a_real_time_sitl_keeps_the_wall_clock_through_a_stall():
    """The process is stopped for 0.3 s (SIGSTOP: a real stall): its simulated time makes the
    missed periods up instead of falling 30 periods behind the controller's mission clock.
    Judged by the vehicle's clock offset, receive time − step · dt, at its least-delayed
    delivery before and after the stall (a late receive by this test only adds delay)."""
    import os
    import signal
    import time

    gcs = Peer()
    sitl = start_sitl(free_port(), "--out", f"udp:{LOOPBACK}:{gcs.port}", "--duration", "60")

    def offset(seconds, after=None):
        states = [m for m in gcs.receive(seconds) if m.get_type() == "AIRSHIP_STATE"
                  and (after is None or m._t_rx >= after)]
        assert states, "no AIRSHIP_STATE on the vehicle's output"
        return min(m._t_rx - m.step * 0.01 for m in states)  # 100 Hz

    try:
        before = offset(0.5)
        os.kill(sitl.pid, signal.SIGSTOP)
        time.sleep(0.3)  # the stall
        os.kill(sitl.pid, signal.SIGCONT)
        resumed = time.monotonic()
        after = offset(0.8, after=resumed + 0.2)  # once it has made the periods up
    finally:
        sitl.terminate()
        finish(sitl)
        gcs.close()
    assert abs(after - before) <= 0.05, (before, after)  # within 5 periods; 30 if it did not catch up
