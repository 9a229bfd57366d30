"""The parameter microservice (mavlink.io/en/services/parameter.html): the table (names,
validation, what may change in flight), the file (atomic, survives SIGKILL mid-write), and the
protocol over real UDP with the SITL routing a ground station's frames to the service."""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from airship_fc.scenario import load_scenario, paper_scenario
from airship_fc.service.config import ServiceConfig
from airship_fc.service.parameters import MAX_NAME, ParamRefused, load_parm, save_parm
from airship_fc.service.service import ControlService
from airship_fc.service.telemetry_out import TelemetryOut
from tests.mavlink_peer import LOOPBACK, Peer, finish, free_port, mavlink, start_service, start_sitl, summary
from tests.test_param_protocol import documented_parameters

WIND = "airship_fc/data/stratosphere_wind.toml"


def float32(v: float) -> float:
    """What a value becomes on the wire (PARAM_VALUE.param_value is a float)."""
    return float(np.float32(v))


def _table(scenario=None, **config):
    return ControlService(ServiceConfig(**config), scenario or paper_scenario()).parameters.table


@pytest.mark.unit
def test_every_parameter_has_a_short_unique_name_and_reads_back_what_the_scenario_says():
    svc = ControlService(ServiceConfig(law="ftss"), load_scenario(WIND))
    t = svc.parameters.table
    names = [p.name for p in t.params]
    assert len(set(names)) == len(names) and all(len(n) <= MAX_NAME and n.isascii() for n in names)
    # the scenario's gains and bounds, not the built-in defaults
    assert t.value("FTSS_ALPHA1") == 0.15 and t.value("FTSS_NNS_EPS") == 0.05
    assert t.value("BND_WT_N") == 15.0 and t.value("BND_LAM_Y") == 0.02
    assert t.value("FS_PERIODS") == 50 and t.by_name["FS_PERIODS"].integer
    assert t.value("SM_K") == svc.scenario.gains["sm"]["k"]


@pytest.mark.unit
def test_a_set_goes_through_the_scenarios_validation_and_a_refusal_changes_nothing():
    svc = ControlService(ServiceConfig(), paper_scenario())
    t = svc.parameters.table
    assert t.set("FTSS_ALPHA1", 0.4) == 0.4 and svc.controller.law.gains.alpha1 == 0.4  # the flying law, live
    before = {p.name: t.value(p.name) for p in t.params}
    for name, value, why in [("FTSS_P1", 1.5, ">= 0.01 and < 1"),
                             ("FTSS_G1", 1.0, "> 1 and <= 3"),
                             ("FTSS_ALPHA1", 1e38, "> 0 and <= 1000"),  # issue 27: accepted, control destroyed
                             ("AFO_L1", 1e38, "> 0 and <= 1000"),
                             ("FTSS_G1", 3e38, "> 1 and <= 3"),  # issue 27: overflowed every period
                             ("FTSS_P1", 1.4e-45, ">= 0.01"),  # issue 27: a denormal exponent
                             ("FS_PERIODS", 2e9, "integer 1-1000"),  # issue 27: the failsafe switched off
                             ("FS_RECOV_PER", 3.4e38, "integer 1-100000"),
                             ("MIS_RADIUS", 1.4e-45, ">= 0.1"),
                             ("MIS_MAX_DIST", 3.4e38, "<= 1e\\+06"),
                             ("MIS_SPEED", 1e-45, ">= 0.01"),
                             ("BND_WT_N", 1e-45, ">= 0.0001"),
                             ("FT_A", 1.2, ">= 0.01 and < 1"),
                             ("BND_WT_N", 100.0, "must be >= final bounds"),
                             ("FS_PERIODS", 0, "integer 1-1000"),
                             ("FS_PERIODS", 2.5, "must be an integer"),
                             ("FTSS_ALPHA1", math.nan, "not a finite number"),
                             ("NO_SUCH_PARAM", 1.0, "no such parameter")]:
        with pytest.raises(ParamRefused, match=why):
            t.set(name, value)
    assert {p.name: t.value(p.name) for p in t.params} == before
    # the bound schedule moves the vehicle's goal: not while tracking, fine in standby
    with pytest.raises(ParamRefused, match="cannot change while tracking"):
        t.set("BND_W0_N", 60.0, tracking=True)
    assert t.set("BND_W0_N", 60.0, tracking=False) == 60.0 and svc.controller.base_bound.initial[0] == 60.0
    assert t.set("FTSS_BETA2", 0.7, tracking=True) == 0.7  # gains may change in flight


@pytest.mark.unit
def test_an_observer_retuned_in_flight_keeps_its_state():
    svc = ControlService(ServiceConfig(observer="paper"), paper_scenario())
    obs = svc.controller.observer
    obs.state.e2_hat[:] = 1.0
    svc.parameters.table.set("PDO_K1", 0.1)
    assert obs.gains.k1 == 0.1 and np.all(obs.state.e2_hat == 1.0)
    # the filter's decay over one 10 ms period follows the new k1 (eq. (27) under a zero-order hold)
    assert obs.params.decay == pytest.approx(math.exp(-0.1 * 0.01))
    assert svc.controller.observer.record.state is obs.state  # the control step reads the same state


