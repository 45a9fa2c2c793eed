"""Position mode across processes: a classifier node fed by a tracker written here (not the simulator).

The tracker moves its targets by the intruder model under the classifier's latest action and
publishes where they are, off-centre in their cell, in a georeferenced map (2 m cells, lower-left
corner at (10, -5)), at 5 Hz and free-running: it never waits for an action.  Everything waits on
conditions (spin_until), never on fixed sleeps.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation, TargetPosition  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from activeclass_ros.bag import read_bag  # noqa: E402
from activeclass_ros.bag.replay import replay_bag  # noqa: E402
from activeclass_ros.domains.georef import Georeference  # noqa: E402
from activeclass_ros.domains.scenarios import load_problem  # noqa: E402
from activeclass_ros.nodes import ros_interface as ri  # noqa: E402
from activeclass_ros.nodes.episode_driver import IsolatedNode  # noqa: E402
from activeclass_ros.nodes.recorder_node import recorder_subscribed  # noqa: E402
from activeclass_ros.viz.convert import bag_to_rrd  # noqa: E402

FIELD = Georeference(2.0, (10.0, -5.0), 8, 8)
RATE = 5.0  # positions per second and target
AFTER_DECISION = 3  # positions a target sends after its decision reached the tracker


class Tracker(IsolatedNode):
    """Free-running tracker: every 1/RATE s each live target's position (then its move under the last
    action heard for it); scripted glitches: a jump, positions outside the map, another frame."""

    def __init__(self, domain_id: int, problem, georeference: Georeference, *, point_id: str = ""):
        super().__init__("test_tracker", domain_id)
        self.problem, self.georeference, self.point_id = problem, georeference, point_id
        self.rng = np.random.default_rng(7)
        self.targets: dict[str, dict] = {}  # id -> state, model, last action, positions sent, jump at
        self.decisions: dict[str, ClassificationDecision] = {}
        self.beliefs: list[Belief] = []
        self.steps: list[TargetObservation] = []
        self.markers: list[Marker] = []
        self.diagnostics: dict[str, str] = {}
        self.strays = 0  # positions sent outside the map or in another frame
        node = self.node
        self.position_pub = node.create_publisher(TargetPosition, ri.POSITION_TOPIC, ri.POSITION_QOS)
        self.point_pub = node.create_publisher(PointStamped, ri.POINT_TOPIC, ri.POSITION_QOS)
        node.create_subscription(PlannedAction, ri.ACTION_TOPIC, self.on_action, ri.ACTION_QOS)
        node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC,
                                 lambda m: self.decisions.setdefault(m.target_id, m), ri.DECISION_QOS)
        self.belief_sub = node.create_subscription(Belief, ri.BELIEF_TOPIC, self.beliefs.append, ri.BELIEF_QOS)
        node.create_subscription(TargetObservation, ri.POSITION_STEPS.name, self.steps.append, ri.POSITION_STEPS.qos)
        node.create_subscription(MarkerArray, ri.TARGET_MARKERS.name, lambda m: self.markers.extend(m.markers),
                                 ri.TARGET_MARKERS.qos)
        node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS.name, self.on_diagnostics, ri.DIAGNOSTICS.qos)
        self.timer = None

    def add(self, target_id: str, model: int, cell=(3, 5), jump_at: int = -1) -> None:
        self.targets[target_id] = {"state": self.problem.state_from_name(f"r{cell[0]}c{cell[1]}"), "model": model,
                                   "action": 0, "sent": 0, "jump_at": jump_at}

    def run(self) -> None:
        self.timer = self.node.create_timer(1.0 / RATE, self.tick)

    def on_action(self, msg: PlannedAction) -> None:
        if msg.target_id in self.targets:
            self.targets[msg.target_id]["action"] = self.problem.action_names.index(msg.action)

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith("classifier: planning"):
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def stamp(self):
        return self.node.get_clock().now().to_msg()

    def tick(self) -> None:
        for target_id, t in self.targets.items():
            if target_id in self.decisions:  # a few more positions after the decision (ignored), then gone
                t["after"] = t.get("after", 0) + 1
                if t["after"] > AFTER_DECISION:
                    continue
            if t["sent"]:  # the move since the last position, under the last action heard (the one in force)
                t["state"], _ = self.problem.sample_world(t["state"], t["model"], t["action"], self.rng)
            if t["sent"] == t["jump_at"]:  # a tracker glitch: at least three cells away in one step
                t["state"] = self.problem.state_from_name("r7c0" if self.cell(t)[0] < 5 else "r0c7")
            x, y = self.georeference.centre(self.cell(t))
            x, y = x + self.rng.uniform(-0.9, 0.9), y + self.rng.uniform(-0.9, 0.9)  # off-centre
            if self.point_id == target_id:
                msg = PointStamped()
                msg.point.x, msg.point.y = x, y
            else:
                msg = TargetPosition(target_id=target_id)
                msg.position.x, msg.position.y = x, y
                msg.covariance[0] = msg.covariance[4] = 0.25
            msg.header.stamp, msg.header.frame_id = self.stamp(), "map"
            (self.point_pub if self.point_id == target_id else self.position_pub).publish(msg)
            t["sent"] += 1

    def cell(self, t):
        return self.problem.layout.state_cells[t["state"]]

    def stray(self) -> None:
        """One position outside the map and one in another frame (ids the classifier must never start)."""
        outside = TargetPosition(target_id="ghost")
        outside.header.stamp, outside.header.frame_id = self.stamp(), "map"
        outside.position.x, outside.position.y = 9.0, 0.0  # west of x0 = 10
        elsewhere = TargetPosition(target_id="odometry")
        elsewhere.header.stamp, elsewhere.header.frame_id = self.stamp(), "odom"
        elsewhere.position.x, elsewhere.position.y = 21.0, 4.0
        self.position_pub.publish(outside)
        self.position_pub.publish(elsewhere)
        self.strays += 2


def connected(tracker: Tracker) -> bool:
    return tracker.position_pub.get_subscription_count() > 0 and tracker.belief_sub.get_publisher_count() > 0


def test_a_free_running_tracker_in_a_georeferenced_map_gets_every_episode_decided(domain, start):
    """The "Done when" run: 6 episodes (2 targets at a time), off-centre metric positions at 5 Hz;
    one target jumps three cells; positions outside the map and in another frame are rejected."""
    problem = load_problem("intruder")
    classifier = start("classifier", scenario="intruder", planner="mcts", samples=300, input="position",
                       map_resolution=2.0, map_origin=[10.0, -5.0], session_timeout=30.0)
    ids = [f"walker{k}" for k in range(6)]
    with Tracker(domain, problem, FIELD) as tracker:
        assert tracker.spin_until(lambda: connected(tracker), 60.0), classifier.tail()
        tracker.settle()
        tracker.run()
        started = 0
        while len(tracker.decisions) < len(ids):
            classifier.check_alive()
            if started - len(tracker.decisions) < 2 and started < len(ids):  # two targets at a time
                tracker.add(ids[started], model=started % 2, jump_at=1 if started == 1 else -1)
                started += 1
                continue
            done = len(tracker.decisions)
            assert tracker.spin_until(lambda: len(tracker.decisions) > done, 60.0), (tracker.decisions.keys(),
                                                                                    classifier.tail())
            tracker.stray()
        assert tracker.spin_until(lambda: int(tracker.diagnostics.get("rejected reports", 0)) >= tracker.strays
                                  and int(tracker.diagnostics.get("episodes decided", 0)) == 6
                                  and int(tracker.diagnostics.get("positions ignored (decided)", 0)) >= 6 * AFTER_DECISION,
                                  30.0), tracker.diagnostics
    decisions = tracker.decisions
    assert set(decisions) == set(ids)  # every episode decided; no session for the strays
    outcomes = {d.outcome_name for d in decisions.values()}
    assert outcomes <= {"CLASSIFIED", "UNSAFE", "HORIZON_REACHED", "COST_EXHAUSTED", "MODEL_MISMATCH"}, outcomes
    assert int(tracker.diagnostics["model mismatches"]) >= 1  # the jump re-synchronised, never hung
    rejected = [b.status_detail for b in tracker.beliefs if b.status == Belief.STATUS_REJECTED]
    assert any("ghost" in r and "outside the map" in r for r in rejected), rejected
    assert any("odometry" in r and "frame 'odom', not 'map'" in r for r in rejected), rejected
    by_target: dict[str, list] = {}
    for step in tracker.steps:
        by_target.setdefault(step.target_id, []).append(step.step)
    assert all(steps == list(range(len(steps))) for steps in by_target.values()), by_target
    added = {m.id for m in tracker.markers if m.action == Marker.ADD}
    deleted = {m.id for m in tracker.markers if m.action == Marker.DELETE}
    assert len(added) == 6 and added == deleted and all(m.header.frame_id == "map" for m in tracker.markers)
    print("field run:", {d.target_id: f"{d.outcome_name} {d.value} after {d.steps} (true: "
                         f"{problem.model_names[int(d.target_id[-1]) % 2]})" for d in decisions.values()},
          {k: tracker.diagnostics[k] for k in ("rejected reports", "model mismatches", "positions ignored (decided)")})


def _write_map(directory):
    rows = ["........", "...##...", "...##...", "........", ".##.....", ".##.....", ".....##.", ".....##."]
    (directory / "site.pgm").write_bytes(b"P5\n8 8\n255\n" + bytes(0 if ch == "#" else 254 for r in rows for ch in r))
    path = directory / "site.yaml"
    path.write_text("image: site.pgm\nresolution: 2.0\norigin: [10.0, -5.0, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return path


def test_point_stamped_positions_on_a_nav2_map_recorded_replayed_and_viewed(domain, start, tmp_path):
    """One target's PointStamped topic (a remapped tracker topic) on a site's map_server map, the
    special cells given in metres: its episode is decided; the recorded bag holds the positions and
    the position steps, replays identically (exact planner) and converts for the viewer."""
    path = _write_map(tmp_path)
    overrides = [f"map_file={path}", "sensitive={polygon: [[10, 7], [14, 7], [14, 11], [10, 11]]}",
                 "hiding={point: [25.0, -4.0]}", "start={cell: [3, 5]}"]
    problem = load_problem("intruder", {"map_file": str(path), "sensitive": {"polygon": [[10, 7], [14, 7], [14, 11],
                                                                                         [10, 11]]},
                                        "hiding": {"point": [25.0, -4.0]}, "start": {"cell": [3, 5]}})
    classifier = start("classifier", scenario="intruder", planner="exact", input="position", point_target_id="intruder",
                       overrides=overrides)
    bag_path = tmp_path / "field.mcap"
    recorder = start("recorder", scenario="intruder", planner="exact", output=str(bag_path), overrides=overrides)
    with Tracker(domain, problem, problem.layout.georeference, point_id="intruder") as tracker:
        assert tracker.spin_until(lambda: tracker.point_pub.get_subscription_count() > 1  # classifier, recorder
                                  and tracker.belief_sub.get_publisher_count() > 0
                                  and recorder_subscribed(tracker.node), 60.0), classifier.tail()
        tracker.settle()
        tracker.add("intruder", model=0)
        tracker.run()
        assert tracker.spin_until(lambda: "intruder" in tracker.decisions, 60.0), classifier.tail()
        steps = len(tracker.steps)
        assert tracker.spin_until(lambda: len(tracker.steps) == tracker.decisions["intruder"].steps + 1, 10.0)
    assert steps and all(s.target_id == "intruder" for s in tracker.steps)
    assert tracker.decisions["intruder"].outcome_name != "ABORTED"
    recorder.stop()
    bag = read_bag(bag_path)
    counts = bag.topic_counts()
    assert counts["/" + ri.POINT_TOPIC] >= len(tracker.steps) and counts["/" + ri.POSITION_STEPS_TOPIC] == len(tracker.steps)
    report = replay_bag(bag)
    assert report.identical, report.differences()
    assert [e.recorded for e in report.episodes] == [e.replayed for e in report.episodes] and report.episodes
    conversion = bag_to_rrd(bag, tmp_path / "field.rrd")
    assert (tmp_path / "field.rrd").stat().st_size > 0 and conversion


def test_the_example_tracker_drives_a_classifier(domain, start, tmp_path):
    """The package's example tracker (a CSV of metric positions) and a position-mode classifier:
    the walk of docs/field.md gets its decision."""
    csv_path = tmp_path / "walk.csv"
    csv_path.write_text("time,target_id,x,y\n0.0,t1,21.3,4.6\n0.2,t1,19.4,4.2\n0.4,t1,17.7,3.1\n0.6,t1,15.2,4.8\n"
                        "0.8,t1,14.6,6.3\n1.0,t1,15.5,8.9\n1.2,t1,15.1,10.4\n")
    classifier = start("classifier", scenario="intruder", planner="exact", input="position", map_resolution=2.0,
                       map_origin=[10.0, -5.0])
    decisions: list[ClassificationDecision] = []
    with IsolatedNode("watch", domain) as watch:
        watch.node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC, decisions.append, ri.DECISION_QOS)
        beliefs = watch.node.create_subscription(Belief, ri.BELIEF_TOPIC, lambda m: None, ri.BELIEF_QOS)
        assert watch.spin_until(lambda: beliefs.get_publisher_count() > 0, 60.0), classifier.tail()
        tracker = subprocess.Popen([sys.executable, "-m", "activeclass_ros.nodes.example_tracker", "--ros-args",
                                    "-p", f"positions:={csv_path}"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            assert watch.spin_until(lambda: decisions, 60.0), classifier.tail()
        finally:
            tracker.send_signal(signal.SIGINT)
            output = tracker.communicate(timeout=10)[0].decode()
    assert tracker.returncode == 0 and "publishing 7 positions of 1 target(s)" in output, output
    assert decisions[0].target_id == "t1" and decisions[0].outcome_name != "ABORTED"


def test_wildlife_publishes_the_uav_move_as_a_goal_in_the_map_frame(domain, start):
    """Each planned UAV move is a PoseStamped goal: the centre, in metres, of a cell next to the UAV's
    (or its own, a blocked move) in the georeferenced grid."""
    from activeclass_ros.nodes.episode_driver import EpisodeDriver
    from geometry_msgs.msg import PoseStamped

    problem = load_problem("wildlife")
    georeference = Georeference(2.0, (10.0, -5.0), problem.layout.grid.n_rows, problem.layout.grid.n_cols)
    nodes = [start("classifier", scenario="wildlife", planner="mcts", samples=100, map_resolution=2.0,
                   map_origin=[10.0, -5.0])]
    goals: list[PoseStamped] = []
    observations: list[TargetObservation] = []
    with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes]) as driver:
        goal_sub = driver.node.create_subscription(PoseStamped, ri.UAV_GOAL.name, goals.append, ri.UAV_GOAL.qos)
        driver.node.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC, observations.append,
                                        ri.OBSERVATION_QOS)
        # the episode is short: hear the classifier's goals before the simulator starts it
        assert driver.spin_until(lambda: goal_sub.get_publisher_count() > 0, 60.0), nodes[0].tail()
        driver.settle()
        nodes.append(start("simulator", scenario="wildlife", auto_episodes=1, min_subscribers=2))
        assert driver.spin_until(lambda: len(goals) >= 2, 60.0), nodes[0].tail()
    first = observations[0]
    uav = (int(first.sensor_position.y), int(first.sensor_position.x))  # the report's cell centre, grid units
    goal = goals[0]
    cell = georeference.cell_of(goal.pose.position.x, goal.pose.position.y)
    assert goal.header.frame_id == "map" and georeference.centre(cell) == (goal.pose.position.x, goal.pose.position.y)
    assert abs(cell[0] - uav[0]) + abs(cell[1] - uav[1]) <= 1
