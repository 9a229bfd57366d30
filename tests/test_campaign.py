"""``airship-fc campaign``: the spec and its draws, the journal, the results, resuming after a
SIGKILL, and a real Dask scheduler with two workers on 127.0.0.1 giving the local run's rows.

The campaign flown here is the paper scenario for 3 s (three laws, four draws, a two-value
sweep: 24 runs of ~0.1 s)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import airship_fc
from airship_fc.campaign.fly import fly
from airship_fc.campaign.journal import flight_code_sha256
from airship_fc.campaign.report import read_parquet
from airship_fc.campaign.spec import load_spec
from airship_fc.errors import CampaignError
from airship_fc.scenario import default_scenario_path, load_scenario

PAPER = default_scenario_path()

SPEC = f"""
schema = "airship_fc.campaign/1"
[campaign]
name = "paper-short"
scenario = "{PAPER}"
laws = ["ftss", "ft", "sm"]
runs = 4
seed = 7
duration_s = 3.0

[vary."initial.position_ned_m"]
mode = "add"
uniform = [[-5.0, -5.0, -5.0], [5.0, 5.0, 5.0]]

[vary."initial.attitude_rad"]
normal = [[0.04, 0.03, 0.52], [0.01, 0.01, 0.02]]

[vary."controller.observer"]
choice = ["paper", "accel-free"]

