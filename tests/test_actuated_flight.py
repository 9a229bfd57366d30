"""Flights on the airship's own propellers and fins: limits, failures, the bound governor, the
PID baseline, the into-wind heading, and the feasibility check (docs/decisions.md §17-19)."""

import json
import math
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from airship_fc.analysis.metrics import compute_metrics, schedule_varpi
from airship_fc.build import build_controller
from airship_fc.core.bounds import PrescribedBound
from airship_fc.core.controller import BoundGovernor
from airship_fc.core.reference import SplineTrajectory
from airship_fc.mavlink.tlog import read_tlog
from airship_fc.runtime.processes import free_port
from airship_fc.scenario import load_scenario
from airship_fc.simulation import simulate
from airship_fc.telemetry.mcap_read import read_samples

DATA = Path(str(resources.files("airship_fc") / "data"))
WIND = DATA / "stratosphere_wind.toml"
FAILURE = DATA / "stratosphere_prop_failure.toml"
ROOT = Path(__file__).resolve().parent.parent


def _inside(r, acts):
    lo, hi = acts.command_limits()
    return (np.all(r.commands >= lo - 1e-9) and np.all(r.commands <= hi + 1e-9)
            and np.all(r.positions >= lo - 1e-9) and np.all(r.positions <= hi + 1e-9))


@pytest.mark.sim
def test_every_command_and_position_stays_inside_its_limits_in_the_realistic_flight():
    sc = load_scenario(WIND)
    r = simulate(sc, duration_s=120.0)
    assert r.commands.shape == (12000, 12) and np.isfinite(r.commands).all() and np.isfinite(r.wrench).all()
    assert _inside(r, sc.truth_actuators)
    assert np.max(np.abs(r.e1_true) / r.varpi) < 1.0  # the truth inside its bound
    # the schedule starts with the first estimate, the scenario's bound (the error is inside it)
    sched = r.meta["schedule"]
    k0 = int(np.argmax(np.isfinite(r.y_est).all(axis=1)))
    assert sched["start_s"] == pytest.approx(r.t[k0]) and k0 > 0
    assert sched["initial"] == list(sc.bound.initial) and sched["final"] == list(sc.bound.final)
    # the governor only ever widens it (holds its clock or restarts it wider): never narrower
    assert np.all(schedule_varpi(r.t, sched)[k0:] <= r.varpi[k0:] * (1 + 1e-12))
    flown = np.max(np.abs(r.e1_true[k0:]) / r.varpi[k0:])
    assert compute_metrics(r)["schedule_max_normalized_error"] >= flown - 1e-12
    # what the truth was pushed with is what the actuators produce (not the law's demand)
    assert np.max(np.abs(r.wrench[:, :3])) <= np.sum(sc.truth_actuators.authority(20.0)[:3])


@pytest.mark.sim
def test_a_lost_propeller_is_detected_shared_out_reported_and_the_flight_goes_on():
    sc = load_scenario(FAILURE)
    r = simulate(sc, duration_s=230.0)
    act = r.meta["actuators"]
    assert act["faults"] == [[200.0, "starboard lost"]]
    assert act["failed"] == {"starboard": "lost"}
    (t_detect, text), (t_check, check) = act["events"]
    assert 200.0 < t_detect <= 200.6 and "starboard lost" in text and t_check == t_detect
    assert "bound schedule" in check
    i_thrust = act["commands"].index("starboard.thrust_n")
    k_detect = int(round(t_detect * 100))
    assert np.all(r.commands[k_detect + 1:, i_thrust] == 0.0)  # no longer asked of it
    assert np.all(r.positions[20001:, i_thrust] == 0.0)  # and it gives nothing
    assert _inside(r, sc.truth_actuators) and np.isfinite(r.wrench).all()
    # the others took its share: the truth stayed inside the bound through the failure
    assert np.max(np.abs(r.e1_true[19000:]) / r.varpi[19000:]) < 1.0


