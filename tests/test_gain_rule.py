"""The gain rule (core/gain_rule.py, docs/decisions.md §28): a scenario with actuators and no
gains gets the rates its authority allows. The property the rule promises is checked on the
laws themselves, not on the rule's own arithmetic: a static error of half the final bound on
one axis makes the law ask exactly the share η of that axis's acceleration budget."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from airship_fc.check_bounds import check_reference
from airship_fc.core import gain_rule
from airship_fc.core.feasibility import reference_wrench
from airship_fc.core.gains import gains_from_dict
from airship_fc.core.laws import LAWS, law_acceleration
from airship_fc.core.model import AirshipModel
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, scenario_from_dict

DATA = default_scenario_path().parent
WIND = DATA / "stratosphere_wind.toml"


def _doc(path):
    return read_toml(path, ScenarioError, "scenario")


def _untuned(drop=("ftss", "pid"), **gains):
    """stratosphere_wind.toml's document without the gains tables ``drop``, plus ``gains``."""
    doc = copy.deepcopy(_doc(WIND))
    for law in drop:
        doc["gains"].pop(law, None)
    doc["gains"].update(gains)
    return doc


def _load(doc):
    return scenario_from_dict(doc, base_dir=DATA)


def _acceleration(law_name, table, final, axis, error):
    law = LAWS[law_name][0](gains_from_dict(LAWS[law_name][1], table, f"gains.{law_name}"))
    e1 = np.zeros(6)
    e1[axis] = error
    acc = np.empty(6)
    law_acceleration(law.record, 0.0, e1, np.zeros(6), np.zeros(6), np.zeros(6), list(final), [0.0] * 6, [0.0] * 6,
                     False, np.zeros(6), acc, np.eye(6))
    return acc


@pytest.mark.unit
@pytest.mark.parametrize("law", ["ftss", "pid"])
def test_half_the_final_bound_asks_the_share_of_each_axis_budget(law):
    """The rule's promise, on the law's own step: e = ϖ_final/2 on axis i alone asks η a_i on
    that axis and nothing on the others — so a bug in the budget, the rate formula, the gains'
    mapping (α, β, axis_rate, velocity_scale; pos_p, vel_p) or the law's use of them breaks it."""
    s = _load(_untuned())
    rule = s.gain_rule
    final = s.bound.final
    rates = rule.ftss_rate if law == "ftss" else rule.pid_bandwidth
    floored = [i for i in range(6) if rates[i] == pytest.approx(gain_rule.OUTRUN * rule.diverging[i])]
    assert len(floored) <= 2  # yaw (the Munk moment), perhaps pitch: the others are the budget's
    for i in range(6):
        acc = _acceleration(law, s.gains[law], final, i, 0.5 * final[i])
        share = gain_rule.SHARE * rule.accel[i]
        if i in floored:  # held faster than the hull diverges: it asks more than its share
            assert -acc[i] > share, (law, i)
        else:
            assert acc[i] == pytest.approx(-share, rel=0.01), (law, i)
        assert np.all(np.delete(acc, i) == 0.0)


@pytest.mark.unit
def test_the_budget_is_the_authority_left_over_the_mass_of_the_weaker_body_axis():
    """On stratosphere_wind's airship (docs/model.md's 19 km hull): north and east take the weaker
    of surge and sway — sway, with 70 % more mass (added mass) and 60 % of the thrust — and
    every budget is (A − h)/M of the body axis it names, at the design airspeed's authority
    (the forecast's heading flown: check-bounds' reference check flies it)."""
    doc = _untuned()
    doc["controller"].pop("weathervane")
    s = _load(doc)
    rule = s.gain_rule
    M = np.diag(AirshipModel(s.nominal_params).M)
    A = s.actuators.authority(rule.airspeed_m_s)
    assert rule.limited_by == ("sway", "sway", "heave", "roll", "pitch", "yaw")
    body = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}
    needed = check_reference(s).needed_max  # the reference's wrench sampled every second
    for a, by in zip(rule.accel, rule.limited_by):
        j = body[by]
        assert 0 < a < A[j] / M[j]  # the holding wrench takes its part ...
        assert a == pytest.approx((A[j] - needed[j]) / M[j], rel=0.05)  # ... what check-bounds says it is
    assert (A[0] / M[0]) > (A[1] / M[1])  # surge is the stronger one: the rule picked right
    # the design airspeed is the reference's slowest in the expected air: the wind's 8 m/s, less
    # the leg's ground speed where it runs downwind
    assert 0 < rule.airspeed_m_s <= 8.0 + 1e-6