@pytest.mark.unit
def test_the_parameter_file_round_trips_and_names_a_bad_line(tmp_path):
    path = tmp_path / "p.parm"
    save_parm(path, {"FTSS_ALPHA1": 0.25, "FS_PERIODS": 80})
    assert load_parm(path) == ({"FTSS_ALPHA1": 0.25, "FS_PERIODS": 80.0}, [])
    t = _table(params_file=str(path))
    assert t.value("FTSS_ALPHA1") == 0.25 and t.value("FS_PERIODS") == 80
    (tmp_path / "bad.parm").write_text("FTSS_ALPHA1 0.2\nFTSS_BETA1\n")
    values, [problem] = load_parm(tmp_path / "bad.parm")
    assert values == {"FTSS_ALPHA1": 0.2} and "bad.parm:2: expected NAME VALUE" in problem
    for what, why in [("zero", "binary"), ("folder", "directory"), ("latin1", "not UTF-8")]:
        if what == "folder":
            (tmp_path / what).mkdir()
        else:
            (tmp_path / what).write_bytes(b"FTSS_ALPHA1 0.2\x00" if what == "zero" else "FTSS_P1 0,5 # é".encode("latin-1"))
        values, [problem] = load_parm(tmp_path / what)
        assert values == {} and why in problem, problem


def written(path, ok, timeout_s: float = 5.0) -> bool:
    """Whether the params file comes to hold values ``ok`` accepts within ``timeout_s`` (the
    service writes it off its loop, within a quarter second of a set)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if ok(load_parm(path)[0]):
            return True
        time.sleep(0.02)
    return False


_WRITER = """
import sys
from airship_fc.service.parameters import save_parm
a = {f"P{i:05d}": float(i) for i in range(20000)}
b = {f"P{i:05d}": float(-i) for i in range(20000)}
save_parm(sys.argv[1], a)
print("ready", flush=True)
while True:
    save_parm(sys.argv[1], b)
    save_parm(sys.argv[1], a)
"""


@pytest.mark.e2e
def test_the_parameter_file_survives_sigkill_mid_write(tmp_path):
    """A writer killed at arbitrary instants while it rewrites the file: what is left is the
    old file or the new one, whole — never a torn mix (write, fsync, rename)."""
    path = tmp_path / "p.parm"
    a = {f"P{i:05d}": float(i) for i in range(20000)}
    b = {f"P{i:05d}": float(-i) for i in range(20000)}
    seen = set()
    for k in range(12):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(0.003 * (k % 6))  # somewhere inside a write, or between two
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        got, _ = load_parm(path)
        assert got in (a, b), f"kill {k}: a torn file ({len(got)} entries)"
        seen.add("a" if got == a else "b")
        leftovers = [p for p in os.listdir(tmp_path) if p != "p.parm"]
        for p in leftovers:  # a temporary file the kill left behind is never the parameter file
            os.unlink(tmp_path / p)
    assert seen  # (which one depends on where each kill landed)


def _gcs_via_sitl(*service_args, params_file=None):
    """SITL (real time) with a ground station on its --out, the service behind it: the SITL
    routes the ground station's frames to the service and its answers back."""
    gcs = Peer(system_id=255, component_id=190)
    port = free_port()
    sitl = start_sitl(port, "--out", f"udpout:{LOOPBACK}:{gcs.port}", "--duration", "60")
    args = list(service_args) + (["--params", str(params_file)] if params_file else [])
    fc = start_service(port, "--duration", "30", *args)
    hb = gcs.receive(15.0, until=lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1)
    assert hb and hb[-1].get_srcComponent() == 1, "the service's heartbeat never reached the ground station"
    return gcs, sitl, fc


def _values(msgs):
    return [m for m in msgs if m.get_type() == "PARAM_VALUE" and m.get_srcComponent() == 1]


def _stop(gcs, sitl, fc):
    fc.terminate()
    rc, out, err = finish(fc)
    sitl.terminate()
    finish(sitl)
    gcs.close()
    return rc, out, err


