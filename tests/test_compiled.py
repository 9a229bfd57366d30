"""The compiled loop (airship_fc.compiled) against the readable one: the same flight.

Both call the same equation functions; the compiled loop is their composition on arrays. Every
recorded array of the compiled flight must equal the readable flight's within 1e-9 of that
column's largest magnitude (on this machine all four laws are bit-identical over the whole
paper flight; docs/decisions.md §21). The shared functions compiled alone must give what the
readable ones give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship_fc import compiled
from airship_fc.campaign.spec import resolve_files
from airship_fc.core.laws import ftss_virtual_control
from airship_fc.core.model import AirshipModel, air_derivative, derivative_trig, forces_trig
from airship_fc.core.observers import paper_ftsdo_update
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, load_scenario, scenario_from_dict
from airship_fc.sim.plant import PlantError
from airship_fc.sim.wind import add_turbulence, dryden_step, uniform_wind_at
from airship_fc.simulation import SimulationResult, simulate

RTOL = 1e-9


def _assert_same_flight(a: SimulationResult, b: SimulationResult) -> None:
    assert a.meta["engine"] == "python" and b.meta["engine"] == "compiled"
    for key in a.ARRAYS:
        x, y = getattr(a, key), getattr(b, key)
        assert x.shape == y.shape, key
        if x.dtype == bool:
            np.testing.assert_array_equal(x, y, err_msg=key)
            continue
        scale = np.maximum(np.abs(x).max(axis=0), 1e-300)
        worst = float((np.abs(x - y) / scale).max())
        assert worst <= RTOL, f"{key}: {worst:.2e} of the column's largest value"

WIND_SCENARIO = default_scenario_path().parent / "stratosphere_wind.toml"


@pytest.mark.sim
@pytest.mark.parametrize("observer", ["paper", "accel-free"])
@pytest.mark.parametrize("law", ["ftss", "ft", "sm", "pid", "mpc"])
def test_the_compiled_flight_is_the_readable_flight(law, observer):
    s = load_scenario()
    _assert_same_flight(simulate(s, law=law, observer=observer, duration_s=30.0, engine="python"),
                        simulate(s, law=law, observer=observer, duration_s=30.0, engine="compiled"))


def _paper_doc() -> dict:
    return read_toml(default_scenario_path(), ScenarioError, "scenario")


@pytest.mark.sim
@pytest.mark.parametrize("disturbance", [{"kind": "none"},
                                         {"kind": "gust", "wrench_body": [3e4, -2e4, 1e4, 0.0, 5e4, -5e4],
                                          "start_s": 5.0, "duration_s": 10.0, "ramp_s": 2.0},
                                         {"kind": "sinusoid", "offset_body": [1e3, 0, 0, 0, 0, 2e3],
                                          "amplitude_body": [5e3, 5e3, 0, 0, 1e4, 0], "frequency_rad_s": 0.3}])
def test_every_disturbance_the_compiled_loop_takes_is_the_readable_one(disturbance):
    doc = _paper_doc()
    doc["disturbance"] = disturbance
    s = scenario_from_dict(doc, base_dir=default_scenario_path().parent)
    _assert_same_flight(simulate(s, duration_s=20.0, engine="python"), simulate(s, duration_s=20.0, engine="compiled"))


WIND = {"mean": {"velocity_ned_m_s": [1.0, -2.0, 0.1], "reference_altitude_m": 100.0,
                 "shear_ned_m_s_per_km": [0.5, -1.0, 0.0], "variation_ned_m_s": [0.3, 0.2, 0.0],
                 "variation_period_s": 60.0},
        "turbulence": {"intensity_m_s": [0.5, 0.5, 0.25], "airspeed_m_s": 5.0, "seed": 3},
        "gust": [{"amplitude_ned_m_s": [1.0, 0.5, 0.0], "start_s": 5.0, "duration_s": 4.0},
                 {"amplitude_ned_m_s": [0.0, -1.0, 0.2], "start_s": 7.0, "duration_s": 6.0}]}


@pytest.mark.sim
@pytest.mark.parametrize("law", ["ftss", "pid"])
@pytest.mark.parametrize("parts", [("mean",), ("mean", "gust"), ("mean", "turbulence", "gust")])
def test_a_windy_compiled_flight_is_the_readable_flight(law, parts):
    """The truth in a wind: the mean wind with shear and variation, two gusts, Dryden turbulence
    (its normals drawn per chunk of the loop: the progress callback makes 200 chunks)."""
    doc = _paper_doc()
    doc["wind"] = {k: WIND[k] for k in parts}
    s = scenario_from_dict(doc, base_dir=default_scenario_path().parent)
    a = simulate(s, law=law, duration_s=20.0, engine="python")
    b = simulate(s, law=law, duration_s=20.0, engine="compiled", progress=lambda k, n: None)
    _assert_same_flight(a, b)
    calm = simulate(load_scenario(), law=law, duration_s=20.0, engine="compiled")
    assert np.abs(b.y - calm.y).max() > 1e-3  # the wind moved the airship (by 1.5 cm in the mean wind alone)


def _exact_state_stratosphere(**trajectory) -> object:
    """stratosphere_wind.toml with the truth's state given to the controller: its propellers and
    fins, the allocation and governor, wind, turbulence and the gust, the into-wind spline."""
    doc = read_toml(default_scenario_path().parent / "stratosphere_wind.toml", ScenarioError, "scenario")
    del doc["sensors"]
    doc["trajectory"].update(trajectory)
    for k, v in list(doc["trajectory"].items()):
        if v is None:
            del doc["trajectory"][k]
    return scenario_from_dict(doc, base_dir=default_scenario_path().parent)


@pytest.mark.sim
@pytest.mark.parametrize("law", ["ftss", "pid", "mpc"])
@pytest.mark.parametrize("heading", ["into-wind", "fixed"])
def test_an_actuated_compiled_flight_is_the_readable_flight(law, heading):
    """Propellers and fins, the two-stage allocation, the predicted actuators, the governor,
    the fault monitor, the truth's actuators per physics step: every array and the actuators'
    meta (allocation calls, bound time held, rearms) the same. PID reads the allocation's
    saturation; the fixed heading holds station where eq. (62) is undefined."""
    s = _exact_state_stratosphere(**({} if heading == "into-wind" else
                                     {"heading_into_wind_ned_m_s": None, "heading_rad": 1.5}))
    a = simulate(s, law=law, duration_s=30.0, engine="python")
    b = simulate(s, law=law, duration_s=30.0, engine="compiled", progress=lambda k, n: None)
    _assert_same_flight(a, b)
    for key in a.OPTIONAL:
        if getattr(a, key) is not None:
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert a.meta["actuators"] == b.meta["actuators"] and a.meta["actuators"]["allocation_calls"] == 3000
    if law == "pid":  # its integrator freezes while the allocation is short: that input is exercised
        assert b.unmet.any()


@pytest.mark.sim
@pytest.mark.parametrize("law", ["ftss", "pid"])
def test_the_authority_settings_compiled_are_the_readable_flight(law):
    """The authority settings of issue 28 on the realistic scenario: the heading filtered into
    the estimated relative wind, the FTSS's rates per axis (the PID's from the gain rule), the
    smoothed allocation with the swivels' hold and side and their tilt filter — every array bit
    for bit, and the reference's heading is the weathervane's (not the forecast's)."""
    doc = resolve_files(read_toml(WIND_SCENARIO, ScenarioError, "scenario"), WIND_SCENARIO.parent)
    doc["controller"]["weathervane"] = {"bandwidth_rad_s": 0.1}
    doc["gains"]["ftss"]["axis_rate"] = [0.25, 0.25, 0.25, 0.5, 0.5, 1.0]
    doc["actuators"]["smoothing"] = [0.01, 0.01]
    doc["actuators"]["tilt_time_constant_s"] = 1.0
    doc["wind"]["mean"]["velocity_ned_m_s"] = [1.5, -7.0, 0.0]  # off the forecast: the vane has work
    s = scenario_from_dict(doc)
    a = simulate(s, law=law, duration_s=20.0, engine="python")
    b = simulate(s, law=law, duration_s=20.0, engine="compiled", progress=lambda k, n: None)
    for key in a.ARRAYS + a.OPTIONAL:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    forecast = s.trajectory.evaluate(20.0 - s.control_dt)[0, 5]
    assert abs(b.y_ref[-1, 5] - forecast) > 1e-3


@pytest.mark.sim
@pytest.mark.parametrize("law", ["ftss", "pid", "mpc"])
def test_a_sensed_compiled_flight_is_the_readable_flight(law):
    """The realistic scenario as shipped: GNSS, AHRS and air data with their rates, latencies,
    biases and noise; the EKF with its latency replays and re-linearisation; the wind estimate
    from air data; the controller waiting for its first estimate and taking over there; the
    actuators and the wind. Every array bit for bit (NaN where the readable has NaN), and the
    estimator's, the schedule's and the actuators' meta."""
    s = load_scenario(default_scenario_path().parent / "stratosphere_wind.toml")
    a = simulate(s, law=law, duration_s=20.0, engine="python")
    b = simulate(s, law=law, duration_s=20.0, engine="compiled", progress=lambda k, n: None)
    assert (a.meta["engine"], b.meta["engine"]) == ("python", "compiled")
    for key in a.ARRAYS + a.OPTIONAL:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    for key in ("estimator", "schedule", "actuators"):
        assert a.meta[key] == b.meta[key], key
    first = int(np.argmax(np.isfinite(b.y_est[:, 0])))
    assert first == 12 and b.meta["schedule"]["start_s"] == pytest.approx(0.12)  # the GNSS's 120 ms latency
    assert b.meta["estimator"]["produced"] == {"gnss": 100, "ahrs": 1000}


@pytest.mark.sim
def test_a_vehicle_leaving_the_model_domain_fails_the_same_way_in_both():
    doc = _paper_doc()
    doc["initial"]["attitude_rad"] = [0.0, 1.4, 0.5]  # 80° nose up, pitching up at 30°/s
    doc["initial"]["rates_frd_rad_s"] = [0.0, 0.5, 0.0]
    s = scenario_from_dict(doc, base_dir=default_scenario_path().parent)
    messages = []
    for engine in ("python", "compiled"):
        with pytest.raises(PlantError) as exc:
            simulate(s, duration_s=5.0, engine=engine)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] and "pitch" in messages[0]


