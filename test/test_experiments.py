"""Smoke tests of every experiment's code path (``--quick``: tiny settings, not the numbers)."""

from __future__ import annotations

import json

import pytest

from activeclass_ros.cli import main
from activeclass_ros.experiments import EXPERIMENTS, run_experiment
from activeclass_ros.experiments.common import ExperimentOptions, binomial90, interval90


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_quick_experiment_writes_its_json_and_figures(tmp_path, name):
    record = run_experiment(name, ExperimentOptions(tmp_path, quick=True, progress=False))
    assert record["files"] and all((tmp_path / f).stat().st_size > 0 for f in record["files"])
    pngs = [f for f in record["files"] if f.endswith(".png")]
    assert pngs and all((tmp_path / f).read_bytes()[:4] == b"\x89PNG" for f in pngs)
    saved = json.loads((tmp_path / f"{name}.json").read_text())
    assert saved["experiment"] == name and saved["quick"] is True


def test_intruder_quick_record_is_consistent(tmp_path):
    record = run_experiment("intruder", ExperimentOptions(tmp_path, quick=True, progress=False))
    exact = record["algorithms"]["exact"]["value"]
    assert 0 < exact < 1
    # mu* is an upper bound of every policy's success probability; the estimates are probabilities
    for name in ("ams", "mcts"):
        estimate = record["algorithms"][name]["value"]
        assert 0 <= estimate["low"] <= estimate["mean"] <= estimate["high"] <= 1
    rows = record["gamma_sweep"]
    assert all(r["value"] <= r["value_without_safety"] + 1e-12 for r in rows)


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
