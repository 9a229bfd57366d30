"""Zenoh telemetry, the ground station, logs, replay and plots — real sessions on loopback,
real processes."""

import json
import math
import os
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from scipy.stats import theilslopes

from airship_fc.analysis.flightlog import load_flight
from airship_fc.errors import LinkError
from airship_fc.mavlink.enums import Mode
from airship_fc.mavlink.tlog import read_tlog
from airship_fc.telemetry.jsonl import TelemetryLogError
from airship_fc.telemetry.mcap_read import LogReader, read_samples
from airship_fc.telemetry.zenoh_bus import open_session, subscribe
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
    wait_ready,
    zenoh_endpoint,
)
from tests.test_mavlink_state import ARDUPILOT_LOG

# The documented schema (docs/telemetry.md), written out here on purpose: this test is a
# subscriber that knows only the documentation, not the code.
COMMON = {"schema", "topic", "vehicle_id", "seq", "step", "t_s", "wall_time_unix_s"}
DOCUMENTED = {
    "state": {"position_ned_m", "attitude_rad", "velocity_frd_m_s", "rates_frd_rad_s", "source"},
    "reference": {"position_ned_m", "attitude_rad", "velocity_ned_m_s", "attitude_rate_rad_s"},
    "errors": {"position_error_ned_m", "attitude_error_rad", "position_bound_m", "attitude_bound_rad",
               "normalized_error", "normalized_error_max", "violation"},
    "observer": {"observer", "disturbance_force_frd_n", "disturbance_torque_frd_n_m"},
    "wrench": {"force_frd_n", "torque_frd_n_m", "valid_mask", "saturated_axes"},
    "status": {"mode", "failsafe_flags", "law", "observer", "lockstep", "control_rate_hz", "periods", "overruns",
               "period_jitter_p99_ms", "compute_p99_ms", "state_source", "state_age_s", "frames_received",
               "frames_rejected", "frames_rejected_by_reason", "saturated_periods", "telemetry_published",
               "telemetry_dropped"},
    "events": {"event", "detail"},
}


class Listener:
    """A plain Zenoh subscriber on airship/*/* that only collects what it hears. It connects to
    ``endpoint`` (a peer listening there already), or with ``listen=True`` listens there itself
    (for a publisher that connects to it later: no connect back-off to wait out)."""

    def __init__(self, endpoint, delay_s=0.0, listen=False):
        self.session = open_session("peer", [endpoint] if listen else (), () if listen else [endpoint])
        self.samples = []
        self.delay_s = delay_s
        self.sub = subscribe(self.session, "airship/*/*", self._on)

    def _on(self, key, data, t_rx):
        self.samples.append((key, json.loads(data), t_rx))
        if self.delay_s:
            time.sleep(self.delay_s)  # a stalled ground station

    def wait_for(self, n, what="samples", where=lambda p: True, timeout_s=20.0):
        """Block until ``n`` samples satisfying ``where`` have arrived; return them."""
        end = time.monotonic() + timeout_s
        while True:
            got = [p for _, p, _ in self.samples if where(p)]
            if len(got) >= n:
                return got
            assert time.monotonic() < end, f"only {len(got)} of {n} {what} heard within {timeout_s} s"
            time.sleep(0.01)

    def close(self):
        self.sub.undeclare()
        self.session.close()