@pytest.mark.e2e
def test_a_ground_station_lists_reads_and_sets_parameters_through_the_sitl(tmp_path):
    params = tmp_path / "airship.parm"
    gcs, sitl, fc = _gcs_via_sitl(params_file=params)
    try:
        gcs.send(mavlink.MAVLink_param_request_list_message(1, 1))
        got = gcs.receive(10.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_index == m.param_count - 1)
        vals = _values(got)
        count = vals[0].param_count
        assert count == len(documented_parameters()) and sorted(v.param_index for v in vals) == list(range(count))
        by_name = {v.param_id: v for v in vals}
        assert by_name["FS_PERIODS"].param_type == mavlink.MAV_PARAM_TYPE_INT32
        assert by_name["FTSS_ALPHA1"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
        # a lost PARAM_VALUE is re-read by index and by name (what a GCS does for the gaps)
        i = by_name["FTSS_BETA1"].param_index
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"", i))
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"FTSS_BETA1", -1))
        reads = []
        while len([r for r in reads if r.param_id == "FTSS_BETA1"]) < 2:
            more = _values(gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE"))
            assert more, "a read was not answered"
            reads += more
        assert [(r.param_id, r.param_index) for r in reads if r.param_id == "FTSS_BETA1"] == [("FTSS_BETA1", i)] * 2
        # a good set: answered with the new value (as float32), persisted
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"FTSS_ALPHA1", 0.45, mavlink.MAV_PARAM_TYPE_REAL32))
        ans = _values(gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE"))
        assert ans[-1].param_id == "FTSS_ALPHA1" and ans[-1].param_value == pytest.approx(float32(0.45))
        assert written(params, lambda v: v == {"FTSS_ALPHA1": pytest.approx(0.45)})
        # repeated (its answer was lost): the same answer, nothing else changes
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"FTSS_ALPHA1", 0.45, mavlink.MAV_PARAM_TYPE_REAL32))
        ans = _values(gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE"))
        assert ans[-1].param_value == pytest.approx(float32(0.45))
        # out of range: the unchanged value, and a STATUSTEXT saying why
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"FTSS_P1", 1.5, mavlink.MAV_PARAM_TYPE_REAL32))
        got = gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "FTSS_P1")
        assert _values(got)[-1].param_value == pytest.approx(0.65)
        got += gcs.receive(1.0, until=lambda m: m.get_type() == "STATUSTEXT" and "FTSS_P1" in m.text)
        assert any(m.get_type() == "STATUSTEXT" and m.text == "FTSS_P1: 1.5 refused: >= 0.01 and < 1" for m in got)
        # the bound schedule while tracking: refused
        gcs.send(mavlink.MAVLink_param_set_message(1, 1, b"BND_W0_N", 60.0, mavlink.MAV_PARAM_TYPE_REAL32))
        got = gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "BND_W0_N")
        assert _values(got)[-1].param_value == pytest.approx(50.0)
        # an unknown name is not answered with a value
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"NOPE", -1))
        assert not _values(gcs.receive(1.0))
    finally:
        rc, out, err = _stop(gcs, sitl, fc)
    s = summary(out)
    assert s["parameters"]["refused"] == 2 and s["parameters"]["set"] == {"FTSS_ALPHA1": pytest.approx(0.45)}
    assert s["rejected_by_reason"].get("param_unknown") == 1
    # the next run starts with the persisted value
    gcs, sitl, fc = _gcs_via_sitl(params_file=params)
    try:
        gcs.send(mavlink.MAVLink_param_request_read_message(1, 1, b"FTSS_ALPHA1", -1))
        got = gcs.receive(5.0, until=lambda m: m.get_type() == "PARAM_VALUE")
        assert _values(got)[-1].param_value == pytest.approx(float32(0.45))
    finally:
        _stop(gcs, sitl, fc)


@pytest.mark.unit
def test_the_parameter_reference_in_the_docs_is_the_one_the_code_makes():
    from pathlib import Path

    from tools.param_docs import document

    doc = (Path(__file__).resolve().parent.parent / "docs" / "parameters.md").read_text()
    assert doc == document(), "run: python -m tools.param_docs"


@pytest.mark.unit
def test_telemetry_rates_are_parameters_applied_from_the_next_period():
    service = ControlService(ServiceConfig(), paper_scenario())
    service.telemetry = TelemetryOut(None, service.config.telemetry.rates_hz, service.dt, "accel-free")  # no session
    assert service.telemetry.every["state"] == 10  # 10 Hz of 100
    assert service.parameters.table.set("TEL_STATE", 25.0) == 25.0
    assert service.telemetry.every["state"] == 4 and service.config.telemetry.rates_hz["state"] == 25.0
    service.parameters.table.set("TEL_WRENCH", 0.0)  # off
    assert not any(service.telemetry._due("wrench", n) for n in range(200))
    with pytest.raises(ParamRefused, match="telemetry.rates_hz.status"):
        service.parameters.table.set("TEL_STATUS", -1.0)
    assert service.config.telemetry.rates_hz["status"] == 1.0


@pytest.mark.unit
def test_wrench_limits_are_parameters_of_a_scenario_that_has_them_and_not_while_tracking():
    table = _table(load_scenario("airship_fc/data/gust_saturation.toml"))
    names = [p.name for p in table.params]
    assert len(table) == len(documented_parameters()) + 12 and names[-12:] == [f"LIM_{k}_{a}" for k in ("MAG", "RATE")
                                                 for a in ("FX", "FY", "FZ", "MX", "MY", "MZ")]
    assert table.value("LIM_MAG_FX") == 1e5  # the scenario's [limits] force_n
    with pytest.raises(ParamRefused, match="cannot change while tracking"):
        table.set("LIM_MAG_FX", 5e4, tracking=True)
    with pytest.raises(ParamRefused, match="limits.magnitude"):
        table.set("LIM_MAG_FX", -1.0)
    assert table.set("LIM_MAG_FX", 5e4) == 5e4 and table.value("LIM_MAG_FY") == 1e5
    assert len(_table()) == len(documented_parameters()) and not any(p.name.startswith("LIM_") for p in _table().params)  # none: no [limits]