[sweep]
"bounds.decay_rate_per_s" = [[0.05, 0.05, 0.05, 0.05, 0.05, 0.05], [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]]
"""


def _spec(tmp_path: Path, text: str = SPEC, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _campaign(*args, check=True, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "airship_fc.cli", "campaign", *map(str, args)], capture_output=True,
                       text=True, timeout=600, **kw)
    if check:
        assert r.returncode == 0, r.stderr
    return r


def _deterministic(rows: list[dict]) -> list[dict]:
    """A run's row without what depends on the machine (its wall time)."""
    return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in rows), key=lambda r: r["id"])


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The campaign flown once on two local processes: (folder, its Parquet rows)."""
    tmp = tmp_path_factory.mktemp("local")
    spec = _spec(tmp)
    _campaign(spec, "--out", tmp / "out", "--workers", 2, "--quiet")
    return tmp / "out", read_parquet(tmp / "out" / "results.parquet")


@pytest.mark.unit
def test_every_draw_is_fixed_by_its_own_seed_and_shared_by_every_law_and_cell(tmp_path):
    spec = load_spec(_spec(tmp_path))
    plan = spec.plan()
    assert len(plan) == 2 * 4 * 3 and len({r.id for r in plan}) == len(plan)
    again = load_spec(_spec(tmp_path, name="again.toml"))
    for i in range(4):
        runs = [r for r in plan if r.sample == i]
        assert len({r.seed for r in runs}) == 1  # one seed per draw ...
        assert all(r.values["initial.position_ned_m"] == runs[0].values["initial.position_ned_m"] for r in runs)
        assert again.draw(i) == spec.draw(i, runs[0].seed)  # ... and it alone fixes the values
    assert len({r.seed for r in plan}) == 4
    assert spec.draw(0) != spec.draw(1)
    # a draw's seed feeds the noise of what has a seed (here nothing: the paper scenario has no
    # sensors or turbulence, so no seed key is added)
    assert "sensors" not in spec.document(plan[0])


@pytest.mark.unit
def test_distributions_follow_their_definitions(tmp_path):
    text = SPEC.replace("runs = 4", "runs = 4000")
    spec = load_spec(_spec(tmp_path, text))
    base = np.array(load_scenario(PAPER).y0[:3])
    draws = [spec.draw(i) for i in range(4000)]
    pos = np.array([d["initial.position_ned_m"] for d in draws]) - base  # mode "add": the offset
    assert np.all(pos >= -5.0) and np.all(pos <= 5.0)
    assert np.allclose(pos.mean(axis=0), 0.0, atol=0.25)  # uniform: mean 0, std 10/sqrt(12) = 2.89
    assert np.allclose(pos.std(axis=0), 10 / math.sqrt(12), rtol=0.05)
    att = np.array([d["initial.attitude_rad"] for d in draws])
    assert np.allclose(att.mean(axis=0), [0.04, 0.03, 0.52], atol=1e-3)
    assert np.allclose(att.std(axis=0), [0.01, 0.01, 0.02], rtol=0.05)
    obs = [d["controller.observer"] for d in draws]
    assert set(obs) == {"paper", "accel-free"} and 0.45 < obs.count("paper") / len(obs) < 0.55
    listed = load_spec(_spec(tmp_path, SPEC + '\n[vary."gains.ftss.alpha1"]\nvalues = [0.3, 0.5, 0.7]\n', "v.toml"))
    assert [listed.draw(i)["gains.ftss.alpha1"] for i in range(5)] == [0.3, 0.5, 0.7, 0.3, 0.5]


@pytest.mark.unit
def test_a_run_document_is_a_complete_scenario_that_flies_the_run(tmp_path):
    spec = load_spec(_spec(tmp_path))
    run = spec.plan()[5]
    doc = spec.document(run)
    assert doc["controller"]["law"] == run.law and doc["scenario"]["duration_s"] == 3.0
    assert doc["bounds"]["decay_rate_per_s"] == spec.cells[run.cell]["bounds.decay_rate_per_s"]
    assert doc["initial"]["attitude_rad"] == run.values["initial.attitude_rad"]


@pytest.mark.e2e
@pytest.mark.parametrize("change, key", [
    (("runs = 4", "runs = 0"), "campaign.runs"),
    (('laws = ["ftss", "ft", "sm"]', 'laws = ["ftss", "lqr"]'), "campaign.laws"),
    (("mode = \"add\"", "mode = \"multiply\""), "vary.initial.position_ned_m.mode"),
    (("normal = [[0.04, 0.03, 0.52], [0.01, 0.01, 0.02]]", "normal = [[0.04, 0.03, 0.52], [-0.01, 0.01, 0.02]]"),
     "vary.initial.attitude_rad.normal"),
    (('[vary."controller.observer"]', '[vary."controller.observr"]'), "controller.observr"),
    (("seed = 7", "seed = 7\nwho = 1"), "campaign.who"),
    (('choice = ["paper", "accel-free"]', 'choice = ["paper", "accel-free"]\nuniform = [0, 1]'),
     "vary.controller.observer"),
])
def test_a_wrong_spec_is_refused_naming_the_key(tmp_path, change, key):
    with pytest.raises(CampaignError) as exc:
        load_spec(_spec(tmp_path, SPEC.replace(*change)))
    assert exc.value.key == key, str(exc.value)
    r = _campaign(_spec(tmp_path, SPEC.replace(*change)), "--out", tmp_path / "o", check=False)
    assert r.returncode == 2 and key in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()  # nothing is flown


@pytest.mark.e2e
def test_a_campaign_writes_every_run_its_results_and_a_command_that_refiles_the_worst(local_run, tmp_path):
    out, rows = local_run
    assert len(rows) == 24 and len({r["id"] for r in rows}) == 24
    assert {r["law"] for r in rows} == {"ftss", "ft", "sm"}
    assert all("failed" not in r or r["failed"] is None for r in rows)
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["runs_planned"] == doc["runs_stored"] == 24 and doc["failed"] == doc["crashed"] == 0
    assert doc["code_sha256"] == flight_code_sha256()  # a fresh campaign says which code flew it
    assert doc["simulated_s"] == pytest.approx(24 * 3.0)
    s = doc["sessions"][0]
    assert doc["aggregate_realtime_factor"] == pytest.approx(s["simulated_s"] / s["wall_s"])
    report = (out / "report.md").read_text()
    worst = max(rows, key=lambda r: r["schedule_max_normalized_error"])
    command = next(line for line in report.splitlines() if line.startswith(f"| {worst['id']} "))
    refly = command.split("`")[1].split()
    assert refly[:3] == ["airship-fc", "simulate", "--scenario"]
    r = subprocess.run([sys.executable, "-m", "airship_fc.cli", *refly[1:-1], str(tmp_path / "refly"), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "refly" / "metrics.json").read_text())[worst["law"]]
    assert m["schedule_max_normalized_error"] == worst["schedule_max_normalized_error"]  # the very same flight
    assert m["error_rms"] == worst["error_rms"]
    assert (out / "distributions.png").stat().st_size > 0 and (out / "violation_vs_parameters.png").exists()
    # the summary pools the two sweep cells; each cell's held count is given on its own as well
    for cell in doc["held_by_cell"]:
        for law, got in cell["laws"].items():
            mine = [r for r in rows if r["cell"] == cell["cell"] and r["law"] == law]
            assert got["runs"] == len(mine) == 4 and got["held"] == sum(bool(r["schedule_held"]) for r in mine)
    assert [c["values"]["bounds.decay_rate_per_s"][0] for c in doc["held_by_cell"]] == [0.05, 0.1]
    section = report.split("## Held, sweep cell by cell")[1].split("## ")[0]
    assert len([line for line in section.splitlines() if line.startswith("| 0 ") or line.startswith("| 1 ")]) == 2


@pytest.mark.e2e
def test_a_second_run_of_the_command_flies_nothing_and_a_foreign_folder_is_refused(local_run, tmp_path):
    out, rows = local_run
    r = _campaign(_spec(tmp_path), "--out", out)
    assert "24 runs stored" in r.stderr and "0 to fly" in r.stderr
    assert _deterministic(read_parquet(out / "results.parquet")) == _deterministic(rows)
    other = _campaign(_spec(tmp_path, SPEC.replace("seed = 7", "seed = 8")), "--out", out, check=False)
    assert other.returncode == 2 and "another --out" in other.stderr


@pytest.mark.e2e
def test_a_campaign_flown_by_other_flight_code_is_refused_but_its_report_can_be_written_again(local_run, tmp_path):
    out, rows = local_run
    old = tmp_path / "old"
    old.mkdir()
    lines = (out / "rows.jsonl").read_text().splitlines()
    head = json.loads(lines[0])
    head["code_sha256"] = "0" * 64  # as if an earlier airship_fc had flown it
    (old / "rows.jsonl").write_text("\n".join([json.dumps(head)] + lines[1:]) + "\n")
    refused = _campaign(_spec(tmp_path), "--out", old, check=False)
    assert refused.returncode == 2 and "other settings or flight code" in refused.stderr
    r = _campaign(_spec(tmp_path), "--out", old, "--report-only")
    assert "flown by other flight code (000000000000)" in r.stderr
    assert _deterministic(read_parquet(old / "results.parquet")) == _deterministic(rows)
    assert json.loads((old / "campaign.json").read_text())["code_sha256"] == "0" * 64
    assert "| 000-" in (old / "report.md").read_text()


@pytest.mark.e2e
def test_more_draws_extend_a_campaign_and_keep_the_runs_flown(local_run, tmp_path):
    out, rows = local_run
    ext = tmp_path / "ext"
    _campaign(_spec(tmp_path), "--out", ext, "--runs", 2, "--quiet")
    r = _campaign(_spec(tmp_path), "--out", ext, "--runs", 4)
    assert "12 runs stored" in r.stderr and "12 to fly" in r.stderr
    assert _deterministic(read_parquet(ext / "results.parquet")) == _deterministic(rows)


@pytest.mark.e2e
def test_a_campaign_killed_at_any_moment_continues_without_losing_or_repeating_a_run(local_run, tmp_path):
    _, rows = local_run
    out = tmp_path / "out"
    spec = _spec(tmp_path)
    for stop_at in (3, 11):  # kill twice, part-way
        proc = subprocess.Popen([sys.executable, "-m", "airship_fc.cli", "campaign", str(spec), "--out", str(out),
                                 "--workers", "2", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)  # its workers with it: the whole campaign dies at once
        journal = out / "rows.jsonl"
        deadline = time.monotonic() + 300
        while not (journal.exists() and journal.read_bytes().count(b"\n") >= 1 + stop_at):
            assert proc.poll() is None and time.monotonic() < deadline, "the campaign ended before the kill"
            time.sleep(0.01)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    with open(out / "rows.jsonl", "ab") as fh:  # and a line torn by the kill
        fh.write(b'{"id": "000-00003-sm", "schedule_max')
    r = _campaign(spec, "--out", out, "--workers", 2)
    assert "torn line dropped" in r.stderr
    ids = [json.loads(line)["id"] for line in (out / "rows.jsonl").read_text().splitlines()[1:]
           if "session" not in json.loads(line)]
    assert len(ids) == len(set(ids)) == 24  # every run once in the journal
    assert _deterministic(read_parquet(out / "results.parquet")) == _deterministic(rows)


@pytest.mark.unit
def test_a_failed_run_is_a_row_that_says_why_and_the_campaign_goes_on(tmp_path):
    spec = load_spec(_spec(tmp_path))
    run = spec.plan()[0]
    doc = spec.document(run)
    doc["initial"]["attitude_rad"] = [0.0, 1.6, 0.0]  # pitch past the model's domain
    row = fly(run.id, doc)
    assert "pitch" in row["failed"] and "schedule_max_normalized_error" not in row


def _start(cmd: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)


@pytest.mark.e2e
def test_a_dask_cluster_on_loopback_flies_the_same_rows_as_the_local_pool(local_run, tmp_path):
    import distributed

    from airship_fc.runtime.processes import free_port

    _, rows = local_run
    port = free_port()
    sched_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    procs = [_start(dask + ["--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                            "--scheduler-file", str(sched_file)])]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists():  # the scheduler writes it once it listens
            assert procs[0].poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        address = json.loads(sched_file.read_text())["address"]
        assert address == f"tcp://127.0.0.1:{port}"
        for _ in range(2):
            procs.append(_start([sys.executable, "-m", "distributed.cli.dask_worker", address, "--host", "127.0.0.1",
                                 "--nthreads", "1", "--no-dashboard", "--no-nanny"]))
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
            assert len(client.scheduler_info()["workers"]) == 2
        r = _campaign(_spec(tmp_path), "--out", tmp_path / "dask", "--scheduler", address, "--batch", 3)
        doc = json.loads((tmp_path / "dask" / "campaign.json").read_text())
        assert doc["sessions"][0]["where"] == address and doc["runs_stored"] == 24, r.stderr
        assert _deterministic(read_parquet(tmp_path / "dask" / "results.parquet")) == _deterministic(rows)
    finally:
        for p in reversed(procs):  # the workers, then the scheduler; none is left behind
            p.terminate()
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.e2e
def test_an_unreachable_scheduler_is_a_clear_error(tmp_path):
    from airship_fc.runtime.processes import free_port

    r = _campaign(_spec(tmp_path), "--out", tmp_path / "o", "--scheduler", f"tcp://127.0.0.1:{free_port()}",
                  check=False)
    assert r.returncode == 2 and "cannot reach the Dask scheduler" in r.stderr


@pytest.mark.unit
@pytest.mark.parametrize("name, runs", [("campaign_example.toml", 250), ("campaign_paper.toml", 60)])
def test_the_shipped_specs_load_and_every_run_of_them_is_a_valid_scenario(name, runs):
    spec = load_spec(PAPER.parent / name)
    plan = spec.plan()
    assert len(plan) == runs and {r.law for r in plan} == set(spec.laws)
    from airship_fc.campaign.spec import check_document

    for run in plan[::len(spec.laws)]:  # every draw
        check_document(spec.document(run), run.id)


#: the modules a flight imports that cannot change its numbers
_NUMBERS_NEUTRAL = {"__init__.py", "errors.py", "campaign/journal.py"}


@pytest.mark.unit
def test_the_journals_code_hash_covers_every_module_a_flight_runs():
    """A journal continues only if the flight code is what it began with: every airship_fc
    module campaign/fly.py imports (transitively, read from the sources) is in the hash."""
    import ast

    from airship_fc.campaign.journal import FLIGHT_SOURCES

    root = Path(airship_fc.__file__).parent

    def module_file(name):
        p = root.joinpath(*name.split(".")[1:])
        return p / "__init__.py" if (p / "__init__.py").exists() else (p.with_suffix(".py") if p.with_suffix(
            ".py").exists() else None)

    seen, todo = set(), [root / "campaign" / "fly.py"]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("airship_fc"):
                names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("airship_fc")]
            else:
                continue
            todo += [m for m in map(module_file, names) if m is not None and m not in seen]
    rel = {f.relative_to(root).as_posix() for f in seen}
    covered = {r for r in rel if any(r == s or r.startswith(s + "/") for s in FLIGHT_SOURCES)}
    assert rel - covered - _NUMBERS_NEUTRAL == set()
    assert all((root / s).exists() for s in FLIGHT_SOURCES)


@pytest.mark.unit
@pytest.mark.parametrize("runs, sweep, said", [
    pytest.param("1000000000", "", "campaign.runs': expected an integer 1-1000000", id="runs-1e9"),
    pytest.param("500000", '[sweep]\n"wind.mean.velocity_ned_m_s" = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], '
                 '[5, 0, 0], [6, 0, 0], [7, 0, 0], [8, 0, 0], [9, 0, 0], [10, 0, 0]]\n',
                 "11 cells x 500000 runs x 2 laws is 11000000 flights", id="flights-past-ten-million"),
])
def test_a_campaign_of_more_flights_than_a_machine_can_fly_is_refused_at_once(tmp_path, runs, sweep, said):
    """Issue 27, finding 7: a campaign with runs = 1e9 was silent for 90 s (planning a billion
    runs) before anything happened. It is refused at once, naming the key."""
    from airship_fc.scenario import default_scenario_path

    spec = tmp_path / "spec.toml"
    spec.write_text(f'schema = "airship_fc.campaign/1"\n[campaign]\nscenario = "{default_scenario_path()}"\n'
                    f'laws = ["ftss", "pid"]\nruns = {runs}\nseed = 1\n{sweep}')
    with pytest.raises(CampaignError, match=said):
        load_spec(spec)
