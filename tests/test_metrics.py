"""Metric definitions on signals whose answer is known in closed form."""

import math

import numpy as np
import pytest

from airship_fc.analysis.metrics import (
    body_velocity_error,
    compute_metrics,
    convergence_times,
    schedule_metrics,
    schedule_varpi,
)
from airship_fc.core.kinematics import rot_gamma, rot_zeta
from airship_fc.simulation import SimulationResult

pytestmark = pytest.mark.unit


def test_convergence_time_of_exponentials():
    t = np.arange(0, 20, 0.001)
    rates = np.array([1.0, 0.5, 2.0])
    err = np.exp(-np.outer(t, rates)) * [3.0, -1.0, 0.2]
    got = convergence_times(t, err, 0.05)
    np.testing.assert_allclose(got, math.log(20) / rates, atol=2e-3)


def test_convergence_time_waits_for_the_last_excursion():
    t = np.arange(0, 10, 0.01)
    e = np.exp(-t)
    e[500] = 0.5  # a late bump at t = 5 s
    assert convergence_times(t, e[:, None], 0.05)[0] == pytest.approx(5.01)
    assert convergence_times(t, np.ones((t.size, 1)), 0.05)[0] is None


def _result(n=2000, dt=0.01):
    t = np.arange(n) * dt
    rates = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 2.0])
    e1 = np.exp(-np.outer(t, rates))
    z = np.zeros((n, 6))
    dist = np.tile([1e4, 0, 0, 0, 0, 100.0], (n, 1))
    varpi = np.full((n, 6), 2.0)
    varpi[:, 5] = 0.9 + 0.5 * np.exp(-t)  # a shrinking bound
    return SimulationResult(t=t, y=z, x=z, y_ref=z, y_ref_dot=z, e1=e1, e2=z, varpi=varpi, wrench=z + 3.0,
                            disturbance=dist, delta_hat=dist * 0.99, violation=np.zeros(n, bool),
                            meta={"law": "x", "wall_time_s": 0.5})


def test_compute_metrics_definitions():
    m = compute_metrics(_result())
    conv = np.array(m["convergence_time_s"])
    np.testing.assert_allclose(conv[:5], math.log(20), atol=0.011)
    assert conv[5] == pytest.approx(math.log(20) / 2, abs=0.011)
    assert m["convergence_spread"] == pytest.approx((conv.max() - conv.min()) / conv.mean())
    assert m["bound_violations"] == 0 and m["max_normalized_error"] == pytest.approx(1.0 / 1.4)
    np.testing.assert_allclose(m["estimation_error_rms"], [100.0, 0, 0, 0, 0, 1.0])
    np.testing.assert_allclose(m["estimation_error_relative"][0], 0.01)
    np.testing.assert_allclose(m["control_rms"], 3.0)
    assert m["realtime_factor"] == pytest.approx(20.0 / 0.5)


def test_bound_violations_count_samples():
    r = _result()
    r.e1[100:110, 2] = 2.5  # 10 samples past the bound of 2
    m = compute_metrics(r)
    assert m["bound_violations"] == 10
    assert m["max_normalized_error"] == pytest.approx(1.25)


def test_the_schedule_judges_against_the_prescribed_bound_not_the_one_flown():
    """A governor that held or restarted the bound leaves ``varpi`` wide; the schedule metric
    judges the same error against eq. (32) from the start of tracking."""
    r = _result()  # varpi 2 in north: never violated as flown
    r.e1[:, 0] = 0.6
    r.e1[:500, 0] = 50.0  # before tracking starts (t < 5 s): not judged
    r.meta["schedule"] = {"start_s": 5.0, "initial": [3.0] + [10.0] * 5, "final": [0.5] + [10.0] * 5,
                          "decay_rate_per_s": [1.0] * 6}
    m = compute_metrics(r)
    assert m["bound_violations"] == 500  # the flown bound sees the 50 m before the start
    # 0.5 + 2.5 e^-(t-5) < 0.6 once t > 5 + ln 25
    t_first = 5.0 + math.log(25.0)
    assert m["schedule_first_violation_s"] == pytest.approx(math.ceil(t_first * 100) / 100)
    assert m["schedule_violations"] == 2000 - math.ceil(t_first * 100)
    assert m["schedule_max_normalized_error"] == pytest.approx(0.6 / (0.5 + 2.5 * math.exp(-14.99)))
    w = schedule_varpi(r.t, r.meta["schedule"])
    assert np.isnan(w[:500]).all() and w[500, 0] == pytest.approx(3.0)


def test_the_schedule_says_which_axis_left_it_when_and_what_was_happening_then():
    """Per axis the worst |e_i|/ϖ_i and its first violation; at the first violation of any
    axis: which axis, the share of the 10 s before it in which the allocation was short, the
    estimate's error on that axis then (estimate − truth) and its share of the bound."""
    t = np.arange(3000) * 0.01  # 30 s
    schedule = {"start_s": 0.0, "initial": [10.0] * 6, "final": [10.0] * 6, "decay_rate_per_s": [1.0] * 6}
    e1 = np.zeros((t.size, 6))
    e1[:, 4] = 4.0  # pitch: 0.4 of its bound throughout, never past it
    e1[2000:, 1] = 12.0  # east: past its bound from 20 s
    e1[2500:, 5] = 11.0  # yaw: from 25 s
    unmet = np.zeros(t.size, bool)
    unmet[1500:2000] = True  # short in 15-20 s: half of the 10 s before 20 s
    est = np.zeros((t.size, 6))
    est[:, 1] = -3.0
    m = schedule_metrics(t, e1, schedule, unmet, est)
    assert m["schedule_axis_max_normalized_error"] == pytest.approx([0.0, 1.2, 0.0, 0.0, 0.4, 1.1])
    assert m["schedule_axis_first_violation_s"] == [None, pytest.approx(20.0), None, None, None, pytest.approx(25.0)]
    assert m["schedule_worst_axis"] == "east"
    v = m["schedule_violation"]
    assert v["axis"] == "east" and v["time_s"] == pytest.approx(20.0) and v["normalized_error"] == pytest.approx(1.2)
    assert v["allocation_short_fraction"] == pytest.approx(0.5, abs=0.002)
    assert v["estimate_error"] == -3.0 and v["estimate_error_bound_fraction"] == pytest.approx(0.3)
    held = schedule_metrics(t, np.minimum(e1, 9.0), schedule, unmet, est)
    assert held["schedule_violation"] is None and held["schedule_axis_first_violation_s"] == [None] * 6


def test_body_velocity_error_is_zero_on_the_reference(rng):
    n = 20
    y_ref = np.column_stack([rng.normal(size=(n, 3)), rng.uniform(-0.5, 0.5, size=(n, 3))])
    x = rng.normal(size=(n, 6))
    y_ref_dot = np.array([np.concatenate([rot_zeta(*y_ref[k, 3:]) @ x[k, :3], rot_gamma(*y_ref[k, 3:5]) @ x[k, 3:]])
                          for k in range(n)])
    np.testing.assert_allclose(body_velocity_error(y_ref, x, y_ref, y_ref_dot), 0.0, atol=1e-12)