@pytest.mark.unit
def test_the_hull_diverges_in_yaw_at_the_munk_rate_and_roll_restores():
    """The divergence rate the rule outruns, against the closed form: a hull held nose into an
    airspeed V turned by a small yaw angle meets the Munk moment (m₂₂ − m₁₁) V² per radian, so
    σ = √((m₂₂ − m₁₁) V² / I_zz) (Lamb 1918; the added masses are the model's, M = m + m_ii);
    the pendulum (centre of gravity below buoyancy) makes roll restore (σ = 0)."""
    s = _load(_untuned())
    model = AirshipModel(s.nominal_params)
    M = np.diag(model.M)
    air = s.expected_air(0.0, -s.trajectory.evaluate(0.0)[0][2])
    tau, airspeed = reference_wrench(model, s.trajectory, 0.0, air)
    sigma = gain_rule.divergence_rates(model, s.trajectory, 0.0, tau, air)
    assert airspeed == pytest.approx(8.0)
    assert sigma[5] == pytest.approx(math.sqrt((M[1] - M[0]) * airspeed ** 2 / M[5]), rel=0.02)
    assert sigma[3] == 0.0 and np.all(sigma[:3] == 0.0)
    assert s.gain_rule.diverging[5] >= sigma[5]  # the rule keeps the fastest along the reference
    # the same hull moving at 6 m/s nose first through still air: the same moment, from its own motion
    V = 6.0

    class Straight:
        def evaluate(self, t):
            return np.array([[V * t, 0.0, -19000.0, 0.0, 0.0, 0.0], [V, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0] * 6])

    tau, airspeed = reference_wrench(model, Straight(), 10.0, None)
    sigma = gain_rule.divergence_rates(model, Straight(), 10.0, tau, None)
    assert airspeed == pytest.approx(V)
    assert sigma[5] == pytest.approx(math.sqrt((M[1] - M[0]) * V ** 2 / M[5]), rel=0.02)


@pytest.mark.unit
def test_a_weathervaning_scenario_is_ruled_on_the_heading_it_flies():
    """With [controller.weathervane] the hold is reckoned nose into the expected relative wind,
    not on the forecast's heading: a mean wind 17° off the forecast costs the forecast's heading
    the Munk moment's worth of yaw (a budget cut by more than half), the weathervane's nothing."""
    doc = _untuned()
    doc["wind"]["mean"]["velocity_ned_m_s"] = [-2.4, -8.0, 0.0]
    vaned = _load(doc).gain_rule
    doc["controller"].pop("weathervane")
    fixed = _load(doc).gain_rule
    assert fixed.accel[5] < 0.5 * vaned.accel[5]
    calm = _load(_untuned()).gain_rule
    assert vaned.accel[5] == pytest.approx(calm.accel[5], rel=0.1)


@pytest.mark.unit
def test_more_authority_gives_faster_rates_as_the_square_root_and_never_past_the_paper():
    accel = np.array([0.05, 0.05, 0.1, 0.015, 0.0035, 0.0046])
    final = np.array([15.0, 15.0, 10.0, 0.07, 0.07, 0.0873])
    lam = gain_rule.ftss_rates(accel, final)
    assert lam.max() < gain_rule.PAPER_STEP1_RATE / 1.2
    more = gain_rule.ftss_rates(1.44 * accel, final)
    assert more == pytest.approx(1.2 * lam)  # √1.44: the demand is quadratic in the rate
    huge = gain_rule.ftss_rates(1e6 * accel, final)
    assert huge.max() == pytest.approx(gain_rule.PAPER_STEP1_RATE)
    assert huge / huge.max() == pytest.approx(lam / lam.max())  # the axes keep their ratios
    w = gain_rule.pid_bandwidths(1e6 * accel, final)
    assert w.max() == pytest.approx(gain_rule.PID_MAX_BANDWIDTH) and np.all(w <= gain_rule.PID_MAX_BANDWIDTH)