@pytest.mark.unit
def test_bound_governor_derivatives_follow_the_chain_rule():
    """ϖ̇ = σ ϖ'(s): the governor's ϖ̇ and ϖ̈ are the time derivatives of its own ϖ(t)."""
    b = PrescribedBound((40.0,) * 6, (5.0,) * 6, (0.05,) * 6)
    g = BoundGovernor(time_constant_s=2.0, threshold=0.5)
    dt = 0.01
    rows = []
    for k in range(3000):
        starving = 500 <= k < 1500  # held back for 10 s, then released
        rows.append(g.evaluate(b, dt, starving))
    w = np.array([r[0][0] for r in rows])
    wd = np.array([r[1][0] for r in rows])
    wdd = np.array([r[2][0] for r in rows])
    # forward differences: first order in dt (λ dt = 5e-4, dt / T = 5e-3)
    np.testing.assert_allclose(np.diff(w) / dt, wd[:-1], rtol=1e-3, atol=1e-3 * np.abs(wd).max())
    np.testing.assert_allclose(np.diff(wd) / dt, wdd[:-1], rtol=1e-2, atol=1e-2 * np.abs(wdd).max())
    assert 5.0 < g.held_s < 10.0  # σ relaxed toward 0 and back (2 s time constant)
    assert np.all(np.diff(w) <= 1e-12)  # never widens


@pytest.mark.unit
def test_into_wind_heading_and_its_derivatives_against_finite_differences():
    traj = SplineTrajectory([0, 100, 200, 300, 400, 500], [[0, 0, -19000], [0, 0, -19000], [200, 50, -19000],
                                                           [600, 100, -19000], [900, 100, -19000],
                                                           [1000, 100, -19000]],
                            heading_into_wind_ned_m_s=[0.0, -8.0, 0.0])
    h = 1e-3
    for t in (50.0, 150.0, 260.0, 410.0):
        r = traj.evaluate(t)
        v = r[1, :2]
        assert r[0, 5] == pytest.approx(math.atan2(v[1] + 8.0, v[0]))  # nose into the relative wind
        d1 = (traj.evaluate(t + h)[0, 5] - traj.evaluate(t - h)[0, 5]) / (2 * h)
        d2 = (traj.evaluate(t + h)[1, 5] - traj.evaluate(t - h)[1, 5]) / (2 * h)
        assert r[1, 5] == pytest.approx(d1, rel=1e-5, abs=1e-10)
        assert r[2, 5] == pytest.approx(d2, rel=1e-4, abs=1e-10)
        assert r[0, 3] == r[0, 4] == 0.0


@pytest.mark.unit
def test_pid_integral_is_limited_and_holds_while_the_allocation_falls_short():
    sc = load_scenario(WIND)
    ctrl = build_controller(sc, "pid")
    law = ctrl.law
    y = sc.y0.copy()
    y[0] += 10.0  # 14 m north of the hold point, at rest
    x = np.zeros(6)
    for k in range(200):
        ctrl.step(k, y, x)
    lim = np.array(law.gains.vel_imax) / np.array(law.gains.vel_i)
    assert np.all(np.abs(law.integral) <= lim + 1e-12)
    before = law.integral.copy()
    ctrl.ctx.saturated = ("fx",)  # as if the last allocation left surge unmet
    law.command(ctrl.ctx, ctrl.delta_hat)
    assert np.array_equal(law.integral, before)


def _check_bounds(*args):
    return subprocess.run([sys.executable, "-m", "airship_fc.cli", "check-bounds", *args], capture_output=True,
                          text=True, timeout=600, cwd=ROOT)


@pytest.mark.e2e
def test_check_bounds_accepts_the_shipped_schedule_and_refuses_a_crabbing_leg(tmp_path):
    p = _check_bounds("--scenario", str(WIND), "--duration", "60")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "reference fits the actuators" in p.stdout and "ACCEPTED" in p.stdout
    crab = tmp_path / "crab.toml"
    text = WIND.read_text().replace('waypoints_file = "stratosphere_wind_waypoints.csv"',
                                    f'waypoints_file = "{DATA / "stratosphere_wind_waypoints.csv"}"')
    crab.write_text(text.replace("heading_into_wind_ned_m_s = [0.0, -8.0, 0.0]", "heading_rad = 1.5707963267948966"))
    p = _check_bounds("--scenario", str(crab))
    assert p.returncode == 2, p.stdout + p.stderr
    assert "needs more than the actuators give" in p.stdout and "no bound schedule can be met" in p.stdout


