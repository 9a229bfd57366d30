"""The MCAP flight log (airship_fc/telemetry/mcap_log.py): rotation without loss or
duplication, the disk budget, integer time stamps, crash tolerance, seeking by the index, the
MAVLink frames' policy, and files that the mcap package's own reader reads unchanged."""

import json

import jsonschema
import pytest
from mcap.reader import make_reader

from airship_fc.mavlink import airship_dialect as mavlink
from airship_fc.mavlink.enums import PERIODIC_STREAMS
from airship_fc.telemetry import payloads
from airship_fc.telemetry.mcap_log import LogFileError, LogPolicy, LogWriter, series_files
from airship_fc.telemetry.mcap_read import LogReader, read_samples
from airship_fc.telemetry.schema import json_schema

PERIOD_NS = 10_000_000  # 100 Hz


class Clock:
    """The writer's monotonic clock, advanced by the test (flushes by wall time, deterministically)."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _state(step: int) -> str:
    p = payloads.envelope("state", "1", step, step, step * 0.01, 1.8e9 + step * 0.01,
                          payloads.state([step * 0.1, 2.0, -3.0, 0.1, 0.2, 0.3], [1.0] * 6, "AIRSHIP_STATE"))
    return json.dumps(p, separators=(",", ":"))


def _fly(writer: LogWriter, clock: Clock, steps) -> None:
    for k in steps:
        clock.t = k * 0.01
        writer.telemetry("state", k, _state(k), 0)


@pytest.mark.sim
def test_rotation_puts_every_sample_in_exactly_one_file_each_readable_alone(tmp_path):
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, epoch_ns=10**18, policy=LogPolicy(rotate_s=7.0), clock=clock)
    _fly(w, clock, range(0, 3000, 4))  # 30 s of 25 Hz samples: 5 files of 7 s
    w.close()
    files = series_files(tmp_path / "f.mcap")
    assert [f.name for f in files] == ["f.mcap", "f.0001.mcap", "f.0002.mcap", "f.0003.mcap", "f.0004.mcap"]
    seen = []
    for f in files:  # the mcap package reads each file alone: schema, channel, metadata and all
        with open(f, "rb") as fh:
            r = make_reader(fh)
            assert {md.name for md in r.iter_metadata()} >= {"airship_fc"}
            for schema, channel, m in r.iter_messages():
                assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                jsonschema.validate(json.loads(m.data), json.loads(schema.data))
                seen.append(json.loads(m.data)["step"])
    assert seen == list(range(0, 3000, 4))  # none lost, none twice, in order
    assert [p["step"] for _, p in read_samples(tmp_path / "f.mcap")] == seen  # the series read as one
    assert [p["step"] for _, p in read_samples(tmp_path)] == seen  # and as a folder


@pytest.mark.unit
def test_time_stamps_are_integer_step_times_without_drift_over_weeks(tmp_path):
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, epoch_ns=1_700_000_000_123_456_789, clock=clock)
    week = 7 * 86400 * 100
    for k in (0, 1, week, 6 * week + 3):
        w.telemetry("state", k, _state(k), 0)
    w.close()
    times = [m.log_time_ns for m in LogReader.open(tmp_path / "f.mcap").messages()]
    assert times == [1_700_000_000_123_456_789 + k * PERIOD_NS for k in (0, 1, week, 6 * week + 3)]


@pytest.mark.unit
def test_an_existing_log_is_continued_never_overwritten(tmp_path):
    clock = Clock()
    for run in range(2):
        w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, clock=clock)
        _fly(w, clock, range(run * 100, run * 100 + 100, 4))
        w.close()
    assert [f.name for f in series_files(tmp_path / "f.mcap")] == ["f.mcap", "f.0001.mcap"]
    assert [p["step"] for _, p in read_samples(tmp_path / "f.mcap")] == list(range(0, 200, 4))


@pytest.mark.unit
def test_the_disk_budget_deletes_the_oldest_finished_files_and_says_so(tmp_path, caplog):
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, policy=LogPolicy(rotate_s=2.0, max_total_mb=0.012), clock=clock)
    _fly(w, clock, range(0, 4000, 4))  # 40 s: 20 files of ~3 kB, the budget holds about four
    w.close()
    left = series_files(tmp_path / "f.mcap")
    assert 2 <= len(left) <= 5 and sum(f.stat().st_size for f in left) <= 0.012e6 + left[-1].stat().st_size
    assert len(w.deleted_files) == 20 - len(left) and w.deleted_files[0] == "f.mcap"
    assert "deleted" in caplog.text and "max_total_mb" in caplog.text
    with open(left[-1], "rb") as fh:  # the next file names what went before it
        md = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["airship_fc"]
    assert set(json.loads(md["deleted_before"])) <= set(w.deleted_files) and json.loads(md["deleted_before"])
    steps = [p["step"] for _, p in read_samples(tmp_path / "f.mcap" if (tmp_path / "f.mcap").exists() else tmp_path)]
    assert steps == list(range(steps[0], 4000, 4))  # what is left is contiguous, up to the end


@pytest.mark.unit
def test_a_writer_killed_mid_chunk_leaves_every_closed_chunk_readable(tmp_path):
    """A file cut anywhere after its last closed chunk (the writer was SIGKILLed): every
    sample in the closed chunks reads back by scanning, the damage is named."""
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, clock=clock)  # flush_s = 1: a chunk a second
    _fly(w, clock, range(0, 1000, 4))
    w._fh.flush()
    size = w._fh.tell()
    data = (tmp_path / "f.mcap").read_bytes()[:size]
    for cut in (size, size - 1, size - 500):
        (tmp_path / "cut.mcap").write_bytes(data[:cut])
        r = LogReader.open(tmp_path / "cut.mcap")
        assert r.damage and "not finished" in r.damage[0]
        steps = [json.loads(m.data)["step"] for m in r.messages()]
        assert steps == list(range(0, len(steps) * 4, 4)) and steps[-1] >= 1000 - 4 - 2 * 100 - 4
        with pytest.raises(LogFileError, match="not finished"):
            list(read_samples(tmp_path / "cut.mcap"))
    w.close()


@pytest.mark.unit
def test_the_configured_flush_interval_is_what_a_kill_loses_and_a_bad_one_is_named(tmp_path):
    """``[telemetry] log_flush_s`` reaches the writer: with 0.25 s, a file read while still open
    (as after a SIGKILL) holds every sample up to a quarter second before the writer stopped."""
    from airship_fc.errors import ConfigError
    from airship_fc.service.config import load_config

    cfg = tmp_path / "fc.toml"
    cfg.write_text("[telemetry]\nlog_flush_s = 0.25\n")
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, clock=clock, policy=load_config(cfg).telemetry.log_policy())
    _fly(w, clock, range(0, 1000, 4))  # 10 s: the last sample at step 996
    w._fh.flush()
    steps = [json.loads(m.data)["step"] for m in LogReader.open(tmp_path / "f.mcap").messages()]
    assert steps == list(range(0, len(steps) * 4, 4)) and 996 - steps[-1] <= 25 + 4
    w.close()
    cfg.write_text("[telemetry]\nlog_flush_s = 0\n")
    with pytest.raises(ConfigError, match="log_flush_s"):
        load_config(cfg)


@pytest.mark.unit
def test_seeking_uses_the_index_not_a_scan(tmp_path):
    """Chunks before the start are never read: overwrite them with garbage in a finished file
    and seeking past them still works (a scan would fail on them)."""
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, epoch_ns=0, clock=clock)
    _fly(w, clock, range(0, 6000, 4))  # 60 s in 1 s chunks
    w.close()
    path = tmp_path / "f.mcap"
    with open(path, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.message_start_time)
    data = bytearray(path.read_bytes())
    for c in chunks[:30]:  # the first 30 s: their records' bodies overwritten
        data[c.chunk_start_offset + 9: c.chunk_start_offset + c.chunk_length] = b"\xff" * (c.chunk_length - 9)
    path.write_bytes(bytes(data))
    r = LogReader.open(path)
    first = next(r.messages(start_ns=45 * 10**9))
    assert first.log_time_ns == 45 * 10**9 and json.loads(first.data)["step"] == 4500
    # from the start it meets the garbage: each damaged chunk skipped, said with the time it held,
    # the rest read (issue 27: a bit flip in a chunk crashed every reader)
    got = list(r.messages())
    assert got[0].log_time_ns == chunks[30].message_start_time and got[-1].log_time_ns == chunks[-1].message_end_time
    lost = [d for d in r.damage if "a damaged chunk skipped" in d]
    assert len(lost) == 30 and "the messages from 0.000 s to 1.000 s" in lost[0]


@pytest.mark.unit
def test_mavlink_frames_by_policy_with_the_periodic_streams_counted(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    state = mav.airship_state_encode(0, 0, [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3).pack(mav)
    text = mav.statustext_encode(6, b"hello").pack(mav)
    counts = {}
    for policy in ("all", "streams", "off"):
        clock = Clock()
        w = LogWriter(tmp_path / f"{policy}.mcap", PERIOD_NS, policy=LogPolicy(mavlink=policy, stream_hz=1.0),
                      clock=clock, streams=PERIODIC_STREAMS)
        for k in range(500):  # 5 s: a state every period, a STATUSTEXT every 10th
            w.mavlink("in", state, k, 0)
            if k % 10 == 0:
                w.mavlink("out", text, k, 0)
        w.close()
        topics = [m.topic for m in LogReader.open(tmp_path / f"{policy}.mcap").messages()]
        counts[policy] = (topics.count("airship/1/mavlink/in"), topics.count("airship/1/mavlink/out"), w.decimated)
    assert counts["all"] == (500, 50, {})
    assert counts["streams"] == (5, 50, {"AIRSHIP_STATE": 495})  # the stream at 1 Hz here, the rest every frame
    with open(tmp_path / "streams.mcap", "rb") as fh:  # and the file says what it left out
        md = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert md["airship_fc.decimated"] == {"AIRSHIP_STATE": "495"} and md["airship_fc"]["mavlink"] == "streams"
    assert counts["off"] == (0, 0, {})


@pytest.mark.unit
def test_the_frame_header_reading_agrees_with_the_dialect():
    from airship_fc.telemetry.mcap_log import MAVLINK1_STX, MAVLINK2_STX, _frame_ident

    assert (MAVLINK2_STX, MAVLINK1_STX) == (mavlink.PROTOCOL_MARKER_V2, mavlink.PROTOCOL_MARKER_V1)
    mav = mavlink.MAVLink(None, srcSystem=7, srcComponent=191)
    for msg in (mav.airship_state_encode(0, 0, [0.0] * 3, [0.0] * 3, [0.0] * 3, [0.0] * 3),
                mav.heartbeat_encode(1, 2, 3, 4, 5)):
        assert _frame_ident(msg.pack(mav)) == (7, 191, msg.get_msgId())


@pytest.mark.unit
def test_bad_paths_and_foreign_files_get_clear_errors(tmp_path):
    with pytest.raises(LogFileError, match="ends in .mcap"):
        LogWriter(tmp_path / "f.jsonl", PERIOD_NS)
    with pytest.raises(LogFileError, match="no such folder"):
        LogWriter(tmp_path / "no" / "f.mcap", PERIOD_NS)
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(LogFileError, match="not an MCAP file"):
        LogReader.open(tmp_path / "x.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogFileError, match="no .mcap file"):
        LogReader.open(tmp_path / "empty")


@pytest.mark.unit
def test_every_topic_schema_declares_its_payload_fields():
    from airship_fc.telemetry.schema import FIELDS

    for topic in FIELDS:
        s = json_schema(topic)
        assert set(FIELDS[topic]) <= set(s["required"]) and s["properties"]["topic"]["const"] == topic


@pytest.mark.e2e
def test_the_sitl_truth_log_holds_every_step_at_its_rate_as_the_vehicle_flew_it(tmp_path):
    """``airship-sitl --truth-log T.mcap``: a truth sample every 1/rate s, step by step, equal
    (within the published resolution) to the AIRSHIP_STATE the vehicle sent for that step; and
    every payload of the service's log valid against the JSON Schema its channel declares."""
    from airship_fc.mavlink.state import airship_state_vectors
    from airship_fc.mavlink.tlog import read_tlog
    from tests.mavlink_peer import finish, free_port, start_service, start_sitl

    port = free_port()
    sitl = start_sitl(port, "--lockstep", "--duration", "5", "--truth-log", str(tmp_path / "truth.mcap"),
                      "--truth-rate", "20")
    fc = start_service(port, "--lockstep", "--duration", "5", "--tlog", str(tmp_path / "f.tlog"), "--log",
                       str(tmp_path / "f.mcap"))
    assert finish(fc)[0] == 0 and finish(sitl)[0] == 0
    topics = set()
    with open(tmp_path / "f.mcap", "rb") as fh:
        for schema, channel, m in make_reader(fh).iter_messages():
            if channel.message_encoding == "json":
                jsonschema.validate(json.loads(m.data), json.loads(schema.data))
            topics.add(channel.topic)
    assert {f"airship/1/{t}" for t in ("state", "reference", "errors", "observer", "wrench", "status", "events",
                                        "mavlink/in", "mavlink/out")} <= topics
    truth = [p for _, p in read_samples(tmp_path / "truth.mcap")]
    assert [p["step"] for p in truth] == list(range(0, 500, 5)) and {p["topic"] for p in truth} == {"truth"}
    states = {}
    for _, m in read_tlog(tmp_path / "f.tlog"):
        if m.get_type() == "AIRSHIP_STATE":
            states.setdefault(int(m.step), airship_state_vectors(m))
    for p in truth:
        if p["step"] in states:
            y, x = states[p["step"]]
            assert max(abs(a - b) for a, b in zip(p["position_ned_m"], y[:3])) <= 0.005
            assert max(abs(a - b) for a, b in zip(p["attitude_rad"], y[3:])) <= 0.5e-5 + 1e-9
    with open(tmp_path / "truth.mcap", "rb") as fh:
        schema = next(iter(make_reader(fh).get_summary().schemas.values()))
    for p in truth:
        jsonschema.validate(p, json.loads(schema.data))


