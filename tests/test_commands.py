"""Commands a ground station sends the service (through the SITL, as over a real autopilot):
arming and disarming with ArduPilot's pre-arm semantics, over real UDP."""

import pytest

from airship_fc.mavlink.enums import Mode
from airship_fc.service.modes import ModeMachine
from tests.mavlink_peer import Peer, finish, mavlink, start_service, summary
from tests.test_parameters import _gcs_via_sitl, _stop

ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.unit
def test_a_disarmed_machine_sends_nothing_in_any_mode_and_arming_restarts_the_law():
    m = ModeMachine(Mode.TRACKING, armed=False)
    assert not m.sends and m.mode == Mode.TRACKING
    m.tracking_started()
    assert [e.name for e in m.arm()] == ["armed"] and m.sends and m.restart  # the law starts afresh
    assert m.arm() == []
    m.period(False)  # stale: failsafe sends (zero wrench, ramped)
    assert m.mode == Mode.FAILSAFE and m.sends
    assert [e.name for e in m.disarm()] == ["disarmed"] and not m.sends
    m.command(Mode.STANDBY)  # in failsafe: where it returns to
    m.arm()
    assert m.sends and m.mode == Mode.FAILSAFE
    m.period(True)  # fresh state again: back to standby, armed, sending nothing
    assert m.mode == Mode.STANDBY and m.armed and not m.sends


def _command(gcs, command, p1, p2=0.0):
    """``command`` to every component of system 1 (the service answers as the autopilot, 1, or
    as a companion, 191, beside a vehicle's own autopilot): its COMMAND_ACK's result."""
    gcs.send(mavlink.MAVLink_command_long_message(1, 0, command, 0, p1, p2, 0, 0, 0, 0, 0))
    got = gcs.receive(5.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == command)
    acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == command]
    assert acks, f"command {command} not answered"
    return acks[-1].result, got


def _gcs_through(vehicle: Peer) -> Peer:
    """A ground station (255/190) whose frames the fake ``vehicle`` routes to the service: it
    sends from the vehicle's socket, as a vehicle forwards a GCS's frames."""
    gcs = Peer(system_id=255, component_id=190, target=vehicle.target)
    gcs.sock.close()
    gcs.sock = vehicle.sock
    return gcs


def _heartbeats(gcs, until):
    """The next heartbeat of the vehicle's autopilot (component 1: the service) satisfying
    ``until``, and every SITL airframe heartbeat (158) heard meanwhile."""
    seen = {1: None, 158: []}
    got = gcs.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and until(m))
    seen[1] = [m for m in got if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and until(m)]
    seen[158] = [m for m in got if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 158]
    return seen, got


@pytest.mark.e2e
def test_a_ground_station_disarms_and_arms_and_the_autopilots_heartbeat_says_so():
    """Through the SITL's output: the service's HEARTBEAT (component 1, the vehicle's autopilot)
    shows armed, disarmed, armed as commanded; the airframe's (158) never shows a mode or arming
    of its own (MAVSDK and QGC take both from component 1)."""
    gcs, sitl, fc = _gcs_via_sitl()
    try:
        hb, _ = _heartbeats(gcs, lambda m: m.base_mode & ARMED)
        assert hb[1][-1].custom_mode == 4 << 16 | 4 << 24  # armed at start, tracking (PX4's AUTO.MISSION)
        result, got = _command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert result == mavlink.MAV_RESULT_ACCEPTED
        hb, _ = _heartbeats(gcs, lambda m: not m.base_mode & ARMED)
        assert hb[1]
        result, got = _command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert result == mavlink.MAV_RESULT_ACCEPTED  # a state, a vehicle, inside the bound: checks pass
        hb, got = _heartbeats(gcs, lambda m: m.base_mode & ARMED)
        airframe = [m for m in got if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 158]
        assert airframe and all((m.autopilot, m.base_mode, m.custom_mode) == (mavlink.MAV_AUTOPILOT_INVALID, 0, 0)
                                for m in airframe)
        result, _ = _command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)  # neither arm nor disarm
        assert result == mavlink.MAV_RESULT_DENIED
    finally:
        rc, out, err = _stop(gcs, sitl, fc)
    s = summary(out)
    assert s["armed"] is True and [e for _, e in s["arming"]] == ["armed", "disarmed", "armed"], (s["arming"], err[-2000:])


@pytest.mark.e2e
def test_arming_without_a_state_fails_with_the_reason_as_prearm_text():
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--disarmed", "--rate", "50")
    try:
        vehicle.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")
        vehicle.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_AIRSHIP, 0, 0, 0, 4, 3))
        gcs = _gcs_through(vehicle)
        result, got = _command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert result == mavlink.MAV_RESULT_FAILED
        texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
        assert "PreArm: no valid state (position fix)" in texts, texts
        # forced (ArduPilot's 21196) it arms anyway, and says so
        result, got = _command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0)
        assert result == mavlink.MAV_RESULT_ACCEPTED
        got += vehicle.receive(2.0, until=lambda m: m.get_type() == "STATUSTEXT" and "armed" in m.text)
        assert any(m.get_type() == "STATUSTEXT" and m.text == "airship_fc: armed (forced)" for m in got)
    finally:
        fc.terminate()
        rc, out, err = finish(fc)
        vehicle.close()
    assert summary(out)["armed"] is True


