"""Classifier node: belief tracking and receding-horizon planning for every target.

Subscribes to ``activeclass/observation`` (topic names are relative: ``/activeclass/...`` in the
root namespace); for each report it updates the target's belief (eq. (2)) with
:class:`~activeclass_ros.online.tracking.Tracker`, plans the next action under the per-step
``deadline`` and publishes it on ``activeclass/action``, then the belief on
``activeclass/belief``; when the episode ends it publishes the latched
``activeclass/decision``.  A bad report is logged, reported on the belief topic with status
``rejected`` and changes nothing.  With the ``rerun`` parameter set it also logs every
observation it receives and every message it publishes to rerun
(:class:`~activeclass_ros.viz.live.LiveRerunLogger`), after publishing.  A managed node
(configure, activate, ...: :class:`ClassifierNode`); while active it publishes its health on
``/diagnostics`` (:meth:`ClassifierNode.publish_diagnostics`).  ``planner``, ``samples``,
``deadline``, ``thresholds`` and the planner options can be set at runtime
(:meth:`ClassifierNode.on_set_parameters`).  Parameters: ``config/params/classifier.yaml``,
``docs/ros.md``, :mod:`~activeclass_ros.nodes.classifier_params`.

Timing: the subscription callback only stamps each report with its arrival (the middleware's
reception time) and queues it; one planning thread takes every queued report, updates the
beliefs, and plans the open targets earliest deadline first, each within an equal share of
the time left before its deadline (``deadline`` seconds from arrival;
:mod:`~activeclass_ros.online.deadlines`), so more targets at once mean fewer simulations
each, not later actions.  ``PlannedAction.simulations`` says how many ran.
"""

from __future__ import annotations

if __name__ == "__main__":  # a signal during the imports below is a clean stop too
    from . import stop_quietly_on_signals
    stop_quietly_on_signals()

import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from rclpy.event_handler import QoSMessageLostInfo, SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult

from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation
from diagnostic_msgs.msg import DiagnosticArray

from . import ros_interface as ri
from ..core.problem import ClassificationProblem
from ..online.reports import report_from_msg
from ..online.deadlines import PlanQueue
from ..online.tracking import BeliefStatus, Decision, Tracker, Update
from . import diagnostics, messages
from .classifier_params import (CLASSIFIER_SPECS, NODE_NAME, effective_overrides, open_rerun_logger,
                                planner_settings)
from .entry import run_node
from .lifecycle import LIFECYCLE_SPECS, ManagedNode
from .params import ParameterError, declare, load_selected_problem, validated

if TYPE_CHECKING:
    from ..viz.live import LiveRerunLogger

def _shown(value: Any) -> str:
    """A parameter value as ``ros2 param`` writes it (arrays as lists)."""
    return repr(list(value) if isinstance(value, tuple) else value)


#: Seconds before the deadline that planning stops, for the belief update and publishing.
PUBLISH_MARGIN = 0.005
#: Seconds between two looks for silent open episodes (``session_timeout``).
EXPIRE_PERIOD = 0.5
#: Decisions over which ``/diagnostics`` gives the latency p95 and the simulations per decision.
STATS_WINDOW = 1000
#: Reports queued per tracked target before the oldest are dropped (counted, logged; the
#: simulator re-sends what goes unanswered).
INBOX_PER_TARGET = 20


@dataclass
class Arrival:
    """One report as it arrived: the message, its reception time (``perf_counter``, and ns since the epoch)."""

    msg: TargetObservation
    perf: float
    received_ns: int


@dataclass
class PendingPlan:
    """An open target waiting for its action: its report and the update of its report."""

    arrival: Arrival
    update: Update


@dataclass
class PlanningStats:
    """What the planning thread counts for ``/diagnostics``, since configure (copied under a lock)."""

    open_targets: int = 0
    decisions: int = 0  # actions planned and published
    decided: int = 0  # episodes ended (decision messages)
    rejected: int = 0  # reports rejected
    deadline_misses: int = 0  # actions published after their deadline
    failures: int = 0  # plans that raised
    latencies: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))  # arrival -> action, s
    simulations: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))

    def copy(self) -> PlanningStats:
        return replace(self, latencies=deque(self.latencies, STATS_WINDOW),
                       simulations=deque(self.simulations, STATS_WINDOW))


