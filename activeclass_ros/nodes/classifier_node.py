"""Classifier node: belief tracking and receding-horizon planning for every target.

Subscribes to ``/activeclass/observation``; for each report it updates the target's belief
(eq. (2)) with :class:`~activeclass_ros.tracking.Tracker`, plans the next action under the
per-step ``deadline`` and publishes it on ``/activeclass/action``, then the belief on
``/activeclass/belief``; when the episode ends it publishes the latched
``/activeclass/decision``.  A bad report is logged, reported on the belief topic with status
``rejected`` and changes nothing.  Parameters: ``config/params/classifier.yaml``,
``docs/ros.md``.
"""

from __future__ import annotations

import math
import sys
import time
import zlib
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter

from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation

from .. import ros_interface as ri
from ..core.planner import Planner
from ..core.problem import ClassificationProblem
from ..core.solvers import PLANNER_NAMES, make_planner
from ..tracking import BeliefStatus, Tracker, Update
from . import messages
from .entry import run_node
from .params import PROBLEM_SPECS, ParameterError, Spec, declare, load_selected_problem

NODE_NAME = "classifier"

CLASSIFIER_SPECS = PROBLEM_SPECS + (
    Spec("planner", "mcts", "planner: exact policy, CB-AMS or MCTS", choices=PLANNER_NAMES),
    Spec("samples", 1000, "samples per decision: MCTS simulations, CB-AMS N_i", low=1, high=10**9),
    Spec("deadline", 0.1, "seconds per step from observation received to action published; 0: none",
         low=0.0, high=3600.0),
    Spec("thresholds", Parameter.Type.DOUBLE_ARRAY,
         "lambda per value in (0.5, 1]: empty = the scenario's, one = every value, else one per value"),
    Spec("horizon", -1, "step bound H; -1: the scenario's", low=-1, high=10**6),
    Spec("cost_bound", -1.0, "cost bound D (.inf: none); -1: the scenario's", low=-1.0, high=math.inf),
    Spec("seed", 0, "random seed of the planners (each target's planner derives its own)", low=0, high=2**31 - 1),
    Spec("target_ids", Parameter.Type.STRING_ARRAY, "accepted target ids; empty: any target announced at step 0"),
)


def task_overrides(values: dict[str, Any], problem: ClassificationProblem) -> dict[str, Any]:
    """The ``horizon``/``cost_bound``/``thresholds`` parameters as scenario overrides."""
    overrides: dict[str, Any] = {}
    if values["horizon"] >= 0:
        overrides["horizon"] = values["horizon"]
    if values["cost_bound"] >= 0:
        overrides["cost_bound"] = None if math.isinf(values["cost_bound"]) else values["cost_bound"]
    thresholds, goal_values = values["thresholds"], problem.goal_values
    if thresholds:
        if len(thresholds) not in (1, len(goal_values)):
            raise ParameterError(f"parameter thresholds: give 1 or {len(goal_values)} values "
                                 f"(for {', '.join(goal_values)}), got {len(thresholds)}")
        for value, threshold in zip(goal_values, thresholds * len(goal_values) if len(thresholds) == 1 else thresholds):
            if not 0.5 < threshold <= 1.0:
                raise ParameterError(f"parameter thresholds: {threshold!r} for {value!r} is outside (0.5, 1]")
            overrides[f"thresholds.{value}"] = threshold
    return overrides


def planner_seed(seed: int, target_id: str) -> int:
    """A per-target seed, stable across runs (the planners of two targets differ)."""
    return (seed * 1_000_003 + zlib.crc32(target_id.encode())) % 2**31


class ClassifierNode(Node):
    """Adapter: observation message -> :class:`Tracker` -> action, belief, decision messages."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.params = values = declare(self, CLASSIFIER_SPECS)
        base = load_selected_problem(values)
        self.problem = load_selected_problem(values, task_overrides(values, base))
        self.deadline = values["deadline"] or None
        self.tracker = Tracker(self.problem, self._make_planner, values["target_ids"])
        self.warm_up()
        # The observation subscription first: a simulator that sees this node's action
        # publisher can then count on its observations being heard.
        self.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC, self.on_observation, ri.OBSERVATION_QOS)
        self.action_pub = self.create_publisher(PlannedAction, ri.ACTION_TOPIC, ri.ACTION_QOS)
        self.belief_pub = self.create_publisher(Belief, ri.BELIEF_TOPIC, ri.BELIEF_QOS)
        self.decision_pub = self.create_publisher(ClassificationDecision, ri.DECISION_TOPIC, ri.DECISION_QOS)
        task = self.problem.task
        self.get_logger().info(
            f"classifying {self.problem.name!r} ({task.attribute}: "
            + ", ".join(f"{v} >= {t:g}" for v, t in task.thresholds.items())
            + f"; H={task.horizon}, D={task.cost_bound:g}) with {values['planner']}, "
            f"{values['samples']} samples, deadline {values['deadline']:g} s")

    def warm_up(self) -> None:
        """One throw-away decision at the root, so compilation and caches do not delay the first target."""
        started = time.perf_counter()
        self._make_planner("").plan(self.problem.root(), None if self.deadline is None else started + self.deadline)
        self.get_logger().info(f"planner warmed up in {time.perf_counter() - started:.2f} s")

    def _make_planner(self, target_id: str) -> Planner:
        values = self.params
        return make_planner(values["planner"], self.problem, samples=values["samples"],
                            seed=planner_seed(values["seed"], target_id), time_limit=self.deadline)

    def on_observation(self, msg: TargetObservation) -> None:
        deadline = None if self.deadline is None else time.perf_counter() + self.deadline
        report = messages.report_from_msg(msg)
        update = self.tracker.observe(report)
        if update.status == BeliefStatus.REJECTED:
            self.get_logger().warning(f"rejected observation (target {report.target_id!r}, episode "
                                      f"{report.episode}, step {report.step}): {update.detail}")
        if update.plan_next:
            self._plan_and_act(update, deadline)
        stamp = self.get_clock().now().to_msg()
        self.belief_pub.publish(messages.rejection_msg(report, update.detail, stamp) if update.belief is None
                                else messages.belief_msg(update.belief, stamp))
        if update.decision is not None:
            self.decision_pub.publish(messages.decision_msg(update.decision, stamp))
            d = update.decision
            self.get_logger().info(f"target {d.target_id!r} episode {d.episode}: {d.outcome.name}"
                                   + (f" {d.value} ({d.confidence:.3f})" if d.value else "")
                                   + f" after {d.steps} steps, cost {d.cost:g}")

    def _plan_and_act(self, update: Update, deadline: float | None) -> None:
        belief = update.belief
        try:
            result = self.tracker.plan(update.target_id, deadline)
        except Exception as err:  # noqa: BLE001 - a failed plan must not stop the node or other targets
            self.get_logger().error(f"planning failed for target {update.target_id!r}: {err}")
            return
        action = self.problem.action_names[result.action]
        self.action_pub.publish(messages.action_msg(update.target_id, belief.episode, belief.step, action,
                                                    self.params["planner"], result,
                                                    self.get_clock().now().to_msg()))


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros classifier [--ros-args ...]``."""
    return run_node(ClassifierNode, NODE_NAME, __doc__, CLASSIFIER_SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
