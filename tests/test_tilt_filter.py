"""The swivels' tilt filter ([actuators] tilt_time_constant_s, core/allocation.py): the box
stage, which sets where the swivels turn, solves for the demand low-passed with that time
constant, while the thrust stage meets the whole demand along the tilts as they are. What a bug
would break: the filter's recursion, that the box stage sees the filtered demand and the thrust
stage the raw one, that a failed actuator starts the filter again, and the scenario key's
checks."""

from __future__ import annotations

import numpy as np
import pytest

from airship_fc.campaign.spec import resolve_files
from airship_fc.core.actuation import Actuation
from airship_fc.core.allocation import Allocator
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, load_scenario, scenario_from_dict

pytestmark = pytest.mark.unit
WIND = default_scenario_path().parent / "stratosphere_wind.toml"
V = 8.0


def _acts():
    return load_scenario(WIND).actuators


def _tilts(acts):
    return [i for i, n in enumerate(acts.command_names) if n.endswith("tilt_rad")]


def test_the_filter_is_the_first_order_recursion_of_its_time_constant():
    """From τ1 to τ2 at n periods: τ_slow = τ2 + (τ1 − τ2)(1 − k)^n, k = dt / (T + dt); the gain
    is Actuation's, from the control period and T."""
    acts = _acts()
    dt, T = 0.01, 1.0
    act = Actuation(acts, dt, smoothing=(0.01, 0.01), tilt_time_constant_s=T)
    r = act.allocator.record
    k = dt / (T + dt)
    assert r.tilt_gain == k
    auth = acts.authority(V)
    t1, t2 = 0.05 * auth, np.array([0.1, -0.05, 0.1, 0.02, -0.05, 0.08]) * auth
    pos = np.zeros(acts.n_commands)
    act.allocator.allocate(t1, V, pos)
    np.testing.assert_array_equal(r.tau_slow, t1)  # the first demand starts the filter
    for n in range(1, 151):
        act.allocator.allocate(t2, V, pos)
        np.testing.assert_allclose(r.tau_slow, t2 + (t1 - t2) * (1.0 - k) ** n, rtol=1e-12, atol=1e-9 * auth.max())


def test_the_box_stage_sees_the_filtered_demand_and_the_thrust_stage_the_whole_one():
    """After a step in the demand the swivels' targets are the plain allocator's for the filtered
    demand (the box stage's problem is strictly convex: its solution does not depend on the warm
    start), not for the new demand; the thrusts are solved for the new demand along the present
    tilts, so the wrench returned is what those tilts give for it."""
    acts = _acts()
    auth = acts.authority(V)
    t1 = np.array([0.3, 0.0, -0.3, 0.0, 0.1, 0.0]) * auth  # forward and up
    t2 = np.array([0.0, 0.0, -0.4, 0.0, 0.0, 0.0]) * auth  # straight up: the swivels near vertical
    pos = np.zeros(acts.n_commands)
    k = 0.01 / (1.0 + 0.01)
    filtered = Allocator(acts, smoothing=(0.0, 0.0), tilt_every=1, tilt_gain=k)
    plain = Allocator(acts, smoothing=(0.0, 0.0), tilt_every=1)
    filtered.allocate(t1, V, pos)
    got = filtered.allocate(t2, V, pos)
    slow = t1 + k * (t2 - t1)
    want = plain.allocate(slow, V, pos)
    new = plain.allocate(t2, V, pos)
    tilts = _tilts(acts)
    np.testing.assert_allclose(got.commands[tilts], want.commands[tilts], atol=1e-9)
    assert np.abs(new.commands[tilts] - got.commands[tilts]).max() > 0.1  # the raw demand turns them elsewhere
    # the thrust stage: the same tilts (here: the present ones, all zero) give the same thrusts for t2
    np.testing.assert_allclose(got.wrench, new.wrench, atol=1e-6 * auth.max())


def test_a_failed_actuator_starts_the_filter_again():
    acts = _acts()
    alloc = Allocator(acts, smoothing=(0.01, 0.01), tilt_gain=0.01)
    pos = np.zeros(acts.n_commands)
    auth = acts.authority(V)
    for _ in range(5):
        alloc.allocate(0.1 * auth, V, pos)
    alloc.set_failed("starboard")
    alloc.allocate(-0.1 * auth, V, pos)
    np.testing.assert_array_equal(alloc.record.tau_slow, -0.1 * auth)


def test_off_by_default_and_a_bad_time_constant_is_named():
    doc = resolve_files(read_toml(WIND, ScenarioError, "scenario"), WIND.parent)
    doc["actuators"].pop("tilt_time_constant_s", None)
    assert scenario_from_dict(doc).tilt_time_constant_s == 0.0
    for bad in (-1.0, 1e4, "slow"):
        doc["actuators"]["tilt_time_constant_s"] = bad
        with pytest.raises(ScenarioError, match="actuators.tilt_time_constant_s"):
            scenario_from_dict(doc)
