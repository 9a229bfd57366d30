"""The weathervane (core/weathervane.py): the heading reference turned into the estimated
relative wind by a command filter — the heading it settles on is the into-wind heading of the
spline's forecast form for the same wind, its rows are each other's derivatives, it turns the
short way across ±180°, it holds below the airspeed floor, and a crosswind the forecast did not
know is flown nose into it."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from airship_fc.analysis.metrics import compute_metrics
from airship_fc.campaign.spec import resolve_files
from airship_fc.core.kinematics import frame_matrices, frame_terms, wrap_angle
from airship_fc.core.reference import into_wind_heading
from airship_fc.core.weathervane import vane_record, weathervane
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, scenario_from_dict
from airship_fc.simulation import simulate

WIND = default_scenario_path().parent / "stratosphere_wind.toml"
DT = 0.01


def _fly_vane(v, wind_ned, yaw, steps, ref_vel=(0.0, 0.0), start_heading=0.0):
    """The filter driven for ``steps`` periods by an airship at rest at heading ``yaw`` in the
    constant wind ``wind_ned``; returns the reference rows of every period (steps, 3)."""
    R, Ri = frame_matrices()
    y_dot, rdot = np.zeros(6), np.zeros(6)
    frame_terms(0.0, 0.0, yaw, 0, 0, 0, 0, 0, 0, R, Ri, y_dot, rdot)
    x = np.zeros(6)
    air = R[:3, :3].T @ (-np.asarray(wind_ned, float))  # v_r = v − R_ζᵀ W with v = 0
    out = np.empty((steps, 3))
    for k in range(steps):
        ref = np.zeros((3, 6))
        ref[1, 0], ref[1, 1] = ref_vel
        ref[0, 5] = start_heading
        weathervane(v, ref, R, x, air[0], air[1], air[2], DT)
        out[k] = ref[:, 5]
    return out


@pytest.mark.unit
@pytest.mark.parametrize("wind", [(0.0, -8.0, 0.0), (1.9, -5.8, 0.0), (-3.0, 4.0, 0.5), (6.0, 0.1, 0.0)])
def test_the_heading_settles_into_the_wind_as_the_forecast_form_computes_it(wind):
    """Whatever the airship's own heading (the estimate is turned back to NED through it), the
    filter settles on the heading that the spline's into-wind form gives for that wind as a
    forecast (reference.into_wind_heading, written independently), at rest."""
    v = vane_record(True, 0.1, 1.0, 1.0)
    rows = _fly_vane(v, wind, yaw=0.7, steps=int(200 / 0.1 / DT / 10))  # 20 time constants
    want = into_wind_heading((0.0, 0.0, 0.0), (0, 0, 0), (0, 0, 0), wind[0], wind[1])[0]
    assert abs(wrap_angle(rows[-1, 0] - want)) < 1e-4
    assert abs(rows[-1, 1]) < 1e-5 and abs(rows[-1, 2]) < 1e-5


@pytest.mark.unit
def test_the_rows_are_each_others_derivatives_and_the_turn_is_smooth():
    """y_c's heading, ẏ_c and ÿ_c as the law needs them: ψ_{k+1} − ψ_k = dt ψ̇_{k+1} and
    ψ̇_{k+1} − ψ̇_k = dt ψ̈_{k+1} (the semi-implicit integration the filter does), and a critically damped turn
    from 0 to the wind never overshoots its target."""
    v = vane_record(True, 0.1, 1.0, 1.0)
    rows = _fly_vane(v, (0.0, -8.0, 0.0), yaw=0.0, steps=12000)
    np.testing.assert_allclose(np.diff(rows[:, 0]), DT * rows[1:, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.diff(rows[:, 1]), DT * rows[1:, 2], rtol=0, atol=1e-12)
    target = math.pi / 2
    assert rows[:, 0].max() <= target + 1e-9 and rows[-1, 0] > target - 0.01
    assert np.all(np.diff(rows[:, 0]) >= -1e-12)  # monotone: no slamming back and forth


@pytest.mark.unit
def test_it_turns_the_short_way_across_180_degrees():
    """From heading 170° to a wind from −170° the filter turns 20° through ±180°, not 340°."""
    v = vane_record(True, 0.1, 1.0, 1.0)
    wind_from = math.radians(-170.0)
    wind = (-8.0 * math.cos(wind_from), -8.0 * math.sin(wind_from), 0.0)  # blowing away from wind_from
    rows = _fly_vane(v, wind, yaw=0.0, steps=20000, start_heading=math.radians(170.0))
    travel = np.abs(np.diff(rows[:, 0])).sum()
    assert travel < math.radians(21.0)
    assert abs(wrap_angle(rows[-1, 0] - wind_from)) < 1e-3


@pytest.mark.unit
def test_below_the_airspeed_floor_the_heading_is_held():
    """In still air relative to the path (the path's velocity equal to the wind) the target is
    undefined: the filter keeps the heading it has instead of turning toward atan2(0, 0)."""
    v = vane_record(True, 0.1, 1.0, 1.0)
    rows = _fly_vane(v, (0.5, 0.3, 0.0), yaw=0.0, steps=5000, ref_vel=(0.2, 0.1), start_heading=1.0)
    assert np.all(rows[:, 0] == 1.0) and np.all(rows[:, 1] == 0.0)


def _doc():
    return resolve_files(read_toml(WIND, ScenarioError, "scenario"), WIND.parent)


@pytest.mark.unit
@pytest.mark.parametrize("table, key", [({"bandwidth": 0.1}, "controller.weathervane.bandwidth"),
                                        ({"bandwidth_rad_s": 5.0}, "controller.weathervane.bandwidth_rad_s"),
                                        ({"damping": -1.0}, "controller.weathervane.damping"),
                                        ("yes", "controller.weathervane")])
def test_a_wrong_weathervane_table_is_refused_naming_the_key(table, key):
    doc = _doc()
    doc["controller"]["weathervane"] = table
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(doc)
    assert e.value.key == key


@pytest.mark.sim
def test_a_crosswind_the_forecast_did_not_know_is_flown_nose_into_it():
    """stratosphere_wind with the truth's mean wind 18° off the forecast the heading is fixed
    by (exact state, no turbulence, 250 s): with the forecast heading the airship is pushed
    broadside and leaves the schedule (measured ~19× the bound); weathervaning it holds, and
    its heading ends within 2° of the true wind's (truth, not the estimate)."""
    base = _doc()
    base.pop("sensors")
    base["wind"].pop("turbulence")
    base["wind"]["mean"]["velocity_ned_m_s"] = [2.0, -6.0, 0.0]
    base["scenario"]["duration_s"] = 250.0
    base["controller"].pop("weathervane")  # shipped with it: the forecast's heading first, and
    base["gains"]["ftss"].pop("axis_rate")  # the paper's one rate and the plain allocation (the
    base["actuators"].pop("smoothing")  # shipped rates hold this crosswind even broadside: 0.49)
    fixed = compute_metrics(simulate(scenario_from_dict(copy.deepcopy(base))))
    base["controller"]["weathervane"] = {"bandwidth_rad_s": 0.1}
    r = simulate(scenario_from_dict(base))
    vaned = compute_metrics(r)
    assert fixed["schedule_max_normalized_error"] > 3.0
    assert vaned["schedule_max_normalized_error"] < 1.0
    # the true wind at the end (mean, shear, variation; no gust before 500 s): the heading points into it
    sc = scenario_from_dict(base)
    wind, _ = sc.wind.mean.at(float(r.t[-1]), -float(r.y[-1, 2]))
    want = math.atan2(-wind[1], -wind[0])
    assert abs(wrap_angle(r.y[-1, 5] - want)) < math.radians(2.0)
