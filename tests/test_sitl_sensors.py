"""The SITL with sensors, measured from its MAVLink output, and the service estimating its
state from them: rates and latencies of every output stream (by lockstep step), the outputs
equal to the sensor model's (so the white noise has the specified spread), the truth only when
asked for, and the lockstep flight over MAVLink bit-identical to the in-process one."""

import json
import math

import numpy as np
import pytest

from airship_fc.scenario import load_scenario
from airship_fc.simulation import simulate
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start, start_sitl

SCENARIO = "airship_fc/data/stratosphere_wind.toml"
STEPS = 1500  # 15 s


def _fly_lockstep_with_a_peer(streams: str):
    """The SITL in lockstep, answered by a plain pymavlink peer with zero wrench: per step, the
    messages that came with it (everything received since the previous AIRSHIP_SIM_STEP)."""
    port = free_port()
    sitl = start_sitl(port, "--scenario", SCENARIO, "--lockstep", "--streams", streams,
                      "--duration", str(STEPS / 100))
    peer = Peer(system_id=1, component_id=191, target=(LOOPBACK, port))
    steps, pending = {}, []
    try:
        peer.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        while len(steps) < STEPS:
            msgs = peer.receive(10.0, until=lambda m: m.get_type() == "AIRSHIP_SIM_STEP")
            assert msgs, f"the SITL stopped stepping after {len(steps)} steps"
            pending += msgs
            if msgs[-1].get_type() != "AIRSHIP_SIM_STEP":
                continue
            tick = msgs[-1]
            steps[tick.step] = pending
            pending = []
            peer.send(mavlink.MAVLink_airship_wrench_setpoint_message(0, tick.step, 1, 1, 12, 0x3F, [0.0] * 3,
                                                                      [0.0] * 3))
    finally:
        rc, _, err = finish(sitl)
        peer.close()
    assert rc == 0, err
    return steps


@pytest.fixture(scope="module")
def lockstep_outputs():
    return _fly_lockstep_with_a_peer("sensors,sys_status,airship_state")


