"""The cause split (campaign/split.py): each variant takes away exactly its cause and leaves the
rest of the draw as it was, every variant of the realistic scenario is a scenario that flies,
and the attribution follows from which variants held; ``airship-fc split`` and ``campaign
--split`` fly them (real process pools) and say so in the report."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import pytest

from airship_fc.campaign.spec import resolve_files
from airship_fc.campaign.split import VARIANTS, attribute, variant_document
from airship_fc.errors import ScenarioError
from airship_fc.files import read_toml
from airship_fc.scenario import default_scenario_path, scenario_from_dict

WIND = default_scenario_path().parent / "stratosphere_wind.toml"


def _doc():
    return resolve_files(read_toml(WIND, ScenarioError, "scenario"), WIND.parent)


@pytest.mark.unit
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_a_variant_takes_away_its_cause_and_nothing_else(variant):
    doc = _doc()
    doc["actuators"]["fault"] = [{"actuator": "upper", "kind": "stuck", "at_s": 10.0}]
    before = copy.deepcopy(doc)
    got = variant_document(doc, variant)
    assert doc == before  # the draw itself untouched
    s = scenario_from_dict(got)
    exact = variant in ("exact_state", "exact_no_turbulence")
    calm = variant in ("no_turbulence", "exact_no_turbulence")
    assert (s.sensors is None) == exact
    assert (s.wind.turbulence is None) == calm and s.wind.gusts and s.wind.mean == scenario_from_dict(before).wind.mean
    assert (s.actuators is None) == (variant == "unlimited_actuators")
    rest = {k: v for k, v in got.items() if k not in ("sensors", "estimator", "wind", "actuators", "scenario")}
    assert rest == {k: v for k, v in before.items() if k not in ("sensors", "estimator", "wind", "actuators",
                                                                 "scenario")}
    assert got["scenario"]["name"].endswith(f"~{variant}")


@pytest.mark.unit
@pytest.mark.parametrize("held, cause", [
    ({"exact_state": True, "no_turbulence": False, "unlimited_actuators": False}, "estimation"),
    ({"exact_state": False, "no_turbulence": True, "unlimited_actuators": True}, "turbulence + authority"),
    ({"exact_state": False, "no_turbulence": False, "unlimited_actuators": False, "exact_no_turbulence": True},
     "estimation and turbulence together"),
    ({"exact_state": False, "no_turbulence": False, "unlimited_actuators": False, "exact_no_turbulence": False},
     "none of these"),
    ({"exact_state": None, "no_turbulence": None, "unlimited_actuators": True}, "authority"),
])
def test_the_cause_is_what_taking_it_away_alone_cures(held, cause):
    assert attribute(held) == cause


@pytest.mark.sim
def test_split_flies_a_scenario_and_its_variants_and_names_the_cause(tmp_path):
    """stratosphere_wind 60 s with the FTSS: five flights in a real process pool, a table, the
    cause, split.json with each flight's row; exit 1 when the flight as it is leaves its
    schedule, 0 when it holds."""
    doc = _doc()
    doc["wind"]["mean"]["velocity_ned_m_s"] = [2.5, -6.0, 0.0]  # 22° off the forecast heading ...
    doc["controller"].pop("weathervane")  # ... flown at that heading (not into the wind), with the
    doc["gains"]["ftss"].pop("axis_rate")  # paper's one rate and the plain allocation: it leaves
    doc["actuators"].pop("smoothing")
    import tomli_w

    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(doc))
    p = subprocess.run([sys.executable, "-m", "airship_fc.cli", "split", "--scenario", str(path), "--duration", "120",
                        "--out", str(tmp_path / "o"), "--workers", "2"], capture_output=True, text=True, timeout=600)
    got = json.loads((tmp_path / "o" / "split.json").read_text())
    assert set(got["runs"]) == {"as_flown", *VARIANTS}
    assert p.returncode == (0 if got["held"]["as_flown"] else 1), p.stderr
    for name, row in got["runs"].items():
        assert row["schedule_held"] == got["held"][name] and name in p.stdout
    assert ("cause: " + (got["cause"] or "none")) in p.stdout
    assert got["held"]["as_flown"] is False and got["cause"] == attribute(got["held"])


@pytest.mark.e2e
def test_a_campaign_splits_its_worst_runs_once_and_reports_the_causes(tmp_path):
    """``campaign --split 1`` on 3 draws of a crosswind 60 s campaign: the worst run that left
    the schedule of each law is flown in the four variants (split.jsonl), the report has the
    cause split with its cause, campaign.json the same; the same command again flies nothing."""
    spec = tmp_path / "c.toml"
    spec.write_text(f'''schema = "airship_fc.campaign/1"
[campaign]
name = "split"
scenario = "{WIND.as_posix()}"
laws = ["ftss", "pid"]
runs = 3
seed = 7
duration_s = 60.0
[vary."wind.mean.velocity_ned_m_s"]
uniform = [[2.0, -7.0, 0.0], [3.0, -6.0, 0.0]]
''')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "airship_fc.cli", "campaign", str(spec), "--out", str(out), "--split", "1", "-q",
           "--workers", "2"]
    subprocess.run(cmd, check=True, timeout=900)
    doc = json.loads((out / "campaign.json").read_text())
    split = doc["cause_split"]
    assert split["runs"], "the crosswind draws are meant to leave the schedule: nothing was split"
    left = {law: [r for r in _rows(out) if r["law"] == law and not r["schedule_held"]] for law in ("ftss", "pid")}
    assert {r["law"] for r in split["runs"]} == {law for law, rows in left.items() if rows}
    for run in split["runs"]:
        worst = max(left[run["law"]], key=lambda r: r["schedule_max_normalized_error"])
        assert run["id"] == worst["id"] and run["cause"] == attribute(run["held"])
        assert all(run["held"][v] is not None for v in VARIANTS)
    lines = (out / "split.jsonl").read_text().splitlines()
    assert len(lines) == 1 + len(VARIANTS) * len(split["runs"])
    report = (out / "report.md").read_text()
    assert "## Cause split" in report and all(run["id"] in report and run["cause"] in report for run in split["runs"])
    subprocess.run(cmd, check=True, timeout=900)
    assert (out / "split.jsonl").read_text().splitlines() == lines  # nothing flown twice


def _rows(out):
    from airship_fc.campaign.report import read_parquet

    return read_parquet(out / "results.parquet")