@pytest.mark.e2e
def test_the_service_flies_the_actuators_over_mavlink_and_reports_a_lost_propeller(tmp_path):
    """SITL + service in lockstep: actuator setpoints out, ACTUATOR_OUTPUT_STATUS and air data
    back; the starboard propeller is lost at 3 s: the service says so (summary, STATUSTEXT,
    telemetry event, the status message's failed-actuator bit)."""
    text = FAILURE.read_text().replace('waypoints_file = "stratosphere_wind_waypoints.csv"',
                                       f'waypoints_file = "{DATA / "stratosphere_wind_waypoints.csv"}"')
    scenario = tmp_path / "fail.toml"
    scenario.write_text(text.replace("at_s = 200.0", "at_s = 3.0"))
    tlog, tel = tmp_path / "f.tlog", tmp_path / "t.mcap"
    p = subprocess.run([sys.executable, "-m", "airship_fc.cli", "run", "--sitl", "--lockstep", "--connect",
                        f"udpout:127.0.0.1:{free_port()}", "--scenario", str(scenario), "--duration", "6",
                        "--tlog", str(tlog), "--telemetry-log", str(tel),
                        "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    act = summary["actuators"]
    assert act["setpoint"] == "actuators" and act["failed"] == {"starboard": "lost"}
    assert 3.0 < act["events"][0][0] <= 3.6
    # re-checked off the loop: the verdict came in a later period, or the flight ended first
    assert len(act["rechecks"]) + act["rechecks_unfinished"] == 1
    assert all(c["verdict_step"] > c["began_step"] for c in act["rechecks"])
    names = [m.get_type() for _, m in read_tlog(tlog)]
    assert "AIRSHIP_ACTUATOR_SETPOINT" in names and "ACTUATOR_OUTPUT_STATUS" in names and "AIRSHIP_AIR_DATA" in names
    assert "AIRSHIP_WRENCH_SETPOINT" not in names
    texts = [m.text for _, m in read_tlog(tlog) if m.get_type() == "STATUSTEXT"]
    assert "airship_fc: actuator starboard lost" in texts
    failed_bits = {m.actuators_failed for _, m in read_tlog(tlog) if m.get_type() == "AIRSHIP_CONTROL_STATUS"}
    assert failed_bits == {0, 2}  # none, then bit 1: the starboard propeller, second in the set
    samples = [p for _, p in read_samples(tel)]
    assert any(e.get("topic") == "events" and e.get("event") == "actuator_failed" for e in samples)
    status = [e for e in samples if e.get("topic") == "status"]
    assert status[-1]["actuators_failed"] == {"starboard": "lost"}


@pytest.mark.realtime
def test_in_real_time_the_loop_keeps_its_period_while_a_failure_is_rechecked(tmp_path):
    """The SITL in real time, the starboard propeller lost at 2 s: whether the bound schedule is
    still achievable with the actuators left (a fly-ahead of the reference, slower than a
    period) is re-checked in a worker thread while the loop serves its periods. A check on the
    event loop would give its verdict in the period it began and serve none meanwhile."""
    text = FAILURE.read_text().replace('waypoints_file = "stratosphere_wind_waypoints.csv"',
                                       f'waypoints_file = "{DATA / "stratosphere_wind_waypoints.csv"}"')
    scenario = tmp_path / "fail.toml"
    scenario.write_text(text.replace("at_s = 200.0", "at_s = 2.0"))
    p = subprocess.run([sys.executable, "-m", "airship_fc.cli", "run", "--sitl", "--connect",
                        f"udpout:127.0.0.1:{free_port()}", "--scenario", str(scenario), "--duration", "6",
                        "--no-telemetry"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    act, dt = summary["actuators"], 1.0 / summary["control_rate_hz"]
    assert not summary["lockstep"] and act["failed"] == {"starboard": "lost"}
    [check] = act["rechecks"]
    assert check["seconds"] > 3 * dt, check  # the check is slower than a period: on the loop it would stall it
    assert check["verdict_step"] > check["began_step"], check  # the loop went on while it ran
    window = [t for t in summary["overrun_times_s"] if check["began_step"] * dt <= t <= check["verdict_step"] * dt]
    # In a worker thread the check held the GIL: 8 gaps, 20 of its 37 periods (54 %) lost, idle
    # (measured). In the worker process the loop loses only what the machine's cores cannot give
    # it: none idle; beside a CPU hog, the hog, the worker, the SITL and the service share two
    # cores, and 18 of 134 periods (13 %) were lost (measured). A quarter tells the two apart.
    assert len(window) <= max(1, 0.25 * (check["verdict_step"] - check["began_step"])), (check, window)
    assert summary["internal_errors"] == {}


@pytest.mark.e2e
def test_a_vehicle_that_allocates_itself_gets_the_wrench_and_flies_it_on_its_actuators(tmp_path):
    """--setpoint wrench: the service sends the law's wrench; the SITL shares it among its
    actuators with its own allocator (as PX4's control allocation does) and reports them."""
    text = WIND.read_text().replace('waypoints_file = "stratosphere_wind_waypoints.csv"',
                                    f'waypoints_file = "{DATA / "stratosphere_wind_waypoints.csv"}"')
    scenario = tmp_path / "wind.toml"
    scenario.write_text(text)
    tlog = tmp_path / "w.tlog"
    p = subprocess.run([sys.executable, "-m", "airship_fc.cli", "run", "--sitl", "--lockstep", "--setpoint", "wrench",
                        "--connect", f"udpout:127.0.0.1:{free_port()}", "--scenario", str(scenario), "--duration", "4",
                        "--tlog", str(tlog), "--no-telemetry"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["actuators"]["setpoint"] == "wrench"
    msgs = [m for _, m in read_tlog(tlog)]
    names = {m.get_type() for m in msgs}
    assert "AIRSHIP_WRENCH_SETPOINT" in names and "AIRSHIP_ACTUATOR_SETPOINT" not in names
    acts = load_scenario(scenario).truth_actuators
    lo, hi = acts.command_limits()
    positions = [list(m.actuator[:acts.n_commands]) for m in msgs if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
    assert len(positions) > 300
    p_arr = np.array(positions)
    assert np.all(p_arr >= lo - 1e-3) and np.all(p_arr <= hi + 1e-3)  # float32 on the wire
    assert np.abs(p_arr[-1]).max() > 0  # the vehicle's own allocation moved them


@pytest.mark.e2e
def test_the_sitl_ignores_and_counts_bad_actuator_setpoints(tmp_path):
    from airship_fc.mavlink.link import mavlink
    from tests.mavlink_peer import LOOPBACK, Peer, finish, start_sitl

    text = WIND.read_text().replace('waypoints_file = "stratosphere_wind_waypoints.csv"',
                                    f'waypoints_file = "{DATA / "stratosphere_wind_waypoints.csv"}"')
    scenario = tmp_path / "wind.toml"
    scenario.write_text(text)
    port = free_port()
    # a long flight (the test ends it): a loaded machine may take many seconds to get here
    sitl = start_sitl(port, "--scenario", str(scenario), "--speedup", "5", "--duration", "3600",
                      "--controller-sysid", "200")
    gcs = Peer(system_id=255, target=(LOOPBACK, port))
    ctl = Peer(system_id=200, target=(LOOPBACK, port))

    def setpoint(values, count=12):
        v = list(values) + [0.0] * (16 - len(values))
        return mavlink.MAVLink_airship_actuator_setpoint_message(0, 0, 1, 1, count, v, 0)

    full = [2000.0] * 12
    try:
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        for _ in range(10):
            gcs.send(setpoint(full))  # wrong sender
            ctl.send(setpoint([float("nan")] + full[1:]))  # right sender, NaN
            ctl.send(setpoint(full[:5], count=5))  # right sender, not this vehicle's 12 actuators
            gcs.receive(0.05)
        # The vehicle routes a frame not addressed to it to its other links, in the order it reads
        # them: each peer's heartbeat reaching the other proves that peer's setpoints were handled.
        ctl.send(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
        gcs.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        def heartbeat_from(sysid):
            return lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid

        got = gcs.receive(30.0, until=heartbeat_from(200))
        assert any(map(heartbeat_from(200), got))
        assert any(map(heartbeat_from(255), ctl.receive(30.0, heartbeat_from(255))))
        got += gcs.receive(30.0, until=lambda m: m.get_type() == "ACTUATOR_OUTPUT_STATUS")
        status = [m for m in got if m.get_type() == "ACTUATOR_OUTPUT_STATUS"]
    finally:
        sitl.terminate()
        _, _, err = finish(sitl)
        gcs.close()
        ctl.close()
    assert status and all(not any(m.actuator[:12]) for m in status)  # nothing moved
    assert "'wrong_sender': 10" in err and "'non_finite': 10" in err and "'wrong_actuator_count': 10" in err