def _flight(tmp_path, seconds, endpoint, extra=(), listener_delay=None, gcs_commands=False):
    """SITL + service in real time for ``seconds``; optionally a listener and mode commands."""
    port, gcs_port = free_port(), free_port()
    sitl = start_sitl(port, "--duration", "120", "--out", f"udp:{LOOPBACK}:{gcs_port}")
    fc = start_service(port, "--zenoh-listen", endpoint, "--duration", str(seconds), "--tlog",
                       str(tmp_path / "f.tlog"), "--telemetry-log", str(tmp_path / "t.mcap"), *extra)
    # Connect once the service listens: Zenoh retries a refused connect with a growing back-off
    # (1, 2, 4 s), which could outlast a short flight.
    wait_ready(fc, "open on")
    listener = Listener(endpoint, listener_delay) if listener_delay is not None else None
    gcs = Peer(system_id=255, port=gcs_port)
    if gcs_commands:
        heard = gcs.receive(10.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
        assert heard and heard[-1].get_type() == "HEARTBEAT", "no heartbeat from the service"
        gcs.target = (LOOPBACK, port)
        # Zenoh delivers only to subscribers already connected: wait until the listener hears the
        # service before making events (the connection takes a few hundred ms to come up).
        if listener is not None:
            listener.wait_for(1, "samples of the service")
        for mode in (Mode.STANDBY, Mode.TRACKING):  # each command is answered before the next
            gcs.send(mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, mode, 0, 0, 0, 0, 0))
            acks = gcs.receive(3.0, until=lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176)
            assert acks and acks[-1].get_type() == "COMMAND_ACK", f"mode {mode} not acknowledged"
        if listener is not None:  # the events of both commands have reached the listener
            listener.wait_for(2, "mode_change events", lambda p: p.get("event") == "mode_change")
    rc, out, err = finish(fc)
    sitl.terminate()
    finish(sitl)
    gcs.close()
    if listener is not None:
        listener.close()
    assert rc == 0, err
    return summary(out), listener


@pytest.mark.e2e
def test_a_subscriber_knowing_only_the_docs_receives_every_topic(tmp_path):
    endpoint = zenoh_endpoint()
    s, listener = _flight(tmp_path, 8.0, endpoint, listener_delay=0.0, gcs_commands=True)
    by_topic = {}
    for key, p, _ in listener.samples:
        assert key == f"airship/1/{p['topic']}"
        assert p["schema"] == "airship_fc.telemetry/1"
        assert COMMON | DOCUMENTED[p["topic"]] <= set(p), (p["topic"], set(p))
        by_topic.setdefault(p["topic"], []).append(p)
    assert set(by_topic) == set(DOCUMENTED)
    for topic, ps in by_topic.items():  # seq counts up per topic, nothing reordered
        assert [p["seq"] for p in ps] == list(range(ps[0]["seq"], ps[0]["seq"] + len(ps))), topic
    st = by_topic["state"][0]
    assert abs(st["position_ned_m"][2] + 18930) < 100 and all(abs(a) < math.pi for a in st["attitude_rad"])
    for e in by_topic["errors"]:  # units consistent: |e| / bound recomputes the normalized error
        bound = np.array(e["position_bound_m"] + e["attitude_bound_rad"])
        ne = np.abs(e["position_error_ned_m"] + e["attitude_error_rad"]) / bound
        # schema.RESOLUTION: the errors to 5 significant digits, the bounds to 1e-3 m and 1e-6 rad,
        # the normalized error to 1e-4
        quantum = np.repeat([1e-3, 1e-6], 3)
        assert np.all(np.abs(ne - e["normalized_error"]) <= 0.5e-4 + 5e-5 * ne + quantum * ne / bound), e
    assert {"mode_change"} <= {e["event"] for e in by_topic["events"]}
    assert s["telemetry"]["dropped"] == 0
    # the telemetry log holds the same samples as the stream
    logged = [(k, p) for k, p in read_samples(tmp_path / "t.mcap")]
    heard = {(k, p["seq"]) for k, p, _ in listener.samples}
    assert heard <= {(k, p["seq"]) for k, p in logged}
    # and the tlog is readable by pymavlink and holds the setpoints that were sent
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    from airship_fc.mavlink import airship_dialect

    mavutil.mavlink = airship_dialect
    log = mavutil.mavlink_connection(str(tmp_path / "f.tlog"))
    n = 0
    while log.recv_match(type="AIRSHIP_WRENCH_SETPOINT") is not None:
        n += 1
    assert n > 200


