"""Actuator health (analysis/actuator_health.py) against signals whose figures are known in
closed form: a sinusoidal fin's rate RMS, a swivel's travel, the share of time at a limit, the
mean and peak of a power trace; and the figures a real actuated flight writes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship_fc.analysis.actuator_health import actuator_health
from airship_fc.analysis.metrics import compute_metrics
from airship_fc.scenario import default_scenario_path, load_scenario
from airship_fc.simulation import simulate

NAMES = ["port.thrust_n", "port.tilt_rad", "upper.deflection_rad", "lower.deflection_rad"]
LIMITS = ([-1000.0, -1.5, -0.4, -0.4], [2000.0, 1.5, 0.4, 0.4])


def _signals(n=200_000, dt=0.01):
    t = np.arange(n) * dt
    pos = np.zeros((n, 4))
    a, w = 0.2, 0.5
    pos[:, 2] = a * np.sin(w * t)  # RMS of its rate: a ω / √2
    pos[:, 3] = np.where(t < t[-1] / 4, 0.4, 0.0)  # a quarter of the time at the upper limit
    pos[:, 1] = 0.3 * np.sin(2 * math.pi * t / 100.0)  # 4 × 0.3 rad of travel per 100 s period
    pos[:, 0] = 500.0
    return t, pos, a, w


@pytest.mark.unit
def test_the_figures_of_signals_known_in_closed_form():
    """Both fins pooled: the upper's sinusoid has rate RMS a ω / √2, the lower one jump of
    0.4 rad in one period (0.4² / dt² once in n − 1 differences); its commands slam from stop to
    stop every period (0.8 rad per 0.01 s) while the upper's are held; the swivel travels
    4 × 0.3 rad per 100 s period; the lower fin spends the first quarter at its limit."""
    t, pos, a, w = _signals()
    n, dt = t.size, 0.01
    cmd = pos.copy()
    cmd[:, 2] = 0.0
    cmd[:, 3] = np.where(np.arange(n) % 2, 0.4, -0.4)
    power = 1000.0 + 500.0 * np.sin(t)
    h = actuator_health(t, cmd, pos, power, NAMES, LIMITS)
    want = math.sqrt(((a * w) ** 2 / 2 + (0.4 / dt) ** 2 / (n - 1)) / 2)
    assert h["fin_rate_rms_rad_s"] == pytest.approx(want, rel=2e-3)
    assert h["fin_command_rate_rms_rad_s"] == pytest.approx(math.sqrt((0.8 / dt) ** 2 / 2), rel=1e-12)
    hours = n * dt / 3600
    assert h["tilt_travel_rad_per_h"]["port"] == pytest.approx(4 * 0.3 * (t[-1] / 100.0) / hours, rel=1e-3)
    assert h["tilt_travel_mean_rad_per_h"] == h["tilt_travel_rad_per_h"]["port"]
    assert h["at_limit_fraction"]["lower.deflection_rad"] == pytest.approx(0.25, abs=1e-4)
    assert h["at_limit_fraction"]["port.thrust_n"] == 0.0
    assert h["fins_at_limit_fraction"] == pytest.approx(0.125, abs=1e-4)
    assert h["power_mean_w"] == pytest.approx(1000.0, abs=2.0) and h["power_peak_w"] == pytest.approx(1500.0, abs=1e-3)


@pytest.mark.unit
def test_without_limits_no_share_at_a_limit_is_claimed():
    t, pos, _, _ = _signals(1000)
    h = actuator_health(t, pos, pos, np.zeros(t.size), NAMES, None)
    assert "at_limit_fraction" not in h and h["fin_rate_rms_rad_s"] > 0


@pytest.mark.sim
def test_an_actuated_flight_reports_its_actuators_health_in_metrics_json():
    """The realistic scenario, 20 s: every key present and within what the actuators can do
    (a fin cannot move faster than its rate limit, a swivel not travel more than its rate
    allows in an hour), the shares in [0, 1]."""
    s = load_scenario(default_scenario_path().parent / "stratosphere_wind.toml").with_overrides(duration_s=20.0)
    m = compute_metrics(simulate(s))
    h = m["actuator_health"]
    fin_rate = max(f.rate_rad_s for f in s.actuators.fins)
    tilt_rate = max(p.tilt_rate_rad_s for p in s.actuators.propellers if p.vectored)
    assert 0 < h["fin_rate_rms_rad_s"] <= fin_rate * (1 + 1e-9)
    assert all(0 <= v <= tilt_rate * 3600 * (1 + 1e-9) for v in h["tilt_travel_rad_per_h"].values())
    assert set(h["at_limit_fraction"]) == set(s.actuators.command_names)
    assert all(0.0 <= v <= 1.0 for v in h["at_limit_fraction"].values())
    assert 0 < h["power_mean_w"] <= h["power_peak_w"]