@pytest.mark.unit
def test_which_laws_are_ruled():
    """Without a table the actuated scenario's FTSS and PID are ruled; a table keeps its own
    values (the shipped tuned FTSS gains fly as shipped); ``rule = "authority"`` rules a table and
    its keys override the rule's; FT, SM, the MPC and an unactuated scenario are not ruled."""
    assert _load(_doc(WIND)).ruled_laws == ("pid",)  # shipped: the FTSS tuned (§25), the PID ruled
    s = _load(_untuned())
    assert s.ruled_laws == ("ftss", "pid") and s.gain_rule is not None
    assert s.gains["ft"] == _doc(WIND)["gains"]["ft"]
    s = _load(_untuned(drop=("pid",), ftss={"rule": "authority", "alpha1": 0.1}))
    assert set(s.ruled_laws) == {"ftss", "pid"}
    assert s.gains["ftss"]["alpha1"] == 0.1
    assert s.gains["ftss"]["axis_rate"] == s.gain_rule.gains["ftss"]["axis_rate"]
    assert "rule" not in s.gains["ftss"]
    s = _load(_untuned(drop=("pid",), ftss={"rule": "paper", "alpha1": 0.1}))
    assert s.ruled_laws == ("pid",) and s.gains["ftss"] == {"alpha1": 0.1}
    paper = _doc(default_scenario_path())
    assert _load(paper).ruled_laws == ()


@pytest.mark.unit
@pytest.mark.parametrize("gains, key, words", [
    ({"ftss": {"rule": "fast"}}, "gains.ftss.rule", "fast"),
    ({"ft": {"rule": "authority"}}, "gains.ft.rule", "ftss, pid only"),
])
def test_a_bad_rule_is_named(gains, key, words):
    with pytest.raises(ScenarioError) as err:
        _load(_untuned(**gains))
    assert err.value.key == key and words in str(err.value)


@pytest.mark.unit
def test_the_rule_without_actuators_is_refused_and_a_reference_past_the_authority_is_named():
    """Without actuators there is nothing to rule from (a named error); a reference that takes
    more than the authority still loads — ruled on a tenth of it, the axis named — so that
    check-bounds can say the reference itself does not fit (the more useful message)."""
    paper = copy.deepcopy(_doc(default_scenario_path()))
    paper.setdefault("gains", {})["ftss"] = {"rule": "authority"}
    with pytest.raises(ScenarioError, match="no \\[actuators\\]"):
        _load(paper)
    with pytest.raises(ValueError, match="the yaw axis has no authority"):
        gain_rule.acceleration_budget([1.0] * 6, [1.0] * 5 + [0.0], [0.0] * 6)
    doc = _untuned()
    doc["trajectory"].pop("heading_into_wind_ned_m_s")
    doc["trajectory"]["heading_rad"] = math.pi / 2  # the leg crabbed across the wind (issue 10) ...
    doc["controller"].pop("weathervane")  # ... and flown so (a weathervane would turn into the wind)
    s = _load(doc)
    assert "north" in s.gain_rule.starved or "east" in s.gain_rule.starved
    assert "the reference takes more than 90% of the authority on north, east" in s.gain_rule.describe()
    assert not check_reference(s).feasible


@pytest.mark.unit
def test_the_rule_reads_the_stratosphere_airship_as_the_tuning_did():
    """docs/decisions.md §28 compares the rule with §25's measured tuning; the properties it
    rests on: translation is the slowest axis, roll (the smallest inertia) the fastest, and no
    rate past the paper's."""
    lam = np.array(_load(_untuned()).gain_rule.ftss_rate)
    assert lam[0] == lam[1] < lam[2] < min(lam[3:])
    assert lam.argmax() == 3 and lam.max() <= gain_rule.PAPER_STEP1_RATE
    assert math.isclose(lam.max() / 2, _load(_untuned()).gains["ftss"]["alpha1"])
