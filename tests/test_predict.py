"""``check-bounds --batch``: the predicted probability of holding a schedule (campaign/predict.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binomtest

from airship_fc.campaign.predict import GROW, batch_documents, verdict, widened
from airship_fc.campaign.spec import load_spec
from airship_fc.campaign.stats import wilson_interval
from airship_fc.cli import main
from airship_fc.core.bounds import PrescribedBound

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "airship_fc" / "data"


@pytest.mark.unit
@pytest.mark.parametrize("held, n", [(237, 250), (0, 40), (40, 40), (1, 3), (57, 100)])
def test_the_interval_is_wilsons(held, n):
    ref = binomtest(held, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(held, n) == pytest.approx((ref.low, ref.high), abs=1e-12)


@pytest.mark.unit
def test_the_verdict_is_against_the_target_and_the_interval():
    assert verdict(96, 100, 0.95) == "accepted"
    assert verdict(237, 250, 0.95) == "marginal"  # 0.948, the interval reaches 0.969
    assert verdict(150, 250, 0.95) == "rejected"  # the interval ends at 0.66
    assert verdict(3, 3, 0.95) == "accepted"  # few flights: the interval (0.44-1) says how little that means


@pytest.mark.unit
def test_a_proposal_widens_each_axis_by_its_quantile_over_the_margin_and_only_where_needed():
    b = PrescribedBound((40.0, 40.0, 30.0, 0.2, 0.2, 0.3), (15.0, 15.0, 10.0, 0.07, 0.07, 0.09), (0.02,) * 6)
    peaks = np.tile([0.5, 1.8, 0.2, 0.95, 0.1, 3.0], (20, 1))
    peaks[0] = [0.5, 9.0, 1.5, 0.95, 0.1, 9.0]  # one flight far out on two axes, just out on a third
    w = widened(b, peaks, 0.95, 0.1)
    f = np.array(w.final) / np.array(b.final)
    # the 19th of 20 (95 % of the batch at or below it) over 0.9; an axis left by any flight at
    # least GROW; the others kept
    assert f == pytest.approx([1.0, 2.0, GROW, 0.95 / 0.9, 1.0, 3.0 / 0.9])
    assert np.array(w.initial) / np.array(b.initial) == pytest.approx(f)
    assert np.array(w.decay_rate_per_s) * f == pytest.approx(b.decay_rate_per_s)  # shrinking as much slower


@pytest.mark.unit
def test_the_batch_flies_exactly_the_campaigns_first_draws_of_the_cell():
    spec = load_spec(DATA / "campaign_example.toml")
    jobs = batch_documents(spec, "ftss", 3, cell=0)
    plan = {r.id: r for r in spec.plan()}
    for rid, doc in jobs:
        assert doc == spec.document(plan[rid])


def _tight(tmp_path, final):
    text = (DATA / "stratosphere_wind.toml").read_text()
    head, rest = text.split("[bounds]", 1)
    rest = rest.split("[disturbance]", 1)[1]
    f = ", ".join(map(str, final))
    path = tmp_path / "tight.toml"
    path.write_text(head + f"[bounds]\ninitial = [40.0, 40.0, 30.0, 0.2, 0.2, 0.3]\nfinal = [{f}]\n"
                    "decay_rate_per_s = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]\n\n[disturbance]" + rest)
    (tmp_path / "stratosphere_wind_waypoints.csv").write_text((DATA / "stratosphere_wind_waypoints.csv").read_text())
    return path


@pytest.mark.sim
def test_a_schedule_too_tight_for_the_turbulence_is_rejected_and_a_wider_one_proposed_that_holds(tmp_path, capsys):
    """A bound down to 1 m / 0.01 rad within 40 s: the batch leaves it; the proposal, flown, holds."""
    scenario = _tight(tmp_path, [1.0, 1.0, 1.0, 0.01, 0.01, 0.01])
    out = tmp_path / "p.json"
    code = main(["check-bounds", "--scenario", str(scenario), "--batch", "3", "--duration", "60",
                 "--workers", "2", "--out", str(out)])
    preds = json.loads(out.read_text())["predictions"]
    assert code == 1, capsys.readouterr().out
    assert preds[0]["verdict"] == "rejected" and preds[0]["held"] == 0
    assert preds[-1]["verdict"] == "accepted" and preds[-1]["held"] == 3
    assert all(a >= b for a, b in zip(preds[-1]["final"], preds[0]["final"]))
    assert "proposed [bounds]" in capsys.readouterr().out


@pytest.mark.unit
def test_wrong_batch_arguments_are_named(capsys):
    assert main(["check-bounds", "--batch", "5"]) == 2
    assert "--scenario or --campaign" in capsys.readouterr().err
    assert main(["check-bounds", "--scenario", str(DATA / "stratosphere_wind.toml"), "--batch", "1"]) == 2
    assert "--batch must be at least 2" in capsys.readouterr().err
    assert main(["check-bounds", "--campaign", str(DATA / "campaign_example.toml"), "--batch", "4",
                 "--cell", "3"]) == 2
    assert "--cell must be 0 to 0" in capsys.readouterr().err
