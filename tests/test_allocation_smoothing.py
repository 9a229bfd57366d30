"""The smoothed allocation ([actuators] smoothing, core/allocation.py and actuator_set.py's
thrust_at_tilt): a swivel keeps its side of ±90° instead of flipping 180° with the sign of a
small force, keeps its tilt when asked for almost nothing, and over a noisy demand the smoothed
allocation moves its tilts and fins far less than the plain one while delivering the same mean
wrench."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship_fc.core.actuator_dynamics import ActuatorState
from airship_fc.core.actuator_set import TILT_HOLD_FRACTION, thrust_and_tilt, thrust_at_tilt
from airship_fc.core.allocation import Allocator
from airship_fc.scenario import default_scenario_path, load_scenario

pytestmark = pytest.mark.unit
LO, HI, TILT = -1000.0, 2000.0, math.pi / 2


def _force(t, lam):
    return t * math.cos(lam), t * math.sin(lam)


@pytest.mark.parametrize("now", [1.5, -1.5])
@pytest.mark.parametrize("a", [-30.0, 30.0])
def test_a_vertical_force_is_met_on_the_side_the_swivel_is_on(now, a):
    """Upward 800 N with a small ±30 N along the axis: the plain choice flips between tilted up
    forward and down reversed with the sign of a; with the present tilt it stays on its side,
    and meets the force as well (within the largest thrust's 5 % cost of the turn it saves)."""
    t, lam = thrust_at_tilt(a, 800.0, LO, HI, TILT, now)
    assert math.copysign(1.0, lam) == math.copysign(1.0, now) and abs(lam) > 1.2
    fa, fb = _force(t, lam)
    assert math.hypot(fa - a, fb - 800.0) < TILT_HOLD_FRACTION * HI
    plain = {math.copysign(1.0, thrust_and_tilt(s, 800.0, LO, HI, TILT)[1]) for s in (-30.0, 30.0)}
    assert plain == {1.0, -1.0}  # (what the plain choice does: the flip this avoids)


def test_almost_no_force_keeps_the_tilt_and_projects_the_thrust():
    a, b = 40.0, -60.0  # 72 N, under 5 % of 2 kN
    t, lam = thrust_at_tilt(a, b, LO, HI, TILT, 0.7)
    assert lam == 0.7 and t == pytest.approx(a * math.cos(0.7) + b * math.sin(0.7), rel=1e-12)


def test_a_large_force_is_met_as_without_the_present_tilt():
    """Far from the hold and the ±90° ambiguity the present tilt changes nothing."""
    for a, b, now in ((1500.0, 400.0, -1.0), (-600.0, 300.0, 0.2), (800.0, -900.0, 1.4)):
        assert thrust_at_tilt(a, b, LO, HI, TILT, now) == pytest.approx(thrust_and_tilt(a, b, LO, HI, TILT))


def test_over_a_noisy_demand_the_smoothed_allocation_wears_the_actuators_less_for_the_same_wrench():
    """2000 periods (20 s) of a demand that a station-keeping airship's law gives in turbulence
    and sensor noise (a steady part plus white noise of a fifth of it on every axis), allocated
    at 7 m/s with the actuators' dynamics in between: the smoothed allocation's tilt travel and
    fin command travel are at most a third of the plain one's, and the mean wrench it delivers
    is the plain one's within 5 % of the axes' authority."""
    s = load_scenario(default_scenario_path().parent / "stratosphere_wind.toml")
    acts = s.actuators
    rng = np.random.default_rng(3)
    auth = acts.authority(7.0)
    steady = np.array([0.05, 0.1, -0.15, 0.02, 0.05, 0.1]) * auth
    demands = steady + rng.normal(0.0, 1.0, (2000, 6)) * np.abs(steady) / 5.0
    results = {}
    for name, smoothing in (("plain", (0.0, 0.0)), ("smoothed", (0.1, 1.0))):
        alloc, dyn = Allocator(acts, smoothing=smoothing), ActuatorState(acts)
        cmds, got = [], []
        for d in demands:
            a = alloc.allocate(d, 7.0, dyn.positions.copy())
            dyn.step(a.commands, 0.01)
            cmds.append(a.commands)
            got.append(acts.wrench(dyn.positions, 7.0))
        cmds, got = np.array(cmds), np.array(got)
        tilts = [i for i, n in enumerate(acts.command_names) if n.endswith("tilt_rad")]
        fins = [i for i, n in enumerate(acts.command_names) if n.endswith("deflection_rad")]
        results[name] = (np.abs(np.diff(cmds[:, tilts], axis=0)).sum(), np.abs(np.diff(cmds[:, fins], axis=0)).sum(),
                         got[500:].mean(axis=0))
    (pt, pf, pw), (st, sf, sw) = results["plain"], results["smoothed"]
    assert st <= pt / 3 and sf <= pf / 3
    assert np.all(np.abs(sw - pw) <= 0.05 * auth)
