"""``activeclass demo``: simulator and classifier as separate processes, summary and JSON line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

import activeclass_msgs.msg  # noqa: F401,E402 - built by `make` (scripts/build_msgs.sh): fail, never skip

pytestmark = pytest.mark.ros


def demo(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", *args],
                          capture_output=True, text=True, timeout=timeout)


def last_json(result: subprocess.CompletedProcess) -> dict:
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_intruder_demo_json():
    result = demo("--scenario", "intruder", "--planner", "exact", "--episodes", "4", "--json")
    summary = last_json(result)
    from activeclass_ros.core.summary import summarise
    assert set(summarise([])) <= set(summary)
    assert summary["episodes"] == 4 and summary["outcomes"]["TIMEOUT"] == 0
    assert summary["classified"] == summary["correct"] + summary["wrong"] == summary["outcomes"]["CLASSIFIED"]
    assert summary["decisions"] >= 4 and 0.0 < summary["latency_p50"] <= summary["latency_p95"]
    assert "classified" in result.stdout and "correct" in result.stdout and "latency" in result.stdout


def test_medical_demo_with_two_targets():
    summary = last_json(demo("--scenario", "medical", "--planner", "exact", "--episodes", "3", "--targets", "2",
                             "--json"))
    assert summary["episodes"] == 6 and summary["outcomes"]["TIMEOUT"] == summary["outcomes"]["ABORTED"] == 0


def test_set_and_true_model_reach_the_nodes_and_the_recording(tmp_path):
    """``--set`` goes to both nodes and into the bag, so ``activeclass replay`` reproduces the run.

    No deadline: a search the deadline cut short depends on the machine's load, not the seed.
    """
    from activeclass_ros.bag import read_bag
    from activeclass_ros.online.interface import BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE

    path = tmp_path / "run.mcap"
    last_json(demo("--scenario", "medical", "--episodes", "3", "--set", "horizon=4", "--true-model", "d2",
                   "--deadline", "0", "--record", str(path), "--json"))
    replay = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "replay", str(path), "--json"],
                            capture_output=True, text=True, timeout=120)
    record = last_json(replay)
    assert record["identical"], record["differences"]
    assert record["decisions"] == record["decisions_agree"] == 3 and record["actions"] == record["actions_agree"] > 0
    bag = read_bag(path)
    assert bag.run.overrides == {"horizon": 4}
    assert yaml.safe_load(bag.run.scenario_config)["task"]["horizon"] == 4  # what replay rebuilds
    assert bag.run.parameters["true_model"] == "d2"
    assert {bag.decode(m).horizon for m in bag.of_type(BELIEF_TYPE)} == {4}  # the classifier's H (scenario: 6)
    assert all(bag.decode(m).steps <= 4 for m in bag.of_type(DECISION_TYPE))
    assert {bag.decode(m).model_name for m in bag.of_type(GROUND_TRUTH_TYPE)} == {"d2"}


def test_demo_refuses_a_malformed_set():
    result = demo("--scenario", "medical", "--set", "horizon", "--episodes", "1")
    assert result.returncode == 2 and "horizon" in result.stderr and "key=value" in result.stderr


def test_demo_reports_a_node_that_fails_to_start():
    result = demo("--scenario", "medical", "--samples", "0", "--episodes", "1")
    assert result.returncode == 2
    assert "classifier node exited with status 2" in result.stderr and "samples" in result.stderr


@pytest.mark.slow
def test_main_job_intruder_mcts_20_episodes():
    """What ``make demo`` runs; decision latency and wall time are reported, not asserted."""
    summary = last_json(demo("--scenario", "intruder", "--planner", "mcts", "--samples", "1000", "--episodes", "20",
                             "--json"))
    assert summary["episodes"] == 20 and summary["outcomes"]["TIMEOUT"] == 0
    assert summary["classified_rate"] >= 0.5  # P_max ~ 0.81 at H=6, D=8


@pytest.mark.slow
def test_wildlife_demo():
    summary = last_json(demo("--scenario", "wildlife", "--episodes", "2", "--json"))
    assert summary["episodes"] == 2 and summary["outcomes"]["TIMEOUT"] == 0 and summary["decisions"] > 0