@pytest.mark.e2e
def test_each_output_stream_has_its_rate_and_latency(lockstep_outputs):
    """ATTITUDE (the AHRS) every 20 ms, 20 ms late; LOCAL_POSITION_NED (the GNSS) every 200 ms,
    120 ms late (as the airframe under a flight controller: no GLOBAL_POSITION_INT, the flight
    controller's is the vehicle's); AIRSHIP_SIM_STEP counts the outputs of its step."""
    for name, every_ms, late_steps in (("ATTITUDE", 20, 2), ("LOCAL_POSITION_NED", 200, 12)):
        got = [(k, m.time_boot_ms) for k, msgs in lockstep_outputs.items() for m in msgs if m.get_type() == name]
        stamps = np.array([t for _, t in got])
        assert np.all(np.diff(stamps) == every_ms), name
        assert all(k - t // 10 == late_steps for k, t in got), name
    for k, msgs in lockstep_outputs.items():
        names = [m.get_type() for m in msgs]
        outputs = names.count("ATTITUDE") + names.count("LOCAL_POSITION_NED")
        assert msgs[-1].outputs == outputs
        assert "GLOBAL_POSITION_INT" not in names
        assert names.count("AIRSHIP_STATE") == 1  # asked for: the truth, once per step
        assert "ODOMETRY" not in names  # the truth streams are replaced


@pytest.mark.e2e
def test_the_outputs_are_the_sensor_models_and_their_noise_has_the_specified_spread(lockstep_outputs):
    """Replaying the scenario's seeded sensor model on the truth the SITL reported gives the
    very outputs it sent; the error's white part (from consecutive differences, where the slow
    bias cancels) has the data-sheet spread."""
    sc = load_scenario(SCENARIO)
    suite = sc.sensors.suite(sc.control_dt)
    truth = {}
    sent = []
    for k in sorted(lockstep_outputs):
        for m in lockstep_outputs[k]:
            if m.get_type() == "AIRSHIP_STATE":
                truth[k] = np.array(list(m.position_ned) + list(m.attitude) + list(m.velocity_frd) + list(m.rates_frd))
            elif m.get_type() == "ATTITUDE":
                sent.append(("ahrs", m.time_boot_ms, (m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed)))
            elif m.get_type() == "LOCAL_POSITION_NED":
                sent.append(("gnss", m.time_boot_ms, (m.x, m.y, m.z, m.vx, m.vy, m.vz)))
    model = [tuple(o) for k in sorted(truth) for o in suite.sample(k, truth[k])]
    n = len(sent)
    assert n > 800 and model[:n] == sent
    ahrs = np.array([v for kind, t, v in sent if kind == "ahrs"])
    att_truth = np.array([np.concatenate([truth[t // 10][3:6], truth[t // 10][9:]]) for kind, t, _ in sent
                          if kind == "ahrs"])
    err = ahrs - att_truth
    err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    white = np.diff(err, axis=0).std(axis=0) / math.sqrt(2)
    spec = sc.sensors.ahrs
    np.testing.assert_allclose(white, list(spec.attitude_white_std_rad) + list(spec.rate_white_std_rad_s), rtol=0.12)


@pytest.mark.e2e
def test_without_asking_there_is_no_truth_on_the_wire():
    steps = _fly_lockstep_with_a_peer("sensors,sys_status")
    names = {m.get_type() for msgs in steps.values() for m in msgs}
    assert {"ATTITUDE", "LOCAL_POSITION_NED", "AIRSHIP_SIM_STEP"} <= names
    assert not names & {"AIRSHIP_STATE", "ODOMETRY"}


@pytest.mark.e2e
def test_lockstep_over_mavlink_with_wind_and_sensors_is_bit_identical_to_the_in_process_run(tmp_path):
    """The service estimating its state from the SITL's sensor outputs, in lockstep: the same
    wrenches and the same estimates, to the bit, as simulate() with the same scenario."""
    rc, out, err = finish(start(["airship_fc.cli", "run", "--sitl", "--lockstep", "--no-telemetry", "--connect",
                                 f"udpout:{LOOPBACK}:{free_port()}", "--scenario", SCENARIO, "--duration", "5",
                                 "--record", str(tmp_path / "rec.npz")]))
    assert rc == 0, err
    r = np.load(tmp_path / "rec.npz")
    ref = simulate(load_scenario(SCENARIO), duration_s=5.0)
    first = int(r["step"][0])
    assert first == 12 and np.all(ref.wrench[:first] == 0)  # no state before the first GNSS output
    # with actuators: the same commands (the truth's wrench is the actuators', not the service's)
    np.testing.assert_array_equal(r["commands"], ref.commands[first:])
    np.testing.assert_array_equal(r["y"], ref.y_est[first:])
    np.testing.assert_array_equal(r["x"], ref.x_est[first:])
    summary = json.loads(out)
    assert summary["state_source"] == "estimator" and summary["estimator"]["late_measurements"] == 0
    assert summary["estimator"].get("duplicate", 0) == 0 and summary["steps"] == 500


@pytest.mark.realtime
def test_a_real_time_service_flies_on_its_estimate(tmp_path):
    """Real time: the service maps the vehicle's stamps onto its clock, starts its periods with
    the first estimate (no stale-state failsafe at takeover) and tracks inside the bounds."""
    rc, out, err = finish(start(["airship_fc.cli", "run", "--sitl", "--no-telemetry", "--connect",
                                 f"udpout:{LOOPBACK}:{free_port()}", "--scenario", SCENARIO, "--duration", "6",
                                 "--record", str(tmp_path / "rec.npz")]))
    assert rc == 0, err
    s = json.loads(out)
    assert s["state_source"] == "estimator"
    # it ends tracking; on a starved machine a late state may have sent it to the stale-state
    # failsafe, which is right then — never any other failsafe
    assert s["mode"] == "tracking" or all("stale" in e for e in s["failsafe_events"]), s
    assert s["estimator"]["outputs_ahrs"] > 200 and s["estimator"]["outputs_gnss"] > 20
    r = np.load(tmp_path / "rec.npz")
    # not at takeover: a stale failsafe (allowed above on a starved machine) comes after the law
    # has run, never at the first periods
    first_law_step = int(r["step"][0])
    assert all(step is not None and step > first_law_step for step in s["failsafe_event_steps"]), (s["failsafe_event_steps"], first_law_step)
    assert (np.abs(r["e1"]) / r["varpi"]).max() < 1.0


@pytest.mark.e2e
@pytest.mark.parametrize("args, message", [
    (["--streams", "odometry"], "unknown stream 'odometry' with the scenario's [sensors]"),
    (["--noise", ",".join(["0.1"] * 12)], "use one of them"),
])
def test_the_sitl_refuses_truth_streams_or_extra_noise_with_sensors(args, message):
    rc, _, err = finish(start(["sitl", "--listen", f"udpin:{LOOPBACK}:{free_port()}", "--scenario", SCENARIO,
                               *args]))
    assert rc != 0 and message in err, err


@pytest.mark.e2e
def test_demo_and_reproduce_accept_the_realistic_scenario_and_judge_the_truth(tmp_path):
    """`airship-fc demo` merges the service's estimates with the SITL's truth (judged against
    the truth, the estimates kept); `reproduce` flies every law on it with the truth-vs-estimate
    figure and report rows."""
    from airship_fc.demo import run_demo
    from airship_fc.simulation import SimulationResult
    from tests.mavlink_peer import zenoh_endpoint

    run_demo(tmp_path / "demo", 8.0, "ftss", None, quiet=True, scenario=SCENARIO, zenoh_listen=zenoh_endpoint())
    out = tmp_path / "demo"
    r = SimulationResult.load_npz(out / "timeseries.npz")
    # one per-step record (the working files it was merged from are gone) beside the MCAP log
    assert {p.name for p in out.iterdir() if p.suffix in (".npz", ".mcap") or p.name.startswith(".")} == \
        {"timeseries.npz", "flight.mcap"}
    assert r.y_est is not None and r.y_est.shape == r.y.shape and not np.array_equal(r.y, r.y_est)
    assert np.abs(r.y[:, :3] - r.y_est[:, :3]).max() < 5.0  # estimates of the same flight (merge: tests/test_demo.py)
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())["ftss"]
    assert metrics["judged_against"] == "truth" and metrics["bound_violations"] == 0 and "estimate" in metrics
    rc, out, err = finish(start(["airship_fc.cli", "reproduce", "--scenario", SCENARIO, "--duration", "10",
                                 "--out", str(tmp_path / "rep"), "--quiet"]))
    assert rc == 0, err
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert set(m) == {"ftss", "ft", "sm"} and all("estimate" in v and v["observer"] == "accel-free" for v in m.values())
    assert (tmp_path / "rep" / "fig17_truth_estimate_increments.png").stat().st_size > 10_000
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "the estimate's view: max normalized error" in report and "control increment RMS ΔMz" in report
