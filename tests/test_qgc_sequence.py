"""QGroundControl's connection sequence, as QGC runs it, replayed against the SITL and the service
(real processes, real UDP on 127.0.0.1): what a vehicle must answer for QGC not to stall at any
step. Written from QGC's sources (mavlink/qgroundcontrol: src/Vehicle/InitialConnectStateMachine.cc,
StandardModes.cc, src/FactSystem/ParameterManager.cc, src/MissionManager/PlanManager.cc,
src/Vehicle/VehicleLinkManager / MultiVehicleManager.cc): QGC is system 255, component 190,
MAVLink 2; it creates the vehicle from a HEARTBEAT of component 1 and addresses component 1
(parameters: component 0, all); every answer must come from component 1, a COMMAND_ACK to
255/190. A step QGC cannot use is skipped at once on COMMAND_ACK UNSUPPORTED; no answer costs it
3 x 3 s per try."""

import pytest

from tests.mavlink_peer import LOOPBACK, Peer, free_port, mavlink, start_service, start_sitl, stop_flight

pytestmark = pytest.mark.e2e

QGC = (255, 190)
VEHICLE = (1, 1)
ANSWER_S = 1.0  # QGC waits 1 s for a requested message after its ACK (RequestMessageState)


class Qgc(Peer):
    """The ground station: sends as QGC does and reads what the vehicle answers."""

    def __init__(self):
        super().__init__(*QGC)

    def heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                    mavlink.MAV_MODE_MANUAL_ARMED, 0, mavlink.MAV_STATE_ACTIVE, 3))

    def request_message(self, message_id: int, p2: float = 0.0, wait: str | None = None):
        """MAV_CMD_REQUEST_MESSAGE to 1:1: (the ACK's result, the requested message or None)."""
        self.send(mavlink.MAVLink_command_long_message(*VEHICLE, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, message_id, p2,
                                                       0, 0, 0, 0, 0))
        got = self.receive(3.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == 512)
        ack = next((m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 512), None)
        assert ack is not None, f"no COMMAND_ACK to REQUEST_MESSAGE {message_id} within QGC's 3 s"
        assert from_vehicle(ack) and (ack.target_system, ack.target_component) == QGC
        if wait is None:
            return ack.result, None
        got += self.receive(ANSWER_S, until=lambda m: m.get_type() == wait)
        return ack.result, next((m for m in reversed(got) if m.get_type() == wait and from_vehicle(m)), None)


def from_vehicle(m) -> bool:
    return (m.get_srcSystem(), m.get_srcComponent()) == VEHICLE


def test_qgroundcontrols_initial_connect_runs_through_every_step_without_a_timeout():
    """Step by step (docs/decisions.md §30): the vehicle's HEARTBEAT from component 1; AUTOPILOT_VERSION
    after its ACK (MAVLink 2, MISSION_INT, bytewise parameters; no fence or rally, so QGC asks for
    neither); AVAILABLE_MODES one index at a time to number_modes; component metadata and
    information UNSUPPORTED at once; the whole parameter list from component 1 (indices 0..N-1,
    one count), a missing index answered by index; the mission list (none: count 0, then QGC's
    ACK); after connecting, gimbal information UNSUPPORTED and an arming command answered by
    component 1."""
    qgc, port = Qgc(), free_port()
    sitl = start_sitl(port, "--out", f"udp:{LOOPBACK}:{qgc.port}", "--duration", "60")
    fc = start_service(port, "--duration", "40", "--no-telemetry")
    try:
        # 0-1: the vehicle QGC creates: a HEARTBEAT of component 1, an airship, generic autopilot
        got = qgc.receive(15.0, until=lambda m: m.get_type() == "HEARTBEAT" and from_vehicle(m))
        hb = got[-1]
        assert from_vehicle(hb) and hb.type == mavlink.MAV_TYPE_AIRSHIP and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        assert hb.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2  # MAVLink 2 from the first frame
        qgc.heartbeat()
        # 2: AUTOPILOT_VERSION
        result, version = qgc.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, wait="AUTOPILOT_VERSION")
        assert result == mavlink.MAV_RESULT_ACCEPTED and version is not None
        caps = version.capabilities
        for bit in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE):
            assert caps & bit, bit
        assert not caps & (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        # 3: standard modes, index 1 first, then one by one until mode_index == number_modes
        modes, index = [], 1
        while True:
            result, mode = qgc.request_message(mavlink.MAVLINK_MSG_ID_AVAILABLE_MODES, index, wait="AVAILABLE_MODES")
            assert result == mavlink.MAV_RESULT_ACCEPTED and mode is not None and mode.mode_index == index
            modes.append(mode)
            if mode.mode_index >= mode.number_modes:
                break
            index += 1
        assert {m.number_modes for m in modes} == {len(modes)} and all(m.mode_name for m in modes)
        assert hb.custom_mode in {m.custom_mode for m in modes}  # the heartbeat's mode has a name
        # 4: component metadata and information: not served, skipped at once
        for mid in (397, 395):  # COMPONENT_METADATA, COMPONENT_INFORMATION (common.xml; newer than the dialect)
            assert qgc.request_message(mid)[0] == mavlink.MAV_RESULT_UNSUPPORTED, mid
        # 5: every parameter, to component 0 (all); complete when every index 0..N-1 came from 1
        qgc.send(mavlink.MAVLink_param_request_list_message(1, 0))
        values: dict = {}
        counts = set()

        def complete(m) -> bool:
            if m.get_type() == "PARAM_VALUE" and from_vehicle(m):
                values[m.param_index] = m
                counts.add(m.param_count)
            return bool(counts) and len(values) == max(counts)

        qgc.receive(10.0, until=complete)
        assert len(counts) == 1, counts
        n = counts.pop()
        assert sorted(values) == list(range(n)) and n > 90
        # a missing index (QGC re-reads by index after 3 s of silence): the PARAM_VALUE of that index
        qgc.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", 7))
        got = qgc.receive(3.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == 7)
        again = [m for m in got if m.get_type() == "PARAM_VALUE" and from_vehicle(m)]
        assert again and again[-1].param_id == values[7].param_id and again[-1].param_value == values[7].param_value
        # 6: the mission: none on the vehicle, count 0; QGC acknowledges
        qgc.send(mavlink.MAVLink_mission_request_list_message(1, 1, mavlink.MAV_MISSION_TYPE_MISSION))
        got = qgc.receive(3.0, until=lambda m: m.get_type() == "MISSION_COUNT")
        count = next((m for m in got if m.get_type() == "MISSION_COUNT" and from_vehicle(m)), None)
        assert count is not None and (count.count, count.mission_type) == (0, mavlink.MAV_MISSION_TYPE_MISSION)
        assert (count.target_system, count.target_component) == QGC
        qgc.send(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION))
        # 9: after connecting: gimbal manager information UNSUPPORTED; a command answered by 1 to 255/190
        assert qgc.request_message(mavlink.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION)[0] == \
            mavlink.MAV_RESULT_UNSUPPORTED
        qgc.send(mavlink.MAVLink_command_long_message(*VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0,
                                                      0, 0))
        got = qgc.receive(3.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == 400)
        ack = next(m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 400)
        assert from_vehicle(ack) and ack.result == mavlink.MAV_RESULT_ACCEPTED and (ack.target_system,
                                                                                     ack.target_component) == QGC
    finally:
        qgc.close()
        rc, out, err = stop_flight(fc, sitl)
    assert rc == 0, err[-2000:]