@pytest.mark.realtime
def test_a_stalled_subscriber_does_not_change_the_control_loop(tmp_path):
    endpoint = zenoh_endpoint()
    free, _ = _flight(tmp_path, 4.0, endpoint)
    stalled, listener = _flight(tmp_path, 4.0, endpoint, listener_delay=0.2)
    taken = len(listener.samples)
    assert taken < 0.2 * stalled["telemetry"]["published"]  # it really was stalled
    # A blocking hand-off would cost ~20 overruns (200 ms at 100 Hz) per sample the stalled
    # subscriber takes, and a p99 period jitter of ~200 ms. The bounds below are a quarter and a
    # tenth of that: far from what blocking does, and from what a loaded 2-core machine adds to
    # a real-time run (a CI run beside other work measured 9 overruns more than the free run).
    assert stalled["overruns"] <= free["overruns"] + max(5, 0.25 * 20 * taken), (stalled["overruns"], taken)
    assert stalled["period_jitter"]["p99_ms"] < max(3 * free["period_jitter"]["p99_ms"], 20.0)


@pytest.mark.e2e
def test_gcs_json_against_a_running_service_prints_valid_samples_and_records_them(tmp_path):
    endpoint = zenoh_endpoint()
    port = free_port()
    sitl = start_sitl(port, "--duration", "120")
    fc = start_service(port, "--zenoh-listen", endpoint, "--duration", "60")
    wait_ready(fc, "open on")  # the ground station connects to a listening service: no back-off
    rc, out, err = finish(start(["tools.gcs", "--json", "--connect", endpoint, "--count", "150", "--duration", "50",
                                 "--record", str(tmp_path / "seen.mcap")]))
    fc.terminate()
    finish(fc)
    sitl.terminate()
    finish(sitl)
    assert rc == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) > 100
    for rec in lines:
        p = rec["payload"]
        assert COMMON | DOCUMENTED[p["topic"]] <= set(p)
    # what it printed is what it recorded, stamped with when it heard each sample
    recorded = list(LogReader.open(tmp_path / "seen.mcap").telemetry())
    assert [(k, p) for k, p, _ in recorded] == [(r["key"], r["payload"]) for r in lines]
    assert [t for _, _, t in recorded] == [int(r["rx_unix_s"] * 1e9) for r in lines]


@pytest.mark.e2e
def test_gcs_says_when_nothing_is_heard():
    rc, out, err = finish(start(["tools.gcs", "--connect", zenoh_endpoint(), "--duration", "1.5",
                                 "--silence-warning", "0.5"]))
    assert rc == 0 and "nothing heard on airship/**" in err
    assert "nothing heard" in out  # the dashboard says it too


def _replay(log, *args, expect=None, where=lambda p: True):
    """``airship-replay LOG --zenoh-connect`` to a listening subscriber; waits (up to 20 s) for
    ``expect`` samples (satisfying ``where``) to arrive. Returns (exit status, stderr, samples)."""
    endpoint = zenoh_endpoint()
    listener = Listener(endpoint, listen=True)
    try:
        rc, _, err = finish(start(["tools.replay", str(log), "--zenoh-connect", endpoint, *args]))
        if expect is not None and rc in (0, 1):
            listener.wait_for(expect, where=where)
    finally:
        listener.close()
    return rc, err, listener.samples


@pytest.mark.realtime
def test_replay_onto_zenoh_reproduces_the_samples_in_order_and_on_time(tmp_path):
    _flight(tmp_path, 6.0, zenoh_endpoint())  # 60 bursts: the drift's slope is read through all of them
    recorded = list(read_samples(tmp_path / "t.mcap"))
    rc, err, samples = _replay(tmp_path / "t.mcap", expect=len(recorded))
    assert rc == 0, err
    heard = [(k, p) for k, p, _ in samples]
    assert heard == recorded
    t_rec = np.array([p["wall_time_unix_s"] for _, p in recorded])
    t_rx = np.array([t for _, _, t in samples])
    lag = (t_rx - t_rx[0]) - (t_rec - t_rec[0])
    # timing (docs/telemetry.md): the median deviation from the recorded spacing < 5 ms, and no
    # drift: the lag's robust (Theil–Sen) slope against the recorded time under 0.25 %. A replay
    # with no timing (everything at once: ~0.5 s) or at twice the speed (~0.25 s) fails the
    # first; one 0.5 % off in speed fails the second. The samples come in bursts (4 topics every
    # 0.1 s), and a burst is delivered up to ~10 ms early or late as a whole. Comparing the
    # medians of the first and the last third of a 2 s replay, as this test once did, read ~7
    # bursts a side and failed idle at 6.9 ms with no drift; a slope through 2 s scattered by up to
    # 0.26 %. Through 6 s (~250 samples) it measured 0.000–0.040 % idle. A stall of this shared VM
    # delays only the samples due during it (seen: 3 samples 34 ms late), which neither a median
    # nor a Theil–Sen slope notices, nor should: it is the machine, not the replay
    dev = np.abs(lag - np.median(lag))
    assert np.median(dev) < 0.005, np.median(dev)
    slope = theilslopes(lag, t_rec - t_rec[0])[0]
    assert abs(slope) < 0.0025, (slope, lag)


