"""Simulator node: plays one scenario's targets from their true models.

Publishes each target's report on ``activeclass/observation`` (topic names are relative:
``/activeclass/...`` in the root namespace) and its true model on the latched
``activeclass/ground_truth``; applies the actions of ``activeclass/action``.  In ``lockstep``
mode (default) a target moves one step per action received; in ``timer`` mode every
``step_period`` seconds, with ``default_action`` when no action for the current step arrived in
time.  A target stops when the world ends its episode or its decision arrives on
``activeclass/decision``.  ``activeclass/reset_episode`` starts a new episode; with
``auto_episodes > 0`` the node also starts that many by itself, one after the other (each
once every target of the previous one is decided).  The step-0 reports of an episode go out
once a classifier is connected.  On a grid it also publishes RViz/Foxglove markers
(:mod:`~activeclass_ros.nodes.markers`: the latched map, each report's target coloured by the
classifier's belief); while active its health goes to ``/diagnostics``.  A managed node
(:class:`SimulatorNode`).

Liveness (``docs/ros.md``, "Protocol"): every report carries this process's ``run_id``, drawn
at start, so a classifier recognises a restarted simulator; actions and decisions of other runs
are ignored.  A target whose decision has not arrived gets its last report again every
``resend_timeout`` seconds without an answer, so a lost message or a restarted classifier (which
answers ``ABORTED`` for an episode it never saw start) cannot stall the loop.  The episode logic
is :class:`~activeclass_ros.online.simulation.Simulation`; parameters:
``config/params/simulator.yaml``.
"""

from __future__ import annotations

if __name__ == "__main__":  # a signal during the imports below is a clean stop too
    from . import stop_quietly_on_signals
    stop_quietly_on_signals()

import sys
import uuid

from rclpy.event_handler import QoSMessageLostInfo
from rclpy.parameter import Parameter
from rclpy.timer import Timer

from activeclass_msgs.msg import Belief, ClassificationDecision, GroundTruth, PlannedAction, TargetObservation
from activeclass_msgs.srv import ResetEpisode
from diagnostic_msgs.msg import DiagnosticArray
from visualization_msgs.msg import MarkerArray

from . import ros_interface as ri
from ..online.reports import TargetReport
from ..online.resend import ResendClock
from ..online.sequence_gaps import SequenceGaps
from ..online.simulation import RejectedAction, Simulation
from . import diagnostics, markers, messages
from .clock_jumps import watch_clock
from .qos_events import QosEvents
from ..viz.scene import grid_scene
from .entry import run_node
from .lifecycle import LIFECYCLE_SPECS, ManagedNode
from .params import PROBLEM_SPECS, ParameterError, Spec, declare, load_selected_problem
from .trust import TRUST_SPECS, NodeTrust

NODE_NAME = "simulator"
#: Seconds between checks for a connected classifier (and for starting automatic episodes).
POLL_PERIOD = 0.02

SIMULATOR_SPECS = PROBLEM_SPECS + (
    Spec("target_ids", Parameter.Type.STRING_ARRAY, "ids of the simulated targets; empty: t0 .. t<n_targets-1>"),
    Spec("n_targets", 1, "number of targets when target_ids is empty", low=1, high=1000),
    Spec("true_model", "", "true model of every target; empty: drawn from the prior per target and episode"),
    Spec("seed", 0, "random seed of the targets' motion and model draws", low=0, high=2**31 - 1),
    Spec("mode", "lockstep", "lockstep: one step per action; timer: one step per step_period",
         choices=("lockstep", "timer")),
    Spec("step_period", 0.5, "seconds per step in timer mode", low=0.001, high=3600.0),
    Spec("default_action", "", "action applied in timer mode when none arrived in time; empty: the first action"),
    Spec("max_steps", 0, "the world ends an episode after this many steps; 0: the scenario's H", low=0, high=10**6),
    Spec("auto_episodes", 0, "episodes started without the reset service, one after the other; 0: none",
         low=0, high=10**9),
    Spec("min_subscribers", 1, "observation subscribers (classifier, recorder, ...) to wait for before an "
         "episode's first reports go out", low=1, high=1000),
    Spec("resend_timeout", 2.0, "seconds without an action or decision after which a target's last report is "
         "sent again; 0: never", low=0.0, high=3600.0),
)


