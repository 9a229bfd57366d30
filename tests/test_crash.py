"""Crash safety of the logs: the service killed with SIGKILL mid-flight leaves a tlog and an
MCAP flight log that read back up to within one second of the kill."""

import os
import signal
import time

import pytest

from airship_fc.errors import LinkError
from airship_fc.mavlink.tlog import read_tlog
from airship_fc.telemetry.mcap_log import LogFileError
from airship_fc.telemetry.mcap_read import read_samples
from tests.mavlink_peer import finish, free_port, start_service, start_sitl, wait_ready, wait_until

pytestmark = pytest.mark.e2e


def _setpoints_on_disk(tlog) -> int:
    n = 0
    try:
        for _, msg in read_tlog(tlog):
            n += msg.get_type() == "AIRSHIP_WRENCH_SETPOINT"
    except (LinkError, FileNotFoundError):  # a record being written, or no file yet
        pass
    return n


def test_sigkill_mid_flight_loses_at_most_one_second_of_either_log(tmp_path):
    tlog, tel = tmp_path / "f.tlog", tmp_path / "t.mcap"
    port = free_port()
    sitl = start_sitl(port, "--duration", "60")
    # the flight log's chunks closed every half second: the other half of the second is what its
    # hand-off (the publisher thread, behind the control loop on a loaded machine) may still hold
    cfg = tmp_path / "fc.toml"
    cfg.write_text("[telemetry]\nlog_flush_s = 0.5\n")
    fc = start_service(port, "--duration", "30", "--config", str(cfg), "--tlog", str(tlog), "--telemetry-log", str(tel))
    wait_ready(fc, "open on")
    # flying: setpoints at 100 Hz, telemetry at its default rates; the tlog flushed at least every second
    wait_until(lambda: _setpoints_on_disk(tlog) >= 300, "300 setpoints in the tlog", poll_s=0.2)
    t_kill = time.time()
    os.kill(fc.pid, signal.SIGKILL)
    finish(fc)
    sitl.terminate()
    finish(sitl)
    # tlog: every complete record reads; a torn last record is named, never silently garbage
    records, torn = [], None
    try:
        for t, msg in read_tlog(tlog):
            records.append((t, msg.get_type()))
    except LinkError as exc:
        torn = str(exc)
    setpoints = [t for t, name in records if name == "AIRSHIP_WRENCH_SETPOINT"]
    assert len(setpoints) > 100
    assert t_kill - setpoints[-1] < 1.0 + 0.1, (t_kill - setpoints[-1], torn)
    # the MCAP log likewise: never finished, so read by scanning its closed chunks (a chunk a
    # second at least), and the reader says so
    samples, torn_tel = [], None
    try:
        for _, p in read_samples(tel):
            samples.append(p)
    except LogFileError as exc:
        torn_tel = exc
    assert torn_tel is not None and "not finished" in str(torn_tel)
    assert samples and t_kill - max(p["wall_time_unix_s"] for p in samples) < 1.0
    rate = os.path.getsize(tlog) / max(1e-9, records[-1][0] - records[0][0])  # bytes per second written
    print(f"tlog: ~{rate * (t_kill - records[-1][0]):.0f} bytes lost (the {1e3 * (t_kill - records[-1][0]):.0f} ms "
          f"after the last record at {rate:.0f} B/s); {len(records)} records, last setpoint {1e3 * (t_kill - setpoints[-1]):.0f} ms before the kill, "
          f"{os.path.getsize(tlog)} bytes, torn tail: {torn}; telemetry: {len(samples)} samples, last "
          f"{1e3 * (t_kill - max(p['wall_time_unix_s'] for p in samples)):.0f} ms before the kill, torn: {torn_tel}")