@pytest.mark.e2e
def test_rerun_of_a_lockstep_flight_is_bit_exact_from_the_tlog_and_the_mcap_log(tmp_path):
    port = free_port()
    sitl = start_sitl(port, "--lockstep", "--duration", "10")
    fc = start_service(port, "--lockstep", "--duration", "10", "--observer", "paper", "--tlog",
                       str(tmp_path / "flight.tlog"), "--log", str(tmp_path / "all.mcap"), "--log-mavlink", "all")
    assert finish(fc)[0] == 0 and finish(sitl)[0] == 0
    reports = []
    for log in ("flight.tlog", "all.mcap"):
        rc, out, err = finish(start(["tools.replay", str(tmp_path / log), "--rerun"]))
        assert rc == 0, err
        reports.append(json.loads(out))
    for report in reports:
        assert report["bit_exact"] and report["compared"] == 1000 and report["max_abs_difference"] == 0.0
    # a log that kept the periodic streams at 1 Hz only cannot be rerun: said, not guessed
    sitl = start_sitl(port, "--lockstep", "--duration", "2")
    fc = start_service(port, "--lockstep", "--duration", "2", "--log", str(tmp_path / "streams.mcap"))
    assert finish(fc)[0] == 0 and finish(sitl)[0] == 0
    rc, out, err = finish(start(["tools.replay", str(tmp_path / "streams.mcap"), "--rerun"]))
    assert rc == 2 and "every control step" in err and 'log_mavlink = "all"' in err
    # a damaged copy: the error names the offset, the part before it is still compared
    data = (tmp_path / "flight.tlog").read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(LinkError, match="byte offset"):
        list(read_tlog(cut))
    rc, out, err = finish(start(["tools.replay", str(cut), "--rerun"]))
    assert rc == 1 and "byte offset" in err
    partial = json.loads(out)
    assert partial["bit_exact"] and 300 < partial["compared"] < 1000


@pytest.mark.e2e
def test_damaged_logs_are_replayed_up_to_the_damage_which_is_named(tmp_path):
    _flight(tmp_path, 3.0, zenoh_endpoint())
    samples = list(read_samples(tmp_path / "t.mcap"))
    # an MCAP log cut short in its last chunk (as by a crash): what the chunks before hold is
    # replayed, the damage named, exit 1
    data = (tmp_path / "t.mcap").read_bytes()
    with open(tmp_path / "t.mcap", "rb") as fh:
        last = max(c.chunk_start_offset for c in make_reader(fh).get_summary().chunk_indexes)
    (tmp_path / "cut.mcap").write_bytes(data[: last + 20])
    kept = sum(1 for _ in read_samples(tmp_path / "cut.mcap", strict=False))
    assert 0 < kept < len(samples)
    rc, err, got = _replay(tmp_path / "cut.mcap", "--speed", "4", expect=kept)
    assert rc == 1 and "not finished" in err and len(got) == kept
    # an older .jsonl telemetry log with a torn line: named by line and byte offset
    lines = [json.dumps({"schema": "airship_fc.telemetry-log/1", "vehicle_id": "1"}).encode()]
    lines += [json.dumps({"key": k, "payload": p}).encode() for k, p in samples]
    bad = tmp_path / "bad.jsonl"
    bad.write_bytes(b"\n".join(lines[:50] + [b'{"key": "airship/1/state", "payl'] + lines[50:]) + b"\n")
    with pytest.raises(TelemetryLogError, match=r"line 51 \(byte offset \d+\)"):
        list(read_samples(bad))
    rc, err, samples = _replay(bad, "--speed", "4", expect=49)
    assert rc == 1 and "line 51" in err
    assert len(samples) == 49