def _both(s, duration_s, law=None):
    a = simulate(s, law=law, duration_s=duration_s, engine="python")
    b = simulate(s, law=law, duration_s=duration_s, engine="compiled", progress=lambda k, n: None)
    for key in a.ARRAYS + a.OPTIONAL:
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    assert {k: v for k, v in a.meta.items() if k not in ("engine", "wall_time_s")} == \
        {k: v for k, v in b.meta.items() if k not in ("engine", "wall_time_s")}
    return b


@pytest.mark.sim
def test_every_kind_of_flight_is_flown_compiled_as_read():
    """What the compiled loop once left to the readable one it now flies, the same flight: the
    raw estimator, sensors without actuators, the wrench limiter, FTSS's anti-windup, the
    truth's scheduled faults — and a lost propeller the monitor detects (the loop stops, the
    failure is told and re-checked, the loop goes on), its events in the meta."""
    data = default_scenario_path().parent
    doc = read_toml(data / "stratosphere_wind.toml", ScenarioError, "scenario")
    doc["estimator"] = {"kind": "raw"}
    _both(scenario_from_dict(doc, base_dir=data), 5.0)
    doc = _paper_doc()
    doc["sensors"] = {"seed": 1}
    doc["wind"] = WIND
    _both(scenario_from_dict(doc, base_dir=data), 2.5)  # (the paper's stiff gains on noisy sensors diverge at 2.7 s)
    limited = load_scenario(data / "gust_saturation.toml")
    _both(limited, 10.0)
    doc = read_toml(data / "gust_saturation.toml", ScenarioError, "scenario")
    doc.setdefault("gains", {}).setdefault("ftss", {})["anti_windup_rate"] = 0.5
    _both(scenario_from_dict(doc, base_dir=data), 10.0)
    doc = read_toml(data / "stratosphere_prop_failure.toml", ScenarioError, "scenario")
    del doc["sensors"]
    failing = scenario_from_dict(doc, base_dir=data)
    fault_s = failing.faults[0].at_s
    b = _both(failing, fault_s + 3.0)
    events = b.meta["actuators"]["events"]
    assert b.meta["actuators"]["faults"] and events and events[0][1].startswith("detected: actuator")
    assert fault_s < events[0][0] < fault_s + 2.0 and b.meta["actuators"]["failed"]


