"""MAVSDK — MAVSDK-Python from PyPI (the native binding, ``mavsdk`` 4.x, which carries its own
libmavsdk), with its defaults: a ground station of system 245, component 190, listening — operating
the airship as it operates PX4 and ArduPilot (issue 29): discovery, telemetry, info, parameters,
actions and modes, missions (mission_raw and mission), on the SITL's ground-station output and on
``airship-fc run --sitl --out``. Real processes, real UDP on 127.0.0.1. Each call's time is
printed (shown with ``-s``, and in the report when a test fails)."""

import asyncio
import math
import time
from pathlib import Path

import mavsdk  # MAVSDK-Python from PyPI: the README's test command installs it
import pytest
from mavsdk import ComponentType, Configuration
from mavsdk.asyncio import Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission import MissionItem as HighLevelItem
from mavsdk.plugins.mission import MissionPlan
from mavsdk.plugins.mission_raw import MissionItem
from mavsdk.plugins.telemetry import FlightMode

from airship_fc.mavlink.state import Home, ned_to_global
from tests.mavlink_peer import LOOPBACK, free_port, start, start_service, start_sitl, stop_flight, summary

pytestmark = pytest.mark.e2e

SCENARIO = str(Path(__file__).parent / "data" / "at_rest.toml")
HOME = Home(47.397742, 8.545594, 0.0)  # the SITL's
#: three waypoints 20 m apart near where the at-rest airship starts (NED m)
POINTS = [(1990.0, 2050.0, -18930.0), (1990.0, 2070.0, -18930.0), (1975.0, 2070.0, -18935.0)]
CALL_S = 15.0  # the longest any one call may take (MAVSDK's own timeouts are 0.5 s x retries)


async def timed(log: list, what: str, awaitable, timeout_s: float = CALL_S):
    """``awaitable``'s result, its wall time in ``log``; a timeout fails naming the call."""
    t0 = time.monotonic()
    try:
        result = await asyncio.wait_for(awaitable, timeout_s)
    except asyncio.TimeoutError:
        pytest.fail(f"MAVSDK {what}: no result in {timeout_s} s; so far: {log}")
    log.append((what, round(time.monotonic() - t0, 2)))
    return result


async def first(stream, where=lambda x: True):
    """The first value of a MAVSDK subscription satisfying ``where``."""
    async for value in stream:
        if where(value):
            return value


