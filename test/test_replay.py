"""Offline re-classification of recorded bags (no ROS graph): reproduction and what-ifs."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest

from activeclass_ros.bag import BagError, BagWriter, read_bag
from activeclass_ros.bag.metadata import RUN_RECORD
from activeclass_ros.bag.replay import UNDECIDED, recorded_settings, replay_bag
from activeclass_ros.online.interface import BELIEF_TYPE, DECISION_TYPE
from activeclass_ros.cli import EXIT_DIFFERS, main

from bag_helpers import copy_bag
from activeclass_ros.core.solvers import PlannerSettings

BAGS = Path(__file__).resolve().parents[1] / "bags"





@pytest.mark.parametrize("name", ["intruder", "medical", "wildlife"])
def test_same_planner_and_seed_reproduce_the_recording(name):
    bag = read_bag(BAGS / f"{name}.mcap")
    report = replay_bag(bag)
    counts = report.counts()
    assert report.identical, report.differences()
    assert counts["decisions"] == counts["decisions_agree"] == bag.run.parameters["episodes"]
    assert counts["actions"] == len(bag.of_type("activeclass_msgs/msg/TargetObservation"))
    assert counts["max_belief_difference"] <= 1e-9
    assert report.settings == recorded_settings(bag)


@pytest.mark.parametrize("name", ["intruder", "medical", "wildlife"])
def test_every_shipped_bag_replays_with_check(name, capsys):
    """Issue 23: `replay bags/wildlife.mcap --check` exited 1, 5 of 10 actions differing."""
    assert main(["replay", str(BAGS / f"{name}.mcap"), "--check"]) == 0
    assert "identical to the recording" in capsys.readouterr().out


def test_searches_cut_short_by_a_deadline_are_named():
    """Replayed with a deadline that stops every search early, the differing actions are each
    explained: this step's search ran another number of simulations, or an earlier one did."""
    bag = read_bag(BAGS / "wildlife.mcap")
    recorded = recorded_settings(bag)
    report = replay_bag(bag, dataclasses.replace(recorded, time_limit=1e-6))
    counts = report.counts()
    assert counts["cut_short"] == counts["actions"] - 2  # every planned step; the 2 deciding ones plan nothing
    assert all(s.replayed_simulations < recorded.samples == s.recorded_simulations for s in report.steps if s.cut_short)
    actions = [line for line in report.differences() if "recorded action" in line]
    assert all("the deadline cut a search short: recorded after 50 simulations, replayed after" in line
               for line in actions)
    assert replay_bag(bag).counts()["cut_short"] == 0


@pytest.mark.slow
@pytest.mark.ros
def test_a_fresh_recording_with_a_deadline_replays_or_says_which_searches_were_cut_short(tmp_path):
    """`demo --record` with MCTS and a 0.1 s deadline: identical, or every differing action
    explained by a search of another length (issue 23: 1-2 actions differed, unexplained)."""
    path = tmp_path / "run.mcap"
    demo = subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "intruder",
                           "--planner", "mcts", "--deadline", "0.1", "--episodes", "4", "--record", str(path)],
                          capture_output=True, text=True, timeout=240)
    assert demo.returncode == 0, demo.stdout + demo.stderr
    report = replay_bag(read_bag(path))
    differing = [line for line in report.differences() if "recorded action" in line]
    assert all("cut a search short" in line or "after the search cut short" in line for line in differing), differing
    assert report.identical or report.counts()["cut_short"] > 0


def test_lower_threshold_decides_earlier():
    bag = read_bag(BAGS / "intruder.mcap")
    report = replay_bag(bag, overrides={"thresholds.human": 0.6, "thresholds.animal": 0.6})
    assert not report.identical
    recorded = {(e.target_id, e.episode): e for e in report.episodes}
    changed = [e for e in recorded.values() if not e.agrees]
    assert changed, "a 0.6 threshold must change some decision"
    for e in changed:  # a lower threshold classifies at least as early
        assert e.replayed.startswith("CLASSIFIED")
        if e.recorded.startswith("CLASSIFIED"):
            assert int(e.replayed.rsplit("@", 1)[1]) <= int(e.recorded.rsplit("@", 1)[1])
    assert any("recorded" in line and "replay" in line for line in report.differences())


