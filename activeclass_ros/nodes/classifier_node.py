"""Classifier node: belief tracking and receding-horizon planning for every target.

Subscribes to ``/activeclass/observation``; for each report it updates the target's belief
(eq. (2)) with :class:`~activeclass_ros.online.tracking.Tracker`, plans the next action under the
per-step ``deadline`` and publishes it on ``/activeclass/action``, then the belief on
``/activeclass/belief``; when the episode ends it publishes the latched
``/activeclass/decision``.  A bad report is logged, reported on the belief topic with status
``rejected`` and changes nothing.  With the ``rerun`` parameter set it also logs every
observation it receives and every message it publishes to rerun
(:class:`~activeclass_ros.viz.live.LiveRerunLogger`), after publishing.  Parameters:
``config/params/classifier.yaml``, ``docs/ros.md``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclpy.node import Node
from rclpy.parameter import Parameter

from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation

from . import ros_interface as ri
from ..core.problem import ClassificationProblem
from ..core.solvers import BACKUPS, ESTIMATORS, PLANNER_NAMES
from ..online.reports import report_from_msg
from ..domains.scenarios import parse_overrides
from ..online.tracking import BeliefStatus, PlannerSettings, Tracker, Update
from . import messages
from .entry import run_node
from .params import (PROBLEM_SPECS, ParameterError, Spec, declare, load_selected_problem, params_file_values,
                     spec_defaults)

if TYPE_CHECKING:
    from ..viz.live import LiveRerunLogger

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
    Spec("exploration", 1.0, "UCB1 exploration constant of ams/mcts (1: the paper's sqrt(2 ln n / N))",
         low=0.0, high=1e6),
    Spec("estimator", "max", "CB-AMS: value a finished node stores (max, or paper: as printed)", choices=ESTIMATORS),
    Spec("backup", "bellman", "MCTS: Q backup (bellman: partial Bellman backup, mean: Algorithm 3)",
         choices=BACKUPS),
    Spec("target_ids", Parameter.Type.STRING_ARRAY, "accepted target ids; empty: any target announced at step 0"),
    Spec("rerun", "", "live rerun logging: empty = off; 'spawn' (a new viewer), a rerun+http:// URL or a .rrd path"),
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


def effective_overrides(values: dict[str, Any]) -> dict[str, Any]:
    """The scenario overrides the classifier runs with: its ``overrides`` with the ``horizon``,
    ``cost_bound`` and ``thresholds`` parameters on top (what a recording of it must hold)."""
    base = load_selected_problem(values)  # validates the overrides
    return {**parse_overrides(list(values["overrides"])), **task_overrides(values, base)}


def launch_overrides(params_file: Path, parameters: dict[str, Any]) -> dict[str, Any]:
    """:func:`effective_overrides` of a classifier started with ``--params-file params_file`` and
    ``-p name:=value`` for each of ``parameters`` (plain values; the later ones win)."""
    return effective_overrides({**spec_defaults(CLASSIFIER_SPECS), **params_file_values(params_file, NODE_NAME),
                                **parameters})


def open_rerun_logger(problem: ClassificationProblem, sink: str) -> LiveRerunLogger | None:
    """The live logger of the ``rerun`` parameter (``None`` when empty); rerun is imported only here."""
    if not sink:
        return None
    try:
        from ..viz.live import LiveRerunLogger
    except ImportError as err:
        raise ParameterError(f"parameter rerun: rerun-sdk is not installed ({err})") from None
    try:
        return LiveRerunLogger.open(problem, sink)
    except (ValueError, RuntimeError) as err:  # a bad sink, no viewer to spawn, an unwritable file
        raise ParameterError(f"parameter rerun: {str(err).strip().splitlines()[0]}") from None


class ClassifierNode(Node):
    """Adapter: observation message -> :class:`Tracker` -> action, belief, decision messages."""

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.rerun_logger: LiveRerunLogger | None = None  # (destroy_node may run on a half-built node)
        values = declare(self, CLASSIFIER_SPECS)
        self.problem = load_selected_problem(values, effective_overrides(values))
        self.planner_settings = PlannerSettings(values["planner"], values["samples"], values["seed"],
                                                values["deadline"], values["exploration"], values["estimator"],
                                                values["backup"])
        self.deadline = self.planner_settings.time_limit
        self.tracker = Tracker(self.problem, lambda target_id: self.planner_settings.make(self.problem, target_id),
                               values["target_ids"])
        self.warm_up()
        self.rerun_logger = open_rerun_logger(self.problem, values["rerun"])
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
            f"{values['samples']} samples, deadline {values['deadline']:g} s"
            + (f"; logging to rerun ({values['rerun']})" if values["rerun"] else ""))

    def warm_up(self) -> None:
        """One throw-away decision at the root, so compilation and caches do not delay the first target."""
        started = time.perf_counter()
        planner = self.planner_settings.make(self.problem, "")
        planner.plan(self.problem.root(), None if self.deadline is None else started + self.deadline)
        self.get_logger().info(f"planner warmed up in {time.perf_counter() - started:.2f} s")

    def on_observation(self, msg: TargetObservation) -> None:
        received_ns = time.time_ns()
        deadline = None if self.deadline is None else time.perf_counter() + self.deadline
        report = report_from_msg(msg)
        update = self.tracker.observe(report)
        if update.status == BeliefStatus.REJECTED:
            self.get_logger().warning(f"rejected observation (target {report.target_id!r}, episode "
                                      f"{report.episode}, step {report.step}): {update.detail}")
        published = []
        if update.plan_next:
            published.append(self._plan_and_act(update, deadline))
        stamp = self.get_clock().now().to_msg()
        published.append(messages.rejection_msg(report, update.detail, stamp) if update.belief is None
                         else messages.belief_msg(update.belief, stamp))
        self.belief_pub.publish(published[-1])
        if update.decision is not None:
            published.append(messages.decision_msg(update.decision, stamp))
            self.decision_pub.publish(published[-1])
            d = update.decision
            self.get_logger().info(f"target {d.target_id!r} episode {d.episode}: {d.outcome.name}"
                                   + (f" {d.value} ({d.confidence:.3f})" if d.value else "")
                                   + f" after {d.steps} steps, cost {d.cost:g}")
        if self.rerun_logger is not None:
            self._log_to_rerun(msg, received_ns, [m for m in published if m is not None])

    def _plan_and_act(self, update: Update, deadline: float | None) -> PlannedAction | None:
        """Plan and publish the next action of an open target; the message (``None`` if planning failed)."""
        belief = update.belief
        try:
            result = self.tracker.plan(update.target_id, deadline)
        except Exception as err:  # noqa: BLE001 - a failed plan must not stop the node or other targets
            self.get_logger().error(f"planning failed for target {update.target_id!r}: {err}")
            return None
        action = self.problem.action_names[result.action]
        msg = messages.action_msg(update.target_id, belief.episode, belief.step, action,
                                  self.planner_settings.planner, result, self.get_clock().now().to_msg())
        self.action_pub.publish(msg)
        return msg

    def _log_to_rerun(self, observation: TargetObservation, received_ns: int, published: list) -> None:
        """The observation (at its arrival time) and the messages published for it, after publishing."""
        try:
            self.rerun_logger.log(observation, received_ns)
            for msg in published:
                self.rerun_logger.log(msg)
        except Exception as err:  # noqa: BLE001 - visualisation must never stop the classifier
            self.get_logger().error(f"rerun logging failed: {err}", throttle_duration_sec=10.0)

    def destroy_node(self) -> None:
        """Send what the rerun logger still buffers, then destroy the node."""
        if self.rerun_logger is not None:
            logger, self.rerun_logger = self.rerun_logger, None
            try:
                logger.close()
            except Exception as err:  # noqa: BLE001 - the node must still be destroyed
                self.get_logger().error(f"closing the rerun log failed: {err}")
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros classifier [--ros-args ...]``."""
    return run_node(ClassifierNode, NODE_NAME, __doc__, CLASSIFIER_SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
