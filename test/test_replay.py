"""Offline re-classification of recorded bags (no ROS graph): reproduction and what-ifs."""

from __future__ import annotations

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
from activeclass_ros.online.planner_settings import PlannerSettings

BAGS = Path(__file__).resolve().parents[1] / "bags"


def copy_bag(source: Path, target: Path, keep=lambda message: True, cut_fraction: float | None = None) -> Path:
    """Rewrite ``source`` with only the messages ``keep`` accepts (or only the first part of the file)."""
    bag = read_bag(source)
    with BagWriter(target, metadata=bag.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in bag.channels.values()}
        for m in bag.messages():
            if keep(m):
                writer.write(ids[m.channel.id], m.data, m.log_time, m.publish_time)
    if cut_fraction is not None:
        data = target.read_bytes()
        target.write_bytes(data[:int(len(data) * cut_fraction)])
    return target


@pytest.mark.parametrize("name", ["intruder", "medical"])
def test_same_planner_and_seed_reproduce_the_recording(name):
    bag = read_bag(BAGS / f"{name}.mcap")
    report = replay_bag(bag)
    counts = report.counts()
    assert report.identical, report.differences()
    assert counts["decisions"] == counts["decisions_agree"] == bag.run.parameters["episodes"]
    assert counts["actions"] == len(bag.of_type("activeclass_msgs/msg/TargetObservation"))
    assert counts["max_belief_difference"] <= 1e-9
    assert report.settings == recorded_settings(bag)


def test_wildlife_beliefs_and_decisions_follow_the_observations():
    """The beliefs and stopping rule depend on the observations only; MCTS actions on the search."""
    report = replay_bag(read_bag(BAGS / "wildlife.mcap"))
    counts = report.counts()
    assert counts["decisions"] == counts["decisions_agree"] >= 1
    assert counts["beliefs"] == counts["beliefs_agree"] == counts["actions"]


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