@pytest.mark.sim
def test_the_shared_equations_compiled_alone_equal_the_readable_ones():
    rng = np.random.default_rng(3)
    m = AirshipModel(load_scenario().nominal_params)
    f_c, d_c = compiled.jit(forces_trig), compiled.jit(derivative_trig)
    for _ in range(50):
        ang = rng.uniform(-0.5, 0.5, 3)
        x = rng.normal(0, 3, 6)
        wind = rng.normal(0, 5, 3)
        tr = (math.sin(ang[0]), math.cos(ang[0]), math.sin(ang[1]), math.cos(ang[1]))
        args = (m.consts, *tr, *x, *wind)
        assert f_c(*args) == forces_trig(*args)
        g = rng.normal(0, 1e4, 6)
        dargs = (m.consts, m.minv_flat, *tr, math.sin(ang[2]), math.cos(ang[2]), *x, *g, *wind)
        assert d_c(*dargs) == derivative_trig(*dargs)
        e1 = rng.normal(0, 1, 6)
        w = np.abs(rng.normal(0, 1, 6)) + 0.5
        e1[0] = 1.5 * w[0]  # past the bound: the clamp
        args = (e2 := rng.normal(0, 1, 6), w, -0.05 * w, 0.0025 * w, 0.3, 0.65, 0.3, 1.1, 1e-4)
        ref = ftss_virtual_control(list(e1), *[a.tolist() if hasattr(a, "tolist") else a for a in args])
        got = compiled.jit(ftss_virtual_control)(e1.copy(), *args)
        assert [list(v) for v in got[:-1]] == [list(v) for v in ref[:-1]] and got[-1] is ref[-1] is True
        assert e2 is args[0]
        six = [rng.normal(0, 1, 6) for _ in range(9)]
        pargs = (*six, 0.999, 0.01, 0.01, 0.05, 2.0, 0.65, 2.0, 1.1, 1e-6)
        ref = paper_ftsdo_update(*[a.tolist() for a in six], *pargs[9:])
        assert [list(v) for v in compiled.jit(paper_ftsdo_update)(*pargs)] == [list(v) for v in ref]
        q = np.concatenate([rng.normal(0, 50, 3), ang, x])
        air = tuple(rng.normal(0, 5, 3)), tuple(rng.normal(0, 0.1, 3))
        assert compiled.jit(air_derivative)(m.consts, m.minv_flat, m.air_consts, q, g, *air) == \
            m.derivative_list(q.tolist(), g.tolist(), air)