@pytest.mark.e2e
def test_the_ardupilot_log_is_replayed_onto_zenoh_and_mavlink_and_plotted(tmp_path):
    rc, err, samples = _replay(ARDUPILOT_LOG, "--speed", "20", expect=176, where=lambda p: p["topic"] == "state")
    assert rc == 0, err
    states = [p for _, p, _ in samples if p["topic"] == "state"]
    status = [p for _, p, _ in samples if p["topic"] == "status"]
    # no fix in this log: gaps (position null), attitude as recorded
    assert len(states) == 176 and states[0]["source"] == "no position fix"
    assert states[0]["position_ned_m"] == [None] * 3 and None not in states[0]["attitude_rad"]
    assert status and "not an airship" in status[0]["note"]
    # onto MAVLink, as a vehicle, towards a listening ground station
    gcs = Peer(system_id=255)
    replay = start(["tools.replay", str(ARDUPILOT_LOG), "--mavlink", f"udpout:{LOOPBACK}:{gcs.port}", "--speed", "20"])
    got = gcs.receive(5.0)
    finish(replay)
    gcs.close()
    types = [m.get_type() for m in got]
    assert types.count("GLOBAL_POSITION_INT") > 150 and types.count("ATTITUDE") > 150
    assert {m.get_srcSystem() for m in got} == {1}
    assert any(m.get_type() == "HEARTBEAT" and m.type == 2 for m in got)  # a quadrotor
    # plotted from its GLOBAL_POSITION_INT + ATTITUDE, with the note
    rc, out, err = finish(start(["airship_fc.cli", "plot", str(ARDUPILOT_LOG), "--out", str(tmp_path / "p")]))
    assert rc == 0, err
    assert "not an airship" in out and "lat = lon = 0" in out and "in all 176 frames" in out
    assert (tmp_path / "p" / "overview_state.png").stat().st_size > 10_000
    assert "not an airship" in (tmp_path / "p" / "notes.txt").read_text()


@pytest.mark.e2e
def test_a_log_whose_fix_comes_late_is_shown_with_its_gaps(tmp_path):
    """Issue 12: the frames before a late fix made lat = lon = 0 home and every real fix was
    dropped; the plot drew straight lines across gaps and its note said "no fix" for the whole
    flight. Now the span without a fix and a dropout are gaps (NaN rows), positions after the
    fix are about it, and the note names the span."""
    path = tmp_path / "late_fix.tlog"
    fixed, unfixed = no_fix_then_fix(path, fix_at_s=10.0, dropout=(20.0, 25.0))
    r, notes = load_flight(path)
    north = r.y[:, 0]
    with_fix = np.isfinite(north)
    assert np.count_nonzero(with_fix) == len(fixed)  # every fix kept
    np.testing.assert_allclose(north[with_fix], [2.0 * (t - 10.002) for t in fixed], atol=0.02)
    assert np.isnan(north[r.t < 10.0]).all() and np.isfinite(r.y[r.t < 10.0, 3:]).all()  # attitude kept
    assert np.isnan(north[(r.t > 20.0) & (r.t < 25.0)]).sum() == 1  # the dropout: one break, no line across
    note = next(n for n in notes if "no position fix" in n)
    assert f"{len(unfixed)} GLOBAL_POSITION_INT frames, 0.0-9.8 s" in note and "47.397742" in note
    assert not any("shown as 0" in n for n in notes)
    rc, out, err = finish(start(["airship_fc.cli", "plot", str(path), "--out", str(tmp_path / "p")]))
    assert rc == 0 and "0.0-9.8 s" in out, err


