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

With ``input:=position`` (``docs/field.md``) it takes an outside tracker's positions instead:
``activeclass/position`` (``TargetPosition``) and, for one target, ``activeclass/point``
(``PointStamped``), each one step (:mod:`~activeclass_ros.online.positions`), and publishes the
step each accepted position made on ``activeclass/position_steps``.  On a grid it draws its
targets on ``activeclass/markers/targets`` in ``map_frame`` (deleted when an episode ends) and,
in wildlife, publishes the UAV's next cell as a ``PoseStamped`` on ``activeclass/uav_goal``.

Timing: the subscription callback only stamps each report with its arrival (the middleware's
reception time) and hands it to the ROS-free :class:`~activeclass_ros.online.planning_loop.PlanningLoop`,
whose one planning thread updates the beliefs and plans the open targets earliest deadline
first, each within an equal share of the time left before its deadline (``deadline`` seconds
from arrival), so more targets at once mean fewer simulations each, not later actions.
``PlannedAction.simulations`` says how many ran.  This node is lifecycle, parameters,
subscriptions and publishing over that loop (it is the loop's
:class:`~activeclass_ros.online.planning_loop.LoopOutput`).

Its clock is watched (:func:`~activeclass_ros.nodes.clock_jumps.watch_clock`): a jump back, one
forward of more than ``session_timeout``, or ``use_sim_time`` flipping goes to
:meth:`PlanningLoop.clock_jumped`, which ends the open episodes ``ABORTED`` and resets the stamp
checks.  While inactive the planning loop is paused: nothing is published into disabled
publishers, no session expires.
"""

from __future__ import annotations

if __name__ == "__main__":  # a signal during the imports below is a clean stop too
    from . import stop_quietly_on_signals
    stop_quietly_on_signals()

import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from rclpy.event_handler import QoSMessageLostInfo
from rclpy.parameter import Parameter
from rcl_interfaces.msg import SetParametersResult

from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation, TargetPosition
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from visualization_msgs.msg import MarkerArray

from . import ros_interface as ri
from ..core.planner import PlanResult
from ..core.solvers import PlannerSettings
from ..online.planning_loop import Arrival, PlanningLoop, PlanningStats, arrival_of
from ..online.positions import position_from_msg, position_from_point
from ..online.reports import report_from_msg
from ..online.sequence_gaps import SequenceGaps
from ..online.shards import Shard
from ..online.tracking import BeliefStatus, Decision, Update
from . import diagnostics, markers, messages
from .classifier_params import (CLASSIFIER_SPECS, NODE_NAME, effective_overrides, georeference, open_rerun_logger,
                                position_input)
from .clock_jumps import watch_clock
from .qos_events import QosEvents
from .entry import run_node
from .lifecycle import LIFECYCLE_SPECS, ManagedNode
from .params import ParameterError, declare, load_selected_problem, validated
from .trust import TRUST_SPECS, NodeTrust

if TYPE_CHECKING:
    from ..viz.live import LiveRerunLogger


def _shown(value: Any) -> str:
    """A parameter value as ``ros2 param`` writes it (arrays as lists)."""
    return repr(list(value) if isinstance(value, tuple) else value)


class ClassifierNode(ManagedNode):
    """Adapter: observation message -> :class:`~activeclass_ros.online.planning_loop.PlanningLoop`
    -> action, belief, decision messages.

    A managed node (:mod:`activeclass_ros.nodes.lifecycle`): *configure* loads the problem, builds
    the planning loop, warms the planner up and creates the publishers and the planning thread;
    *activate* takes observations, enables the publishers and resumes the loop; *deactivate*
    pauses the loop after the step in progress, then stops both (reports queued but not answered
    are dropped, counted: the simulator re-sends them); *cleanup* and *shutdown* stop the
    planning thread and release everything configure built.
    """

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.rerun_logger: LiveRerunLogger | None = None
        self.loop: PlanningLoop | None = None  # configured
        self.observation_sub = None  # configured
        self.position_subs: list = []  # configured, position mode
        self.georeference = None  # configured: where the grid lies in map_frame (None: no grid)
        self.marker_ids: dict[str, int] = {}  # target -> its marker id, while its episode is open
        self.active = False
        self.lifecycle_publishers: list = []  # configured
        self.diagnostics_timer = None  # active
        self.jump_handle = None  # configured
        self.qos_events = QosEvents(self)
        self.input_gaps = SequenceGaps()  # reports the middleware never delivered
        self.values = declare(self, CLASSIFIER_SPECS + LIFECYCLE_SPECS + TRUST_SPECS)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        if self.values["autostart"]:
            self.autostart()

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Load the problem, build the planning loop, warm the planner up; publishers and planning thread."""
        values = self.values
        self.trust = NodeTrust(self, values)
        problem = load_selected_problem(values, effective_overrides(values))
        try:
            shard = Shard(values["shard_index"], values["shard_count"])
        except ValueError as err:
            raise ParameterError(f"parameters shard_index/shard_count: {err}") from None
        self.georeference = georeference(values, problem)
        positions = position_input(values, problem)
        self.loop = PlanningLoop(problem, PlannerSettings.from_parameters(values), self,
                                 target_ids=values["target_ids"], max_targets=values["max_targets"],
                                 session_timeout=values["session_timeout"] or None, shard=shard,
                                 positions=positions)
        self.get_logger().info(f"planner warmed up in {self.loop.warm_up():.2f} s")
        self.rerun_logger = open_rerun_logger(problem, values["rerun"])
        # The input subscription first: a simulator that sees this node's action
        # publisher can then count on its observations being heard (once active).
        events = self.qos_events
        if positions is None:
            self.observation_sub = self.trust.subscription(
                TargetObservation, ri.OBSERVATION_TOPIC, self.on_observation, ri.OBSERVATION_QOS, with_info=True,
                event_callbacks=events.subscription(ri.OBSERVATION_TOPIC, message_lost=self.on_message_lost))
        else:
            self.create_position_subscriptions()
            if self.trust.verifier is not None:
                self.get_logger().warning("position input (TargetPosition, PointStamped) is not authenticated: "
                                          "only reports are checked against the keystore")
        self.action_pub = self.create_lifecycle_publisher(PlannedAction, ri.ACTION_TOPIC, ri.ACTION_QOS,
                                                          event_callbacks=events.publisher(ri.ACTION_TOPIC))
        self.belief_pub = self.create_lifecycle_publisher(Belief, ri.BELIEF_TOPIC, ri.BELIEF_QOS,
                                                          event_callbacks=events.publisher(ri.BELIEF_TOPIC))
        self.decision_pub = self.create_lifecycle_publisher(ClassificationDecision, ri.DECISION_TOPIC,
                                                            ri.DECISION_QOS,
                                                            event_callbacks=events.publisher(ri.DECISION_TOPIC))
        self.diagnostics_pub = self.create_lifecycle_publisher(DiagnosticArray, ri.DIAGNOSTICS.name, ri.DIAGNOSTICS.qos)
        self.lifecycle_publishers = [self.action_pub, self.belief_pub, self.decision_pub, self.diagnostics_pub]
        self.create_field_publishers(positions is not None)
        self.reported = PlanningStats()
        self.loop.start()
        self.loop.pause()  # until activate
        self.jump_handle = watch_clock(self, self.loop.clock_jumped, self.loop.tracker.session_timeout)
        task = problem.task
        self.get_logger().info(
            f"classifying {problem.name!r} ({task.attribute}: "
            + ", ".join(f"{v} >= {t:g}" for v, t in task.thresholds.items())
            + f"; H={task.horizon}, D={task.cost_bound:g}) with {values['planner']}, "
            f"{values['samples']} samples, deadline {values['deadline']:g} s"
            + (f"; {self.loop.shard}" if self.loop.shard.count > 1 else "")
            + (f"; logging to rerun ({values['rerun']})" if values["rerun"] else "")
            + ("" if positions is None else f"; positions in {values['map_frame']!r}, grid "
               f"{self.georeference.describe()}"))

    def create_position_subscriptions(self) -> None:
        """Position mode: the tracker's ``TargetPosition`` topic and one target's ``PointStamped`` topic."""
        qos = QoSProfile(history=ri.POSITION_QOS.history, depth=ri.POSITION_QOS.depth,
                         durability=ri.POSITION_QOS.durability,
                         reliability=(ReliabilityPolicy.BEST_EFFORT if self.values["position_qos"] == "best_effort"
                                      else ReliabilityPolicy.RELIABLE))
        events = self.qos_events
        self.position_subs = [
            self.create_subscription(TargetPosition, ri.POSITION_TOPIC, self.on_position, qos,
                                     event_callbacks=events.subscription(ri.POSITION_TOPIC,
                                                                         message_lost=self.on_message_lost)),
            self.create_subscription(PointStamped, ri.POINT_TOPIC, self.on_point, qos,
                                     event_callbacks=events.subscription(ri.POINT_TOPIC,
                                                                         message_lost=self.on_message_lost))]

    def create_field_publishers(self, positions: bool) -> None:
        """The classifier's markers (a grid problem), the position steps (position mode) and the UAV's
        goal (wildlife)."""
        self.marker_ids, self.next_marker_id = {}, 0
        self.markers_pub = self.steps_pub = self.goal_pub = None
        if self.georeference is None:
            return
        self.markers_pub = self.create_lifecycle_publisher(MarkerArray, ri.TARGET_MARKERS.name, ri.TARGET_MARKERS.qos)
        self.lifecycle_publishers.append(self.markers_pub)
        if positions:
            self.steps_pub = self.create_lifecycle_publisher(TargetObservation, ri.POSITION_STEPS.name,
                                                             ri.POSITION_STEPS.qos)
            self.lifecycle_publishers.append(self.steps_pub)
        if hasattr(self.loop.problem, "next_states"):  # the wildlife UAV: a flight controller's goal
            self.goal_pub = self.create_lifecycle_publisher(PoseStamped, ri.UAV_GOAL.name, ri.UAV_GOAL.qos)
            self.lifecycle_publishers.append(self.goal_pub)

    def activate(self) -> None:
        """Take observations and publish diagnostics (the lifecycle enables the publishers)."""
        self.loop.resume()
        self.active = True
        self.diagnostics_timer = self.create_timer(diagnostics.PERIOD, self.publish_diagnostics)

    def deactivate(self) -> None:
        """Ignore observations; pause the loop after the step in progress (before the publishers are
        disabled); drop the reports not yet taken, counted (the simulator re-sends what goes unanswered)."""
        self.active = False
        if self.loop is not None:
            self.loop.pause()
            self.loop.clear()
        if self.diagnostics_timer is not None:
            self.destroy_timer(self.diagnostics_timer)
            self.diagnostics_timer = None

    def cleanup(self) -> None:
        """Stop the planning thread, send what the rerun logger still buffers, release the problem."""
        self.deactivate()
        if self.jump_handle is not None:
            self.jump_handle.unregister()
            self.jump_handle = None
        if self.loop is not None:
            self.loop.stop()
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
        for subscription in self.position_subs:
            self.destroy_subscription(subscription)
        self.lifecycle_publishers, self.observation_sub, self.loop, self.position_subs = [], None, None, []

    def publish_diagnostics(self) -> None:
        """The planning status on ``/diagnostics``: counts since configure; the level from the last period
        (ERROR: a plan raised, or a namesake node is on the graph; WARN: late decisions, rejected or
        dropped reports, endpoints of incompatible QoS)."""
        loop = self.loop
        stats = loop.stats_copy()
        last, self.reported = self.reported, stats
        health = diagnostics.Health()
        period = f"in the last {diagnostics.PERIOD:g} s"
        if stats.failures > last.failures:
            health.error(f"planning failed for {stats.failures - last.failures} target(s) {period}")
        namesakes = self.namesakes()
        if namesakes:
            health.error(f"{namesakes} other node(s) named {self.get_fully_qualified_name()} on the graph: "
                         "their actions and decisions mix with these")
        late, decided = stats.deadline_misses - last.deadline_misses, stats.decisions - last.decisions
        if late:
            health.warn(f"{late} of {decided} decisions missed the {loop.deadline:g} s deadline {period}")
        if stats.rejected > last.rejected:
            health.warn(f"{stats.rejected - last.rejected} report(s) rejected {period}")
        if stats.dropped > last.dropped:
            health.warn(f"{stats.dropped - last.dropped} report(s) dropped {period}")
        if stats.mismatches > last.mismatches:
            health.warn(f"{stats.mismatches - last.mismatches} position(s) impossible under every model "
                        f"(re-synchronised) {period}")
        incompatible = sum(self.qos_events.incompatible.values())
        if incompatible:
            health.warn(f"endpoints of incompatible QoS (no message passes): {self.qos_events.describe()}")
        latencies, simulations = list(stats.latencies), list(stats.simulations)
        values = {
            "targets open": stats.open_targets, "decisions": stats.decisions, "episodes decided": stats.decided,
            "rejected reports": stats.rejected, "re-sent reports": stats.duplicates, "dropped reports": stats.dropped,
            "reports of other shards": stats.other_shard,
            "incompatible QoS endpoints": incompatible, "namesakes on the graph": namesakes,
            "deadline misses": stats.deadline_misses, "planning failures": stats.failures,
            "latency p95 (s)": float(np.percentile(latencies, 95)) if latencies else 0.0,
            "deadline (s)": loop.deadline or 0.0, "planner": loop.settings.planner,
            "samples": loop.settings.samples,
            "simulations per decision": float(np.mean(simulations)) if simulations else 0.0,
            "input": self.values["input"],
        }
        if loop.feed is not None:
            values.update({"model mismatches": stats.mismatches, "positions ignored (decided)": stats.ignored})
        self.trust.report(health, values)
        ok = (f"{decided} decisions {period}, all within the deadline" if decided else "waiting for reports")
        self.diagnostics_pub.publish(diagnostics.diagnostic_array(
            self, diagnostics.diagnostic_status(self, "planning", health, ok, values)))

    # ------------------------------------------------------------------ executor thread
    def on_observation(self, msg: TargetObservation, info: dict) -> None:
        self._take(ri.OBSERVATION_TOPIC, report_from_msg(msg), msg, info)

    def on_position(self, msg: TargetPosition, info: dict) -> None:
        """Position mode: a tracker's position."""
        self._take(ri.POSITION_TOPIC, position_from_msg(msg), msg, info)

    def on_point(self, msg: PointStamped, info: dict) -> None:
        """Position mode: a ``PointStamped`` is a position of the target ``point_target_id``."""
        self._take(ri.POINT_TOPIC, position_from_point(msg, self.values["point_target_id"]), msg, info)

    def _take(self, topic: str, report, msg, info: dict) -> None:
        """Hand a report (or position) with its arrival time to the planning loop (inactive: dropped,
        counted; messages the publisher's sequence numbers skip: counted as dropped)."""
        lost = self.input_gaps.see(topic, (info.get("publisher_gid") or {}).get("data", b""),
                                   info.get("publication_sequence_number"), info.get("source_timestamp", 0))
        if lost and self.loop is not None:
            self.loop.count_dropped(lost, "never delivered: the publisher's sequence numbers skip them")
        if self.active:
            self.loop.submit(arrival_of(report, msg, info))
        elif self.loop is not None:
            self.loop.count_dropped(1, "the classifier is inactive")

    def on_message_lost(self, info: QoSMessageLostInfo) -> None:
        self.loop.count_dropped(info.total_count_change, "the middleware lost them")

    def on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a runtime change of the dynamic parameters (the read-only ones rclpy refuses
        itself) and hand it to the planning loop, which applies it before its next decision; a
        bad value is refused with the reason."""
        specs = {spec.name: spec for spec in CLASSIFIER_SPECS}
        changed = {p.name: p.value for p in parameters if p.name in specs}
        if not changed:
            return SetParametersResult(successful=True)  # use_sim_time and the like: rclpy's own
        values = dict(self.values)
        try:
            for name, value in changed.items():
                values[name] = validated(specs[name], value)
            settings = PlannerSettings.from_parameters(values)
            problem = None
            if self.loop is not None and values["thresholds"] != self.values["thresholds"]:
                problem = load_selected_problem(values, effective_overrides(values))
        except (ParameterError, ValueError) as err:
            self.get_logger().warning(f"refused to set {', '.join(changed)}: {err}")
            return SetParametersResult(successful=False, reason=str(err))
        self.values = values
        if self.loop is not None:  # not configured: configure takes them
            self.loop.retune(settings, problem or self.loop.problem)
        self.get_logger().info("set " + ", ".join(f"{name}={_shown(values[name])}" for name in changed)
                               + ": applies from the next decision")
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ planning thread (LoopOutput)
    def action(self, update: Update, run_id: str, result: PlanResult) -> PlannedAction:
        belief, loop = update.belief, self.loop
        msg = messages.action_msg(update.target_id, run_id, belief.episode, belief.step,
                                  loop.problem.action_names[result.action], loop.settings.planner, result,
                                  self.get_clock().now().to_msg())
        self.trust.publish(self.action_pub, msg)
        if self.goal_pub is not None:
            self.publish_uav_goal(update.target_id, result.action, msg.header.stamp)
        return msg

    def publish_uav_goal(self, target_id: str, action: int, stamp) -> None:
        """Wildlife: the cell the UAV's move leads to (its centre in ``map_frame``), for a flight controller."""
        problem, session = self.loop.problem, self.loop.tracker.sessions[target_id]
        cell = problem.sensor_cell(int(problem.next_states(np.array([session.node.state]), action)[0]))
        goal = PoseStamped()
        goal.header.stamp, goal.header.frame_id = stamp, self.values["map_frame"]
        goal.pose.position.x, goal.pose.position.y = self.georeference.centre(cell)
        goal.pose.orientation.w = 1.0
        self.goal_pub.publish(goal)

    def position_step(self, arrival: Arrival) -> TargetObservation:
        """Position mode: the step report an accepted position made, for the recorder, replay and view."""
        msg = messages.observation_msg(arrival.report, self.get_clock().now().to_msg())
        self.trust.publish(self.steps_pub, msg)
        return msg

    def publish_target_markers(self, arrival: Arrival, update: Update, stamp) -> None:
        """The target at its position (position mode: as measured; else its cell's centre, in wildlife the
        UAV's), coloured by its belief and labelled; deleted when its episode ends."""
        target_id, belief = update.target_id, update.belief
        if self.markers_pub is None or belief is None or update.status == BeliefStatus.REJECTED:
            return
        frame = self.values["map_frame"]
        if update.decision is not None or update.status == BeliefStatus.TERMINAL:
            marker_id = self.marker_ids.pop(target_id, None)
            if marker_id is not None:
                self.markers_pub.publish(markers.deleted_target_markers(marker_id, frame, stamp))
            return
        if arrival.position is not None:
            where = arrival.position.x, arrival.position.y
        else:
            state = self.loop.tracker.sessions[target_id].node.state
            cells = self.loop.problem.target_cells(state) if arrival.report.row >= 0 else ()
            where = self.georeference.centre(cells[0] if len(cells) == 1 else self.loop.problem.sensor_cell(state))
        if target_id not in self.marker_ids:
            self.marker_ids[target_id], self.next_marker_id = self.next_marker_id, self.next_marker_id + 1
        self.markers_pub.publish(markers.target_markers(target_id, self.marker_ids[target_id], where,
                                                        belief.marginals, belief.values,
                                                        self.georeference.resolution, frame, stamp))

    def belief(self, arrival: Arrival, update: Update) -> Belief:
        stamp = self.get_clock().now().to_msg()
        msg = (messages.rejection_msg(arrival.report, update.detail, stamp) if update.belief is None
               else messages.belief_msg(update.belief, stamp))
        self.trust.publish(self.belief_pub, msg)
        self.publish_target_markers(arrival, update, stamp)
        return msg

    def decision(self, decision: Decision) -> ClassificationDecision:
        msg = messages.decision_msg(decision, self.get_clock().now().to_msg())
        self.trust.publish(self.decision_pub, msg)
        marker_id = self.marker_ids.pop(decision.target_id, None)  # an expired or superseded session
        if marker_id is not None:
            self.markers_pub.publish(markers.deleted_target_markers(marker_id, self.values["map_frame"],
                                                                    msg.header.stamp))
        return msg

    def answered(self, arrival: Arrival, published: list) -> None:
        """Log the observation (at its arrival time) and what was published for it to rerun."""
        if self.rerun_logger is None:
            return
        try:
            self.rerun_logger.log(arrival.msg, arrival.received_ns)
            for msg in published:
                self.rerun_logger.log(msg)
        except Exception as err:  # noqa: BLE001 - visualisation must never stop the classifier
            self.get_logger().error(f"rerun logging failed: {err}", throttle_duration_sec=10.0)

    def log(self, level: str, text: str, throttle: float = 0.0) -> None:
        # rclpy fixes a call site's severity and features at its first call: one call site each
        logger = self.get_logger()
        if throttle:
            logger.warning(text, throttle_duration_sec=throttle)
        elif level == "error":
            logger.error(text)
        elif level == "warning":
            logger.warning(text)
        else:
            logger.info(text)

    def destroy_node(self) -> None:
        """Release what configure built, then destroy the node."""
        self.cleanup()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros classifier [--ros-args ...]``."""
    return run_node(ClassifierNode, NODE_NAME, __doc__, CLASSIFIER_SPECS + LIFECYCLE_SPECS + TRUST_SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
