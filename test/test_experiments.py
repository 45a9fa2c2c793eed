"""Smoke tests of every experiment's code path (``--quick``: tiny settings, not the numbers)."""

from __future__ import annotations

import json

import pytest

from activeclass_ros.cli import main
from activeclass_ros.experiments import EXPERIMENTS, run_experiment
from activeclass_ros.experiments.common import ExperimentOptions, binomial90, interval90


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """Every experiment run once with ``--quick``: ``(output folder, {name: record})``."""
    out = tmp_path_factory.mktemp("results")
    return out, {name: run_experiment(name, ExperimentOptions(out, quick=True, progress=False)) for name in EXPERIMENTS}


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_quick_experiment_writes_its_json_and_figures(quick, name):
    out, records = quick
    record = records[name]
    assert record["files"] and all((out / f).stat().st_size > 0 for f in record["files"])
    pngs = [f for f in record["files"] if f.endswith(".png")]
    assert pngs and all((out / f).read_bytes()[:4] == b"\x89PNG" for f in pngs)
    saved = json.loads((out / f"{name}.json").read_text())
    assert saved["experiment"] == name and saved["quick"] is True


def test_intruder_quick_record_is_consistent(quick):
    record = quick[1]["intruder"]
    exact = record["algorithms"]["exact"]["value"]
    assert 0 < exact < 1
    ams, mcts = (record["algorithms"][name]["value"] for name in ("ams", "mcts"))
    # CB-AMS, N_i = 300: one root estimate has sd ~0.010 (5%-95% of 20 seeds: 0.795-0.828,
    # docs/REPRODUCTION.md), so the mean of the 2 quick runs is within 5 sd = 0.035 of mu*
    assert ams["runs"] == 2 and abs(ams["mean"] - exact) < 0.035
    # MCTS, N = 100: sd ~0.029 (0.823-0.918 over 100 seeds) and biased upwards by ~0.07; 5 sd of
    # the mean of 2 runs is 0.1
    assert mcts["runs"] == 2 and exact - 0.1 < mcts["mean"] < exact + 0.07 + 0.1
    # relaxing a constraint never lowers mu*
    assert all(r["value"] <= min(r["value_without_safety"], r["value_without_cost_bound"]) + 1e-12
               for r in record["gamma_sweep"])


def test_medical_quick_exact_values_are_the_paper_example(quick):
    rows = quick[1]["medical"]["rows"]
    # Fig. 4: from (0.5, 0.5) under lambda_a, a2 reaches the goal with probability 0.25 in one step
    first = next(r for r in rows if r["thresholds"] == "a" and r["horizon"] == 1 and r["safety"])
    assert first["exact"]["value"] == pytest.approx(0.25)


def test_convergence_quick_record_measures_the_estimators(quick):
    record = quick[1]["convergence"]
    assert record["problems"]["medical"]["mu_star"] == pytest.approx(0.7588255, abs=1e-6)
    rows = {(r["problem"], r["variant"], r["budget"]): r for r in record["rows"]}
    assert len(rows) == 2 * 5 * 2 and all(r["runs"] == 2 for r in rows.values())
    backup = rows["medical", "ams backup", 100]
    assert backup["mean_abs_error"] < 1e-3 and backup["closed_rate"] == 1.0  # the 1,280-node graph closes
    assert rows["medical", "ams paper", 100]["bias"] < -0.05  # line 21 averages every sample: biased low
    row = rows["intruder", "mcts mean", 10]
    assert row["low"] <= row["mu_star"] + row["bias"] <= row["high"] and "closed_rate" not in row


def test_cli_runs_an_experiment(tmp_path, capsys):
    assert main(["experiment", "medical", "--quick", "--no-progress", "--out", str(tmp_path)]) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert line["experiment"] == "medical" and "medical.json" in line["files"]


def test_unknown_experiment_is_rejected(capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "nosuch"])
    assert "invalid choice" in capsys.readouterr().err


def test_intervals():
    assert interval90([0.5] * 10) == {"mean": 0.5, "low": 0.5, "high": 0.5, "runs": 10}
    rate = binomial90(30, 100)
    assert rate["low"] < 0.3 < rate["high"] and rate["rate"] == 0.3
    assert binomial90(0, 5)["low"] == 0.0 and binomial90(5, 5)["high"] == pytest.approx(1.0)
