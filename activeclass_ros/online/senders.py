"""Who may send what on the activeclass topics: the identities a receiver with a keystore accepts.

Patterns match keystore identities (``fnmatch``: ``sensor*`` is ``sensor``, ``sensor_uav2``, ...):
reports come from simulators and sensors, ground truth from simulators, actions, beliefs and
decisions from classifiers; the bag player may republish any of them (it re-signs only what it
verified in the bag, ``docs/ros.md``, "Security").  The recorder publishes nothing on them.
"""

from __future__ import annotations

from .interface import (ACTION_TYPE, BELIEF_TYPE, DECISION_TYPE, GROUND_TRUTH_TYPE, OBSERVATION_TYPE,
                        POSITION_STEPS_TOPIC)

_CLASSIFIERS = ("classifier*", "bag_player*")

#: ROS type name -> the identity patterns allowed to send it.
ALLOWED_SENDERS: dict[str, tuple[str, ...]] = {
    OBSERVATION_TYPE: ("simulator*", "sensor*", "bag_player*"),
    GROUND_TRUTH_TYPE: ("simulator*", "bag_player*"),
    ACTION_TYPE: _CLASSIFIERS,
    BELIEF_TYPE: _CLASSIFIERS,
    DECISION_TYPE: _CLASSIFIERS,
}

#: Topics whose senders are not those of their type: in position mode the classifier publishes the
#: step each accepted position made as a ``TargetObservation`` (a record for the recorder and the
#: bag tools; no node takes it as input).
TOPIC_SENDERS: dict[str, dict[str, tuple[str, ...]]] = {
    POSITION_STEPS_TOPIC: {OBSERVATION_TYPE: _CLASSIFIERS},
}


def senders_on(topic: str) -> dict[str, tuple[str, ...]]:
    """The allowed senders by type on ``topic`` (a resolved or relative name)."""
    for name, allowed in TOPIC_SENDERS.items():
        if topic == name or topic.endswith("/" + name):
            return allowed
    return ALLOWED_SENDERS
