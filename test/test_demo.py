"""``activeclass demo``: simulator and classifier as separate processes, summary and JSON line."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("rclpy", reason="ROS 2 wheels not installed; run scripts/build_msgs.sh")
pytest.importorskip("activeclass_msgs.msg", reason="activeclass_msgs not built; run scripts/build_msgs.sh")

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
    assert {"episodes", "success_rate", "latency_p50", "latency_p95"} <= set(summary)
    assert summary["episodes"] == 4 and summary["decisions"] == 4
    assert 0.0 <= summary["success_rate"] <= 1.0
    assert 0.0 < summary["latency_p50"] <= summary["latency_p95"]
    assert "success rate" in result.stdout and "latency" in result.stdout


def test_medical_demo_with_two_targets():
    summary = last_json(demo("--scenario", "medical", "--planner", "exact", "--episodes", "3", "--targets", "2",
                             "--json"))
    assert summary["target_episodes"] == 6 and summary["decisions"] == 6
    assert set(summary["outcomes"]) <= {"CLASSIFIED", "UNSAFE", "COST_EXHAUSTED", "HORIZON_REACHED"}


def test_demo_reports_a_node_that_fails_to_start():
    result = demo("--scenario", "medical", "--samples", "0", "--episodes", "1")
    assert result.returncode == 2
    assert "classifier node exited with status 2" in result.stderr and "samples" in result.stderr


@pytest.mark.slow
def test_main_job_intruder_mcts_20_episodes():
    """What ``make demo`` runs; decision latency and wall time are reported, not asserted."""
    summary = last_json(demo("--scenario", "intruder", "--planner", "mcts", "--samples", "1000", "--episodes", "20",
                             "--json"))
    assert summary["episodes"] == 20 and summary["decisions"] == 20
    assert summary["success_rate"] >= 0.5  # P_max ~ 0.81 at H=6, D=8


@pytest.mark.slow
def test_wildlife_demo():
    summary = last_json(demo("--scenario", "wildlife", "--episodes", "2", "--json"))
    assert summary["decisions"] == 2 and summary["timed_actions"] > 0
