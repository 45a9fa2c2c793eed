"""Labelled tracks from a recorded bag, for ``activeclass fit`` (:mod:`activeclass_ros.core.fitting`).

A track is one target's episode in one simulator run: its observations
(``TargetObservation``: ``state`` at ``step``; ``last_action``, the action applied to reach it,
is the action of the step before) labelled with the episode's ``GroundTruth.model_name``.
Observations the simulator sent again for the same step (it re-sends while the classifier is
silent) count once.  An episode without ground truth, or with only its step-0 observation,
has no labelled transition: it is skipped and counted, as is what the bag lost to damage.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.fitting import TrackBuilder
from ..online.interface import GROUND_TRUTH_TYPE, OBSERVATION_TYPE
from .errors import BagError
from .reader import Bag


@dataclass(frozen=True)
class BagTracks:
    """What :func:`add_bag_tracks` took from one bag, and what it left out."""

    tracks: int
    transitions: int
    without_ground_truth: int  # episodes skipped: no GroundTruth message
    single_observation: int    # episodes skipped: only one step observed
    repeated: int              # observations sent again for the same step, counted once
    damage: str                # what the bag lost to damage ("" when nothing)


def add_bag_tracks(bag: Bag, builder: TrackBuilder) -> BagTracks:
    """Feed the bag's labelled tracks to ``builder`` (rows in step order, one per step)."""
    bag.require([OBSERVATION_TYPE, GROUND_TRUTH_TYPE], "fit")
    truth: dict[tuple[str, int], str] = {}
    episodes: dict[tuple[str, str, int], dict[int, tuple[str, str]]] = {}  # -> step -> (state, last_action)
    repeated = 0
    for message in bag.messages(OBSERVATION_TYPE, GROUND_TRUTH_TYPE):
        m = bag.decode(message)
        if message.channel.type_name == GROUND_TRUTH_TYPE:
            known = truth.setdefault((m.target_id, m.episode), m.model_name)
            if known != m.model_name:
                raise BagError(f"{bag.path}: target {m.target_id!r} episode {m.episode} has two ground truths, "
                               f"{known!r} and {m.model_name!r}")
            continue
        steps = episodes.setdefault((m.run_id, m.target_id, m.episode), {})
        row = (m.state, m.last_action)
        if m.step in steps:
            if steps[m.step] != row:
                raise BagError(f"{bag.path}: target {m.target_id!r} episode {m.episode} step {m.step} observed twice, "
                               f"in {steps[m.step][0]!r} and in {m.state!r}")
            repeated += 1
            continue
        steps[m.step] = row
    tracks = transitions = without_truth = single = 0
    for (run_id, target_id, episode), steps in episodes.items():
        label = truth.get((target_id, episode))
        if label is None:
            without_truth += 1
            continue
        if len(steps) == 1:
            single += 1
            continue
        order = sorted(steps)
        track_id = f"{target_id} episode {episode}" + (f" run {run_id}" if run_id else "")
        for k, step in enumerate(order):
            action = steps[order[k + 1]][1] if k + 1 < len(order) else ""
            builder.add(f"{bag.path}: target {target_id!r} episode {episode} step {step}", str(bag.path),
                        track_id, label, step, steps[step][0], action)
        tracks += 1
        transitions += len(order) - 1
    return BagTracks(tracks, transitions, without_truth, single, repeated, bag.damage)