def arrival_of(msg: TargetObservation, info: dict) -> Arrival:
    """When ``msg`` arrived: the middleware's reception stamp (``info``), mapped onto ``perf_counter``;
    now when the middleware gives none (or one from the future)."""
    perf, now_ns = time.perf_counter(), time.time_ns()
    received = info.get("received_timestamp") or 0 if isinstance(info, dict) else 0
    waited = (now_ns - received) * 1e-9 if 0 < received <= now_ns else 0.0
    return Arrival(msg, perf - min(waited, 60.0), received if waited else now_ns)


class ClassifierNode(ManagedNode):
    """Adapter: observation message -> :class:`Tracker` -> action, belief, decision messages.

    A managed node (:mod:`activeclass_ros.nodes.lifecycle`): *configure* loads the problem, builds
    the tracker, warms the planner up and creates the publishers and the planning thread;
    *activate* subscribes to the observations and enables the publishers; *deactivate* stops both
    (reports queued but not answered are dropped: the simulator re-sends them); *cleanup* and
    *shutdown* stop the planning thread and release everything configure built.
    """

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.rerun_logger: LiveRerunLogger | None = None
        self.worker: threading.Thread | None = None
        self.tracker: Tracker | None = None  # configured
        self.observation_sub = None  # configured
        self.active = False
        self.wakeup = threading.Condition()
        self.inbox: deque[Arrival] = deque()
        self.lifecycle_publishers: list = []  # configured
        self.stats_lock = threading.Lock()
        self.diagnostics_timer = None  # active
        self.values = declare(self, CLASSIFIER_SPECS + LIFECYCLE_SPECS)
        self.retuned: tuple[dict[str, Any], ClassificationProblem] | None = None  # accepted, not yet applied
        self.add_on_set_parameters_callback(self.on_set_parameters)
        if self.values["autostart"]:
            self.autostart()

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Load the problem, build the tracker, warm the planner up; publishers and planning thread."""
        values = self.values
        self.problem = load_selected_problem(values, effective_overrides(values))
        self.planner_settings = planner_settings(values)
        self.deadline = self.planner_settings.time_limit
        self.tracker = Tracker(self.problem, lambda target_id: self.planner_settings.make(self.problem, target_id),
                               values["target_ids"], values["max_targets"], values["session_timeout"] or None)
        self.warm_up()
        self.rerun_logger = open_rerun_logger(self.problem, values["rerun"])
        self.inbox_limit = INBOX_PER_TARGET * values["max_targets"]
        self.dropped = 0  # reports dropped: inbox overflow, and what the middleware says it lost
        self.stopping = False
        # The observation subscription first: a simulator that sees this node's action
        # publisher can then count on its observations being heard (once active).
        self.observation_sub = self.create_subscription(
            TargetObservation, ri.OBSERVATION_TOPIC, self.on_observation, ri.OBSERVATION_QOS,
            event_callbacks=SubscriptionEventCallbacks(message_lost=self.on_message_lost))
        self.action_pub = self.create_lifecycle_publisher(PlannedAction, ri.ACTION_TOPIC, ri.ACTION_QOS)
        self.belief_pub = self.create_lifecycle_publisher(Belief, ri.BELIEF_TOPIC, ri.BELIEF_QOS)
        self.decision_pub = self.create_lifecycle_publisher(ClassificationDecision, ri.DECISION_TOPIC,
                                                            ri.DECISION_QOS)
        self.diagnostics_pub = self.create_lifecycle_publisher(DiagnosticArray, ri.DIAGNOSTICS.name, ri.DIAGNOSTICS.qos)
        self.lifecycle_publishers = [self.action_pub, self.belief_pub, self.decision_pub, self.diagnostics_pub]
        self.stats, self.reported = PlanningStats(), PlanningStats()
        self.dropped_reported = 0
        self.worker = threading.Thread(target=self.work, name="classifier-planning", daemon=True)
        self.worker.start()
        task = self.problem.task
        self.get_logger().info(
            f"classifying {self.problem.name!r} ({task.attribute}: "
            + ", ".join(f"{v} >= {t:g}" for v, t in task.thresholds.items())
            + f"; H={task.horizon}, D={task.cost_bound:g}) with {values['planner']}, "
            f"{values['samples']} samples, deadline {values['deadline']:g} s"
            + (f"; logging to rerun ({values['rerun']})" if values["rerun"] else ""))

    def activate(self) -> None:
        """Take observations and publish diagnostics (the lifecycle enables the publishers)."""
        self.active = True
        self.diagnostics_timer = self.create_timer(diagnostics.PERIOD, self.publish_diagnostics)

    def deactivate(self) -> None:
        """Ignore observations; drop the reports not yet taken (the simulator re-sends what goes unanswered)."""
        with self.wakeup:
            self.active = False
            self.inbox.clear()
        if self.diagnostics_timer is not None:
            self.destroy_timer(self.diagnostics_timer)
            self.diagnostics_timer = None

    def cleanup(self) -> None:
        """Stop the planning thread, send what the rerun logger still buffers, release the problem."""
        self.deactivate()
        if self.worker is not None:
            with self.wakeup:
                self.stopping = True
                self.wakeup.notify()
            self.worker.join(timeout=10.0)
            self.worker = None
        if self.rerun_logger is not None:
            logger, self.rerun_logger = self.rerun_logger, None
            try:
                logger.close()
            except Exception as err:  # noqa: BLE001 - the node must still be cleaned up
                self.get_logger().error(f"closing the rerun log failed: {err}")
        for publisher in self.lifecycle_publishers:
            self.destroy_lifecycle_publisher(publisher)
        if self.observation_sub is not None:
            self.destroy_subscription(self.observation_sub)
        self.lifecycle_publishers, self.observation_sub, self.tracker = [], None, None

    def warm_up(self) -> None:
        """One throw-away decision at the root, so compilation and caches do not delay the first target."""
        seconds = self.planner_settings.warm_up(self.problem)
        self.get_logger().info(f"planner warmed up in {seconds:.2f} s")

    def publish_diagnostics(self) -> None:
        """The planning status on ``/diagnostics``: counts since configure; the level from the last period
        (ERROR: a plan raised; WARN: late decisions, rejected or dropped reports)."""
        with self.stats_lock:
            stats = self.stats.copy()
        last, self.reported = self.reported, stats
        dropped, self.dropped_reported = self.dropped - self.dropped_reported, self.dropped
        health = diagnostics.Health()
        period = f"in the last {diagnostics.PERIOD:g} s"
        if stats.failures > last.failures:
            health.error(f"planning failed for {stats.failures - last.failures} target(s) {period}")
        late, decided = stats.deadline_misses - last.deadline_misses, stats.decisions - last.decisions
        if late:
            health.warn(f"{late} of {decided} decisions missed the {self.deadline:g} s deadline {period}")
        if stats.rejected > last.rejected:
            health.warn(f"{stats.rejected - last.rejected} report(s) rejected {period}")
        if dropped:
            health.warn(f"{dropped} report(s) dropped {period}")
        latencies, simulations = list(stats.latencies), list(stats.simulations)
        values = {
            "targets open": stats.open_targets, "decisions": stats.decisions, "episodes decided": stats.decided,
            "rejected reports": stats.rejected, "dropped reports": self.dropped,
            "deadline misses": stats.deadline_misses, "planning failures": stats.failures,
            "latency p95 (s)": float(np.percentile(latencies, 95)) if latencies else 0.0,
            "deadline (s)": self.deadline or 0.0, "planner": self.planner_settings.planner,
            "samples": self.planner_settings.samples,
            "simulations per decision": float(np.mean(simulations)) if simulations else 0.0,
        }
        ok = (f"{decided} decisions {period}, all within the deadline" if decided else "waiting for reports")
        self.diagnostics_pub.publish(diagnostics.diagnostic_array(
            self, diagnostics.diagnostic_status(self, "planning", health, ok, values)))

    # ------------------------------------------------------------------ executor thread
    def on_observation(self, msg: TargetObservation, info: dict) -> None:
        """Queue the report with its arrival time; the planning thread does the rest (inactive: ignored)."""
        arrival = arrival_of(msg, info)
        with self.wakeup:
            if not self.active:
                return
            self.inbox.append(arrival)
            overflow = len(self.inbox) - self.inbox_limit
            for _ in range(max(0, overflow)):
                self.inbox.popleft()
            self.wakeup.notify()
        if overflow > 0:
            self._count_lost(overflow, "the planning queue is full")

    def on_message_lost(self, info: QoSMessageLostInfo) -> None:
        self._count_lost(info.total_count_change, "the middleware lost them")

    def _count_lost(self, count: int, why: str) -> None:
        self.dropped += count
        self.get_logger().warning(f"{count} observation(s) dropped ({why}); {self.dropped} in all; the simulator "
                                  "re-sends what goes unanswered", throttle_duration_sec=1.0)

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a runtime change of the dynamic parameters (the read-only ones rclpy refuses
        itself) and hand it to the planning thread, which applies it before its next decision; a
        bad value is refused with the reason."""
        specs = {spec.name: spec for spec in CLASSIFIER_SPECS}
        changed = {p.name: p.value for p in parameters if p.name in specs}
        if not changed:
            return SetParametersResult(successful=True)  # use_sim_time and the like: rclpy's own
        with self.wakeup:
            base, problem = self.retuned or (self.values, None)
        values = dict(base)
        try:
            for name, value in changed.items():
                values[name] = validated(specs[name], value)
            if self.tracker is not None and values["thresholds"] != base["thresholds"]:
                problem = load_selected_problem(values, effective_overrides(values))
        except ParameterError as err:
            self.get_logger().warning(f"refused to set {', '.join(changed)}: {err}")
            return SetParametersResult(successful=False, reason=str(err))
        with self.wakeup:
            if self.tracker is None:  # not configured: configure takes them
                self.values = values
            else:
                self.retuned = values, problem or self.problem
                self.wakeup.notify()
        self.get_logger().info("set " + ", ".join(f"{name}={_shown(values[name])}" for name in changed)
                               + ": applies from the next decision")
        return SetParametersResult(successful=True)

    def retune(self, values: dict[str, Any], problem: ClassificationProblem) -> None:
        """Planning thread, between two decisions: plan with the new parameter values from now on."""
        self.values, self.problem = values, problem
        self.planner_settings = planner_settings(values)
        self.deadline = self.planner_settings.time_limit
        self.tracker.retune(problem)
        self.get_logger().info(f"planning with {values['planner']}, {values['samples']} samples, deadline "
                               f"{values['deadline']:g} s" + (f", thresholds {list(values['thresholds'])}"
                                                             if values["thresholds"] else ""))

    # ------------------------------------------------------------------ planning thread
    def work(self) -> None:
        """Take the queued reports, answer them, plan the open targets earliest deadline first."""
        pending: PlanQueue[PendingPlan] = PlanQueue()
        next_expiry = time.monotonic() + EXPIRE_PERIOD
        while True:
            with self.wakeup:
                while (not self.inbox and not pending and not self.stopping and self.retuned is None
                       and time.monotonic() < next_expiry):
                    self.wakeup.wait(timeout=max(0.0, next_expiry - time.monotonic()))
                if self.stopping:
                    return
                arrivals = list(self.inbox)
                self.inbox.clear()
                retuned, self.retuned = self.retuned, None
            try:
                if retuned is not None:
                    self.retune(*retuned)
                for arrival in arrivals:
                    self.receive(arrival, pending)
                if pending:
                    self.plan_one(pending)
                if time.monotonic() >= next_expiry:
                    next_expiry = time.monotonic() + EXPIRE_PERIOD
                    for decision in self.tracker.expire():
                        pending.pop(decision.target_id)
                        self._publish_decision(decision, self.get_clock().now().to_msg())
                open_targets = sum(session.is_open for session in self.tracker.sessions.values())
                with self.stats_lock:
                    self.stats.open_targets = open_targets
            except Exception as err:  # noqa: BLE001 - one bad message must not stop the classifier
                if self.stopping:
                    return
                self.get_logger().error(f"classifier step failed: {type(err).__name__}: {err}")

    def receive(self, arrival: Arrival, pending: PlanQueue[PendingPlan]) -> None:
        """Update the belief of one report; answer it now unless its target is to be planned."""
        report = report_from_msg(arrival.msg)
        update = self.tracker.observe(report)
        stamp = self.get_clock().now().to_msg()
        if update.superseded is not None:
            self._publish_decision(update.superseded, stamp)
        if update.resend is not None:
            self.action_pub.publish(self._action(update, report.run_id, update.resend))
            self.get_logger().info(f"re-sent the action of target {report.target_id!r} step {report.step}")
        elif update.status == BeliefStatus.REJECTED:
            with self.stats_lock:
                self.stats.rejected += 1
            self.get_logger().warning(f"rejected observation (target {report.target_id[:64]!r}, episode "
                                      f"{report.episode}, step {report.step}): {update.detail}")
        moot = pending.pop(report.target_id) if update.status != BeliefStatus.REJECTED else None
        if moot is not None:  # a newer report of the target came first: answer the older one unplanned
            self.answer(moot.arrival, moot.update, None)
        if update.plan_next:
            deadline = None if self.deadline is None else arrival.perf + self.deadline - PUBLISH_MARGIN
            pending.push(report.target_id, PendingPlan(arrival, update), deadline)
        else:
            self.answer(arrival, update, None)

    def plan_one(self, pending: PlanQueue[PendingPlan]) -> None:
        """Plan the target with the earliest deadline in its share of the time left
        (:meth:`~activeclass_ros.online.deadlines.PlanQueue.next`)."""
        target_id, first, deadline = pending.next(time.perf_counter())
        try:
            result = self.tracker.plan(target_id, deadline)
        except Exception as err:  # noqa: BLE001 - a failed plan must not stop the node or other targets
            with self.stats_lock:
                self.stats.failures += 1
            self.get_logger().error(f"planning failed for target {target_id!r}: {err}")
            self.answer(first.arrival, first.update, None)
            return
        action = self._action(first.update, first.arrival.msg.run_id, result)
        self.action_pub.publish(action)
        latency = time.perf_counter() - first.arrival.perf
        with self.stats_lock:
            stats = self.stats
            stats.decisions += 1
            stats.deadline_misses += self.deadline is not None and latency > self.deadline
            stats.latencies.append(latency)
            stats.simulations.append(result.simulations)
        self.answer(first.arrival, first.update, action)

    def _action(self, update: Update, run_id: str, result) -> PlannedAction:
        belief = update.belief
        return messages.action_msg(update.target_id, run_id, belief.episode, belief.step,
                                   self.problem.action_names[result.action], self.planner_settings.planner, result,
                                   self.get_clock().now().to_msg())

    def answer(self, arrival: Arrival, update: Update, action: PlannedAction | None) -> None:
        """Publish the belief (after the action) and the decision of one report; log them to rerun."""
        report_msg = arrival.msg
        stamp = self.get_clock().now().to_msg()
        published = [] if action is None else [action]
        published.append(messages.rejection_msg(report_from_msg(report_msg), update.detail, stamp)
                         if update.belief is None else messages.belief_msg(update.belief, stamp))
        self.belief_pub.publish(published[-1])
        if update.decision is not None:
            published.append(self._publish_decision(update.decision, stamp))
        if self.rerun_logger is not None:
            self._log_to_rerun(report_msg, arrival.received_ns, published)

    def _publish_decision(self, d: Decision, stamp) -> ClassificationDecision:
        msg = messages.decision_msg(d, stamp)
        self.decision_pub.publish(msg)
        with self.stats_lock:
            self.stats.decided += 1
        self.get_logger().info(f"target {d.target_id!r} episode {d.episode}: {d.outcome.name}"
                               + (f" {d.value} ({d.confidence:.3f})" if d.value else "")
                               + f" after {d.steps} steps, cost {d.cost:g}" + (f": {d.detail}" if d.detail else ""))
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
        """Release what configure built, then destroy the node."""
        self.cleanup()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros classifier [--ros-args ...]``."""
    return run_node(ClassifierNode, NODE_NAME, __doc__, CLASSIFIER_SPECS + LIFECYCLE_SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