def test_other_planner_keeps_beliefs():
    bag = read_bag(BAGS / "medical.mcap")
    settings = PlannerSettings("mcts", samples=50, seed=5)
    report = replay_bag(bag, settings)
    assert report.settings.planner == "mcts" and report.recorded_settings.planner == "exact"
    counts = report.counts()
    assert counts["beliefs"] == counts["actions"]  # every step compared


def test_truncated_bag_replays_what_is_left(tmp_path):
    cut = copy_bag(BAGS / "intruder.mcap", tmp_path / "cut.mcap", cut_fraction=0.8)
    bag = read_bag(cut)
    assert not bag.complete
    report = replay_bag(bag)
    assert report.counts()["actions"] == len(bag.of_type("activeclass_msgs/msg/TargetObservation"))
    assert all(e.agrees or e.recorded == UNDECIDED for e in report.episodes)


def test_missing_topics_get_one_clear_message(tmp_path):
    no_obs = copy_bag(BAGS / "intruder.mcap", tmp_path / "no_obs.mcap",
                      keep=lambda m: m.channel.type_name != "activeclass_msgs/msg/TargetObservation")
    with pytest.raises(BagError, match="topic /activeclass/observation has no messages .replay needs them"):
        replay_bag(read_bag(no_obs))
    only_obs = copy_bag(BAGS / "intruder.mcap", tmp_path / "only_obs.mcap",
                        keep=lambda m: m.channel.type_name not in (
                            "activeclass_msgs/msg/PlannedAction", BELIEF_TYPE, DECISION_TYPE))
    with pytest.raises(BagError, match="no recorded actions or decisions to compare with"):
        replay_bag(read_bag(only_obs))


def test_bag_from_another_version(tmp_path):
    bag = read_bag(BAGS / "medical.mcap")
    record = {**bag.metadata[RUN_RECORD], "bag_format": "activeclass-bag/0", "package_version": "0.0.1"}
    old = tmp_path / "old.mcap"
    copy_bag(BAGS / "medical.mcap", old)
    rewritten = read_bag(old)
    with BagWriter(tmp_path / "old2.mcap", metadata={RUN_RECORD: record}) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name) for c in rewritten.channels.values()}
        for m in rewritten.messages():
            writer.write(ids[m.channel.id], m.data, m.log_time)
    with pytest.raises(BagError, match="bag format 'activeclass-bag/0' by activeclass_ros 0.0.1"):
        replay_bag(read_bag(tmp_path / "old2.mcap"))


def test_cli_replay(capsys):
    path = str(BAGS / "medical.mcap")
    assert main(["replay", path, "--check"]) == 0
    out = capsys.readouterr().out
    assert "identical to the recording" in out and "recorded with exact" in out
    assert main(["replay", path, "--json", "--set", "thresholds.1=0.55", "--set", "thresholds.2=0.55"]) in (0, 1)
    record = json.loads(capsys.readouterr().out)
    assert record["overrides"] == {"thresholds.1": 0.55, "thresholds.2": 0.55}
    assert record["identical"] is False and record["differences"]
    assert main(["replay", path, "--check", "--set", "thresholds.1=0.55", "--set", "thresholds.2=0.55"]) == EXIT_DIFFERS
    capsys.readouterr()
    assert main(["replay", path, "--set", "no_such_key=1"]) == 2
    assert "no_such_key" in capsys.readouterr().err


def test_replay_never_imports_rclpy():
    """``activeclass replay`` runs where no ROS is installed: nothing of rclpy or the nodes is imported."""
    code = ("import json, sys\n"
            "import activeclass_ros.bag.replay\n"
            "from activeclass_ros.cli import main\n"
            f"main(['replay', {str(BAGS / 'medical.mcap')!r}, '--json'])\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'activeclass_msgs')\n"
            "                        or m.startswith('activeclass_ros.nodes'))))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    replayed, imported = (json.loads(line) for line in result.stdout.strip().splitlines()[-2:])
    assert replayed["identical"]
    assert imported == []