@pytest.mark.e2e
@pytest.mark.parametrize("forced", [False, True])
def test_a_refused_vehicle_cannot_be_armed_even_forced(forced, tmp_path):
    from airship_fc.mavlink.tlog import read_tlog
    from tests.foreign_logs import no_fix_then_fix
    from tests.test_service import _stream

    path = tmp_path / "copter.tlog"
    no_fix_then_fix(path, fix_at_s=0.5, dropout=None, duration_s=4.0)
    frames = [(t, bytes(m.get_msgbuf())) for t, m in read_tlog(path)]
    vehicle = Peer(system_id=1, component_id=1)
    fc = start_service(vehicle.port, "--rate", "50")
    try:
        got = vehicle.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT")
        _stream(vehicle, frames, got, speed=4.0)
        result, got = _command(_gcs_through(vehicle), mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0,
                               21196.0 if forced else 0.0)
    finally:
        fc.terminate()
        rc, out, err = finish(fc)
        vehicle.close()
    assert result == mavlink.MAV_RESULT_FAILED
    assert summary(out)["armed"] is False


@pytest.mark.unit
def test_a_disarmed_machine_does_not_enter_failsafe():
    m = ModeMachine(Mode.TRACKING, armed=False, lockstep=True, failsafe_periods=2)
    assert m.period(False) == [] and m.mode == Mode.TRACKING
    assert m.state_rejected() == [] and m.state_rejected() == [] and m.mode == Mode.TRACKING
    m.arm()
    assert [e.name for e in m.period(False)] == ["failsafe_enter"]


@pytest.mark.unit
def test_arming_checks_refuse_a_vehicle_far_from_the_reference_and_pass_one_near_it():
    """Issue 12: a vehicle at home was sent the paper's absolute rose (2.8 km off, 19 km up)."""
    import time

    import numpy as np

    from airship_fc.mavlink.state import VehicleState
    from airship_fc.scenario import paper_scenario
    from airship_fc.service.arming import ARM_MAX_BOUNDS
    from airship_fc.service.config import ServiceConfig
    from airship_fc.service.service import ControlService

    svc = ControlService(ServiceConfig(lockstep=True), paper_scenario())  # no state rate to learn
    svc.link.heard.set()
    start = svc.controller.reference.evaluate(0.0)[0]

    def state(y):
        return VehicleState(y=np.asarray(y, float), x=np.zeros(6), source="AIRSHIP_STATE", time_s=0.0,
                            received_s=time.monotonic())

    assert svc.arming.failures(state(start + [30.0, -50.0, 70.0, 0, 0, 0])) == []  # the paper's own start
    w0 = np.asarray(svc.controller.base_bound.initial)
    just_inside = start.copy()
    just_inside[:3] += 0.99 * ARM_MAX_BOUNDS * w0[:3]
    assert svc.arming.failures(state(just_inside)) == []
    home = state(np.zeros(6))
    why = svc.arming.failures(home)
    assert len(why) == 1 and "from the reference" in why[0] and "m from the reference" in why[0], why


@pytest.mark.unit
def test_arming_checks_that_the_reference_fits_the_actuators_left():
    """Issue 12's bound feasibility at arming: the scenario's reference walked by inverse
    dynamics against the actuators — fits with all of them; with the main propellers failed
    it does not, and arming is refused saying so."""
    import time

    import numpy as np

    from airship_fc.mavlink.state import VehicleState
    from airship_fc.scenario import load_scenario
    from airship_fc.service.config import ServiceConfig
    from airship_fc.service.service import ControlService

    svc = ControlService(ServiceConfig(lockstep=True), load_scenario("airship_fc/data/stratosphere_wind.toml"))
    svc.link.heard.set()
    at_start = VehicleState(y=svc.controller.reference.evaluate(0.0)[0], x=np.zeros(6), source="AIRSHIP_STATE",
                            time_s=0.0, received_s=time.monotonic())
    assert svc.arming.failures(at_start) == []
    fit = svc.reference_fit.result()
    assert fit.feasible and svc.reference_fit.result() is fit  # computed once, not every period
    for name in ("port", "starboard", "stern"):
        svc.controller.actuation.failed[name] = "lost"
        idx = svc.controller.actuation.actuators.command_index(name)
        svc.controller.actuation.predicted.positions[idx] = 0.0
    assert svc.arming.failures(at_start) == ["reference needs more than the actuators give"]
