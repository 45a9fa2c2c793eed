"""Run metadata: what produced a recording, stored in the bag as an MCAP metadata record.

A bag is self-describing: the record ``activeclass_run`` holds the scenario name, its full
configuration (YAML text, ``--set`` overrides applied), the model, the planner and its
parameters, the seed and the package version, so ``activeclass replay`` and ``activeclass
view`` rebuild the problem (and its map) from the bag alone.  MCAP metadata values are
strings; structured values are JSON.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from .errors import BagError

#: Name of the MCAP metadata record holding a :class:`RunMetadata`.
RUN_RECORD = "activeclass_run"
#: Layout of the run record and topics this package reads and writes; bump on a breaking change.
BAG_FORMAT = "activeclass-bag/1"
ROS_DISTRO = "kilted"
#: The metadata record rosbag2 writes (``ROS_DISTRO``), which ``ros2 bag`` tools look for.
ROSBAG2_RECORD = "rosbag2"
_JSON_FIELDS = ("overrides", "parameters")
#: Name of the MCAP metadata record of what the recorder knows it missed (the publishers'
#: sequence numbers skipped, :mod:`activeclass_ros.online.sequence_gaps`), written when it
#: finishes: ``lost`` (total) and, per topic with a gap, a one-line account.
GAPS_RECORD = "activeclass_recording_gaps"


def gaps_record(gaps) -> dict[str, str]:
    """The :data:`GAPS_RECORD` of a :class:`~activeclass_ros.online.sequence_gaps.SequenceGaps`."""
    return {"lost": str(gaps.lost), **{topic: g.describe() for topic, g in gaps.topics.items()}}


def recorded_gaps(metadata: dict[str, dict[str, str]]) -> str:
    """What a bag's :data:`GAPS_RECORD` says was lost, in one line (empty: nothing, or no record)."""
    record = metadata.get(GAPS_RECORD) or {}
    if record.get("lost", "0") == "0":
        return ""
    return f"{record['lost']} message(s) never recorded (" + "; ".join(
        f"{topic}: {line}" for topic, line in sorted(record.items()) if topic != "lost") + ")"


def ros_distro() -> str:
    """``$ROS_DISTRO`` of a sourced ROS install, else the distribution of the ROS wheels this uses."""
    return os.environ.get("ROS_DISTRO") or ROS_DISTRO


def package_version() -> str:
    try:
        return version("activeclass_ros")
    except PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True)
class RunMetadata:
    """What a recording is a recording of."""

    scenario: str                      # scenario name (or model file) given to load_problem
    scenario_config: str               # YAML text of its configuration, overrides applied
    overrides: dict[str, Any] = field(default_factory=dict)   # the --set overrides, for the record
    model: str = ""                    # problem.name
    planner: str = ""
    seed: int = 0
    parameters: dict[str, Any] = field(default_factory=dict)  # samples, time_limit, episodes, ...
    package_version: str = field(default_factory=package_version)
    ros_distro: str = field(default_factory=ros_distro)
    created: str = field(default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds"))
    bag_format: str = BAG_FORMAT

    def to_record(self) -> dict[str, str]:
        """The MCAP metadata map (string values)."""
        out = {}
        for key, value in asdict(self).items():
            out[key] = json.dumps(value, sort_keys=True) if key in _JSON_FIELDS else str(value)
        return out

    @staticmethod
    def from_record(record: dict[str, str], where: str) -> "RunMetadata":
        """Parse the record of a bag; raises :class:`BagError` naming ``where`` and the problem."""
        found = record.get("bag_format", "")
        if found != BAG_FORMAT:
            raise BagError(f"{where}: recorded in bag format {found or 'unknown'!r} by activeclass_ros "
                           f"{record.get('package_version', '?')}; this activeclass_ros {package_version()} "
                           f"reads {BAG_FORMAT!r} (re-record it, or use that version)")
        missing = [f.name for f in fields(RunMetadata) if f.name not in record]
        if missing:
            raise BagError(f"{where}: run metadata lacks {', '.join(missing)}")
        values: dict[str, Any] = {}
        try:
            for f in fields(RunMetadata):
                raw = record[f.name]
                values[f.name] = json.loads(raw) if f.name in _JSON_FIELDS else raw
            values["seed"] = int(values["seed"])
        except ValueError as err:
            raise BagError(f"{where}: unreadable run metadata ({err})") from None
        return RunMetadata(**values)
