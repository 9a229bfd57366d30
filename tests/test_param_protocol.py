"""The MAVLink parameter microservice (mavlink.io/en/services/parameter.html) at the protocol
level, in-process: a ground station's PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET,
packed as a ground station packs them (system 255, component 190) and parsed as the vehicle's
link parses them, handed to :meth:`ParamProtocol.handle`; the vehicle's PARAM_VALUE and
STATUSTEXT answers parsed back from the frames it sends. No socket, no process, no clock.

The spec's rules checked here: a list request is answered with every parameter, ``param_index``
0..``param_count``-1, one ``param_count``; a read by index ignores ``param_id``, a read by name
uses ``param_index`` -1; a read of a parameter that does not exist is not answered; a PARAM_SET
of a known parameter is answered with PARAM_VALUE carrying the value in force, whether it was
set or not; ``param_id`` is NUL-terminated only when shorter than 16 characters.
tests/test_parameters.py covers the table itself (names, validation messages, the file's
atomicity) and the same protocol over real UDP through the SITL.
"""

import contextlib
import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from airship_fc.mavlink import messages
from airship_fc.mavlink.link import mavlink
from airship_fc.scenario import load_scenario, paper_scenario
from airship_fc.service.config import ServiceConfig
from airship_fc.service.param_protocol import ParamProtocol
from airship_fc.service.parameters import MAX_NAME, Group, ParameterTable, load_parm
from airship_fc.service.service import ControlService

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parent.parent
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32
GCS_ID = (255, 190)  # a ground station (ServiceConfig's default command source is system 255)
VEHICLE_ID = (1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)  # the service (ServiceConfig's system_id, component_id)
#: the integer parameters (control periods): MAV_PARAM_TYPE_INT32, encoded bytewise (docs/parameters.md)
INTEGER_PARAMS = {"FS_PERIODS", "FS_RECOV_PER", "MIS_HOME_ITEM"}


def float32(v: float) -> float:
    """What a value becomes on the wire (param_value is a float)."""
    return float(np.float32(v))


def documented_parameters() -> list[tuple[int, str, float, bool]]:
    """docs/parameters.md's table: (index, name, default, settable in flight), in its order."""
    return [(i, name, default, flying) for i, name, default, _, flying in documented_ranges()]


def documented_ranges() -> list[tuple[int, str, float, str, bool]]:
    """docs/parameters.md's table with each parameter's range as written there."""
    rows = re.findall(r"^\| (\d+) \| `(\w+)` \| [^|]* \| ([^|]+) \| ([^|]+) \| (yes|no) \|",
                      (ROOT / "docs" / "parameters.md").read_text(), flags=re.M)
    return [(int(i), name, float(default), limits.strip(), flying == "yes") for i, name, default, limits, flying in rows]


# -- a ground station, in-process ----------------------------------------------------------------
class Gcs:
    """A ground station talking to ``proto`` (a ParamProtocol): :meth:`ask` packs a message as a
    ground station does, parses it as the vehicle's link does, hands it to ``proto.handle`` and
    returns what the vehicle sent in answer, parsed from its frames (``frames`` collects them, the
    vehicle's side appends to it)."""

    def __init__(self, proto: ParamProtocol, frames: list):
        self.proto, self.frames = proto, frames
        self._packer = mavlink.MAVLink(None, srcSystem=GCS_ID[0], srcComponent=GCS_ID[1])
        self._vehicle_side = mavlink.MAVLink(None)
        self._gcs_side = mavlink.MAVLink(None)

    def ask(self, msg) -> list:
        (request,) = self._vehicle_side.parse_buffer(msg.pack(self._packer))
        assert (request.get_srcSystem(), request.get_srcComponent()) == GCS_ID
        self.frames.clear()
        self.proto.handle(request, 0.0)
        return self.heard()

    def heard(self) -> list:
        """What the vehicle sent since the last request, as the ground station parses it."""
        return [m for frame in self.frames for m in self._gcs_side.parse_buffer(frame)]

    def request_list(self) -> list:
        return self.ask(mavlink.MAVLink_param_request_list_message(*VEHICLE_ID))

    def read(self, name: str = "", index: int = -1) -> list:
        return self.ask(mavlink.MAVLink_param_request_read_message(*VEHICLE_ID, name.encode(), index))

    def set(self, name: str, value: float, param_type: int = REAL32) -> list:
        return self.ask(mavlink.MAVLink_param_set_message(*VEHICLE_ID, name.encode(), value, param_type))