@pytest.mark.e2e
def test_a_damaged_or_empty_log_gets_the_same_answer_from_every_command(tmp_path):
    """Issue 12: a damaged log exited 0 from `airship-fc plot` and 2 from `airship-replay
    --mavlink`, and an empty one 0 from the latter. Now each command reads a damaged log up to
    the damage, names it and exits 1; a log with nothing in it is an error (exit 2) for all."""
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(ARDUPILOT_LOG.read_bytes()[:3000] + b"\xfd\x09garbage")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    gcs = Peer(system_id=255)
    try:
        for log, status in ((damaged, 1), (empty, 2)):
            answers = {
                "plot": finish(start(["airship_fc.cli", "plot", str(log), "--out", str(tmp_path / log.stem)])),
                "replay --mavlink": finish(start(["tools.replay", str(log), "--mavlink", f"udpout:{LOOPBACK}:{gcs.port}",
                                                  "--speed", "50"])),
                "replay onto Zenoh": _replay(log, "--speed", "50", "--wait", "0")[:2] + ("",),
            }
            for command, (rc, out, err) in answers.items():
                assert rc == status, (command, rc, out, err)
                text = out + err
                assert ("byte offset 3002" in text) if status == 1 else ("nothing" in text or "no MAVLink" in text), \
                    (command, text)
                assert "Traceback" not in text, (command, text)
    finally:
        gcs.close()


@pytest.mark.e2e
def test_plot_from_our_logs_draws_the_reproduction_figures(tmp_path):
    _flight(tmp_path, 2.0, zenoh_endpoint())
    for log in ("t.mcap", "f.tlog"):
        rc, out, err = finish(start(["airship_fc.cli", "plot", str(tmp_path / log), "--out", str(tmp_path / log[:1])]))
        assert rc == 0, err
        pngs = sorted(p.name for p in (tmp_path / log[:1]).glob("*.png"))
        assert "fig06_ftss_position_errors_bounds.png" in pngs and len(pngs) == 10
    r, notes = load_flight(tmp_path / "t.mcap")
    assert r.e1.shape[1] == 6 and not np.isnan(r.e1).any()


@pytest.mark.unit
def test_an_event_before_the_first_period_has_no_step_rather_than_step_0(tmp_path):
    """Issue 12: events before the service had served a period carried step 0 / t 0, which is
    a real period's stamp; now they carry null (and their wall time), later ones their period."""
    from airship_fc.service.modes import Event
    from airship_fc.service.telemetry_out import TelemetryOut
    from airship_fc.telemetry.zenoh_bus import TelemetryConfig, TelemetryPublisher

    log = tmp_path / "t.mcap"
    pub = TelemetryPublisher(TelemetryConfig(listen=(zenoh_endpoint(),), log=str(log)), threaded=False)
    out = TelemetryOut(pub, {"status": 0}, 0.02, "accel-free")
    out.events(None, [Event("failsafe_enter", "invalid state")])
    out.events(355, [Event("bound_violation", "x")])
    pub.pump()
    pub.close()
    got = [p for _, p in read_samples(log)]
    assert [(p["event"], p["step"], p["t_s"]) for p in got] == [("failsafe_enter", None, None),
                                                             ("bound_violation", 355, pytest.approx(7.1))]
    assert all(p["wall_time_unix_s"] > 1e9 for p in got)


@pytest.mark.unit
def test_an_unthreaded_publisher_sends_only_when_pumped_and_in_order(tmp_path):
    from airship_fc.telemetry.zenoh_bus import TelemetryConfig, TelemetryPublisher

    endpoint = zenoh_endpoint()
    pub = TelemetryPublisher(TelemetryConfig(listen=(endpoint,), log=str(tmp_path / "t.mcap")), threaded=False)
    listener = Listener(endpoint)
    try:
        end = time.monotonic() + 10.0
        while time.monotonic() < end and not listener.samples:  # until the listener is connected
            pub.offer("events", 0, 0.0, {"event": "probe", "detail": ""})
            pub.pump()
            time.sleep(0.05)
        assert listener.samples, "listener never connected"

        def details():  # the samples of this test (probes still in flight may arrive any time)
            return [p["detail"] for _, p, _ in listener.samples if p["event"] == "e"]

        for i in range(5):
            pub.offer("events", i, i * 0.01, {"event": "e", "detail": str(i)})
        time.sleep(0.3)  # a window in which a threaded or eager publisher would have sent them
        assert details() == [] and pub.queue  # nothing leaves before the owner pumps
        pub.pump()
        listener.wait_for(5, "pumped samples", lambda p: p["event"] == "e", timeout_s=5.0)
        assert details() == ["0", "1", "2", "3", "4"]
    finally:
        listener.close()
        pub.close()
    assert [p["detail"] for _, p in read_samples(tmp_path / "t.mcap")][-5:] == ["0", "1", "2", "3", "4"]


