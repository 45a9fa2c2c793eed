"""Conversions between ``activeclass_msgs`` messages and the plain values of the core.

Message -> report is ROS-free and lives in :mod:`activeclass_ros.online.reports` (the offline replay
uses it too).
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point

from activeclass_msgs.msg import (Belief, ClassificationDecision, GroundTruth, PlannedAction,
                                  TargetObservation, TypeDetection)

from ..core.outcome import Outcome
from ..core.planner import PlanResult
from ..online.reports import TargetReport
from ..online.tracking import BeliefSnapshot, Decision

FRAME_ID = "map"

#: :class:`~activeclass_ros.core.outcome.Outcome` <-> the ``outcome`` constants of
#: ``ClassificationDecision``: the one place the two encodings meet.  ``MODEL_MISMATCH`` (position
#: mode) has no constant of its own: a new constant would change the message's definition, and bags
#: recorded with the old one would no longer be read; it travels as ``ABORTED`` (the episode was cut
#: short) with ``outcome_name`` ``MODEL_MISMATCH``, which :func:`decision_outcome` reads first.
DECISION_OUTCOMES = {
    Outcome.CLASSIFIED: ClassificationDecision.CLASSIFIED,
    Outcome.UNSAFE: ClassificationDecision.UNSAFE,
    Outcome.COST_EXHAUSTED: ClassificationDecision.COST_EXHAUSTED,
    Outcome.HORIZON_REACHED: ClassificationDecision.HORIZON_REACHED,
    Outcome.ABORTED: ClassificationDecision.ABORTED,
    Outcome.MODEL_MISMATCH: ClassificationDecision.ABORTED,
}
_OUTCOMES_BY_CONSTANT = {constant: outcome for outcome, constant in DECISION_OUTCOMES.items()
                         if outcome != Outcome.MODEL_MISMATCH}


def decision_outcome(msg: ClassificationDecision) -> Outcome:
    """The :class:`Outcome` a decision message carries: its ``outcome_name`` where that names one
    that the constant stands for (``MODEL_MISMATCH`` under ``ABORTED``), else the constant's."""
    named = Outcome.__members__.get(msg.outcome_name)
    return named if named is not None and DECISION_OUTCOMES.get(named) == msg.outcome else _OUTCOMES_BY_CONSTANT[msg.outcome]


def seconds(stamp: Time) -> float:
    """A header stamp in seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def _point(p: tuple[float, float, float]) -> Point:
    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def observation_msg(report: TargetReport, stamp: Time) -> TargetObservation:
    msg = TargetObservation(
        target_id=report.target_id, scenario=report.scenario, run_id=report.run_id, episode=report.episode,
        step=report.step, state=report.state, row=report.row, col=report.col, position=_point(report.position),
        sensor_position=_point(report.sensor_position), observation=report.observation,
        last_action=report.last_action, terminal=report.terminal)
    msg.detections = [TypeDetection(animal_id=d.animal_id, observed_type=d.observed_type, distance=float(d.distance),
                                    line_of_sight=d.line_of_sight, position=_point(d.position))
                      for d in report.detections]
    for part in (msg, *msg.detections):
        part.header.stamp, part.header.frame_id = stamp, FRAME_ID
    return msg


def belief_msg(belief: BeliefSnapshot, stamp: Time) -> Belief:
    msg = Belief(
        target_id=belief.target_id, episode=belief.episode, step=belief.step,
        model_names=list(belief.model_names), probabilities=list(belief.probabilities),
        attribute=belief.attribute, values=list(belief.values), marginals=list(belief.marginals),
        thresholds=list(belief.thresholds), accumulated_cost=belief.cost, cost_bound=belief.cost_bound,
        horizon=belief.horizon, status=belief.status.value, status_detail=belief.detail)
    msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
    return msg


def rejection_msg(report: TargetReport, detail: str, stamp: Time) -> Belief:
    """The belief-topic status of a report for a target that has no belief yet."""
    msg = Belief(target_id=report.target_id, episode=report.episode, step=report.step,
                 status=Belief.STATUS_REJECTED, status_detail=detail)
    msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
    return msg


def action_msg(target_id: str, run_id: str, episode: int, step: int, action: str, planner: str,
               result: PlanResult, stamp: Time) -> PlannedAction:
    msg = PlannedAction(target_id=target_id, run_id=run_id, episode=episode, step=step, action=action,
                        planner=planner, value_estimate=float(result.value),
                        simulations=int(result.simulations), planning_time=float(result.seconds))
    msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
    return msg


def decision_msg(decision: Decision, stamp: Time) -> ClassificationDecision:
    msg = ClassificationDecision(
        target_id=decision.target_id, run_id=decision.run_id, episode=decision.episode,
        attribute=decision.attribute, value=decision.value, confidence=float(decision.confidence),
        steps=decision.steps, cost=float(decision.cost), outcome=DECISION_OUTCOMES[decision.outcome],
        outcome_name=decision.outcome.name, detail=decision.detail)
    msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
    return msg


def ground_truth_msg(target_id: str, episode: int, model_name: str, attributes: dict[str, str],
                     stamp: Time) -> GroundTruth:
    msg = GroundTruth(target_id=target_id, episode=episode, model_name=model_name,
                      attribute_names=list(attributes), attribute_values=list(attributes.values()))
    msg.header.stamp, msg.header.frame_id = stamp, FRAME_ID
    return msg