@pytest.mark.sim
def test_the_wind_equations_compiled_alone_equal_the_readable_ones():
    s = scenario_from_dict({**_paper_doc(), "wind": WIND}, base_dir=default_scenario_path().parent)
    w = s.wind.field(0.01).record
    gusts = [tuple(g) for g in w.gusts.tolist()]
    uniform, step = compiled.jit(uniform_wind_at), compiled.jit(dryden_step)
    turbulent = compiled.jit(add_turbulence)
    rng = np.random.default_rng(5)
    x = tuple(w.x.tolist())
    for t in np.linspace(0.0, 15.0, 301):
        alt = float(rng.uniform(0.0, 300.0))
        assert uniform(w.mean, w.gusts, t, alt) == uniform_wind_at(w.mean, gusts, t, alt)
        e = rng.standard_normal(5)
        new = step(np.array(x), w.coef, e)
        assert new == dryden_step(x, w.coef, e.tolist())
        v = tuple(rng.normal(0, 3, 3))
        assert turbulent(v, np.array(new), w.coef, *w.along) == add_turbulence(v, new, w.coef, *w.along)
        x = new


@pytest.mark.sim
def test_the_actuator_and_allocation_equations_compiled_alone_equal_the_readable_ones():
    """Allocation (both stages, the active-set QP and its solves), the actuators' dynamics and
    wrench: the same bits compiled as read, over random demands, airspeeds and positions (one
    ulp of difference would grow to percents in a closed-loop flight: core/linalg.py)."""
    from airship_fc.core.actuator_dynamics import ActuatorState, actuator_step
    from airship_fc.core.actuator_set import actuator_wrench, commands_from_virtual_inputs, virtual_inputs
    from airship_fc.core.allocation import Allocator, allocate_wrench, solve_box_qp
    from airship_fc.core.linalg import gram, solve, solve_compiled

    s = load_scenario(default_scenario_path().parent / "stratosphere_wind.toml")
    acts = s.actuators
    allocs = (Allocator(acts), Allocator(acts, smoothing=(0.1, 1.0)))  # the plain and the smoothed allocation
    fns = {f: compiled.jit(f) for f in (allocate_wrench, solve_box_qp, actuator_step, actuator_wrench,
                                        commands_from_virtual_inputs, virtual_inputs, gram, solve_compiled)}
    rng = np.random.default_rng(11)
    dyn = ActuatorState(acts)
    state = (np.zeros(0), np.zeros(0), np.zeros(0), 0)
    pos = np.zeros(acts.n_commands)
    tau = np.zeros(6)
    for k in range(300):
        last, tau = tau, rng.normal(0.0, 1.0, 6) * acts.authority(8.0) * rng.uniform(0.1, 1.5)
        tau_box = tau if k % 3 else 0.5 * (tau + last)  # the box stage on a tilt filter's demand, every third
        va = float(rng.uniform(0.0, 12.0))
        alloc = allocs[k % 2]
        r = alloc.record
        args = (tau, alloc.effectiveness(va), r.scale, r.lo, r.hi, r.axis_weights, r.damping, r.smoothing, r.tolerance, True,
                r.tilt_every, r.layout, r.prop_vi, r.prop_ci, r.thrust_lo, r.thrust_hi, r.fin_v, r.fin_c, pos, *state,
                tau_box)
        ref, got = allocate_wrench(*args), fns[allocate_wrench](*args)
        for a, b in zip(ref, got):
            np.testing.assert_array_equal(a, b)
        state = ref[5:]
        d = dyn.record
        step = (pos, ref[0], d.lo, d.hi, d.tau, d.rate, 0.005)
        new = actuator_step(*step)
        np.testing.assert_array_equal(new, fns[actuator_step](*step))
        pos = new
        v = virtual_inputs(pos, acts.layout[0])
        np.testing.assert_array_equal(v, fns[virtual_inputs](pos, acts.layout[0]))
        props, fins = acts.unit_columns()
        np.testing.assert_array_equal(actuator_wrench(props, fins, v, 3.2), fns[actuator_wrench](props, fins, v, 3.2))
        u = rng.normal(0.0, 1.0, len(pos)) * r.scale
        for now in (np.zeros(0), pos):  # without and with the present tilts (the smoothed allocation's)
            np.testing.assert_array_equal(commands_from_virtual_inputs(u, *acts.layout, now),
                                          fns[commands_from_virtual_inputs](u, *acts.layout, now))
        A, b = rng.normal(size=(9, 9)) + 9 * np.eye(9), rng.normal(size=9)
        np.testing.assert_array_equal(solve(A, b), fns[solve_compiled](A, b))
        np.testing.assert_array_equal(gram(A[:6]), fns[gram](A[:6]))
    assert alloc.allocate(tau, 8.0, pos).commands.shape == pos.shape