class EventSink:
    """Stands in for the telemetry the service's events go to (``EventLog.telemetry``)."""

    def __init__(self):
        self.got = []

    def events(self, step, events) -> None:
        self.got += events

    def named(self, name: str) -> list:
        return [e for e in self.got if e.name == name]


def service(scenario=None, **config) -> tuple[ControlService, Gcs, EventSink]:
    """The control service built in-process (not running), a ground station on its parameter
    microservice (every frame the service sends is what the ground station hears) and the events
    it publishes."""
    svc = ControlService(ServiceConfig(**config), scenario or paper_scenario())
    frames: list = []
    svc.link.endpoint.frame_sink = lambda way, frame: frames.append(frame) if way == "out" else None
    svc.events.telemetry = sink = EventSink()
    return svc, Gcs(svc.parameters, frames), sink


def types(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def only_value(msgs):
    """The single PARAM_VALUE of an answer."""
    values = [m for m in msgs if m.get_type() == "PARAM_VALUE"]
    assert len(values) == 1, f"expected one PARAM_VALUE, got {types(msgs)}"
    return values[0]


def saved(gcs: "Gcs", path) -> dict:
    """What the params file holds once the writer has written what was set (it writes off the
    loop: flushed first); its lines must all read back."""
    assert gcs.proto.store.flush(), "the parameter writer did not finish"
    values, problems = load_parm(path)
    assert problems == []
    return values


def texts(msgs) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def int_of(v) -> int:
    """An INT32 PARAM_VALUE's integer, decoded bytewise as MAVSDK does (its four bytes)."""
    return struct.unpack("<i", struct.pack("<f", v.param_value))[0]


def bytewise(n: int) -> float:
    """The param_value a client sends for the INT32 ``n``, encoded bytewise."""
    return struct.unpack("<f", struct.pack("<i", n))[0]


def as_tuple(v) -> tuple:
    return v.param_id, v.param_value, v.param_type, v.param_count, v.param_index


# -- PARAM_REQUEST_LIST --------------------------------------------------------------------------
def test_a_list_request_sends_every_documented_parameter_once_in_index_order():
    """PARAM_REQUEST_LIST: one PARAM_VALUE per parameter, param_index 0..param_count-1 in order,
    every one with the same param_count; the names (unique, ≤ 16 ASCII characters) at the indices
    docs/parameters.md gives them, with their documented defaults; the control periods INT32
    encoded bytewise (the integer's bytes, little-endian, in the float field), the rest REAL32."""
    _, gcs, _ = service()
    got = gcs.request_list()
    doc = documented_parameters()
    assert types(got) == ["PARAM_VALUE"] * len(doc)
    assert [v.param_index for v in got] == list(range(len(doc)))
    assert {v.param_count for v in got} == {len(doc)}
    names = [v.param_id for v in got]
    assert len(set(names)) == len(names) and all(0 < len(n) <= MAX_NAME and n.isascii() for n in names)
    assert [(v.param_index, v.param_id) for v in got] == [(i, name) for i, name, _, _ in doc]
    for v, (_, name, default, _) in zip(got, doc):
        if name in INTEGER_PARAMS:
            assert v.param_type == INT32 and int_of(v) == default >= 1, name
        else:
            assert v.param_type == REAL32, name
            assert v.param_value == pytest.approx(default, rel=1e-5), name  # the doc prints 6 digits


def test_a_list_request_is_answered_alike_every_time_and_by_every_run():
    """The index of a parameter is stable: a second list request, and a second service built
    from the same scenario, give the same name and value at every index (a ground station's
    cache keyed by index stays right)."""
    _, gcs, _ = service()
    first = [as_tuple(v) for v in gcs.request_list()]
    assert [as_tuple(v) for v in gcs.request_list()] == first
    _, other, _ = service()
    assert [as_tuple(v) for v in other.request_list()] == first


def test_a_scenario_with_limits_lists_its_twelve_limits_after_the_others_with_one_count():
    """With [limits]: the documented parameters keep their indices, the wrench limits follow, and
    param_count counts them all on every PARAM_VALUE."""
    _, gcs, _ = service(load_scenario(str(ROOT / "airship_fc" / "data" / "gust_saturation.toml")))
    got = gcs.request_list()
    doc = [name for _, name, _, _ in documented_parameters()]
    assert [v.param_index for v in got] == list(range(len(got))) and {v.param_count for v in got} == {len(got)}
    assert [v.param_id for v in got[:len(doc)]] == doc
    assert len(got) == len(doc) + 12 and all(v.param_id.startswith("LIM_") for v in got[len(doc):])


# -- PARAM_REQUEST_READ --------------------------------------------------------------------------
def test_a_read_by_name_and_a_read_by_index_answer_the_same_parameter_as_the_list():
    """For every parameter: PARAM_REQUEST_READ by index (param_id then ignored, even when it names
    another parameter) and by name (param_index -1) each get one PARAM_VALUE, identical to the
    one the list sent at that index."""
    _, gcs, _ = service()
    listed = gcs.request_list()
    n = len(listed)
    for i, v in enumerate(listed):
        decoy = listed[(i + 1) % n].param_id  # the spec: with param_index >= 0 the id is ignored
        by_index = only_value(gcs.read(decoy, index=i))
        by_name = only_value(gcs.read(v.param_id, index=-1))
        assert as_tuple(by_index) == as_tuple(by_name) == as_tuple(v)


def param_error(got, name: str, index: int, error: int) -> None:
    """``got`` holds exactly one PARAM_ERROR: to the ground station that asked, naming the
    parameter as it was asked for, with ``error``."""
    (e,) = [m for m in got if m.get_type() == "PARAM_ERROR"]
    assert (e.target_system, e.target_component) == GCS_ID
    assert (e.param_id, e.param_index, e.error) == (name, index, error)


def test_reads_of_parameters_that_do_not_exist_get_param_error_and_are_counted():
    """An unknown name (also a prefix of a real one), an index past the end: no PARAM_VALUE, one
    PARAM_ERROR DOES_NOT_EXIST naming what was asked (by name with index -1, by index with an empty
    id), each counted in the service's rejected_by_reason."""
    svc, gcs, _ = service()
    n = len(svc.parameters.table)
    for name in ("NO_SUCH_PARAM", "FTSS_ALPHA", "FTSS_ALPHA12", ""):
        got = gcs.read(name)
        assert types(got) == ["PARAM_ERROR"], name
        param_error(got, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
    for index in (n, n + 1, 32767):
        got = gcs.read("FTSS_ALPHA1", index=index)  # by index: the valid name is ignored
        assert types(got) == ["PARAM_ERROR"], index
        param_error(got, "", index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
    summary = svc.summary()
    rejected = summary["rejected_by_reason"]
    assert rejected.get("param_unknown") == 4 and rejected.get("param_index_unknown") == 3
    assert summary["parameters"]["param_errors_sent"] == {"DOES_NOT_EXIST": 7}


# -- PARAM_SET -----------------------------------------------------------------------------------
def test_a_set_gain_retunes_the_flying_law_and_is_echoed_with_the_new_value():
    """PARAM_SET of a gain while tracking: the law the control step takes has the new gain, the
    answer is one PARAM_VALUE (at the parameter's list index, the same param_count) with the new
    value, then the STATUSTEXT saying it; a read returns it; the change is published as an event
    and reported among the values set."""
    svc, gcs, sink = service()
    listed = {v.param_id: v for v in gcs.request_list()}
    before = svc.controller.law.gains.alpha1
    got = gcs.set("FTSS_ALPHA1", 0.45)
    assert types(got) == ["PARAM_VALUE", "STATUSTEXT"]  # the answer first
    echo = got[0]
    assert (echo.param_id, echo.param_type) == ("FTSS_ALPHA1", REAL32)
    assert (echo.param_index, echo.param_count) == (listed["FTSS_ALPHA1"].param_index, len(listed))
    assert echo.param_value == float32(0.45) != float32(before)
    assert svc.controller.law.gains.alpha1 == float32(0.45)
    assert svc.controller.record.law.ftss.alpha1 == float32(0.45)  # what the control step reads
    (said,) = texts(got)
    assert said.startswith("FTSS_ALPHA1") and "0.45" in said
    assert as_tuple(only_value(gcs.read("FTSS_ALPHA1"))) == as_tuple(echo)
    (event,) = sink.named("param_set")
    assert "FTSS_ALPHA1" in event.detail and "0.45" in event.detail
    assert svc.summary()["parameters"]["set"] == {"FTSS_ALPHA1": float32(0.45)}


def test_an_integer_set_reaches_the_mode_machine_and_is_echoed_as_int32():
    """PARAM_SET of FS_PERIODS (INT32, bytewise, as MAVSDK sends it; and REAL32 with a whole
    value, as pymavlink and MAVProxy send it): the mode machine's failsafe counts the new number
    of periods, the echo is INT32 with that value, bytewise."""
    svc, gcs, _ = service()
    assert svc.modes.failsafe_periods != 80
    echo = only_value(gcs.set("FS_PERIODS", bytewise(80), INT32))
    assert (echo.param_id, echo.param_type, int_of(echo)) == ("FS_PERIODS", INT32, 80)
    assert svc.modes.failsafe_periods == 80
    echo = only_value(gcs.set("FS_PERIODS", 90.0, REAL32))
    assert (echo.param_type, int_of(echo)) == (INT32, 90) and svc.modes.failsafe_periods == 90
    echo = only_value(gcs.set("FS_PERIODS", bytewise(80), INT32))
    assert svc.modes.failsafe_periods == 80 and svc.config.failsafe_periods == 80


def test_a_set_of_the_bound_schedule_applies_in_standby_and_is_refused_once_flying():
    """Whether the vehicle flies is asked at each PARAM_SET: the same microservice applies a bound
    in standby and refuses the next one once tracking (answered PARAM_ERROR PERMISSION_DENIED and
    the value in force)."""
    svc = ControlService(ServiceConfig(mode="standby"), paper_scenario())
    flying = [False]
    frames: list = []
    vehicle = mavlink.MAVLink(None, srcSystem=VEHICLE_ID[0], srcComponent=VEHICLE_ID[1])
    proto = ParamProtocol(svc.parameters.table, lambda m: frames.append(m.pack(vehicle)),
                          lambda text: frames.append(messages.statustext(text).pack(vehicle)),
                          lambda events: None, lambda: flying[0], None)
    gcs = Gcs(proto, frames)
    assert only_value(gcs.set("BND_W0_N", 60.0)).param_value == 60.0
    assert svc.controller.base_bound.initial[0] == 60.0
    flying[0] = True
    got = gcs.set("BND_W0_N", 70.0)
    assert only_value(got).param_value == 60.0 and svc.controller.base_bound.initial[0] == 60.0
    assert proto.refused == 1 and any("cannot change while tracking" in t for t in texts(got))
    param_error(got, "BND_W0_N", -1, mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED)  # valid, but not now


def test_exactly_the_parameters_documented_as_not_in_flight_are_refused_while_tracking():
    """While tracking, a PARAM_SET of each parameter to the value it already has: refused exactly
    for those docs/parameters.md says cannot change in flight, accepted for every other; every
    one answered with its value."""
    svc, gcs, _ = service()
    for _, name, _, in_flight in documented_parameters():
        old = svc.parameters.table.value(name)
        refused_before = svc.parameters.refused
        got = gcs.set(name, bytewise(int(old)) if name in INTEGER_PARAMS else old,
                      INT32 if name in INTEGER_PARAMS else REAL32)
        v = only_value(got)
        assert (int_of(v) if name in INTEGER_PARAMS else v.param_value) == float32(old), name
        assert svc.parameters.refused - refused_before == (0 if in_flight else 1), name


REFUSALS = [  # (name, value sent, its MAV_PARAM_TYPE, what the STATUSTEXT says after the name)
    pytest.param("FTSS_P1", 1.5, REAL32, "1.5 refused: >= 0.01 and < 1", id="out-of-range"),
    pytest.param("BND_W0_N", 60.0, REAL32, "cannot change while tracking", id="not-in-flight"),
    pytest.param("FS_PERIODS", 2.5, REAL32, "must be an integer", id="not-an-integer"),
    pytest.param("FS_PERIODS", bytewise(0), INT32, "refused", id="integer-out-of-range"),
    pytest.param("FTSS_ALPHA1", math.nan, REAL32, "nan is not a finite number", id="nan"),
    pytest.param("FTSS_ALPHA1", -math.inf, REAL32, "-inf is not a finite number", id="inf"),
    # issue 27: accepted before, and each destroyed control or the failsafe
    pytest.param("FTSS_ALPHA1", 1e38, REAL32, "<= 1000", id="absurd-gain"),
    pytest.param("AFO_L1", 1e38, REAL32, "<= 1000", id="absurd-observer-gain"),
    pytest.param("FTSS_G1", 3e38, REAL32, "<= 3", id="overflowing-exponent"),
    pytest.param("FS_PERIODS", bytewise(2_000_000_000), INT32, "1-1000", id="failsafe-off"),
    pytest.param("MIS_RADIUS", 1.4e-45, REAL32, ">= 0.1", id="denormal-radius"),
    # param_type must be the parameter's (an integer one also takes REAL32)
    pytest.param("FTSS_ALPHA1", 0.4, INT32, "param_type 6, expected REAL32", id="int-for-real"),
    pytest.param("FTSS_ALPHA1", 0.4, 255, "param_type 255, expected REAL32", id="no-such-type"),
    pytest.param("FS_PERIODS", 80.0, mavlink.MAV_PARAM_TYPE_REAL64, "param_type 10, expected INT32",
                 id="real64-for-int"),
]


@pytest.mark.parametrize("name, value, param_type, why", REFUSALS)
def test_a_refused_set_keeps_the_value_answers_with_it_and_says_why(name, value, param_type, why):
    """A PARAM_SET the vehicle refuses (while tracking): nothing changes anywhere (every value
    reads as before), the answer is PARAM_ERROR (TYPE_MISMATCH for a wrong param_type, else
    VALUE_OUT_OF_RANGE), then the PARAM_VALUE of the value in force (the spec: the current value
    whether the set succeeded or not), then a STATUSTEXT naming the parameter and the reason; the
    refusal is counted in the run's summary and published as an event."""
    svc, gcs, sink = service()
    before = [as_tuple(v) for v in gcs.request_list()]
    old = svc.parameters.table.value(name)
    got = gcs.set(name, value, param_type)
    assert types(got) == ["PARAM_ERROR", "PARAM_VALUE", "STATUSTEXT"]
    param_error(got, name, -1, 7 if "param_type" in why  # MAV_PARAM_ERROR_TYPE_MISMATCH (common.xml)
                else mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED if "tracking" in why
                else mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
    echo = got[1]
    assert echo.param_id == name and (int_of(echo) if name in INTEGER_PARAMS else echo.param_value) == float32(old)
    assert echo.param_type == (INT32 if name in INTEGER_PARAMS else REAL32)
    (said,) = texts(got)
    assert said.startswith(name) and why in said
    assert [as_tuple(v) for v in gcs.request_list()] == before
    report = svc.summary()["parameters"]
    assert report["refused"] == 1 and report["set"] == {}
    (event,) = sink.named("param_refused")
    assert name in event.detail and not sink.named("param_set")


def test_a_set_of_a_parameter_that_does_not_exist_gets_param_error_is_said_and_counted():
    """PARAM_SET of an unknown name: no PARAM_VALUE (there is no value to send), PARAM_ERROR
    DOES_NOT_EXIST and a STATUSTEXT naming it, counted in rejected_by_reason; no parameter changes."""
    svc, gcs, _ = service()
    before = [as_tuple(v) for v in gcs.request_list()]
    got = gcs.set("FTSS_ALPHA9", 0.5)
    assert types(got) == ["PARAM_ERROR", "STATUSTEXT"] and "FTSS_ALPHA9" in got[1].text and "unknown" in got[1].text
    param_error(got, "FTSS_ALPHA9", -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
    assert svc.summary()["rejected_by_reason"].get("param_unknown") == 1
    assert [as_tuple(v) for v in gcs.request_list()] == before


# -- names of 16 characters ----------------------------------------------------------------------
@dataclass(frozen=True)
class LongNames:
    """A group whose parameter names are 16 and 15 characters long: TST_SIXTEEN_CHAR, TST_SIXTEEN_CHA."""

    sixteen_char: float = 1.0
    sixteen_cha: float = 2.0


def long_names_protocol() -> tuple[ParamProtocol, Gcs, list]:
    held = [LongNames()]
    group = Group("test", "TST", lambda: held[0], lambda new: held.__setitem__(0, new),
                  {"sixteen_char": ("", "16 characters"), "sixteen_cha": ("", "15 characters")})
    frames: list = []
    vehicle = mavlink.MAVLink(None, srcSystem=VEHICLE_ID[0], srcComponent=VEHICLE_ID[1])
    proto = ParamProtocol(ParameterTable([group]), lambda m: frames.append(m.pack(vehicle)),
                          lambda text: frames.append(messages.statustext(text).pack(vehicle)),
                          lambda events: None, lambda: False, None)
    return proto, Gcs(proto, frames), frames


def test_a_sixteen_character_name_fills_param_id_without_a_nul_and_is_found_whole():
    """A name of MAX_NAME (16) characters goes out in all 16 bytes of param_id, no NUL; a ground
    station reads and sets it by its 16-character name (no terminator either), and the parameter
    whose name is its first 15 characters stays a different parameter."""
    long, short = "TST_SIXTEEN_CHAR", "TST_SIXTEEN_CHA"
    assert len(long) == MAX_NAME
    proto, gcs, frames = long_names_protocol()
    listed = gcs.request_list()
    assert [(v.param_id, v.param_index, v.param_count) for v in listed] == [(long, 0, 2), (short, 1, 2)]
    # PARAM_VALUE's payload: param_value f32, param_count u16, param_index u16, param_id char[16], param_type u8
    payload = frames[0][mavlink.HEADER_LEN_V2:]
    assert payload[8:24] == long.encode() and payload[24] == REAL32
    assert only_value(gcs.read(long)).param_index == 0 and only_value(gcs.read(short)).param_index == 1
    assert only_value(gcs.set(long, 5.0)).param_value == 5.0
    assert (proto.table.value(long), proto.table.value(short)) == (5.0, 2.0)
    assert only_value(gcs.set(short, 6.0)).param_id == short
    assert (proto.table.value(long), proto.table.value(short)) == (5.0, 6.0)


# -- persistence ---------------------------------------------------------------------------------
def test_a_set_value_is_persisted_and_the_next_run_starts_with_it(tmp_path):
    """With a params file: a value set over MAVLink is in the file at once; the next service built
    with that file flies with it (the law's gain, the mode machine's failsafe periods) and answers
    with it; a value set in that run joins the earlier one in the file."""
    path = tmp_path / "airship.parm"
    _, gcs, _ = service(params_file=str(path))
    gcs.set("FTSS_ALPHA1", 0.45)
    gcs.set("FS_PERIODS", bytewise(80), INT32)
    assert saved(gcs, path) == {"FTSS_ALPHA1": float32(0.45), "FS_PERIODS": 80.0}
    svc2, gcs2, _ = service(params_file=str(path))
    assert svc2.controller.law.gains.alpha1 == float32(0.45) and svc2.modes.failsafe_periods == 80
    assert only_value(gcs2.read("FTSS_ALPHA1")).param_value == float32(0.45)
    assert int_of(only_value(gcs2.read("FS_PERIODS"))) == 80
    gcs2.set("SM_K", 3.0)
    assert saved(gcs2, path) == {"FTSS_ALPHA1": float32(0.45), "FS_PERIODS": 80.0, "SM_K": 3.0}
    assert svc2.summary()["parameters"]["file"] == str(path)


def test_a_refused_set_is_not_persisted(tmp_path):
    """A refused PARAM_SET writes nothing: the next run starts from the scenario's value."""
    path = tmp_path / "airship.parm"
    _, gcs, _ = service(params_file=str(path))
    gcs.set("FTSS_P1", 1.5)
    gcs.set("BND_W0_N", 60.0)  # tracking: refused
    assert saved(gcs, path) == {}
    assert service(params_file=str(path))[0].parameters.table.value("FTSS_P1") == 0.65


def test_values_reached_by_accepted_sets_are_loaded_back_by_the_next_run(tmp_path):
    """The state a ground station reached through accepted PARAM_SETs is the state the next run
    starts with (the module: "the values persisted in earlier runs are applied at start"). The
    bound schedule checks Ω_0 >= Ω_t across two parameters: in standby, lowering Ω_t (BND_WT_N)
    to 2 m and then Ω_0 (BND_W0_N) to 3 m is accepted set by set, and must load back."""
    path = tmp_path / "airship.parm"
    _, gcs, _ = service(mode="standby", params_file=str(path))
    assert only_value(gcs.set("BND_WT_N", 2.0)).param_value == 2.0
    assert only_value(gcs.set("BND_W0_N", 3.0)).param_value == 3.0
    assert saved(gcs, path) == {"BND_WT_N": 2.0, "BND_W0_N": 3.0}
    table = service(mode="standby", params_file=str(path))[0].parameters.table
    assert (table.value("BND_W0_N"), table.value("BND_WT_N")) == (3.0, 2.0)


def test_a_set_that_cannot_be_persisted_is_still_answered_with_the_value_in_force(tmp_path):
    """The spec: after a PARAM_SET of a known parameter the vehicle sends PARAM_VALUE with the
    current value, whether the set succeeded or not. A params file that cannot be written (its
    directory is gone) must not swallow the answer: the ground station learns the value in
    force (else it re-sends, and the re-send is answered as a success that was never saved)."""
    svc, gcs, _ = service(params_file=str(tmp_path / "gone" / "airship.parm"))
    with contextlib.suppress(OSError):  # the link counts a handler's exception; the answer is what matters
        gcs.set("FTSS_ALPHA1", 0.45)
    in_force = svc.parameters.table.value("FTSS_ALPHA1")
    assert [(v.param_id, v.param_value) for v in gcs.heard() if v.get_type() == "PARAM_VALUE"] == \
        [("FTSS_ALPHA1", float32(in_force))]


@pytest.mark.parametrize("lines, bad, said", [
    pytest.param(["# by hand", "FTSS_ALPHA1 0.35", "", "FTSS_BETA1 = 0.4"], 4, "expected NAME VALUE",
                 id="three-fields"),
    pytest.param(["FTSS_ALPHA1 0.35", "FTSS_BETA1 zero"], 2, "expected NAME VALUE", id="not-a-number"),
    pytest.param(["FTSS_ALPHA1 0.35", "FTSS_BETA1"], 2, "expected NAME VALUE", id="no-value"),
    pytest.param(["FTSS_ALPHA1 0.35", "FTSS_BETA1 nan"], 2, "not a finite number", id="nan"),
])
def test_a_malformed_params_file_line_is_reported_and_skipped_and_the_rest_applied(tmp_path, lines, bad, said):
    """A params file with a malformed line (issue 27: a persisted bad line must never stop the
    start): the service starts, the good lines are in force, the summary names the file, the
    line and why."""
    path = tmp_path / "airship.parm"
    path.write_text("\n".join(lines) + "\n")
    svc = ControlService(ServiceConfig(params_file=str(path)), paper_scenario())
    assert svc.parameters.table.value("FTSS_ALPHA1") == 0.35
    assert svc.parameters.table.value("FTSS_BETA1") == 0.3  # the scenario's: the bad line skipped
    [why] = svc.summary()["parameters"]["load_skipped"]
    assert f"{path}:{bad}:" in why and said in why


@pytest.mark.parametrize("line, why", [
    pytest.param("FTSS_P1 1.5", ">= 0.01 and < 1", id="out-of-range"),
    pytest.param("FTSS_ALPHA1 1e38", "<= 1000", id="absurd-gain"),
    pytest.param("FS_PERIODS 2e9", "1-1000", id="failsafe-off"),
    pytest.param("FS_PERIODS 2.5", "must be an integer", id="not-an-integer"),
    pytest.param("TEL_STATE 500", "<= 100", id="telemetry"),
    pytest.param("LIM_MAG_FX 100", "no such parameter", id="another-scenarios"),
])
def test_a_params_file_value_the_vehicle_refuses_is_skipped_reported_and_kept_in_the_file(tmp_path, line, why):
    """A well-formed line whose value a PARAM_SET would be refused (issue 27: FS_PERIODS = 2e9
    switched the failsafe off for good; a persisted value must not stop the start either): the
    service starts with the scenario's value, the rest of the file applied, the summary says
    which line and why; the line stays in the file when a later set rewrites it (another
    scenario may use it: nothing is lost)."""
    path = tmp_path / "airship.parm"
    path.write_text(f"FTSS_BETA1 0.4\n{line}\n")
    name = line.split()[0]
    svc, gcs, _ = service(params_file=str(path))
    table = svc.parameters.table
    assert table.value("FTSS_BETA1") == 0.4
    if name in table.by_name:
        assert table.value(name) == service()[0].parameters.table.value(name)  # the scenario's
    [said] = svc.summary()["parameters"]["load_skipped"]
    assert said.startswith(name) and why in said
    gcs.set("SM_K", 3.0)
    assert saved(gcs, path) == {"FTSS_BETA1": 0.4, "SM_K": 3.0, name: float(line.split()[1])}
