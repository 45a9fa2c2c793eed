"""Convert a bag to a rerun recording: ``activeclass view``.

The problem (and so the map) is rebuilt from the bag's run metadata; every activeclass
message is logged at its recorded log time through :class:`~.rerun_log.RerunLog`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from ..bag.reader import Bag
from ..bag.scenario import rebuild_problem
from ..online.interface import OBSERVATION_TYPE
from ..core.problem import ClassificationProblem
from .blueprint import activeclass_blueprint
from .rerun_log import RerunLog

APPLICATION_ID = "activeclass"


@dataclass(frozen=True)
class Conversion:
    """What :func:`log_bag` logged."""

    messages: int
    targets: int
    has_map: bool


def new_recording(bag: Bag) -> rr.RecordingStream:
    """A recording stream named after the bag (not the global one)."""
    return rr.RecordingStream(APPLICATION_ID, recording_id=f"{bag.path.stem}-{bag.run.created}")


def viewable_problem(bag: Bag) -> ClassificationProblem:
    """The recorded problem; :class:`~activeclass_ros.bag.BagError` if the bag cannot be shown."""
    bag.require([OBSERVATION_TYPE], "view")
    return rebuild_problem(bag.run)


def log_bag(bag: Bag, recording: rr.RecordingStream, problem: ClassificationProblem | None = None) -> Conversion:
    """Log the blueprint and every message of ``bag`` to ``recording``."""
    problem = problem or viewable_problem(bag)
    log = RerunLog(problem, recording)
    logged = 0
    for message in sorted(bag.messages, key=lambda m: m.log_time):
        if message.channel.type_name in log.handlers:
            log.add(message.channel.type_name, bag.decode(message), message.log_time)
            logged += 1
    recording.send_blueprint(activeclass_blueprint(log.scene, problem.task.attribute, len(problem.goal_values),
                                                   len(log.target_ids)))
    log.send()
    return Conversion(logged, len(log.target_ids), log.scene is not None)


def bag_to_rrd(bag: Bag, rrd_path: str | Path) -> Conversion:
    """Write the recording of ``bag`` to an ``.rrd`` file."""
    recording = new_recording(bag)
    recording.save(str(rrd_path))
    try:
        return log_bag(bag, recording)
    finally:
        recording.flush()
        recording.disconnect()
