"""Who may command: MAVLink 2 signing with a key file, and the list of command sources.
Real processes, real UDP on loopback; the attacker is a plain pymavlink peer."""

import os
import re

import pytest

from airship_fc.errors import ConfigError
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.signing import TELEMETRY_IDS, enable_signing, load_key
from airship_fc.telemetry.zenoh_bus import open_session, subscribe
from tests.mavlink_peer import (
    LOOPBACK,
    Peer,
    finish,
    free_port,
    mavlink,
    start_service,
    start_sitl,
    summary,
    wait_ready,
    wait_until,
    zenoh_endpoint,
)


def _key_file(tmp_path, text="correct horse battery staple", mode=0o600, name="key"):
    p = tmp_path / name
    p.write_text(text)
    os.chmod(p, mode)
    return p


@pytest.mark.unit
def test_key_file_forms_and_loose_permissions(tmp_path):
    import hashlib

    assert load_key(_key_file(tmp_path)) == hashlib.sha256(b"correct horse battery staple").digest()
    assert load_key(_key_file(tmp_path, "ab" * 32, name="hex")) == bytes([0xAB] * 32)
    raw = tmp_path / "raw"
    raw.write_bytes(bytes(range(32)))
    os.chmod(raw, 0o400)
    assert load_key(raw) == bytes(range(32))
    with pytest.raises(ConfigError, match="readable by others.*chmod 600"):
        load_key(_key_file(tmp_path, mode=0o644, name="loose"))
    with pytest.raises(ConfigError, match="empty"):
        load_key(_key_file(tmp_path, "  \n", name="empty"))
    with pytest.raises(ConfigError, match="not found"):
        load_key(tmp_path / "missing")


@pytest.mark.unit
def test_only_telemetry_may_arrive_unsigned():
    for name in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE", "PARAM_SET", "SETUP_SIGNING", "AIRSHIP_WRENCH_SETPOINT"):
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") not in TELEMETRY_IDS
    for name in ("HEARTBEAT", "RADIO_STATUS", "ODOMETRY", "ATTITUDE", "AIRSHIP_STATE"):
        assert getattr(mavlink, f"MAVLINK_MSG_ID_{name}") in TELEMETRY_IDS


@pytest.mark.e2e
def test_a_signed_vehicle_flies_with_the_key_and_refuses_setpoints_without_it(tmp_path):
    key = _key_file(tmp_path)
    port = free_port()
    sitl = start_sitl(port, "--lockstep", "--duration", "5", "--signing-key", str(key))
    rc, out, err = finish(start_service(port, "--lockstep", "--duration", "5", "--no-telemetry",
                                        "--signing-key", str(key)))
    assert rc == 0, err
    s = summary(out)
    _, _, sitl_err = finish(sitl)
    assert s["steps"] == 500 and "setpoints applied 500" in sitl_err
    assert s["signing"]["good_signatures"] >= 500 and s["signing"]["rejected"] == 0
    # the same vehicle, a service without the key: every setpoint refused, the vehicle never moves on
    port = free_port()
    sitl = start_sitl(port, "--duration", "30", "--signing-key", str(key))
    rc, out, err = finish(start_service(port, "--duration", "2", "--no-telemetry"))
    sitl.terminate()
    _, _, sitl_err = finish(sitl)
    assert rc == 0, err
    assert "setpoints applied 0" in sitl_err
    refused = int(re.search(r"'bad_signature': (\d+)", sitl_err).group(1))
    assert refused >= 150  # ~200 setpoints in 2 s at 100 Hz, all refused
    assert re.search(r"'rejected': (\d+)", sitl_err).group(1) == str(refused)


@pytest.mark.e2e
def test_commands_need_a_good_signature_and_a_listed_source(tmp_path):
    key = _key_file(tmp_path)
    port, gcs_port = free_port(), free_port()
    sitl = start_sitl(port, "--duration", "60", "--out", f"udp:{LOOPBACK}:{gcs_port}")  # a vehicle that does not sign
    fc = start_service(port, "--duration", "9", "--signing-key", str(key), "--command-source", "255/190",
                       "--no-telemetry")
    gcs = Peer(system_id=255, component_id=190, port=gcs_port)
    heard = gcs.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
    assert heard and heard[-1].get_srcComponent() == 1
    assert heard[-1]._header.incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED, "the service signs what it sends"
    gcs.target = (LOOPBACK, port)  # through the vehicle, which routes it to the service

    def try_mode(peer, mode, wait_s=0.6):
        peer.target = (LOOPBACK, port)
        peer.send(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0))
        acks = gcs.receive(wait_s, until=lambda m: m.get_type() == "COMMAND_ACK")
        return [m for m in acks if m.get_type() == "COMMAND_ACK"]

    assert try_mode(gcs, Mode.STANDBY) == []  # unsigned: refused, not answered
    enable_signing(gcs.mav, b"\x01" * 32)
    assert try_mode(gcs, Mode.STANDBY) == []  # signed with another key: refused
    enable_signing(gcs.mav, load_key(key))
    stranger = Peer(system_id=42, component_id=190)
    enable_signing(stranger.mav, load_key(key))
    denied = try_mode(stranger, Mode.STANDBY, wait_s=3.0)  # good signature, but system 42 may not command:
    assert denied and (denied[-1].result, denied[-1].target_system) == (mavlink.MAV_RESULT_DENIED, 42)  # told so
    acks = try_mode(gcs, Mode.STANDBY, wait_s=3.0)  # good signature from the listed source
    assert acks and acks[-1].result == mavlink.MAV_RESULT_ACCEPTED
    rc, out, err = finish(fc)
    sitl.terminate()
    finish(sitl)
    gcs.close()
    stranger.close()
    assert rc == 0, err
    s = summary(out)
    assert s["mode"] == "standby"  # only the good command took effect
    assert s["rejected_by_reason"]["bad_signature"] == 2
    assert s["rejected_by_reason"]["command_from_unlisted_source"] == 1
    assert s["signing"]["rejected"] == 2 and s["signing"]["bad_signatures"] == 1
    # the vehicle's unsigned telemetry was still used: the service flew until the mode change
    assert s["signing"]["unsigned_accepted"] > 100 and s["state_source"] == "AIRSHIP_STATE"
    print(f"signing: service counters {s['signing']}; rejected by reason {s['rejected_by_reason']}")


@pytest.mark.e2e
def test_nothing_received_over_zenoh_reaches_the_vehicle(tmp_path):
    """A Zenoh peer publishing commands of every plausible shape on the vehicle's key space
    changes nothing: the service only publishes there."""
    import json

    endpoint = zenoh_endpoint()
    port = free_port()
    sitl = start_sitl(port, "--duration", "60")
    fc = start_service(port, "--duration", "5", "--zenoh-listen", endpoint)
    wait_ready(fc, "open on")
    session = open_session("peer", (), [endpoint])
    heard = []
    sub = subscribe(session, "airship/1/*", lambda key, data, t: heard.append(key))
    try:
        wait_until(lambda: heard, "telemetry of the service (the peer is connected)")
        for k in ("airship/1/command", "airship/1/mode", "airship/1/status", "airship/1/wrench", "airship/**"):
            for payload in ({"mode": "standby"}, {"command": 176, "param2": 0}, {"force_frd_n": [1e9, 0, 0]}):
                session.put(k, json.dumps(payload).encode())
        rc, out, err = finish(fc)
    finally:
        sub.undeclare()
        session.close()
        sitl.terminate()
        finish(sitl)
    assert rc == 0, err
    s = summary(out)
    assert s["mode"] == "tracking" and not s["failsafe_events"]