class SimulatorNode(ManagedNode):
    """Adapter: action / decision / reset messages -> :class:`Simulation` -> observation messages.

    A managed node (:mod:`activeclass_ros.nodes.lifecycle`): *configure* loads the problem and
    the targets and creates the publishers and the reset service; *activate* subscribes to
    actions and decisions and starts the timers (episodes, re-sends, timer-mode steps); while not
    active a reset is refused.  *deactivate* stops the timers and subscriptions (the open
    episodes wait); *cleanup* and *shutdown* release everything configure built.
    """

    def __init__(self, **node_options):
        super().__init__(NODE_NAME, **node_options)
        self.sim: Simulation | None = None  # configured
        self.active_entities: list = []  # subscriptions and timers while active
        self.values = declare(self, SIMULATOR_SPECS + LIFECYCLE_SPECS + TRUST_SPECS)
        self.run_id = uuid.uuid4().hex[:12]
        self.qos_events = QosEvents(self)
        self.input_gaps = SequenceGaps()  # actions the middleware never delivered
        # stamps follow the clock; the classifier ends what a jump leaves open (its own watch)
        self.jump_handle = watch_clock(self, self.on_clock_jump, None)
        if self.values["autostart"]:
            self.autostart()

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        values = self.values
        self.trust = NodeTrust(self, values)
        problem = load_selected_problem(values)
        target_ids = values["target_ids"] or tuple(f"t{k}" for k in range(values["n_targets"]))
        default = values["default_action"] or problem.action_names[0]
        if default not in problem.action_names:
            raise ParameterError(f"parameter default_action: {default!r} is not one of {', '.join(problem.action_names)}")
        try:
            self.sim = Simulation(problem, target_ids, values["max_steps"] or problem.horizon,
                                  values["seed"], values["true_model"], self.run_id)
        except ValueError as err:
            raise ParameterError(f"parameters target_ids/true_model: {err}") from None
        self.default_action = problem.action_names.index(default)
        self.auto_episodes_left = values["auto_episodes"]
        self.min_subscribers = values["min_subscribers"]
        self.unsent: list[TargetReport] = []  # step-0 reports waiting for a classifier
        self.resend = ResendClock(values["resend_timeout"])
        self.sent = self.ignored = self.episodes_started = 0  # reports published, actions ignored
        self.reported = (0, 0)  # (re-sent, ignored) at the last diagnostics
        self.lockstep = values["mode"] == "lockstep"
        self.observation_pub = self.create_lifecycle_publisher(TargetObservation, ri.OBSERVATION_TOPIC,
                                                               ri.OBSERVATION_QOS)
        self.truth_pub = self.create_lifecycle_publisher(GroundTruth, ri.GROUND_TRUTH_TOPIC, ri.GROUND_TRUTH_QOS)
        self.reset_service = self.create_service(ResetEpisode, ri.RESET_EPISODE_SERVICE, self.on_reset)
        self.diagnostics_pub = self.create_lifecycle_publisher(DiagnosticArray, ri.DIAGNOSTICS.name, ri.DIAGNOSTICS.qos)
        self.scene = grid_scene(problem)  # None: no markers (medical)
        self.marker_index = {target_id: k for k, target_id in enumerate(target_ids)}
        self.beliefs: dict[str, tuple[int, tuple[float, ...]]] = {}  # target -> (episode, marginals) heard
        self.goal_values = tuple(problem.goal_values)
        if self.scene is not None:
            self.map_pub = self.create_lifecycle_publisher(MarkerArray, ri.MAP_MARKERS.name, ri.MAP_MARKERS.qos)
            self.scene_pub = self.create_lifecycle_publisher(MarkerArray, ri.SCENE_MARKERS.name,
                                                             ri.SCENE_MARKERS.qos)
        self.get_logger().info(f"simulating {problem.name!r} with targets {', '.join(target_ids)} "
                               f"({values['mode']}, run {self.run_id}); waiting for a reset or automatic episode")

    def activate(self) -> None:
        self.action_sub = self.trust.subscription(
            PlannedAction, ri.ACTION_TOPIC, self.on_action, ri.ACTION_QOS, with_info=True,
            event_callbacks=self.qos_events.subscription(ri.ACTION_TOPIC, message_lost=self.on_message_lost))
        self.step_timer = None if self.lockstep else self.create_timer(self.values["step_period"], self.tick)
        if self.scene is not None:
            self.map_pub.publish(markers.map_markers(self.scene, self.get_clock().now().to_msg()))
            # not authenticated: a belief only colours a marker, and the markers are not signed (a forged
            # belief can do no more than a forged marker); docs/ros.md, "Security"
            self.active_entities.append(self.create_subscription(Belief, ri.BELIEF_TOPIC, self.on_belief,
                                                                 ri.BELIEF_QOS))
        self.active_entities += [self.action_sub, self.trust.subscription(
            ClassificationDecision, ri.DECISION_TOPIC, self.on_decision, ri.DECISION_QOS),
            self.create_timer(POLL_PERIOD, self.poll), self.create_timer(diagnostics.PERIOD, self.publish_diagnostics)
        ] + ([self.step_timer] if self.step_timer else [])

    def deactivate(self) -> None:
        for entity in self.active_entities:
            if isinstance(entity, Timer):
                self.destroy_timer(entity)
            else:
                self.destroy_subscription(entity)
        self.active_entities = []

    def cleanup(self) -> None:
        self.deactivate()
        if self.sim is not None:
            self.destroy_service(self.reset_service)
            self.destroy_lifecycle_publisher(self.observation_pub)
            self.destroy_lifecycle_publisher(self.truth_pub)
            self.destroy_lifecycle_publisher(self.diagnostics_pub)
            if self.scene is not None:
                self.destroy_lifecycle_publisher(self.map_pub)
                self.destroy_lifecycle_publisher(self.scene_pub)
            self.sim = None

    # ------------------------------------------------------------------ episodes
    def start_episode(self, episode: int = 0, seed: int = -1, true_model: str = "") -> int:
        reports = self.sim.start_episode(episode, seed, true_model)
        self.resend.clear()
        stamp = self.get_clock().now().to_msg()
        for truth in self.sim.ground_truth():
            self.trust.publish(self.truth_pub, messages.ground_truth_msg(truth.target_id, truth.episode,
                                                                         truth.model_name, truth.attributes, stamp))
        self.unsent = reports
        self.episodes_started += 1
        self.get_logger().info(f"episode {self.sim.episode} started")
        self.poll()
        return self.sim.episode

    def classifier_connected(self) -> bool:
        return (self.observation_pub.get_subscription_count() >= self.min_subscribers
                and self.action_sub.get_publisher_count() > 0)

    def poll(self) -> None:
        """Send waiting step-0 reports once a classifier listens; re-send unanswered reports (all of
        them when a classifier joined); start automatic episodes."""
        joined = self.resend.listeners(self.action_sub.get_publisher_count())
        if self.unsent and self.classifier_connected():
            reports, self.unsent, joined = self.unsent, [], False
            for report in reports:
                self.publish(report)
            if self.step_timer is not None:
                self.step_timer.reset()  # a full step_period for the first action
        if not self.unsent:
            self.resend_unanswered(joined)
        if not self.unsent and not self.sim.undecided and self.auto_episodes_left > 0:
            self.auto_episodes_left -= 1
            self.start_episode()

    def on_reset(self, request: ResetEpisode.Request, response: ResetEpisode.Response) -> ResetEpisode.Response:
        if not self.active_entities:
            response.success, response.message = False, "the simulator is not active (lifecycle state inactive)"
            return response
        try:
            response.episode = self.start_episode(request.episode, request.seed, request.true_model)
            response.success, response.message = True, f"episode {response.episode} started"
        except ValueError as err:
            self.get_logger().warning(f"reset refused: {err}")
            response.success, response.message, response.episode = False, str(err), max(self.sim.episode, 0)
        return response

    def resend_unanswered(self, joined: bool = False) -> None:
        """Publish again the last report of every undecided target unanswered for ``resend_timeout``
        (of every one when a classifier ``joined``)."""
        late = self.resend.due(self.sim.undecided, everyone=joined)
        for target_id in late:
            self.publish(self.sim.last_reports[target_id])
        if late:
            why = "a classifier joined" if joined else f"no answer for {self.resend.timeout:g} s"
            self.get_logger().warning(f"{why}: re-sent the last report of {len(late)} target(s) "
                                      f"({self.resend.resent} re-sent in all)", throttle_duration_sec=5.0)

    def on_clock_jump(self, seconds: float, new_source: str) -> None:
        self.get_logger().warning(
            (f"the clock changed to {new_source}" if new_source else f"the clock jumped {seconds:+.1f} s")
            + ": report stamps follow it; a classifier on this clock ends the open episodes ABORTED")

    def on_message_lost(self, info: QoSMessageLostInfo) -> None:
        self.get_logger().warning(f"{info.total_count_change} action(s) lost by the middleware "
                                  f"({info.total_count} in all); unanswered reports are re-sent")

    # ------------------------------------------------------------------ steps
    def on_action(self, msg: PlannedAction, info: dict) -> None:
        lost = self.input_gaps.see(ri.ACTION_TOPIC, (info.get("publisher_gid") or {}).get("data", b""),
                                   info.get("publication_sequence_number"), info.get("source_timestamp", 0))
        if lost:
            self.get_logger().warning(f"{lost} action(s) never delivered (the publisher's sequence numbers skip "
                                      f"them; {self.input_gaps.lost} in all); unanswered reports are re-sent",
                                      throttle_duration_sec=1.0)
        try:
            action = self.sim.check_action(msg.target_id, msg.episode, msg.step, msg.action, msg.run_id)
        except RejectedAction as err:
            self.ignored += 1
            self.get_logger().warning(f"ignored action: {err}", throttle_duration_sec=1.0)
            return
        self.resend.touch(msg.target_id)  # answered (timer mode: until the next tick)
        if self.lockstep:
            self.publish(self.sim.step(msg.target_id, action))
        else:
            self.sim.queue(msg.target_id, msg.step, action)

    def tick(self) -> None:
        """Timer mode: step every active target with its queued or the default action."""
        if not self.unsent:
            for report in self.sim.step_all(self.default_action):
                self.publish(report)

    def on_decision(self, msg: ClassificationDecision) -> None:
        if msg.run_id != self.run_id:
            return  # of another run (latched from before this simulator started)
        if self.sim.end_target(msg.target_id, msg.episode):
            self.resend.forget(msg.target_id)
            self.get_logger().info(f"target {msg.target_id!r} episode {msg.episode}: {msg.outcome_name} {msg.value}"
                                   + (f" ({msg.detail})" if msg.detail else ""))

    def publish_diagnostics(self) -> None:
        """The episodes' status on ``/diagnostics``: WARN while reports wait for a classifier, or when
        reports had to be re-sent or actions were ignored in the last period."""
        health = diagnostics.Health()
        period = f"in the last {diagnostics.PERIOD:g} s"
        if self.unsent:
            health.warn(f"{len(self.unsent)} step-0 report(s) wait for a classifier (min_subscribers "
                        f"{self.min_subscribers})")
        resent, ignored = self.resend.resent - self.reported[0], self.ignored - self.reported[1]
        self.reported = (self.resend.resent, self.ignored)
        if resent:
            health.warn(f"{resent} report(s) re-sent {period}: no answer within {self.resend.timeout:g} s")
        if ignored:
            health.warn(f"{ignored} action(s) ignored {period}")
        namesakes = self.namesakes()
        if namesakes:
            health.error(f"{namesakes} other node(s) named {self.get_fully_qualified_name()} on the graph: "
                         "their reports mix with these")
        if self.qos_events.incompatible:
            health.warn(f"endpoints of incompatible QoS (no message passes): {self.qos_events.describe()}")
        values = {"episode": self.sim.episode, "episodes started": self.episodes_started,
                  "targets undecided": len(self.sim.undecided), "reports sent": self.sent,
                  "reports re-sent": self.resend.resent, "actions ignored": self.ignored,
                  "actions lost": self.input_gaps.lost,
                  "automatic episodes left": self.auto_episodes_left, "run": self.run_id}
        self.trust.report(health, values)
        ok = f"{len(self.sim.undecided)} target(s) in play" if self.sim.undecided else "waiting for an episode"
        self.diagnostics_pub.publish(diagnostics.diagnostic_array(
            self, diagnostics.diagnostic_status(self, "episodes", health, ok, values)))

    def on_belief(self, msg: Belief) -> None:
        """Keep each target's latest belief for the colour of its marker."""
        if msg.marginals and msg.status != Belief.STATUS_REJECTED:
            self.beliefs[msg.target_id] = (msg.episode, tuple(msg.marginals))

    def publish(self, report: TargetReport) -> None:
        """The report on the observation topic, then its scene markers (grid problems)."""
        self.sent += 1
        self.resend.touch(report.target_id)
        stamp = self.get_clock().now().to_msg()
        self.trust.publish(self.observation_pub, messages.observation_msg(report, stamp))
        if self.scene is not None:
            episode, marginals = self.beliefs.get(report.target_id, (None, None))
            self.scene_pub.publish(markers.scene_markers(report, self.marker_index.get(report.target_id, 0),
                                                         marginals if episode == report.episode else None,
                                                         self.goal_values, stamp))


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros simulator [--ros-args ...]``."""
    return run_node(SimulatorNode, NODE_NAME, __doc__, SIMULATOR_SPECS + LIFECYCLE_SPECS + TRUST_SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
