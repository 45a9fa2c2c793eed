"""What an evaluator sees of an online run: ground truths, decisions and stamps (no ROS).

The demo's episode driver and the node tests fill an :class:`EpisodeLog` from the topics;
:meth:`EpisodeLog.summary` is the one summary of :mod:`~activeclass_ros.core.summary`, with
observation -> action latencies.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..core.episode import EpisodeResult
from ..core.outcome import Outcome
from ..core.summary import summarise


@dataclass
class TargetEpisode:
    """One target in one episode as an evaluator sees it: the decision, once it arrives."""

    attribute: str = ""
    value: str = ""
    outcome: Outcome = Outcome.TIMEOUT  # until a decision arrives
    steps: int = 0
    cost: float = 0.0


class EpisodeLog:
    """Ground truths, decisions and stamps of a run (the demo, a replayed recording).

    Target episodes are keyed ``(target_id, episode)``; stamps are seconds, keyed
    ``(target_id, episode, step)``.  :meth:`summary` is the one summary of
    :mod:`~activeclass_ros.core.summary`, with observation -> action latencies.
    """

    def __init__(self):
        self.truths: dict[tuple[str, int], dict[str, str]] = {}
        self.true_models: dict[tuple[str, int], str] = {}
        self.results: dict[tuple[str, int], TargetEpisode] = {}
        self.observed_at: dict[tuple[str, int, int], float] = {}
        self.acted_at: dict[tuple[str, int, int], tuple[float, float, int]] = {}  # stamp, planning s, simulations

    def expect(self, target_id: str, episode: int) -> None:
        """A target episode that counts (as a TIMEOUT) even if its decision never arrives."""
        self.results.setdefault((target_id, episode), TargetEpisode())

    def truth(self, target_id: str, episode: int, attributes: dict[str, str], model_name: str = "") -> None:
        self.truths[(target_id, episode)] = dict(attributes)
        self.true_models[(target_id, episode)] = model_name

    def decision(self, target_id: str, episode: int, attribute: str, value: str, outcome: Outcome,
                 steps: int, cost: float) -> None:
        self.results[(target_id, episode)] = TargetEpisode(attribute, value, outcome, steps, cost)

    def decided(self, target_id: str, episode: int) -> bool:
        result = self.results.get((target_id, episode))
        return result is not None and result.outcome != Outcome.TIMEOUT

    def observation(self, target_id: str, episode: int, step: int, stamp: float) -> None:
        self.observed_at[(target_id, episode, step)] = stamp

    def action(self, target_id: str, episode: int, step: int, stamp: float, planning_time: float,
               simulations: int = 0) -> None:
        self.acted_at[(target_id, episode, step)] = (stamp, planning_time, simulations)

    def episode_results(self) -> list[EpisodeResult]:
        """Every target episode as the summary counts it, with its timed actions."""
        timed: dict[tuple[str, int], list[tuple[float, float, int]]] = {}
        for (target_id, episode, step), (stamp, planning, simulations) in self.acted_at.items():
            seen = self.observed_at.get((target_id, episode, step))
            if seen is not None:
                timed.setdefault((target_id, episode), []).append((stamp - seen, planning, simulations))
        out = []
        for key, r in self.results.items():
            truth = self.truths.get(key, {})
            latency, planning, simulations = zip(*timed[key]) if key in timed else ((), (), ())
            out.append(EpisodeResult(r.outcome, self.true_models.get(key, ""), truth.get(r.attribute, ""), r.value,
                                     r.cost, r.steps, latency, planning, sum(simulations)))
        return out

    def summary(self, seconds: float = 0.0) -> dict:
        """:func:`~activeclass_ros.core.summary.summarise` of :meth:`episode_results`."""
        return summarise(self.episode_results(), seconds)