@pytest.mark.e2e
def test_a_log_with_bits_flipped_in_its_chunks_is_plotted_and_rerun_up_to_what_was_lost(tmp_path):
    """Issue 27, finding 6: bit flips inside the chunks of a finished MCAP log gave tracebacks
    (ZstdError, UnicodeDecodeError, JSONDecodeError) in `airship-fc plot` and `airship-replay
    --rerun`. Now each command reads the other chunks, names the damaged ones with the time they
    held and exits 1 (read, with damage), never a traceback; the rerun of what was kept is
    still bit-exact. (99 corruptions in-process: test_mcap_log.py.)"""
    import random

    port = free_port()
    sitl = start_sitl(port, "--lockstep", "--duration", "40")
    fc = start_service(port, "--lockstep", "--duration", "40", "--observer", "paper", "--log",
                       str(tmp_path / "all.mcap"), "--log-mavlink", "all")
    assert finish(fc)[0] == 0 and finish(sitl)[0] == 0
    clean = (tmp_path / "all.mcap").read_bytes()
    with open(tmp_path / "all.mcap", "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    for seed in range(2):
        rnd = random.Random(seed)
        data = bytearray(clean)
        assert len(chunks) >= 3  # (chunks of ~0.4 MB: 40 s of every frame)
        for c in rnd.sample(chunks, 1):
            for _ in range(3):
                data[rnd.randrange(c.chunk_start_offset + 60, c.chunk_start_offset + c.chunk_length)] ^= 0x10
        log = tmp_path / f"flipped{seed}.mcap"
        log.write_bytes(bytes(data))
        plot = finish(start(["airship_fc.cli", "plot", str(log), "--out", str(tmp_path / f"p{seed}")]))
        rerun = finish(start(["tools.replay", str(log), "--rerun"]))
        for name, (rc, out, err) in (("plot", plot), ("rerun", rerun)):
            assert rc == 1 and "damaged chunk" in out + err and "Traceback" not in out + err, (seed, name, rc, err)
        report = json.loads(rerun[1])  # compared up to the first lost step (none if the first chunk is lost)
        assert report["compared"] < 4000 and (report["bit_exact"] or report["compared"] == 0)


@pytest.mark.unit
@pytest.mark.parametrize("lossless", [True, False])
def test_a_lockstep_log_waits_for_room_and_loses_nothing_a_realtime_one_drops_the_oldest_counted(tmp_path, lossless):
    """A loaded machine lost 10 setpoints from a lockstep demo's flight.mcap: the hand-off to the
    log's thread dropped its oldest entries when full. In lockstep (lossless) the offering loop
    waits for room and every frame is logged; in real time the oldest are dropped, and the count
    says how many (frames logged + dropped = frames offered)."""
    from airship_fc.mavlink.link import mavlink as dialect
    from airship_fc.telemetry.config import TelemetryConfig
    from airship_fc.telemetry.zenoh_bus import TelemetryPublisher

    log = tmp_path / "f.mcap"
    pub = TelemetryPublisher(TelemetryConfig(enabled=False, log=str(log), queue_size=5, log_mavlink="all"),
                             lossless=lossless)
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=191)
    n = 3000
    for k in range(n):
        pub.period_now = k
        pub.offer_frame("out", mav.airship_wrench_setpoint_encode(k, k, 1, 1, 12, 63, [0.0] * 3, [0.0] * 3).pack(mav))
    pub.close()
    logged = sum(1 for m in LogReader.open(log).messages() if m.encoding == "mavlink")
    assert logged + pub.dropped == n
    if lossless:
        assert pub.dropped == 0 and pub.waits > 0  # (it did have to wait: the queue holds 5)
