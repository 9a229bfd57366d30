"""The roll trim ([controller.trim], core/trim.py): the roll reference moves to where the hull's
pendulum holds the roll moment the observer finds. What a bug would break: the fixed point
δ̂/(W z_G) with its clamp, an approach without overshoot, the trajectory's rows kept under the
trim, the key's checks, and in a closed-loop flight against a steady unmodelled roll moment,
the law's steady roll moment going to zero with the hull hanging at the pendulum's angle."""

from __future__ import annotations

import numpy as np
import pytest

from airship_fc.campaign.spec import resolve_files
from airship_fc.core.trim import pendulum_trim, trim_record, trim_reset
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, scenario_from_dict
from airship_fc.simulation import simulate

STIFF = 1.33e6  # N·m/rad: W z_G of the 19 km airship (265 kN at 5 m)


def _run(rec, dh, seconds, dt=0.01, base=None):
    rows = []
    for _ in range(int(round(seconds / dt))):
        ref = np.zeros((3, 6)) if base is None else base.copy()
        pendulum_trim(rec, ref, dh, dt)
        rows.append(ref)
    return np.array(rows)


@pytest.mark.unit
def test_the_trim_settles_at_the_pendulums_angle_without_overshoot():
    """A steady δ̂ (roll 18 kN·m): the trim goes to δ̂/(W z_G) monotonically (the first-order
    filter and ζ = 1), with φ̇ and φ̈ the derivatives of φ; nothing but roll is touched."""
    rec = trim_record(True, 0.1, 1.0, 0.05, STIFF)
    dh = np.array([0.0, 0.0, 0.0, 18e3, -4e3, 7e3])
    rows = _run(rec, dh, 300.0)
    want = 18e3 / STIFF
    np.testing.assert_allclose(rows[-1, 0, 3], want, rtol=1e-6)
    a = rows[:, 0, 3]
    assert np.all(np.diff(a) >= -1e-15) and a.max() <= want * (1 + 1e-9)
    np.testing.assert_allclose(np.diff(rows[:, 0, 3]) / 0.01, rows[1:, 1, 3], atol=1e-9)
    np.testing.assert_allclose(np.diff(rows[:, 1, 3]) / 0.01, rows[1:, 2, 3], atol=1e-9)
    assert np.all(rows[:, :, [0, 1, 2, 4, 5]] == 0.0)


@pytest.mark.unit
def test_the_trim_is_clamped_and_adds_to_the_trajectorys_rows():
    rec = trim_record(True, 0.2, 1.0, 0.02, STIFF)
    base = np.array([[1.0, 2.0, 3.0, 0.01, -0.02, 0.5], [0.1, 0.2, 0.3, 0.001, 0.002, 0.0], [0.0] * 6])
    rows = _run(rec, np.array([0, 0, 0, -1e6, 1e6, 0.0]), 150.0, base=base)  # 0.75 rad asked: clamped
    np.testing.assert_allclose(rows[-1, 0, 3], base[0, 3] - 0.02, atol=1e-9)
    np.testing.assert_allclose(rows[-1, 1, 3], base[1, 3], atol=1e-9)
    np.testing.assert_array_equal(rows[-1, :, [0, 1, 2, 4, 5]], base[:, [0, 1, 2, 4, 5]].T)


@pytest.mark.unit
def test_a_reset_starts_from_no_trim():
    rec = trim_record(True, 0.1, 1.0, 0.05, STIFF)
    _run(rec, np.array([0, 0, 0, 18e3, 0, 0.0]), 50.0)
    assert rec.angle[0] > 0.005
    trim_reset(rec)
    rows = _run(rec, np.zeros(6), 0.01)
    assert abs(rows[0, 0, 3]) < 1e-12


def _doc():
    path = default_scenario_path()
    return resolve_files(read_toml(path, ScenarioError, "scenario"), path.parent)


@pytest.mark.unit
def test_bad_trim_settings_are_named(tmp_path):
    doc = _doc()
    for key, bad in (("bandwidth_rad_s", 0.0), ("bandwidth_rad_s", 2.0), ("max_rad", -0.1), ("speed", 1.0)):
        doc.setdefault("controller", {})["trim"] = {key: bad}
        with pytest.raises(ScenarioError, match="controller.trim"):
            scenario_from_dict(doc)
    doc["controller"]["trim"] = {}
    params = (default_scenario_path().parent / "airship_19km.toml").read_text()
    cg = "[cg_offset_frd_m]\nvalue = [0.0, 0.0, 5.0]"
    assert cg in params
    (tmp_path / "top_heavy.toml").write_text(params.replace(cg, "[cg_offset_frd_m]\nvalue = [0.0, 0.0, -1.0]"))
    doc.setdefault("model", {})["params"] = "top_heavy.toml"
    with pytest.raises(ScenarioError, match="centre of gravity below"):
        scenario_from_dict(doc, base_dir=tmp_path)


@pytest.mark.sim
def test_against_a_steady_roll_moment_the_trim_lets_the_pendulum_hold_it():
    """The paper's scenario with its δ(t) replaced by a steady, unmodelled 12 kN·m of roll
    (exact state, no actuators), against the same flight without it. Without the trim the law
    adds −δ to its roll moment for the whole flight. With the trim the hull hangs δ/(W z_G)
    further over, and the law's roll moment is within a tenth of δ of the undisturbed flight's."""
    doc = _doc()
    d = 12e3
    doc["disturbance"] = {"kind": "none"}
    calm = scenario_from_dict(doc)
    doc["disturbance"] = {"kind": "sinusoid", "offset_body": [0.0, 0.0, 0.0, d, 0.0, 0.0],
                          "amplitude_body": [0.0] * 6, "frequency_rad_s": 0.0}
    off = scenario_from_dict(doc)
    doc.setdefault("controller", {})["trim"] = {"bandwidth_rad_s": 0.2, "max_rad": 0.05}
    on = scenario_from_dict(doc)
    p = on.nominal_params
    stiff = p.weight_n * p.cg_offset_frd_m[2]
    c, a, b = (simulate(s, duration_s=120.0, engine="python") for s in (calm, off, on))
    late = c.t > 90.0
    np.testing.assert_allclose((a.wrench[late, 3] - c.wrench[late, 3]).mean(), -d, rtol=0.1)
    assert abs((b.wrench[late, 3] - c.wrench[late, 3]).mean()) <= 0.1 * d
    np.testing.assert_allclose((b.y[late, 3] - a.y[late, 3]).mean(), d / stiff, rtol=0.1)
    assert np.abs(b.wrench[late, 3] - c.wrench[late, 3]).max() <= 0.2 * d  # and no chatter