@pytest.mark.unit
def test_every_chunk_has_its_message_index_as_foxglove_requires(tmp_path):
    """Foxglove's reader (@mcap/core) refuses a chunk index without message indexes; the
    mcap package's does not mind, so this is checked here on the summary itself."""
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, clock=clock)
    _fly(w, clock, range(0, 1000, 4))
    w.mavlink("in", bytes(12), 1000, 0)
    w.close()
    with open(tmp_path / "f.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert len(summary.chunk_indexes) >= 10
    for c in summary.chunk_indexes:
        assert c.message_index_offsets and c.message_index_length > 0, c


# -- issue 27, finding 6: corrupted and hostile logs -------------------------------------------
def _finished_log(tmp_path, seconds: int = 20):
    """A finished log of ``seconds`` s of 25 Hz state samples in 1 s chunks, and its chunk index."""
    clock = Clock()
    w = LogWriter(tmp_path / "f.mcap", PERIOD_NS, epoch_ns=0, clock=clock)
    _fly(w, clock, range(0, seconds * 100, 4))
    w.close()
    path = tmp_path / "f.mcap"
    with open(path, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes, key=lambda c: c.message_start_time)
    return path, chunks


@pytest.mark.unit
def test_bit_flips_inside_chunks_lose_those_chunks_only_and_say_which(tmp_path):
    """99 corruptions of a finished log, each a few bits flipped inside the chunks' bodies (what
    broke airship-replay, plot and --rerun 15 times in 99 with ZstdError, UnicodeDecodeError,
    JSONDecodeError: the indexed path checked no CRC). Every time the reader raises nothing; a
    chunk with a flipped bit is skipped (its CRC) and named with its time range; every sample
    of the other chunks is read, exactly once, in order."""
    import random

    path, chunks = _finished_log(tmp_path)
    clean = path.read_bytes()
    clean_by_step = {json.loads(m.data)["step"]: m.data for m in LogReader.open(path).messages()}
    total = list(clean_by_step)
    assert total == list(range(0, 2000, 4))
    detected = 0
    for seed in range(99):
        rnd = random.Random(seed)
        data = bytearray(clean)
        hit = set()
        for _ in range(rnd.randint(1, 4)):
            i = rnd.randrange(len(chunks))
            c = chunks[i]
            pos = rnd.randrange(c.chunk_start_offset + 9 + 40, c.chunk_start_offset + c.chunk_length)  # the body
            data[pos] ^= 1 << rnd.randrange(8)
            hit.add(i)
        path.write_bytes(bytes(data))
        r = LogReader.open(path)
        got = [m.data for m in r.messages()]
        steps = [json.loads(d)["step"] for d in got]
        assert got == [clean_by_step[k] for k in steps], f"seed {seed}: a damaged message got through"
        assert steps == sorted(set(steps)), f"seed {seed}: out of order or twice"
        lost = {i for i, c in enumerate(chunks) if not any(c.message_start_time <= k * PERIOD_NS <=
                                                           c.message_end_time for k in steps)}
        assert lost <= hit, f"seed {seed}: an undamaged chunk was lost"  # (a flip zstd decodes alike is no loss)
        assert set(total) - set(steps) == {k for k in total for i in lost if chunks[i].message_start_time <=
                                           k * PERIOD_NS <= chunks[i].message_end_time}  # whole chunks only
        assert len([d for d in r.damage if "a damaged chunk skipped" in d]) == len(lost), f"seed {seed}"
        assert [p["step"] for _, p, _ in r.telemetry()] == steps
        detected += len(lost)
    assert detected > 99  # (most flips are caught by the CRC or by zstd)


@pytest.mark.unit
def test_a_folder_with_an_empty_or_foreign_mcap_reads_its_good_files(tmp_path):
    """A folder with one empty .mcap aborted before reading its good files."""
    path, _ = _finished_log(tmp_path, seconds=3)
    (tmp_path / "f.0001.mcap").write_bytes(b"")
    (tmp_path / "f.0002.mcap").write_bytes(b"not an mcap file at all")
    r = LogReader.open(tmp_path)
    assert len(list(r.messages())) == 75
    assert sum("skipped" in d for d in r.damage) == 2
    (tmp_path / "f.mcap").write_bytes(b"")
    with pytest.raises(LogFileError, match="no readable .mcap file"):
        LogReader.open(tmp_path)


@pytest.mark.unit
@pytest.mark.parametrize("data, why", [
    pytest.param(b"\xff\xfe not utf-8", "not JSON", id="not-utf8"),
    pytest.param(b'{"schema": "airship_fc.telemetry/1", "topic": ', "not JSON", id="truncated-json"),
    pytest.param(b"[" * 100_000 + b"]" * 100_000, "not JSON", id="nested-deep"),
    pytest.param(b'["a list"]', "not an object", id="a-list"),
    pytest.param(json.dumps({**json.loads(_state(5)), "position_ned_m": "north"}).encode(), "position_ned_m",
                 id="a-string-for-a-vector"),
    pytest.param(json.dumps({**json.loads(_state(5)), "position_ned_m": [1.0]}).encode(), "position_ned_m",
                 id="a-short-vector"),
    pytest.param(json.dumps({**json.loads(_state(5)), "step": "five"}).encode(), "step", id="a-string-step"),
    pytest.param(json.dumps({**json.loads(_state(5)), "topic": "nope"}).encode(), "topic", id="unknown-topic"),
])
def test_a_hostile_payload_is_refused_per_message_and_counted(tmp_path, data, why):
    """Hostile-but-valid JSON raised in replay and plot: each such message is refused (counted by
    why, said once in the damage), the rest of the log read."""
    clock = Clock()
    w = LogWriter(tmp_path / "h.mcap", PERIOD_NS, epoch_ns=0, clock=clock)
    _fly(w, clock, range(0, 40, 4))
    clock.t = 0.41
    w.write("airship/1/state", 41 * PERIOD_NS, data)
    _fly(w, clock, range(44, 80, 4))
    w.close()
    r = LogReader.open(tmp_path / "h.mcap")
    steps = [p["step"] for _, p, _ in r.telemetry()]
    assert steps == list(range(0, 40, 4)) + list(range(44, 80, 4))
    assert sum(r.refused.values()) == 1 and any(why in d for d in r.damage), (r.refused, r.damage)
