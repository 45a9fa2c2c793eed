"""Offline re-classification: feed a bag's observations to the tracker, compare with the recording.

The recorded observations are played, in log-time order, through the same
:class:`~activeclass_ros.online.tracking.Tracker` (belief update, receding-horizon planner,
episode ends) as the classifier node, with the problem rebuilt from the bag's metadata and
each target's planner built from the same :class:`~activeclass_ros.core.solvers.PlannerSettings`;
no ROS is involved (the messages are decoded by rosbags, never rclpy).  Each step's replayed
belief and action, and each episode's decision, are compared with what the classifier
published at the time.
The planner is warmed up first, as the classifier node warms its own (one throw-away decision
at the root), so the first decision is planned alike.  With the recorded planner, seed and
settings the replay is identical -- up to a search the *deadline* cut short, which depends on
the machine: each step's simulations are compared with the recorded ones, and a differing
action is said to come from searches of different lengths (that step) or to follow one (a
later step: the planner's random stream and statistics differ from there); replay with
``deadline`` 0 to take the sample budget alone.  With another planner, threshold or model
setting it shows how yesterday's data would have been classified.

The observations were produced by the recorded actions, so the replayed belief follows the
recorded trajectory; a replayed action that differs is what the other planner *would* have
done.  An episode the replay decides earlier is marked decided at that step; one it has not
decided when the recorded observations end is ``UNDECIDED``.  A position-mode bag
(``docs/field.md``) replays the classifier's position steps (``activeclass/position_steps``: the
cell and the action in force of each accepted position) under the same mismatch policy.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

from ..core.solvers import PlannerSettings, load_kernels, target_planners
from ..online.reports import report_from_msg
from ..online.tracking import Tracker
from .errors import BagError
from .reader import Bag
from .scenario import rebuild_problem
from ..online.interface import ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, OBSERVATION_TYPE, POSITION_STEPS_TOPIC
from ..online.positions import DEFAULT_MISMATCH_LIMIT

#: Largest difference of a belief probability still counted as "agrees".
BELIEF_TOLERANCE = 1e-9
UNDECIDED = "UNDECIDED"


def recorded_settings(bag: Bag) -> PlannerSettings:
    """The planner settings the recorded classifier ran with (from the bag's run metadata)."""
    return PlannerSettings.from_parameters(recorded_parameters(bag))


def recorded_parameters(bag: Bag) -> dict[str, Any]:
    """The recorded classifier's parameter values, with the run's planner and seed."""
    return {**bag.run.parameters, "planner": bag.run.planner, "seed": bag.run.seed}


@dataclass(frozen=True)
class StepComparison:
    """One observation: the action and belief recorded after it, and the replayed ones."""

    target_id: str
    episode: int
    step: int
    recorded_action: str | None
    replayed_action: str | None
    belief_difference: float | None  # max |recorded - replayed| over the model probabilities
    recorded_simulations: int | None = None  # the searches' lengths (PlannedAction.simulations)
    replayed_simulations: int | None = None

    @property
    def action_agrees(self) -> bool:
        return self.recorded_action == self.replayed_action

    @property
    def cut_short(self) -> bool:
        """The recorded and the replayed search ran different numbers of simulations: a deadline
        stopped one of them at another point."""
        return (self.recorded_simulations is not None and self.replayed_simulations is not None
                and self.recorded_simulations != self.replayed_simulations)

    @property
    def belief_agrees(self) -> bool:
        return self.belief_difference is not None and self.belief_difference <= BELIEF_TOLERANCE


@dataclass(frozen=True)
class EpisodeComparison:
    """One target episode: the recorded and the replayed decision (``outcome value@steps``)."""

    target_id: str
    episode: int
    recorded: str
    replayed: str

    @property
    def agrees(self) -> bool:
        return self.recorded == self.replayed


@dataclass
class ReplayReport:
    """Where the replay agrees with the recording."""

    settings: PlannerSettings
    recorded_settings: PlannerSettings
    overrides: dict[str, Any]
    steps: list[StepComparison] = field(default_factory=list)
    episodes: list[EpisodeComparison] = field(default_factory=list)

    def counts(self) -> dict[str, Any]:
        differences = [s.belief_difference for s in self.steps if s.belief_difference is not None]
        return {
            "decisions": len(self.episodes),
            "decisions_agree": sum(e.agrees for e in self.episodes),
            "actions": len(self.steps),
            "actions_agree": sum(s.action_agrees for s in self.steps),
            "beliefs": len(differences),
            "beliefs_agree": sum(s.belief_agrees for s in self.steps),
            "max_belief_difference": max(differences, default=0.0),
            "cut_short": sum(s.cut_short for s in self.steps),
        }

    @property
    def identical(self) -> bool:
        c = self.counts()
        return (c["decisions"] == c["decisions_agree"] and c["actions"] == c["actions_agree"]
                and c["beliefs"] == c["beliefs_agree"] == c["actions"])

    def differences(self) -> list[str]:
        """One line per disagreeing episode and step, in recorded order."""
        lines = [f"{e.target_id} episode {e.episode}: recorded {e.recorded}, replay {e.replayed}"
                 for e in self.episodes if not e.agrees]
        first_cut: dict[str, StepComparison] = {}  # per target, the first search cut short
        for s in self.steps:
            where = f"{s.target_id} episode {s.episode} step {s.step}"
            if s.cut_short:
                first_cut.setdefault(s.target_id, s)
            if not s.action_agrees:
                lines.append(f"{where}: recorded action {s.recorded_action or '-'}, replay {s.replayed_action or '-'}"
                             + _why(s, first_cut.get(s.target_id)))
            if not s.belief_agrees:
                diff = "no recorded belief" if s.belief_difference is None else f"belief differs by {s.belief_difference:.3g}"
                lines.append(f"{where}: {diff}")
        return lines

    def to_json(self) -> dict[str, Any]:
        return {"settings": asdict(self.settings), "recorded_settings": asdict(self.recorded_settings),
                "overrides": self.overrides, **self.counts(), "identical": self.identical,
                "differences": self.differences()}


def recorded_mismatch_limit(bag: Bag) -> int | None:
    """A position-mode bag (it has the classifier's position steps) replays with the recorded
    classifier's ``mismatch_limit`` (``run_parameters``; the default 3 when not recorded), a report-mode
    bag without the mismatch policy (``None``)."""
    counts = bag.topic_counts()
    if not any(topic.endswith(POSITION_STEPS_TOPIC) and counts[topic] for topic in counts):
        return None
    return int(bag.run.parameters.get("mismatch_limit", DEFAULT_MISMATCH_LIMIT))


def _why(step: StepComparison, first_cut: StepComparison | None) -> str:
    """What explains a differing action: its own search cut short, or one before it."""
    if step.cut_short:
        return (f" (the deadline cut a search short: recorded after {step.recorded_simulations} simulations, "
                f"replayed after {step.replayed_simulations})")
    if first_cut is not None:
        return (f" (after the search cut short at episode {first_cut.episode} step {first_cut.step}: "
                "the planner's random stream and statistics differ from there)")
    return ""


def _decision_text(outcome: str, value: str, steps: int) -> str:
    return f"{outcome}{' ' + value if value else ''}@{steps}"


def replay_bag(bag: Bag, settings: PlannerSettings | None = None,
               overrides: dict[str, Any] | None = None) -> ReplayReport:
    """Re-classify the bag's observations with ``settings`` (default: the recorded ones)."""
    bag.require([OBSERVATION_TYPE], "replay")
    recorded = recorded_settings(bag)
    settings = settings or recorded
    problem = rebuild_problem(bag.run, overrides)
    outputs = _recorded_outputs(bag)
    load_kernels(settings, problem)  # as the classifier node does before its first target
    tracker = Tracker(problem, target_planners(settings, problem), mismatch_limit=recorded_mismatch_limit(bag))
    report = ReplayReport(settings, recorded, dict(overrides or {}))
    replayed_decisions: dict[tuple[str, int], str] = {}
    episode_order: list[tuple[str, int]] = []
    for message in bag.messages(OBSERVATION_TYPE):
        observation = report_from_msg(bag.decode(message))
        key = (observation.target_id, observation.episode)
        if key not in episode_order:
            episode_order.append(key)
        deadline = None if settings.time_limit is None else time.perf_counter() + settings.time_limit
        update = tracker.observe(observation)
        action = simulations = None
        if update.plan_next:
            result = tracker.plan(observation.target_id, deadline)
            action, simulations = problem.action_names[result.action], result.simulations
        if update.decision is not None:
            d = update.decision
            replayed_decisions[key] = _decision_text(d.outcome.name, d.value, d.steps)
        step_key = (*key, observation.step)
        recorded_belief = outputs["beliefs"].get(step_key)
        difference = None
        if recorded_belief is not None and update.belief is not None:
            replayed = update.belief.probabilities
            difference = (max(abs(a - b) for a, b in zip(recorded_belief, replayed))
                          if len(recorded_belief) == len(replayed) else math.inf)
        recorded_action = outputs["actions"].get(step_key)
        report.steps.append(StepComparison(*step_key, None if recorded_action is None else recorded_action[0], action,
                                           difference, None if recorded_action is None else recorded_action[1],
                                           simulations))
    for key in episode_order:
        report.episodes.append(EpisodeComparison(*key, outputs["decisions"].get(key, UNDECIDED),
                                                 replayed_decisions.get(key, UNDECIDED)))
    return report


def _recorded_outputs(bag: Bag) -> dict[str, dict]:
    """The classifier's published actions and beliefs per step, and decisions per episode."""
    present = {c.type_name for c in bag.channels.values()}
    bag.require_definitions([t for t in (ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE) if t in present], "replay")
    out: dict[str, dict] = {"actions": {}, "beliefs": {}, "decisions": {}}
    for message in bag.messages(ACTION_TYPE):
        m = bag.decode(message)
        out["actions"].setdefault((m.target_id, m.episode, m.step), (m.action, int(m.simulations)))
    for message in bag.messages(BELIEF_TYPE):
        m = bag.decode(message)
        if len(m.probabilities):
            out["beliefs"].setdefault((m.target_id, m.episode, m.step), tuple(map(float, m.probabilities)))
    for message in bag.messages(DECISION_TYPE):
        m = bag.decode(message)
        out["decisions"][(m.target_id, m.episode)] = _decision_text(m.outcome_name, m.value, m.steps)
    if not out["decisions"] and not out["actions"]:
        raise BagError(f"{bag.path}: has no recorded actions or decisions to compare with "
                       f"(topics: {', '.join(sorted(bag.topic_counts())) or 'none'})")
    return out