async def until(ask, timeout_s: float = 5.0):
    """Ask ``ask()`` (a MAVSDK query) again until it answers True (the vehicle's next message
    makes it so); fails at ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not await ask():
        assert time.monotonic() < end, f"{ask.__name__} still False after {timeout_s} s"
        await asyncio.sleep(0.05)
    return True


def raw_items() -> list:
    """The three waypoints as mission_raw items: NAV_WAYPOINT, relative altitude, item 0 current."""
    items = []
    for seq, (n, e, d) in enumerate(POINTS):
        lat, lon, alt = ned_to_global(n, e, d, HOME)
        items.append(MissionItem(seq, 6, 16, 1 if seq == 0 else 0, 1, 0.0, 2.0, 0.0, math.nan,
                                 int(round(lat * 1e7)), int(round(lon * 1e7)), float(alt - HOME.alt_m), 0))
    return items


def as_tuple(item) -> tuple:
    return (item.seq, item.frame, item.command, item.current, item.autocontinue, item.param1, item.param2,
            item.x, item.y, item.z, item.mission_type)


async def mission_raw_round_trip(log: list, raw, tel) -> None:
    """The three waypoints uploaded with mission_raw, downloaded back identical, started, and the
    flight mode Mission in telemetry."""
    items = raw_items()
    await timed(log, "mission_raw.upload_mission", raw.upload_mission(items))
    back = await timed(log, "mission_raw.download_mission", raw.download_mission())
    assert [as_tuple(b) for b in back] == [as_tuple(i) for i in items]
    await timed(log, "mission_raw.start_mission", raw.start_mission())
    await timed(log, "MISSION in telemetry", first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.MISSION))


def run_session(session, log: list, fc, sitl=None) -> str:
    """Run the MAVSDK ``session`` (its call times printed), then stop the flight's processes;
    the service must exit cleanly: its stdout (the summary)."""
    try:
        asyncio.run(session())
        print("MAVSDK calls (s):", log)
    finally:
        rc, out, err = stop_flight(fc, sitl)
    assert rc == 0, err[-2000:]
    return out


async def connect(port: int, log: list):
    """MAVSDK as a ground station with its defaults, listening on ``port``: the first autopilot."""
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.add_any_connection(f"udpin://{LOOPBACK}:{port}")
    system = await timed(log, "first_autopilot", m.first_autopilot(timeout_s=CALL_S), CALL_S + 5)
    assert system is not None, "no autopilot discovered"
    return m, system


def test_mavsdk_operates_the_airship_on_the_sitls_output():
    """On the SITL's output, the service behind it: discovery finds component 1 (the service)
    with the airframe beside it; position, attitude, armed, home, health all OK (one SYS_STATUS),
    the flight mode named; the version; every parameter, integers bytewise as MAVSDK reads them,
    a set applied, a refused one failed with PARAM_ERROR's reason; disarm/arm/hold/return
    acknowledged and seen in telemetry; a 3-waypoint mission uploaded with mission_raw,
    downloaded identical, started, and every item reached in order, item 0 first."""
    gcs, port = free_port(), free_port()
    sitl = start_sitl(port, "--scenario", SCENARIO, "--rate", "10", "--out", f"udp:{LOOPBACK}:{gcs}",
                      "--duration", "400")
    fc = start_service(port, "--scenario", SCENARIO, "--rate", "10", "--mode", "loiter", "--duration", "380",
                       "--no-telemetry")
    log: list = []

    async def session():
        m, system = await connect(gcs, log)
        try:
            assert sorted(await system.component_ids()) == [1, 158]
            tel, par, act, info, raw = (TelemetryAsync(system), ParamAsync(system), ActionAsync(system),
                                        InfoAsync(system), MissionRawAsync(system))
            pos = await timed(log, "telemetry.position", first(tel.subscribe_position()))
            n, e, d = POINTS[0]
            assert abs(pos.relative_altitude_m - 18930.0) < 20.0
            await timed(log, "telemetry.attitude_euler", first(tel.subscribe_attitude_euler()))
            assert await timed(log, "telemetry.armed", first(tel.subscribe_armed())) is True
            await timed(log, "telemetry.home", first(tel.subscribe_home()))
            assert await timed(log, "telemetry.health_all_ok", first(tel.subscribe_health_all_ok())) is True
            assert await timed(log, "telemetry.flight_mode", first(tel.subscribe_flight_mode(),
                                                                    lambda f: f == FlightMode.HOLD)) == FlightMode.HOLD
            version = await timed(log, "info.get_version", info.get_version())
            assert (version.flight_sw_major, version.flight_sw_minor) >= (0, 1)
            every = await timed(log, "param.get_all_params", par.get_all_params())
            ints = {p.name: p.value for p in every.int_params}
            assert ints["FS_PERIODS"] == 50 and ints["MIS_HOME_ITEM"] == 2 and len(every.float_params) > 90
            assert await timed(log, "param.get_param_int", par.get_param_int("FS_PERIODS")) == 50
            await timed(log, "param.set_param_int", par.set_param_int("FS_PERIODS", 60))
            assert await par.get_param_int("FS_PERIODS") == 60
            for name, value in (("MIS_SPEED", 5.0), ("MIS_ACCEL", 1.0), ("MIS_YAW_RATE", 30.0), ("MIS_YAW_ACCEL", 30.0)):
                await timed(log, f"param.set_param_float {name}", par.set_param_float(name, value))
            with pytest.raises(mavsdk.MavsdkError, match="VALUE_OUT_OF_RANGE"):
                await timed(log, "param.set_param_float refused", par.set_param_float("FTSS_P1", 1.5))
            await timed(log, "action.disarm", act.disarm())
            await timed(log, "disarmed in telemetry", first(tel.subscribe_armed(), lambda a: a is False))
            await timed(log, "action.arm", act.arm())
            await timed(log, "armed in telemetry", first(tel.subscribe_armed(), lambda a: a is True))
            await timed(log, "action.return_to_launch", act.return_to_launch())
            await timed(log, "RTL in telemetry", first(tel.subscribe_flight_mode(),
                                                       lambda f: f == FlightMode.RETURN_TO_LAUNCH))
            await timed(log, "action.hold", act.hold())
            await timed(log, "HOLD in telemetry", first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD))
            await mission_raw_round_trip(log, raw, tel)
            progress = []
            await timed(log, "mission flown", first(raw.subscribe_mission_progress(),
                                                    lambda p: progress.append(p.current) or p.current == p.total == 3),
                        240.0)
            assert sorted(set(progress)) == [c for c in dict.fromkeys(progress)]  # never back
            await timed(log, "mission_raw.is_mission_finished", until(raw.is_mission_finished))
        finally:
            m.destroy()

    out = run_session(session, log, fc, sitl)
    mission = summary(out)["mission"]
    assert mission["reached"] == [0, 1, 2] and mission["items"] == 3  # every item, in order, item 0 first


def test_mavsdk_operates_run_sitl_out_and_flies_a_high_level_mission_upload():
    """``airship-fc run --sitl --out`` (one command): the same discovery, the vehicle's position
    (the service's state of it, not only its own messages), home, health, the named flight mode,
    the version, parameters, disarm/arm/hold/return; a mission_raw mission uploaded, downloaded
    identical and started; a high-level ``mission`` plan uploaded and downloaded back item for
    item."""
    gcs, port = free_port(), free_port()
    fc = start(["airship_fc.cli", "run", "--sitl", "--connect", f"udpout:{LOOPBACK}:{port}", "--out",
                f"udp:{LOOPBACK}:{gcs}", "--duration", "120", "--no-telemetry"])
    log: list = []

    async def session():
        m, system = await connect(gcs, log)
        try:
            tel, par, act, mission, raw, info = (TelemetryAsync(system), ParamAsync(system), ActionAsync(system),
                                                 MissionAsync(system), MissionRawAsync(system), InfoAsync(system))
            pos = await timed(log, "telemetry.position", first(tel.subscribe_position()))
            assert abs(pos.relative_altitude_m - 18930.0) < 100.0  # the paper's airship, about home
            await timed(log, "telemetry.home", first(tel.subscribe_home()))
            assert await timed(log, "telemetry.health_all_ok", first(tel.subscribe_health_all_ok())) is True
            await timed(log, "info.get_version", info.get_version())
            await timed(log, "action.disarm", act.disarm())
            await timed(log, "disarmed in telemetry", first(tel.subscribe_armed(), lambda a: a is False))
            await timed(log, "action.arm", act.arm())
            await timed(log, "armed in telemetry", first(tel.subscribe_armed(), lambda a: a is True))
            assert await timed(log, "telemetry.flight_mode", first(tel.subscribe_flight_mode(),
                                                                    lambda f: f == FlightMode.MISSION)) == \
                FlightMode.MISSION  # tracking the paper's reference
            every = await timed(log, "param.get_all_params", par.get_all_params())
            assert {p.name: p.value for p in every.int_params}["FS_PERIODS"] == 50
            await timed(log, "action.hold", act.hold())
            await timed(log, "HOLD in telemetry", first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD))
            await timed(log, "action.return_to_launch", act.return_to_launch())
            await timed(log, "RTL in telemetry", first(tel.subscribe_flight_mode(),
                                                       lambda f: f == FlightMode.RETURN_TO_LAUNCH))
            await mission_raw_round_trip(log, raw, tel)
            plan = []
            for n, e, d in POINTS:
                lat, lon, alt = ned_to_global(n, e, d, HOME)
                plan.append(HighLevelItem(lat, lon, float(alt - HOME.alt_m), 2.0, True, math.nan, math.nan,
                                          HighLevelItem.CameraAction.NONE, 10.0, math.nan, 2.0, math.nan, math.nan,
                                          HighLevelItem.VehicleAction.NONE))
            await timed(log, "mission.upload_mission", mission.upload_mission(MissionPlan(plan)))
            back = await timed(log, "mission.download_mission", mission.download_mission())
            assert len(back.mission_items) == len(plan)
            for got, sent in zip(back.mission_items, plan):  # positions to the 1e-7 degree the wire carries
                assert (got.latitude_deg, got.longitude_deg) == pytest.approx((sent.latitude_deg, sent.longitude_deg),
                                                                              abs=1.5e-7)
                assert (got.relative_altitude_m, got.loiter_time_s, got.speed_m_s) == \
                    pytest.approx((sent.relative_altitude_m, sent.loiter_time_s, sent.speed_m_s))
        finally:
            m.destroy()

    run_session(session, log, fc)
